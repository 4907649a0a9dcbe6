"""The offline simulator: the nodes' digital loop without ROS, and the continuous model.

* :func:`run_digital`     the digital loop of :mod:`esdi_ros.core.digital`, step for
                          step what the node graph computes (same functions, same order)
* :func:`run_continuous`  the continuous-time model (eq. 25 or eq. 6) with solve_ivp
* :func:`run_averaged`    the averaged system (eq. 33 or eq. 16)
* :func:`run_batch`       the digital loop vectorized over a batch of initial positions
                          and/or dither scales (e.g. a basin map), with a progress bar

Every run returns a :class:`Trajectory` whose arrays are indexed by the sample k
(t_k = k h, k = 0 .. N-1: the messages the graph publishes), plus the state after
the last step.  :meth:`Trajectory.orbit` summarizes the end of a source-seeking run.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field, replace

import numpy as np
from scipy.integrate import solve_ivp

from . import digital, dynamics, graphs
from .errors import ParameterError
from .scenario import Scenario
from .sensor import SensorNoise

#: number of whole dither periods that the orbit summary averages over
ORBIT_PERIODS = 10


@dataclass(frozen=True)
class Orbit:
    """End-of-run summary of a source-seeking trajectory (all in metres).

    ``centre``: time average of q over the last ``periods`` whole dither periods;
    ``radius``: RMS distance of q from that centre over the same window;
    ``distance``: |centre - global maximizer of psi|.
    """

    centre: np.ndarray
    radius: float
    distance: float
    periods: int
    window: tuple

    def as_dict(self):
        return {'centre': [float(x) for x in self.centre], 'radius': float(self.radius),
                'distance_to_source': float(self.distance), 'periods': self.periods,
                'window_s': [float(x) for x in self.window]}


def orbit_window(n_samples: int, h: float, period: float, periods: int = ORBIT_PERIODS):
    """(first sample, number of whole periods) of the averaging window at the end of a run.

    Uses ``periods`` whole periods, or as many as fit if the run is shorter (at least 1).
    The window holds round(n P / h) samples; its length differs from n P by at most h/2,
    so the orbit's zero-mean part leaks into the centre by at most ~ radius h / (n P)."""
    fit = int(np.floor(n_samples * h / period))
    if fit < 1:
        raise ParameterError(f'the run ({n_samples * h:g} s) is shorter than one dither period '
                             f'({period:g} s): no orbit centre can be formed')
    n = min(periods, fit)
    return n_samples - int(round(n * period / h)), n


def orbit_summary(t, q, h, period, maximizer, periods: int = ORBIT_PERIODS) -> Orbit:
    """The :class:`Orbit` of positions q (N, 2) sampled at t (N,) with period h."""
    start, n = orbit_window(len(q), h, period, periods)
    win = q[start:]
    centre = win.mean(axis=0)
    radius = float(np.sqrt(np.mean(np.sum((win - centre) ** 2, axis=-1))))
    return Orbit(centre, radius, float(np.linalg.norm(centre - maximizer)), n, (t[start], t[-1]))


@dataclass
class Trajectory:
    """Time series of one run: ``t`` (N,) and named arrays ``data[name]`` (N, ...).

    Source seeking: q, v (N, 2), y, eta, y_hp (N,), f (N, 2); the state after the last
    step in ``final`` (q, v, eta).  Classical ES: x (N, 2), y, eta, y_hp, theta,
    theta_hat, xi, a (N,).  Continuous runs have no f / y_hp samples of a hold.
    """

    t: np.ndarray
    data: dict
    scenario: Scenario
    kind: str = 'digital'
    final: dict = dc_field(default_factory=dict)

    def __getattr__(self, name):
        try:
            return self.__dict__['data'][name]
        except KeyError:
            raise AttributeError(name) from None

    def orbit(self, periods: int = ORBIT_PERIODS) -> Orbit:
        sc = self.scenario
        return orbit_summary(self.t, self.data['q'], self.t[1] - self.t[0], sc.dither_period(),
                             sc.field().global_maximizer(), periods)


def _steps(sc: Scenario, duration):
    if duration is not None:
        if not (np.isfinite(duration) and duration > 0):
            raise ParameterError(f'duration = {duration!r}: expected a number of seconds > 0', 'duration')
        return int(round(duration / sc.h))
    return sc.steps


# --- source seeking --------------------------------------------------------------

def run_digital(sc: Scenario, duration: float | None = None, per_node: bool = False) -> Trajectory:
    """The digital loop of the scenario's node graph (:func:`run_ss_digital`,
    :func:`run_es_digital`: ``impl['digital']`` of :mod:`esdi_ros.core.graphs`)."""
    return sc.spec.function('digital')(sc, duration, per_node)


def run_continuous(sc: Scenario, duration: float | None = None, method: str = 'RK45',
                   rtol: float = 1e-8, atol: float = 1e-10) -> Trajectory:
    """The continuous model (eq. 25, or eq. 6 for classical ES) sampled at t_k = k h."""
    return sc.spec.function('continuous')(sc, duration, method, rtol, atol)


def run_averaged(sc: Scenario, duration: float | None = None, **kw) -> Trajectory:
    """The averaged system (eq. 33; eq. 16 for classical ES) sampled at t_k = k h
    (keywords: :func:`run_ss_averaged`, :func:`run_es_averaged`)."""
    return sc.spec.function('averaged')(sc, duration, **kw)


def report(tr: 'Trajectory') -> dict:
    """The end-of-run figures of a simulated trajectory (``esdi simulate``'s report):
    ``impl['sim_report']`` of its graph."""
    return tr.scenario.spec.function('sim_report')(tr)


def ss_report(tr: 'Trajectory') -> dict:
    """Source seeking: the final position and the orbit over the last dither periods."""
    return {'final_position': [float(x) for x in tr.final['q']], **tr.orbit().as_dict()}


def es_report(tr: 'Trajectory') -> dict:
    """Classical ES: the final theta_hat and its mean over the last whole dither period."""
    sc = tr.scenario
    out = {'final_theta_hat': float(tr.final['theta_hat'])}
    period = sc.dither_period()
    if tr.t[-1] + sc.h >= period:
        # theta_hat oscillates with the dither: its mean over the last whole period
        last = tr.t >= tr.t[-1] + sc.h - period
        out['theta_hat_mean_last_period'] = float(np.mean(tr.theta_hat[last]))
    return out


def run_ss_digital(sc: Scenario, duration: float | None = None, per_node: bool = False) -> Trajectory:
    """The source-seeking graph's digital loop (module docstring of :mod:`esdi_ros.core.digital`).

    ``per_node=True`` calls each node's step function once per sample, exactly as the
    graph does.  The default computes the same steps faster: the known functions of time
    (``ForceLaw.terms``, the dither of eq. 21) are evaluated for all t_k in one vectorized
    call, psi by ``Field.psi_point`` and the plant / filter steps with the coefficients of
    ``PlantStep`` and ``highpass_decay`` in scalar arithmetic.  Both agree to rounding
    (~1e-13 m; test_simulate.py checks 1e-12)."""
    n, t, field, law, plant, decay, noise, q, v, eta = _digital_setup(sc, duration)
    if not per_node:
        return _run_digital_fast(sc, t, field, law, plant, decay, noise, q, v, eta)
    Q, V, F = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    Y, E = np.empty(n), np.empty(n)
    for k in range(n):
        y = float(field.psi(q)) + noise.sample()
        f = law.force(t[k], y - eta)
        Q[k], V[k], Y[k], E[k], F[k] = q, v, y, eta, f
        q, v = plant(q, v, f)
        eta = digital.highpass_step(eta, y, decay)
    return Trajectory(t, {'q': Q, 'v': V, 'y': Y, 'eta': E, 'y_hp': Y - E, 'f': F}, sc, 'digital',
                      {'q': q, 'v': v, 'eta': eta})


def _digital_setup(sc: Scenario, duration):
    n = _steps(sc, duration)
    hp, p0 = sc.node('highpass'), sc.node('plant')
    return (n, np.arange(n) * sc.h, sc.field(), sc.force_law(), sc.plant_step(),
            digital.highpass_decay(hp['omega_h'], sc.h), SensorNoise.from_params(sc.node('sensor')),
            np.array(p0['initial_position'], dtype=float), np.array(p0['initial_velocity'], dtype=float),
            float(hp['eta0']))


def _run_digital_fast(sc, t, field, law, plant, decay, noise, q, v, eta) -> Trajectory:
    n = len(t)
    noisy = noise.std > 0
    q1, q2 = (float(x) for x in q)
    v1, v2 = (float(x) for x in v)
    ff, nrm = law.terms(t)                       # (n, 2) each: f_k = ff_k + gain y_hp,k nrm_k
    ff1, ff2, n1, n2 = (a.tolist() for a in (ff[:, 0], ff[:, 1], nrm[:, 0], nrm[:, 1]))
    gain = law.gain
    pdecay, phi1, phi2, inv_m = plant.coefficients
    psi = field.psi_point
    Q1, Q2, V1, V2, Y, E, F1, F2 = ([0.0] * n for _ in range(8))
    for k in range(n):
        y = psi((q1, q2))
        if noisy:
            y += noise.sample()
        g = gain * (y - eta)
        f1 = ff1[k] + g * n1[k]
        f2 = ff2[k] + g * n2[k]
        Q1[k], Q2[k], V1[k], V2[k], Y[k], E[k], F1[k], F2[k] = q1, q2, v1, v2, y, eta, f1, f2
        g1, g2 = f1 * inv_m, f2 * inv_m
        q1, q2 = q1 + phi1 * v1 + phi2 * g1, q2 + phi1 * v2 + phi2 * g2
        v1, v2 = pdecay * v1 + phi1 * g1, pdecay * v2 + phi1 * g2
        eta = decay * eta + (1.0 - decay) * y    # digital.highpass_step
    Y, E = np.array(Y), np.array(E)
    return Trajectory(t, {'q': np.c_[Q1, Q2], 'v': np.c_[V1, V2], 'y': Y, 'eta': E, 'y_hp': Y - E,
                          'f': np.c_[F1, F2]}, sc, 'digital',
                      {'q': np.array([q1, q2]), 'v': np.array([v1, v2]), 'eta': eta})


def _source_seeking_setup(sc):
    p0, hp = sc.node('plant'), sc.node('highpass')
    x0 = np.r_[p0['initial_position'], p0['initial_velocity'], hp['eta0']].astype(float)
    return p0, hp, x0


def run_ss_continuous(sc: Scenario, duration: float | None = None, method: str = 'RK45',
                      rtol: float = 1e-8, atol: float = 1e-10) -> Trajectory:
    """The continuous model eq. (25) sampled at t_k = k h."""
    n = _steps(sc, duration)
    h = sc.h
    if sc.node('sensor')['noise_std'] > 0:
        raise ParameterError('the continuous model has no measurement noise: set sensor.noise_std=0.0')
    p0, hp, x0 = _source_seeking_setup(sc)
    law = replace(sc.force_law(), hold=0.0)
    rhs = dynamics.source_seeking_rhs(sc.field(), law, p0['mass'], p0['damping'], hp['omega_h'])
    t = np.arange(n + 1) * h
    sol = _solve(rhs, t, x0, method, rtol, atol, max_step=sc.dither_period() / 20)
    x = sol.y.T
    y = sc.field().psi(x[:, 0:2])
    return Trajectory(t[:n], {'q': x[:n, 0:2], 'v': x[:n, 2:4], 'eta': x[:n, 4], 'y': y[:n],
                              'y_hp': y[:n] - x[:n, 4], 'f': law.force(t[:n], y[:n] - x[:n, 4])},
                      sc, f'continuous ({method})', {'q': x[n, 0:2], 'v': x[n, 2:4], 'eta': x[n, 4]})


def run_ss_averaged(sc: Scenario, duration: float | None = None, rtol: float = 1e-8,
                    atol: float = 1e-10, transform_initial: bool = True) -> Trajectory:
    """The averaged system eq. (33) sampled at t_k = k h.

    For source seeking the averaged state approximates q~ of eq. (26), so by default it
    starts from the transformed initial state (q~(0), q~'(0)) (eq. 37) of the dither that
    the mass actually traces, (mu/m) u, with the averaged gain (mu/m) c (eq. 24)."""
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, x0 = _source_seeking_setup(sc)
    law = sc.force_law()
    s = sc.mass_ratio()
    if transform_initial:
        qt, vt = dynamics.transformed(law, p0['mass'], p0['damping'], 0.0, x0[0:2], x0[2:4])
        x0 = np.r_[qt, vt, x0[4]]
    rhs = dynamics.averaged_rhs(sc.field(), sc.traced_manifold(), p0['mass'], p0['damping'],
                                s * law.c, hp['omega_h'])
    t = np.arange(n + 1) * h
    sol = _solve(rhs, t, x0, 'RK45', rtol, atol)
    x = sol.y.T
    return Trajectory(t[:n], {'q': x[:n, 0:2], 'v': x[:n, 2:4], 'eta': x[:n, 4]}, sc, 'averaged',
                      {'q': x[n, 0:2], 'v': x[n, 2:4], 'eta': x[n, 4]})


def _solve(rhs, t, x0, method, rtol, atol, max_step=np.inf):
    sol = solve_ivp(rhs, (t[0], t[-1]), x0, method=method, t_eval=t, rtol=rtol, atol=atol,
                    max_step=max_step)
    if not sol.success:
        raise RuntimeError(f'solve_ivp ({method}) failed: {sol.message}')
    return sol


@dataclass(frozen=True)
class BatchResult:
    """End-of-run summary of a batch: per trajectory (B,) arrays; see :class:`Orbit`."""

    centre: np.ndarray       # (B, 2)
    radius: np.ndarray       # (B,)
    distance: np.ndarray     # (B,)
    initial_position: np.ndarray
    scale: np.ndarray
    final_q: np.ndarray
    steps: int

    def converged(self, tol: float):
        return self.distance <= tol


def run_batch(sc: Scenario, initial_positions=None, scales=None, duration: float | None = None,
              periods: int = ORBIT_PERIODS, progress: bool = False) -> BatchResult:
    """The digital loop for B trajectories at once (numpy over the batch axis).

    ``initial_positions`` (B, 2) and/or ``scales`` (B,), which multiply the dither curve
    u (for a disk: radii scale * a).  Only the orbit statistics over the final window are
    kept (running sums of q and |q|^2), so memory is O(B)."""
    if not sc.spec.has('batch'):
        have = [g.name for g in graphs.GRAPHS.values() if g.has('batch')]
        raise ParameterError(f'batch runs are implemented for the {", ".join(have)} graph, not {sc.graph}')
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, _ = _source_seeking_setup(sc)
    q0 = np.asarray(p0['initial_position'] if initial_positions is None else initial_positions, float)
    s = np.asarray(1.0 if scales is None else scales, float)
    q0, s = np.broadcast_arrays(np.atleast_2d(q0), np.atleast_1d(s)[:, None])
    s = s[:, 0].copy()
    q = q0.copy()
    if q.shape[-1] != 2:
        raise ParameterError(f'initial_positions must have shape (B, 2), got {q0.shape}')
    if np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ParameterError('scales must be finite and > 0')
    b = q.shape[0]
    v = np.broadcast_to(np.asarray(p0['initial_velocity'], float), q.shape).copy()
    eta = np.full(b, float(hp['eta0']))
    field, law, plant = sc.field(), sc.force_law(), sc.plant_step()
    decay = digital.highpass_decay(hp['omega_h'], h)
    if sc.node('sensor')['noise_std'] > 0:
        raise ParameterError('batch runs have no measurement noise: set sensor.noise_std=0.0')
    start, _ = orbit_window(n, h, sc.dither_period(), periods)
    acc, acc2 = np.zeros((b, 2)), np.zeros(b)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, unit='step', desc=f'batch of {b}', mininterval=0.5)
    ones = bool(np.all(s == 1.0))
    chunk = 2048                    # the dither terms for `chunk` samples at once (same values)
    for k in range(n):
        j = k % chunk
        if j == 0:
            ff, nrm = law.terms(np.arange(k, min(n, k + chunk)) * h)
        if k >= start:
            acc += q
            acc2 += q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]
        y = field.psi(q)
        f = law.combine(ff[j], nrm[j], y - eta, 1.0 if ones else s)
        q, v = plant(q, v, f)
        eta = decay * eta + (1.0 - decay) * y
        if bar is not None and (k % 1000 == 999 or k == n - 1):
            bar.update(k + 1 - bar.n)
    if bar is not None:
        bar.close()
    m = n - start
    centre = acc / m
    radius = np.sqrt(np.maximum(acc2 / m - np.einsum('bi,bi->b', centre, centre), 0.0))
    dist = np.linalg.norm(centre - field.global_maximizer(), axis=-1)
    return BatchResult(centre, radius, dist, q0, s, q, n)


# --- classical extremum seeking (Section 3) -----------------------------------------

def _es_setup(sc):
    p0, hp, c = sc.node('siso_plant'), sc.node('highpass'), sc.node('es_controller')
    decay_rate = c['epsilon'] ** 2 if c['amplitude_decay'] else 0.0
    return p0, hp, c, decay_rate


def run_es_digital(sc: Scenario, duration: float | None = None, per_node: bool = False) -> Trajectory:
    """The classical loop's digital version: siso_plant, highpass, es_controller nodes.

    ``per_node`` as in :func:`run_digital`: True calls the node step functions once per
    sample; the default does the same arithmetic in scalar form with sin(eps t_k)
    precomputed (agrees to rounding, tested)."""
    if not per_node:
        return _run_es_digital_fast(sc, duration)
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, c, decay_rate = _es_setup(sc)
    field = sc.field()
    plant = digital.SisoStep(h)
    ctrl = digital.EsControllerStep(c['epsilon'], c['omega_l'], c['k'], h, decay_rate)
    decay = digital.highpass_decay(hp['omega_h'], h)
    x = np.array(p0['initial_state'], float)
    th, xi, a, eta = float(c['theta_hat0']), float(c['xi0']), float(c['amplitude']), float(hp['eta0'])
    t = np.arange(n) * h
    out = {name: np.empty(n) for name in ('y', 'eta', 'theta', 'theta_hat', 'xi', 'a')}
    X = np.empty((n, 2))
    for k in range(n):
        y = float(field.psi(np.array([siso_s(x)])))
        theta = ctrl.theta(t[k], th, a)
        X[k] = x
        for name, val in (('y', y), ('eta', eta), ('theta', theta), ('theta_hat', th), ('xi', xi), ('a', a)):
            out[name][k] = val
        th, xi, a = ctrl(t[k], th, xi, a, y - eta)
        x = plant(x, theta)
        eta = digital.highpass_step(eta, y, decay)
    out['x'] = X
    out['y_hp'] = out['y'] - out['eta']
    return Trajectory(t, out, sc, 'digital', {'x': x, 'theta_hat': th, 'xi': xi, 'a': a, 'eta': eta})


def _run_es_digital_fast(sc: Scenario, duration) -> Trajectory:
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, c, decay_rate = _es_setup(sc)
    psi = sc.field().psi_point
    (p11, p12), (p21, p22) = digital.SisoStep(h).matrices[0].tolist()
    g1, g2 = digital.SisoStep(h).matrices[1].tolist()
    ctrl = digital.EsControllerStep(c['epsilon'], c['omega_l'], c['k'], h, decay_rate)
    xdecay, phi1, phi2, a_decay = ctrl.coefficients
    kgain, omega_l = ctrl.k, ctrl.omega_l
    c1, c2 = digital.SISO_C.tolist()
    decay = digital.highpass_decay(hp['omega_h'], h)
    x1, x2 = (float(v) for v in p0['initial_state'])
    th, xi, a, eta = float(c['theta_hat0']), float(c['xi0']), float(c['amplitude']), float(hp['eta0'])
    t = np.arange(n) * h
    sines = np.sin(ctrl.epsilon * t).tolist()
    cols = {name: [0.0] * n for name in ('x1', 'x2', 'y', 'eta', 'theta', 'theta_hat', 'xi', 'a')}
    X1, X2, Yl, El, TH, THH, XI, A = cols.values()
    for k in range(n):
        sk = sines[k]
        y = psi((x1 * c1 + x2 * c2,))
        theta = th + a * sk
        X1[k], X2[k], Yl[k], El[k], TH[k], THH[k], XI[k], A[k] = x1, x2, y, eta, theta, th, xi, a
        w = omega_l * ((y - eta) * a * sk)                       # EsControllerStep
        th, xi, a = th + kgain * (phi1 * xi + phi2 * w), xdecay * xi + phi1 * w, a * a_decay
        x1, x2 = x1 * p11 + x2 * p12 + theta * g1, x1 * p21 + x2 * p22 + theta * g2   # SisoStep
        eta = decay * eta + (1.0 - decay) * y                    # highpass_step
    out = {name: np.array(v) for name, v in cols.items() if name not in ('x1', 'x2')}
    out['x'] = np.c_[X1, X2]
    out['y_hp'] = out['y'] - out['eta']
    return Trajectory(t, out, sc, 'digital', {'x': np.array([x1, x2]), 'theta_hat': th, 'xi': xi,
                                              'a': a, 'eta': eta})


def siso_s(x):
    return float(digital.siso_output_argument(x))


def run_es_continuous(sc, duration=None, method='RK45', rtol=1e-8, atol=1e-10) -> Trajectory:
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, c, decay_rate = _es_setup(sc)
    field = sc.field()
    rhs = dynamics.es_rhs(field, c['epsilon'], hp['omega_h'], c['omega_l'], c['k'], decay_rate)
    x0 = np.r_[p0['initial_state'], c['theta_hat0'], c['xi0'], hp['eta0'], c['amplitude']].astype(float)
    t = np.arange(n + 1) * h
    sol = _solve(rhs, t, x0, method, rtol, atol, max_step=0.25)
    x = sol.y.T
    y = field.psi(digital.siso_output_argument(x[:, 0:2])[:, None])
    out = {'x': x[:n, 0:2], 'theta_hat': x[:n, 2], 'xi': x[:n, 3], 'eta': x[:n, 4], 'a': x[:n, 5],
           'y': y[:n]}
    out['theta'] = out['theta_hat'] + out['a'] * np.sin(c['epsilon'] * t[:n])
    out['y_hp'] = out['y'] - out['eta']
    return Trajectory(t[:n], out, sc, f'continuous ({method})', {'x': x[n, 0:2], 'theta_hat': x[n, 2]})


def run_es_averaged(sc, duration=None, rtol=1e-8, atol=1e-10) -> Trajectory:
    """eq. (16) with constant a (the scenario's amplitude); theta(0) = theta_hat(0), theta'(0) = k xi(0)."""
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, c, decay_rate = _es_setup(sc)
    if decay_rate:
        raise ParameterError('the averaged system eq. (16) has a constant amplitude: '
                             'set es_controller.amplitude_decay=false')
    rhs = dynamics.es_averaged_rhs(sc.field(), c['amplitude'], hp['omega_h'], c['omega_l'], c['k'])
    t = np.arange(n + 1) * h
    sol = _solve(rhs, t, np.array([c['theta_hat0'], c['k'] * c['xi0'], hp['eta0']], float), 'RK45', rtol, atol)
    x = sol.y.T
    return Trajectory(t[:n], {'theta_hat': x[:n, 0], 'eta': x[:n, 2]}, sc, 'averaged',
                      {'theta_hat': x[n, 0]})
