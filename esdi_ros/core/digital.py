"""The digital loop that the nodes run, one pure function per node and step.

Sample period h; at t_k = k h:

1. sensor      y_k = psi(q_k)
2. highpass    outputs eta_k and y_k - eta_k, then eta_{k+1} = highpass_step(eta_k, y_k)
3. controller  f_k = ForceLaw.force(t_k, y_k - eta_k)                  (eqs. 21 / 23)
4. plant       (q_{k+1}, v_{k+1}) = plant_step(q_k, v_k, f_k)          (eq. 20)

The force is held over [t_k, t_k + h) (zero-order hold) and the plant and the
filters are integrated exactly over the hold, so the only discretization error
is the hold itself.  Every function is vectorized over leading batch axes.

Exact hold of a damped integrator x' = v, v' = -lam v + g (g constant on the step):

    v_{k+1} = e^{-lam h} v_k + phi1 g,    x_{k+1} = x_k + phi1 v_k + phi2 g,
    phi1 = (1 - e^{-lam h}) / lam,        phi2 = (h - phi1) / lam,

with the limits phi1 = h, phi2 = h^2/2 for lam = 0.  The plant m q'' = -kappa q' + f
is this with lam = kappa/m, g = f/m; the first-order filter eta' = -omega_h eta + omega_h y
is the velocity part with lam = omega_h, g = omega_h y.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .manifolds import Manifold


@dataclass(frozen=True)
class Hold:
    """Exact zero-order-hold coefficients of x' = v, v' = -rate v + g over one period h."""

    rate: float
    h: float

    def __post_init__(self):
        if not (np.isfinite(self.h) and self.h > 0):
            raise ParameterError(f'sample period must be > 0 s, got {self.h!r}')
        if not (np.isfinite(self.rate) and self.rate >= 0):
            raise ParameterError(f'decay rate must be >= 0 1/s, got {self.rate!r}')

    @property
    def decay(self):
        return float(np.exp(-self.rate * self.h))

    @property
    def phi1(self):
        x = self.rate * self.h
        return self.h if x == 0 else float(-np.expm1(-x) / self.rate)

    @property
    def phi2(self):
        x = self.rate * self.h
        if x < 1e-4:                                   # series avoids cancellation in h - phi1
            return self.h**2 * (0.5 - x / 6 + x * x / 24)
        return float((self.h - self.phi1) / self.rate)


@dataclass(frozen=True)
class PlantStep:
    """The point-mass plant m q'' = -kappa q' + f (eq. 20) discretized exactly under a
    zero-order-held force.  q, v: (..., 2) in m and m/s; f: (..., 2) in N."""

    mass: float
    damping: float
    h: float

    def __post_init__(self):
        for name in ('mass', 'damping'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f'plant: {name} must be > 0, got {v!r}')
        hold = Hold(self.damping / self.mass, self.h)
        object.__setattr__(self, '_c', (hold.decay, hold.phi1, hold.phi2, 1.0 / self.mass))

    @property
    def coefficients(self):
        """(e^{-kappa h/m}, phi1, phi2, 1/m) of the exact step (module docstring)."""
        return self._c

    def __call__(self, q, v, f):
        decay, phi1, phi2, inv_m = self._c
        g = np.multiply(f, inv_m)
        return q + phi1 * v + phi2 * g, decay * v + phi1 * g


def plant_step(q, v, f, mass, damping, h):
    """One exact step of eq. (20): returns (q_{k+1}, v_{k+1}).  See :class:`PlantStep`."""
    return PlantStep(mass, damping, h)(q, v, f)


def highpass_decay(omega_h: float, h: float) -> float:
    """exp(-omega_h h), the one-step decay of the filter eta' = -omega_h eta + omega_h y (eq. 22)."""
    if not (np.isfinite(omega_h) and omega_h > 0):
        raise ParameterError(f'highpass: omega_h must be > 0 rad/s, got {omega_h!r}')
    return Hold(omega_h, h).decay


def highpass_step(eta, y, decay):
    """eta_{k+1} from eta_k and the held input y_k (exact for eq. 22); the filter output
    at t_k is y_k - eta_k.  ``decay`` is :func:`highpass_decay`."""
    return decay * eta + (1.0 - decay) * y


@dataclass(frozen=True, eq=False)
class ForceLaw:
    """The source-seeking force of eq. (21), or eq. (23) when ``mu`` != plant mass:

        f(t) = mu/eps^2 u''(tau) + c T / A(M) (y - eta) |u'(tau)| nu(u(tau)),  tau = t/eps + phase.

    ``manifold`` gives u (period T = 2 pi); ``epsilon`` > 0 (s), ``c`` > 0 the gain,
    ``mu`` > 0 (kg) the controller's mass estimate, ``phase`` (rad) shifts the dither.

    ``hold`` is the zero-order-hold period h (s) over which the force is held.  With
    ``hold > 0`` the two known functions of time in eq. (21) are replaced by their exact
    means over [t, t + h), computed at t (closed form: the mean of u''(s/eps)/eps^2 is
    (u'(tau(t+h)) - u'(tau(t))) / (eps h), and the mean of |u'| nu, a rotated u', is the
    rotated (u(tau(t+h)) - u(tau(t))) eps / h).  The held force then gives the plant the
    same impulse as the continuous dither, which removes the phase lag h/2 of a point
    sample (about 10x smaller deviation from eq. (25) at h = 5 ms, see the tests).
    ``hold = 0`` samples eq. (21) at t.
    """

    manifold: Manifold
    epsilon: float
    c: float
    mu: float
    phase: float = 0.0
    hold: float = 0.0

    def __post_init__(self):
        for name in ('epsilon', 'c', 'mu'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f'controller: {name} must be > 0, got {v!r}')
        if not np.isfinite(self.phase):
            raise ParameterError(f'controller: phase must be finite, got {self.phase!r}')
        if not (np.isfinite(self.hold) and self.hold >= 0):
            raise ParameterError(f'controller: hold must be >= 0 s, got {self.hold!r}')
        m = self.manifold
        object.__setattr__(self, '_gain', self.c * m.period / m.area)

    @property
    def gain(self):
        """c T / A(M), the gain of the measurement term (1/m^2 for T in s-units of tau)."""
        return self._gain

    def tau(self, t):
        return np.asarray(t, dtype=float) / self.epsilon + self.phase

    def dither(self, t):
        """u(t/eps + phase): where the orbit sits relative to its centre, (..., 2) m."""
        return self.manifold.u(self.tau(t))

    def terms(self, t):
        """(feedforward mu/eps^2 u'', boundary factor |u'| nu) at t, each (..., 2); the
        means over [t, t + hold) when ``hold`` > 0 (class docstring)."""
        m, eps, h = self.manifold, self.epsilon, self.hold
        if np.ndim(t) == 0:
            return self._terms_at(float(t))
        tau = self.tau(t)
        if h == 0:
            return (self.mu / eps**2) * m.ddu(tau), m.scaled_normal(tau)
        tau1 = self.tau(np.asarray(t, dtype=float) + h)
        ff = (self.mu / (eps * h)) * (m.du(tau1) - m.du(tau))
        d = (eps / h) * (m.u(tau1) - m.u(tau))
        return ff, m.orientation * np.stack([d[..., 1], -d[..., 0]], axis=-1)

    def _terms_at(self, t: float) -> tuple:
        """:meth:`terms` at one time t: the same formulas on Python floats
        (:meth:`Manifold.point <esdi_ros.core.manifolds.Manifold.point>`), each term a
        (2,) array.  Every caller with one t (the controller node, ``run_digital(per_node=
        True)``) takes this path, so they compute the same bits."""
        m, eps, h = self.manifold, self.epsilon, self.hold
        tau = t / eps + self.phase
        if h == 0:
            a1, a2 = m.point(tau, 2)
            d1, d2 = m.point(tau, 1)
            o = m.orientation
            g = self.mu / eps**2
            return np.array((g * a1, g * a2)), np.array((o * d2, -o * d1))
        tau1 = (t + h) / eps + self.phase
        p1, p2 = m.point(tau1, 1)
        q1, q2 = m.point(tau, 1)
        g = self.mu / (eps * h)
        u1, u2 = m.point(tau1, 0)
        w1, w2 = m.point(tau, 0)
        r = eps / h
        d1, d2 = r * (u1 - w1), r * (u2 - w2)
        o = m.orientation
        return np.array((g * (p1 - q1), g * (p2 - q2))), np.array((o * d2, -o * d1))

    def force(self, t, y_hp, scale=1.0):
        """f at time t (s) for the high-passed measurement y_hp = y - eta, (..., 2) in N.

        t is a scalar (shared by a batch) or broadcasts with y_hp.  ``scale`` (broadcasts
        with y_hp) applies the law to the curve scale*u instead of u (area scale^2 A):
        f = scale mu/eps^2 u'' + c T/(scale A) y_hp |u'| nu, as for a batch of disk radii.
        """
        ff, nrm = self.terms(t)
        return self.combine(ff, nrm, y_hp, scale)

    def combine(self, ff, nrm, y_hp, scale=1.0):
        """The force from the two dither terms (ff, nrm) = :meth:`terms` at t:
        f = scale ff + (c T / A) y_hp / scale nrm.  ``force(t, ...)`` is
        ``combine(*terms(t), ...)``; a batch run precomputes ``terms`` for many t at once."""
        y_hp = np.asarray(y_hp, dtype=float)
        scale = np.asarray(scale, dtype=float)
        return scale[..., None] * ff + (self._gain * y_hp / scale)[..., None] * nrm


# --- classical extremum seeking (Section 3, eqs. 6, 7, 17) ---------------------------

#: closed-loop matrix of eq. (17) under u = -x1 - 4 x2 + theta: x' = A x + B theta
SISO_A = np.array([[-1.0, 1.0], [-1.0, -3.0]])
SISO_B = np.array([0.0, 1.0])
#: output direction: y = psi(s) with s = x1 + 3 x2, so that y = psi(theta) at l(theta)
SISO_C = np.array([1.0, 3.0])


@dataclass(frozen=True)
class SisoStep:
    """Exact step of the linear closed loop x' = A x + B theta (eq. 17 with the feedback
    u = -x1 - 4 x2 + theta), theta held over the period h.  Equilibrium l(theta) = theta/4 [1, 1]."""

    h: float

    def __post_init__(self):
        from scipy.linalg import expm
        if not (np.isfinite(self.h) and self.h > 0):
            raise ParameterError(f'sample period must be > 0 s, got {self.h!r}')
        aug = np.zeros((3, 3))
        aug[:2, :2] = SISO_A
        aug[:2, 2] = SISO_B
        e = expm(aug * self.h)
        object.__setattr__(self, '_phi', e[:2, :2].copy())
        object.__setattr__(self, '_gamma', e[:2, 2].copy())

    @property
    def matrices(self):
        """(Phi, Gamma): x_{k+1} = Phi x_k + Gamma theta_k, Phi (2, 2), Gamma (2,)."""
        return self._phi, self._gamma

    def __call__(self, x, theta):
        return x @ self._phi.T + np.asarray(theta, dtype=float)[..., None] * self._gamma


def siso_output_argument(x):
    """s = x1 + 3 x2; the output of eq. (17) is y = psi(s) with psi of eq. (18)."""
    return np.asarray(x) @ SISO_C


@dataclass(frozen=True)
class EsControllerStep:
    """Exact step of the extremum-seeking filters of eqs. (6b, 6c) and of the amplitude
    a' = -decay_rate a (decay_rate = eps^2 for the shrinking amplitude, 0 for constant a).

    At t_k the controller outputs theta_k = theta_hat_k + a_k sin(eps t_k) (eq. 6a) and
    holds w_k = (y_k - eta_k) a_k sin(eps t_k) over the step:
    xi' = -omega_l xi + omega_l w, theta_hat' = k xi.
    """

    epsilon: float
    omega_l: float
    k: float
    h: float
    decay_rate: float = 0.0

    def __post_init__(self):
        for name in ('epsilon', 'omega_l', 'k'):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ParameterError(f'es_controller: {name} must be > 0, got {v!r}')
        hold = Hold(self.omega_l, self.h)
        object.__setattr__(self, '_c', (hold.decay, hold.phi1, hold.phi2,
                                        float(np.exp(-self.decay_rate * self.h))))

    @property
    def coefficients(self):
        """(e^{-omega_l h}, phi1, phi2, e^{-decay_rate h}) of the exact step."""
        return self._c

    def theta(self, t, theta_hat, a):
        """theta = theta_hat + a sin(eps t), the plant's set-point at t (eq. 6a)."""
        return theta_hat + a * np.sin(self.epsilon * t)

    def __call__(self, t, theta_hat, xi, a, y_hp):
        """(theta_hat, xi, a) at t + h from their values at t and y_hp = y - eta at t."""
        decay, phi1, phi2, a_decay = self._c
        w = np.asarray(y_hp) * a * np.sin(self.epsilon * t)
        g = self.omega_l * w
        return (theta_hat + self.k * (phi1 * xi + phi2 * g), decay * xi + phi1 * g, a * a_decay)
