"""The digital loop that the nodes run: the parameters of each node's step.

Sample period h; at t_k = k h:

1. sensor      y_k = psi(q_k)
2. highpass    outputs eta_k and y_k - eta_k, then eta_{k+1} = highpass_step(eta_k, y_k)
3. controller  f_k = ForceLaw.force(t_k, y_k - eta_k)                  (eqs. 21 / 23)
4. plant       (q_{k+1}, v_{k+1}) = PlantStep(q_k, v_k, f_k)           (eq. 20)

The force is held over [t_k, t_k + h) (zero-order hold) and the plant and the
filters are integrated exactly over the hold, so the only discretization error
is the hold itself.  The updates themselves are the kernels of
:mod:`esdi_ros.core.kernels`; this module holds the parameters: it validates them,
computes the coefficients of each exact step once, and packs them for the kernels.

Exact hold of a damped integrator x' = v, v' = -lam v + g (g constant on the step):

    v_{k+1} = e^{-lam h} v_k + phi1 g,    x_{k+1} = x_k + phi1 v_k + phi2 g,
    phi1 = (1 - e^{-lam h}) / lam,        phi2 = (h - phi1) / lam,

with the limits phi1 = h, phi2 = h^2/2 for lam = 0.  The plant m q'' = -kappa q' + f
is this with lam = kappa/m, g = f/m; the first-order filter eta' = -omega_h eta + omega_h y
is the velocity part with lam = omega_h, g = omega_h y.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import kernels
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
    def coefficients(self) -> tuple:
        """(e^{-kappa h/m}, phi1, phi2, 1/m) of the exact step (module docstring): the
        ``pc`` of :func:`esdi_ros.core.kernels.plant_step`."""
        return self._c

    def __call__(self, q, v, f):
        """(q_{k+1}, v_{k+1}) as (2,) arrays from q_k, v_k, f_k (each two floats)."""
        r = kernels.plant_step(float(q[0]), float(q[1]), float(v[0]), float(v[1]),
                               float(f[0]), float(f[1]), self._c)
        return np.array(r[:2]), np.array(r[2:])


def highpass_decay(omega_h: float, h: float) -> float:
    """exp(-omega_h h), the one-step decay of the filter eta' = -omega_h eta + omega_h y (eq. 22):
    the ``decay`` of :func:`esdi_ros.core.kernels.highpass_step`."""
    if not (np.isfinite(omega_h) and omega_h > 0):
        raise ParameterError(f'highpass: omega_h must be > 0 rad/s, got {omega_h!r}')
    return Hold(omega_h, h).decay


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
    ``hold = 0`` samples eq. (21) at t.  A digital loop of period h uses hold = 0 or h
    (:func:`esdi_ros.core.scenario.force_law_of`) and :meth:`sample_terms`.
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

    @functools.cached_property
    def kernel(self) -> tuple:
        """(lp, kw, cr, ci), float64 arrays: lp = [eps, phase, mu, hold, gain, orientation]
        and the manifold's coefficients, the arguments of
        :func:`esdi_ros.core.kernels.dither_terms`."""
        lp = np.array([self.epsilon, self.phase, self.mu, self.hold, self._gain, self.manifold.orientation])
        return (lp, *self.manifold.kernel)

    @functools.cached_property
    def _point_kernel(self) -> tuple:
        """:attr:`kernel` as tuples of Python floats, the manifold's from the manifold."""
        return (tuple(self.kernel[0].tolist()), *self.manifold._point_kernel)

    def tau(self, t):
        return np.asarray(t, dtype=float) / self.epsilon + self.phase

    def dither(self, t):
        """u(t/eps + phase): where the orbit sits relative to its centre, (..., 2) m."""
        return self.manifold.u(self.tau(t))

    def terms(self, t: float) -> tuple:
        """(ff1, ff2, n1, n2) at one time t (s): the feedforward mu/eps^2 u'' and the boundary
        factor |u'| nu of eq. (21), or their means over [t, t + hold) when ``hold`` > 0
        (class docstring): :func:`esdi_ros.core.kernels.dither_terms`, interpreted."""
        t = float(t)
        return kernels.dither_terms(*self._point_kernel, t, t + self.hold)

    def sample_terms(self, k: int, h: float) -> tuple:
        """:meth:`terms` of sample k of a digital loop with period h (= ``hold`` when
        hold > 0): over [k h, (k + 1) h), both ends computed from k as every loop kernel
        does (what the controller node calls per sample)."""
        return kernels.dither_terms(*self._point_kernel, k * h, (k + 1) * h)

    def terms_at(self, t):
        """:meth:`terms` for every t of an array (N,): shape (N, 4)."""
        t = np.ascontiguousarray(t, dtype=float).ravel()
        out = np.empty((t.size, 4))
        kernels.run_points('dither_terms_points', t.size, *self.kernel, t, out)
        return out

    def combine(self, terms: tuple, y_hp: float, scale: float = 1.0) -> tuple:
        """(f1, f2) from the four dither ``terms`` at t (:meth:`terms`) and y_hp = y - eta:
        f = scale ff + (c T/A) y_hp / scale nrm (:func:`esdi_ros.core.kernels.force`).
        ``force(t, y_hp)`` is ``combine(terms(t), y_hp)``: the controller node evaluates
        the terms when the position's stamp arrives and combines when y_hp does."""
        return kernels.force(*terms, self._gain, float(y_hp), float(scale))

    def force(self, t, y_hp):
        """f at time t (s) for the high-passed measurement y_hp = y - eta, in N: (f1, f2)
        for a scalar t, an (N, 2) array for arrays t and y_hp (N,)."""
        if np.ndim(t) == 0 and np.ndim(y_hp) == 0:
            return self.combine(self.terms(t), y_hp)
        t, y_hp = (np.ascontiguousarray(a, dtype=float).ravel() for a in np.broadcast_arrays(t, y_hp))
        out = np.empty((t.size, 2))
        kernels.run_points('forces', t.size, *self.kernel, t, y_hp, out)
        return out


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

    @functools.cached_property
    def coefficients(self) -> tuple:
        """(Phi11, Phi12, Phi21, Phi22, Gamma1, Gamma2): the ``sc`` of
        :func:`esdi_ros.core.kernels.siso_step`."""
        return (*self._phi.ravel().tolist(), *self._gamma.tolist())

    def __call__(self, x, theta) -> tuple:
        """x_{k+1} as two floats from x_k (two floats) and the held theta_k."""
        return kernels.siso_step(float(x[0]), float(x[1]), float(theta), self.coefficients)


def siso_output_argument(x):
    """s = x1 + 3 x2 for x (..., 2); the output of eq. (17) is y = psi(s) with psi of eq. (18)
    (:func:`esdi_ros.core.kernels.siso_output`, which is plain arithmetic on arrays too)."""
    x = np.asarray(x, dtype=float)
    return kernels.siso_output(x[..., 0], x[..., 1])


@dataclass(frozen=True)
class EsControllerStep:
    """Exact step of the extremum-seeking filters of eqs. (6b, 6c) and of the amplitude
    a' = -decay_rate a (decay_rate = eps^2 for the shrinking amplitude, 0 for constant a).

    At t_k the controller outputs theta_k = theta_hat_k + a_k sin(eps t_k) (eq. 6a) and
    holds w_k = (y_k - eta_k) a_k sin(eps t_k) over the step:
    xi' = -omega_l xi + omega_l w, theta_hat' = k xi
    (:func:`esdi_ros.core.kernels.es_theta`, :func:`~esdi_ros.core.kernels.es_step`).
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
        object.__setattr__(self, '_c', (float(self.epsilon), float(self.omega_l), float(self.k),
                                        hold.decay, hold.phi1, hold.phi2,
                                        float(np.exp(-self.decay_rate * self.h))))

    @classmethod
    def from_params(cls, values: dict, h: float) -> 'EsControllerStep':
        """The step of the es_controller's parameters (``epsilon``, ``omega_l``, ``k``,
        ``amplitude_decay``: the shrinking amplitude a' = -eps^2 a of Section 3.3)."""
        eps = values['epsilon']
        return cls(eps, values['omega_l'], values['k'], h, eps ** 2 if values['amplitude_decay'] else 0.0)

    @property
    def coefficients(self) -> tuple:
        """(eps, omega_l, k, e^{-omega_l h}, phi1, phi2, e^{-decay_rate h}): the ``ec`` of
        :func:`esdi_ros.core.kernels.es_step`."""
        return self._c

    def theta(self, t: float, theta_hat: float, a: float) -> float:
        """theta = theta_hat + a sin(eps t), the plant's set-point at t (eq. 6a)."""
        return kernels.es_theta(float(t), float(theta_hat), float(a), self._c[0])

    def __call__(self, t, theta_hat, xi, a, y_hp) -> tuple:
        """(theta_hat, xi, a) at t + h from their values at t and y_hp = y - eta at t."""
        return kernels.es_step(float(t), float(theta_hat), float(xi), float(a), float(y_hp), self._c)
