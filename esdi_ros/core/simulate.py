"""The offline simulator: the nodes' digital loop without ROS, and the continuous model.

* :func:`run_digital`     the digital loop: the loop kernel of :mod:`esdi_ros.core.kernels`,
                          compiled; step for step what the node graph computes (the same
                          kernels in the same order: the same bits)
* :func:`run_continuous`  the continuous-time model (eq. 25 or eq. 6) with solve_ivp
* :func:`run_averaged`    the averaged system (eq. 33 or eq. 16)
* :func:`run_fleet`       every robot of a fleet (:mod:`esdi_ros.core.fleet`), one run each
* :func:`run_batch`       the digital loop for a batch of initial positions and/or dither
                          scales (e.g. a basin map), compiled, in threads, with a progress
                          bar (on Dask: :mod:`esdi_ros.sweeps`)

Every run returns a :class:`Trajectory` whose arrays are indexed by the sample k
(t_k = k h, k = 0 .. N-1: the messages the graph publishes), plus the state after
the last step.  :meth:`Trajectory.orbit` summarizes the end of a source-seeking run.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field as dc_field, replace

import numpy as np

from . import digital, dynamics, graphs, kernels
from .errors import FieldDomainError, ParameterError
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
    compute_s: float = 0.0      # seconds of the simulation alone (no import, compilation or I/O)

    def __getattr__(self, name):
        try:
            return self.__dict__['data'][name]
        except KeyError:
            raise AttributeError(name) from None

    def orbit(self, periods: int = ORBIT_PERIODS) -> Orbit:
        sc = self.scenario
        return orbit_summary(self.t, self.data['q'], self.t[1] - self.t[0], sc.dither_period(),
                             sc.field().global_maximizer(), periods)


def check_domain(sc: Scenario, t, q, y=None) -> None:
    """Raise :class:`FieldDomainError` if the run left the field's domain: psi is NaN there
    (a ``grid`` field with outside = error, :func:`esdi_ros.core.kernels.grid_point`), and
    the NaN then runs through the loop, so a finite last sample means a whole run inside
    (one test per run, none in the loop).  The message names the first position where psi
    (``y``, else the next position ``q``) is not finite."""
    last = y[-1] if y is not None else q[-1].sum()
    if np.isfinite(last) and (y is None or np.isfinite(q[-1]).all()):
        return
    bad = ~np.isfinite(y) if y is not None else ~np.isfinite(q).all(axis=-1)
    k = int(np.argmax(bad))
    if y is None:
        k = max(k - 1, 0)
    raise FieldDomainError(f'{sc.field().outside_message(q[k])} at t = {t[k]:.6g} s')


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


def run_fleet(fleet, kind: str = 'digital', duration: float | None = None, **kw) -> dict:
    """Every robot of a :class:`~esdi_ros.core.fleet.Fleet` offline: {namespace:
    Trajectory}, in the fleet's order.  One run per robot of the function ``esdi
    simulate`` runs for one scenario (``kind``: 'digital' :func:`run_digital`,
    'continuous' :func:`run_continuous`, 'averaged' :func:`run_averaged`; ``kw`` go to
    it): the robots of a fleet do not interact (one field, one simulated time), so each
    robot's trajectory is its own single-robot run, bit for bit."""
    run = {'digital': run_digital, 'continuous': run_continuous, 'averaged': run_averaged}.get(kind)
    if run is None:
        raise ParameterError(f'kind = {kind!r}: expected digital, continuous or averaged', 'kind')
    return {ns: run(sc, duration, **kw) for ns, sc in fleet.robots.items()}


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
    """The source-seeking graph's digital loop (module docstring of :mod:`esdi_ros.core.digital`):
    the loop kernel :func:`esdi_ros.core.kernels.ss_run`, compiled (:mod:`~esdi_ros.core.compiled`).

    ``per_node=True`` runs the same loop interpreted, calling the step kernels one by one
    from Python as the nodes do (about 100x slower); both compute the same bits (tested)."""
    n = _steps(sc, duration)
    hp, p0 = sc.node('highpass'), sc.node('plant')
    kind, fp = sc.field().kernel
    state = np.array([*p0['initial_position'], *p0['initial_velocity'], hp['eta0']], dtype=float)
    args = (sc.h, state, np.array(sc.plant_step().coefficients), digital.highpass_decay(hp['omega_h'], sc.h),
            kind, fp, *sc.force_law().kernel, SensorNoise.from_params(sc.node('sensor')).draws(n))
    out = np.empty((n, 8))
    seconds = _run_loop('ss_run', args, out, per_node)
    q, v, y, eta, f = out[:, 0:2], out[:, 2:4], out[:, 4], out[:, 5], out[:, 6:8]
    check_domain(sc, np.arange(n) * sc.h, q, y)
    return Trajectory(np.arange(n) * sc.h, {'q': q, 'v': v, 'y': y, 'eta': eta, 'y_hp': y - eta, 'f': f},
                      sc, 'digital', {'q': state[0:2], 'v': state[2:4], 'eta': float(state[4])}, seconds)


def _run_loop(name: str, args: tuple, out: np.ndarray, per_node: bool) -> float:
    """Run the loop kernel ``name`` (compiled, or interpreted with ``per_node``) on
    ``args`` and ``out``; the state array args[1] is updated in place.  Returns the
    seconds of the loop alone (no import, no compilation)."""
    if per_node:
        state, py = args[1], [a.tolist() if isinstance(a, np.ndarray) else a for a in args]
        t0 = time.perf_counter()
        getattr(kernels, name)(*py, out)
        seconds = time.perf_counter() - t0
        state[:] = py[1]
        return seconds
    from . import compiled
    t0 = time.perf_counter()
    getattr(compiled, name)(*args, out)
    return time.perf_counter() - t0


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
    check_domain(sc, t, x[:, 0:2], y)
    return Trajectory(t[:n], {'q': x[:n, 0:2], 'v': x[:n, 2:4], 'eta': x[:n, 4], 'y': y[:n],
                              'y_hp': y[:n] - x[:n, 4], 'f': law.force(t[:n], y[:n] - x[:n, 4])},
                      sc, f'continuous ({method})', {'q': x[n, 0:2], 'v': x[n, 2:4], 'eta': x[n, 4]},
                      sol.compute_s)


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
    check_domain(sc, t, x[:, 0:2])
    return Trajectory(t[:n], {'q': x[:n, 0:2], 'v': x[:n, 2:4], 'eta': x[:n, 4]}, sc, 'averaged',
                      {'q': x[n, 0:2], 'v': x[n, 2:4], 'eta': x[n, 4]}, sol.compute_s)


def _solve(rhs, t, x0, method, rtol, atol, max_step=np.inf):
    """solve_ivp on t with t_eval = t; the result carries ``compute_s``, its seconds."""
    from scipy.integrate import solve_ivp     # here: importing scipy.integrate costs ~1 s
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (t[0], t[-1]), x0, method=method, t_eval=t, rtol=rtol, atol=atol,
                    max_step=max_step)
    sol.compute_s = time.perf_counter() - t0
    if not sol.success:
        raise RuntimeError(f'solve_ivp ({method}) failed: {sol.message}')
    return sol


@dataclass(frozen=True)
class BatchResult:
    """End-of-run summary of a batch: per trajectory (B,) arrays; see :class:`Orbit`.
    ``compute_s``: seconds of the loop alone; ``trajectory_steps_per_s`` = B steps / compute_s."""

    centre: np.ndarray       # (B, 2)
    radius: np.ndarray       # (B,)
    distance: np.ndarray     # (B,)
    initial_position: np.ndarray
    scale: np.ndarray
    final_q: np.ndarray
    steps: int
    compute_s: float = 0.0

    def converged(self, tol: float):
        return self.distance <= tol

    @property
    def trajectory_steps_per_s(self) -> float:
        return self.scale.size * self.steps / self.compute_s if self.compute_s > 0 else float('nan')


#: samples per call of the batch kernel between progress updates (and per Dask-free time slice)
BATCH_SLICE = 4000
#: samples whose dither terms the batch kernel computes at once (a (T, 4) buffer per chunk)
TERMS_BLOCK = 1024


@dataclass(frozen=True, eq=False)
class BatchProblem:
    """Everything a batch needs, as numbers (picklable: Dask ships it to its workers):
    the kernels' packed parameters, the B initial positions and dither scales, the
    number of samples and the first sample of the orbit window (:func:`orbit_window`)."""

    steps: int
    h: float
    start: int
    q0: np.ndarray             # (B, 2)
    scale: np.ndarray          # (B,)
    v0: np.ndarray             # (2,)
    eta0: float
    pc: np.ndarray
    hp_decay: float
    field: tuple               # (kind, p)
    law: tuple                 # (lp, kw, cr, ci)
    maximizer: np.ndarray

    @property
    def size(self) -> int:
        return self.scale.size

    def subset(self, lo: int, hi: int) -> 'BatchProblem':
        """The problem of trajectories lo .. hi-1 only (a Dask task's chunk)."""
        return replace(self, q0=self.q0[lo:hi].copy(), scale=self.scale[lo:hi].copy())

    def initial_state(self, lo: int = 0, hi: int | None = None) -> 'BatchState':
        """The state of trajectories lo .. hi-1 before sample 0."""
        q0 = self.q0[lo:hi]
        x = np.empty((q0.shape[0], 5))
        x[:, 0:2], x[:, 2:4], x[:, 4] = q0, self.v0, self.eta0
        return BatchState(x, np.zeros((q0.shape[0], 2)), np.zeros(q0.shape[0]), lo)

    def advance(self, st: 'BatchState', k0: int, k1: int) -> None:
        """Samples k0 .. k1-1 of the trajectories in ``st`` (in place; releases the GIL):
        :func:`esdi_ros.core.kernels.ss_batch`, compiled."""
        from . import compiled
        hi = st.lo + st.x.shape[0]
        compiled.ss_batch(k0, k1, self.h, self.start, st.x, self.scale[st.lo:hi], self.pc, st.acc, st.acc2,
                          self.hp_decay, *self.field, *self.law, st.terms)

    def solve(self, lo: int, hi: int) -> 'BatchState':
        """Trajectories lo .. hi-1 over all samples, in this thread (a Dask task)."""
        st = self.initial_state(lo, hi)
        self.advance(st, 0, self.steps)
        return st

    def first_exit(self, b: int) -> tuple:
        """(sample k, position q_k) where trajectory b first met a NaN psi (left a grid
        field's domain): the trajectory again, one sample per kernel call from the state
        before the slice in which it became NaN.  Only on that error path."""
        st = self.initial_state(b, b + 1)
        for k0 in range(0, self.steps, BATCH_SLICE):
            before = (st.x.copy(), st.acc.copy(), st.acc2.copy())
            self.advance(st, k0, min(self.steps, k0 + BATCH_SLICE))
            if not np.isfinite(st.x).all():
                st.x[:], st.acc[:], st.acc2[:] = before
                for k in range(k0, self.steps):
                    q = st.x[0, 0:2].copy()
                    self.advance(st, k, k + 1)
                    if not np.isfinite(st.x).all():
                        return k, q
        return self.steps, st.x[0, 0:2].copy()

    def check_domain(self, x, field_message) -> None:
        """Raise FieldDomainError if a trajectory's final state x (B, 5) is not finite,
        naming the first such trajectory's first position outside (``field_message(q)``)."""
        if np.isfinite(x).all():
            return
        b = int(np.argmax(~np.isfinite(x).all(axis=1)))
        k, q = self.first_exit(b)
        raise FieldDomainError(f'{field_message(q)} at t = {k * self.h:.6g} s (batch trajectory {b}: '
                               f'q(0) = ({self.q0[b, 0]:g}, {self.q0[b, 1]:g}) m, dither scale {self.scale[b]:g})')

    def result(self, states, compute_s: float) -> BatchResult:
        """The :class:`BatchResult` of chunk states that cover 0 .. B-1 in order."""
        x = np.concatenate([st.x for st in states])
        acc = np.concatenate([st.acc for st in states])
        acc2 = np.concatenate([st.acc2 for st in states])
        m = self.steps - self.start
        centre = acc / m
        radius = np.sqrt(np.maximum(acc2 / m - np.einsum('bi,bi->b', centre, centre), 0.0))
        dist = np.linalg.norm(centre - self.maximizer, axis=-1)
        return BatchResult(centre, radius, dist, self.q0, self.scale, x[:, 0:2].copy(), self.steps, compute_s)


@dataclass(eq=False)
class BatchState:
    """Trajectories lo .. lo+len(x)-1 of a batch: x (b, 5) = [q1, q2, v1, v2, eta] and the
    orbit sums acc (b, 2) of q and acc2 (b,) of |q|^2 over the samples k >= start."""

    x: np.ndarray
    acc: np.ndarray
    acc2: np.ndarray
    lo: int

    def __post_init__(self):
        self.terms = np.empty((TERMS_BLOCK, 4))

    def __getstate__(self):                     # the terms buffer is scratch space
        return {k: v for k, v in self.__dict__.items() if k != 'terms'}

    def __setstate__(self, d):
        self.__dict__.update(d)
        self.terms = np.empty((TERMS_BLOCK, 4))


def batch_problem(sc: Scenario, initial_positions=None, scales=None, duration: float | None = None,
                  periods: int = ORBIT_PERIODS) -> BatchProblem:
    """The :class:`BatchProblem` of a scenario: ``initial_positions`` (B, 2) and/or
    ``scales`` (B,), which multiply the dither curve u (for a disk: radii scale * a);
    either defaults to the scenario's (one start, scale 1)."""
    if not sc.spec.has('batch'):
        have = [g.name for g in graphs.GRAPHS.values() if g.has('batch')]
        raise ParameterError(f'batch runs are implemented for the {", ".join(have)} graph, not {sc.graph}')
    n = _steps(sc, duration)
    p0, hp, _ = _source_seeking_setup(sc)
    q0 = np.asarray(p0['initial_position'] if initial_positions is None else initial_positions, float)
    s = np.asarray(1.0 if scales is None else scales, float)
    if q0.shape[-1:] != (2,) or q0.ndim > 2:
        raise ParameterError(f'initial_positions = array of shape {q0.shape}: expected (B, 2)',
                             'initial_positions')
    if s.ndim > 1 or np.any(~np.isfinite(s)) or np.any(s <= 0):
        raise ParameterError('scales: expected finite numbers > 0', 'scales')
    q0, s = np.broadcast_arrays(np.atleast_2d(q0), np.atleast_1d(s)[:, None])
    if sc.node('sensor')['noise_std'] > 0:
        raise ParameterError('batch runs have no measurement noise: set sensor.noise_std=0.0')
    start, _ = orbit_window(n, sc.h, sc.dither_period(), periods)
    return BatchProblem(n, sc.h, start, np.ascontiguousarray(q0), np.ascontiguousarray(s[:, 0]),
                        np.asarray(p0['initial_velocity'], float), float(hp['eta0']),
                        np.array(sc.plant_step().coefficients), digital.highpass_decay(hp['omega_h'], sc.h),
                        sc.field().kernel, sc.force_law().kernel, np.asarray(sc.field().global_maximizer(), float))


def default_threads() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0))


def chunk_bounds(b: int, chunks: int) -> list:
    """[(lo, hi)]: b trajectories in ``chunks`` contiguous chunks of nearly equal size."""
    edges = np.linspace(0, b, min(chunks, b) + 1).round().astype(int)
    return [(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:])]


def run_batch(sc: Scenario, initial_positions=None, scales=None, duration: float | None = None,
              periods: int = ORBIT_PERIODS, progress: bool = False, threads: int | None = None) -> BatchResult:
    """The digital loop for B trajectories at once (:func:`batch_problem`).

    The compiled kernel :func:`esdi_ros.core.kernels.ss_batch` runs ``threads`` (default:
    every CPU) contiguous chunks of trajectories in parallel threads, :data:`BATCH_SLICE`
    samples at a time (a progress bar counts them).  Each trajectory does the arithmetic
    of :func:`run_ss_digital`, whatever its chunk: the result does not depend on
    ``threads`` (bit for bit, tested).  Only the orbit sums over the final window are
    kept, so memory is O(B).  For Dask, :func:`esdi_ros.sweeps.run_batch_dask`."""
    from concurrent.futures import ThreadPoolExecutor
    from . import compiled                               # compile (or load) before the clock starts
    del compiled
    problem = batch_problem(sc, initial_positions, scales, duration, periods)
    threads = default_threads() if threads is None else int(threads)
    if threads < 1:
        raise ParameterError(f'threads = {threads}: expected a whole number >= 1', 'threads')
    states = [problem.initial_state(lo, hi) for lo, hi in chunk_bounds(problem.size, threads)]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=problem.steps, unit='step', desc=f'batch of {problem.size}', mininterval=0.5)
    t0 = time.perf_counter()
    with ThreadPoolExecutor(len(states)) as pool:
        for k0 in range(0, problem.steps, BATCH_SLICE):
            k1 = min(problem.steps, k0 + BATCH_SLICE)
            for fut in [pool.submit(problem.advance, st, k0, k1) for st in states]:
                fut.result()
            if bar is not None:
                bar.update(k1 - k0)
    seconds = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    problem.check_domain(np.concatenate([st.x for st in states]), sc.field().outside_message)
    return problem.result(states, seconds)


# --- classical extremum seeking (Section 3) -----------------------------------------

def _es_setup(sc):
    p0, hp, c = sc.node('siso_plant'), sc.node('highpass'), sc.node('es_controller')
    return p0, hp, c, digital.EsControllerStep.from_params(c, sc.h)


def run_es_digital(sc: Scenario, duration: float | None = None, per_node: bool = False) -> Trajectory:
    """The classical loop's digital version (siso_plant, highpass, es_controller nodes):
    the loop kernel :func:`esdi_ros.core.kernels.es_run`; ``per_node`` as in
    :func:`run_ss_digital` (the same loop interpreted, the same bits)."""
    n = _steps(sc, duration)
    p0, hp, c, ctrl = _es_setup(sc)
    kind, fp = sc.field().kernel
    state = np.array([*p0['initial_state'], c['theta_hat0'], c['xi0'], c['amplitude'], hp['eta0']], dtype=float)
    args = (sc.h, state, np.array(digital.SisoStep(sc.h).coefficients), np.array(ctrl.coefficients),
            digital.highpass_decay(hp['omega_h'], sc.h), kind, fp)
    out = np.empty((n, 8))
    seconds = _run_loop('es_run', args, out, per_node)
    data = {name: out[:, j] for j, name in enumerate(('x1', 'x2', 'y', 'eta', 'theta', 'theta_hat', 'xi', 'a'))}
    data['x'] = out[:, 0:2]
    del data['x1'], data['x2']
    data['y_hp'] = data['y'] - data['eta']
    x1, x2, th, xi, a, eta = state.tolist()
    return Trajectory(np.arange(n) * sc.h, data, sc, 'digital',
                      {'x': state[0:2].copy(), 'theta_hat': th, 'xi': xi, 'a': a, 'eta': eta}, seconds)


def run_es_continuous(sc, duration=None, method='RK45', rtol=1e-8, atol=1e-10) -> Trajectory:
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, c, ctrl = _es_setup(sc)
    field = sc.field()
    rhs = dynamics.es_rhs(field, c['epsilon'], hp['omega_h'], c['omega_l'], c['k'], ctrl.decay_rate)
    x0 = np.r_[p0['initial_state'], c['theta_hat0'], c['xi0'], hp['eta0'], c['amplitude']].astype(float)
    t = np.arange(n + 1) * h
    sol = _solve(rhs, t, x0, method, rtol, atol, max_step=0.25)
    x = sol.y.T
    y = field.psi(digital.siso_output_argument(x[:, 0:2])[:, None])
    out = {'x': x[:n, 0:2], 'theta_hat': x[:n, 2], 'xi': x[:n, 3], 'eta': x[:n, 4], 'a': x[:n, 5],
           'y': y[:n]}
    out['theta'] = np.empty(n)
    kernels.run_points('es_thetas', n, t[:n].copy(), out['theta_hat'].copy(), out['a'].copy(), ctrl.epsilon,
                       out['theta'])
    out['y_hp'] = out['y'] - out['eta']
    return Trajectory(t[:n], out, sc, f'continuous ({method})', {'x': x[n, 0:2], 'theta_hat': x[n, 2]}, sol.compute_s)


def run_es_averaged(sc, duration=None, rtol=1e-8, atol=1e-10) -> Trajectory:
    """eq. (16) with constant a (the scenario's amplitude); theta(0) = theta_hat(0), theta'(0) = k xi(0)."""
    n = _steps(sc, duration)
    h = sc.h
    p0, hp, c, ctrl = _es_setup(sc)
    if ctrl.decay_rate:
        raise ParameterError('the averaged system eq. (16) has a constant amplitude: '
                             'set es_controller.amplitude_decay=false')
    rhs = dynamics.es_averaged_rhs(sc.field(), c['amplitude'], hp['omega_h'], c['omega_l'], c['k'])
    t = np.arange(n + 1) * h
    sol = _solve(rhs, t, np.array([c['theta_hat0'], c['k'] * c['xi0'], hp['eta0']], float), 'RK45', rtol, atol)
    x = sol.y.T
    return Trajectory(t[:n], {'theta_hat': x[:n, 0], 'eta': x[:n, 2]}, sc, 'averaged',
                      {'theta_hat': x[n, 0]}, sol.compute_s)
