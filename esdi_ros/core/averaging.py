"""Local averages of psi: the averaged signals that the averaged systems follow.

Source seeking (Section 4.2), for a manifold M with boundary curve u:

* ``psi_bar(field, M, q)``      psi_bar_M(q) = (1/A) int_M psi(q + p) dp             (eq. 31)
* ``grad_psi_bar(field, M, q)`` (1/A) int_0^T psi(q + u) |u'| nu(u) dtau
                                = grad psi_bar_M(q) by the divergence theorem       (eqs. 28-30)
* ``z_bar(field, M, q)``        (1/T) int_0^T psi(q + u(tau)) dtau                  (eq. 32)

Classical extremum seeking in 1-D (Section 3.2), for a dither amplitude a:

* ``psi_bar_1d(field, a, theta)`` (1/2a) int_{-a}^{a} psi(theta+v) (4/pi) sqrt(1-(v/a)^2) dv (eq. 15)
* ``G_bar_1d(field, a, theta)``   (1/2pi) int_0^{2pi} psi(theta + a sin s) a sin s ds  (eq. 13a)
* ``z_bar_1d(field, a, theta)``   (1/2pi) int_0^{2pi} psi(theta + a sin s) ds          (eq. 13b)

Quadratures and their accuracy:

* Integrals over one period of a smooth periodic integrand use the n-point
  trapezoidal rule, whose error decays geometrically in n (like rho^-n for an
  integrand analytic in a strip of half-width log rho); for the trigonometric
  polynomials and Gaussian-type fields here n = 128 gives ~1e-13 relative error.
* The area integral of eq. (31) uses the cone map p = s u(tau), s in [0, 1],
  whose Jacobian is s (u1 u2' - u2 u1'); its degree at p is the winding number
  of u around p, so int_M g = orientation * int_0^T int_0^1 g(s u) s (u x u') ds dtau
  for any simple closed curve, convex or not.  Gauss-Legendre in s (exact for
  polynomials of degree 2 n_s - 1) times the trapezoidal rule in tau.
* eq. (15) is Gauss-Chebyshev of the second kind: exact for polynomials of
  degree <= 2n - 1, geometric convergence for analytic psi.

M is always the region enclosed by the zero-mean curve u that the mass traces (a
parametrization given with a non-zero mean was shifted, see :mod:`manifolds`): that
is the average the closed loop follows, since q = q~ + u(t/eps) + O(eps) (eq. 26).

Every function takes points ``q`` of shape (..., 2) (or ``theta`` of any shape in
1-D) and works in chunks so that large grids do not exhaust memory.
"""
from __future__ import annotations

import numpy as np

from .fields import Field
from .manifolds import Manifold

#: number of trapezoidal nodes on the dither period (see module docstring)
N_TAU = 128
#: number of Gauss-Legendre nodes in the radial cone variable s
N_S = 32
_CHUNK = 1 << 21          # evaluations of psi per chunk


def _chunked(fn, q, width, out_shape):
    """Apply fn to the rows of q (flattened to (N, d)) in chunks of ~_CHUNK/width rows."""
    q = np.asarray(q, dtype=float)
    lead = q.shape[:-1]
    flat = q.reshape(-1, q.shape[-1])
    rows = max(1, _CHUNK // width)
    out = np.empty((flat.shape[0],) + out_shape)
    for i in range(0, flat.shape[0], rows):
        out[i:i + rows] = fn(flat[i:i + rows])
    return out.reshape(lead + out_shape)


def grad_psi_bar(field: Field, manifold: Manifold, q, n_tau: int = N_TAU):
    """grad psi_bar_M(q) by the boundary integral (eqs. 28-30); shape (..., 2), 1/m units of psi."""
    tau = manifold.nodes(n_tau)
    pts = manifold.u(tau)                                  # (n, 2)
    wn = manifold.scaled_normal(tau) * (manifold.period / n_tau / manifold.area)

    def fn(rows):
        return np.einsum('bn,nd->bd', field.psi(rows[:, None, :] + pts), wn)
    return _chunked(fn, q, n_tau, (2,))


def z_bar(field: Field, manifold: Manifold, q, n_tau: int = N_TAU):
    """z_bar_M(q), the mean of psi along one dither period (eq. 32); shape (...)."""
    pts = manifold.u(manifold.nodes(n_tau))

    def fn(rows):
        return field.psi(rows[:, None, :] + pts).mean(axis=1)
    return _chunked(fn, q, n_tau, ())


def psi_bar(field: Field, manifold: Manifold, q, n_tau: int = N_TAU, n_s: int = N_S):
    """psi_bar_M(q) = (1/A(M)) int_M psi(q + p) dp (eq. 31) by cone quadrature; shape (...)."""
    tau = manifold.nodes(n_tau)
    u = manifold.u(tau)
    du = manifold.du(tau)
    jac = (u[:, 0] * du[:, 1] - u[:, 1] * du[:, 0]) * manifold.orientation   # (n_tau,)
    x, w = np.polynomial.legendre.leggauss(n_s)
    s, ws = 0.5 * (x + 1), 0.5 * w                                      # on [0, 1]
    pts = (s[:, None, None] * u[None]).reshape(-1, 2)                   # (n_s*n_tau, 2)
    weights = (ws[:, None] * s[:, None] * jac[None]).ravel() * (manifold.period / n_tau / manifold.area)

    def fn(rows):
        return field.psi(rows[:, None, :] + pts) @ weights
    return _chunked(fn, q, pts.shape[0], ())


def G_bar(field: Field, manifold: Manifold, q, c: float, n_tau: int = N_TAU):
    """The averaged force of eq. (28), G_bar_M = c grad psi_bar_M (eq. 30); shape (..., 2)."""
    return c * grad_psi_bar(field, manifold, q, n_tau)


# --- one dimension (Section 3) -------------------------------------------------

def _as_points_1d(theta):
    return np.asarray(theta, dtype=float)[..., None]


def psi_bar_1d(field: Field, a: float, theta, n: int = 64):
    """psi_bar_a(theta) of eq. (15): the average of psi under the semicircle kernel
    (2/(pi a)) sqrt(1 - (v/a)^2) on [-a, a]; Gauss-Chebyshev (2nd kind) with n nodes."""
    j = np.arange(1, n + 1)
    x = np.cos(j * np.pi / (n + 1))
    w = (2.0 / (n + 1)) * np.sin(j * np.pi / (n + 1)) ** 2           # sums to 1
    th = np.asarray(theta, dtype=float)
    return field.psi(_as_points_1d(th[..., None] + a * x)) @ w


def dpsi_bar_1d(field: Field, a: float, theta, n: int = 64):
    """psi_bar_a'(theta): the kernel average of psi' (differentiation under the integral)."""
    j = np.arange(1, n + 1)
    x = np.cos(j * np.pi / (n + 1))
    w = (2.0 / (n + 1)) * np.sin(j * np.pi / (n + 1)) ** 2
    th = np.asarray(theta, dtype=float)
    return field.grad(_as_points_1d(th[..., None] + a * x))[..., 0] @ w


def G_bar_1d(field: Field, a: float, theta, n: int = 128):
    """G_bar_a(theta) of eq. (13a) by the trapezoidal rule over sigma in [0, 2 pi)."""
    s = np.arange(n) * (2 * np.pi / n)
    th = np.asarray(theta, dtype=float)
    return field.psi(_as_points_1d(th[..., None] + a * np.sin(s))) @ (a * np.sin(s)) / n


def z_bar_1d(field: Field, a: float, theta, n: int = 128):
    """z_bar_a(theta) of eq. (13b) by the trapezoidal rule over sigma in [0, 2 pi)."""
    s = np.arange(n) * (2 * np.pi / n)
    th = np.asarray(theta, dtype=float)
    return field.psi(_as_points_1d(th[..., None] + a * np.sin(s))).mean(axis=-1)


def psi_bar_polynomial(coefficients, a: float):
    """Closed form of eq. (15) for a polynomial psi = sum_j c_j theta^j: the
    coefficients (ascending) of psi_bar_a, from the moments of the semicircle law,
    E[v^(2i)] = Catalan(i) (a/2)^(2i), odd moments zero.  For eq. (18) this gives

        psi_bar_a = -t^4 + 8/15 t^3 + (6/5 - 3/2 a^2) t^2 + 2/5 a^2 t + 10 + 3/10 a^2 - a^4/8,

    i.e. the constant term of the printed eq. (19) should read -a^4/8, not -a^2/8.
    """
    from math import comb
    c = np.asarray(coefficients, dtype=float)
    deg = c.size - 1
    out = np.zeros(deg + 1)
    for j, cj in enumerate(c):
        for m in range(0, j + 1, 2):                        # E[(t+v)^j] = sum C(j,m) t^(j-m) E[v^m]
            i = m // 2
            moment = comb(2 * i, i) / (i + 1) * (a / 2) ** (2 * i)
            out[j - m] += cj * comb(j, m) * moment
    return out
