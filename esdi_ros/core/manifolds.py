"""Dither manifolds M and their boundary curves u (Section 4.1).

The boundary of M is traced by a closed curve u: R -> R^2 of period T = 2*pi that is
smooth, zero-mean and has a nowhere-vanishing derivative, and whose restriction to
(0, T) is injective.  Every curve here is a trigonometric polynomial, stored as the
complex Fourier series

    u1(tau) + i u2(tau) = sum_k c_k exp(i k tau),     k in `wavenumbers`, k != 0,

so that u, its derivatives and its zero-mean antiderivative U are exact:
d^n/dtau^n multiplies c_k by (i k)^n and U has the coefficients c_k / (i k).  The sums
are the kernel :func:`esdi_ros.core.kernels.series_point` (:attr:`Manifold.kernel`).
A parametrization that is not zero-mean (a constant term c_0) is shifted so
that it is: c_0 is dropped (and kept, for information only, as
:attr:`Manifold.offset`).  From then on M is the region enclosed by the shifted,
zero-mean curve: the mass orbits its centre along that curve, and psi_bar_M
(eq. 31) is the average over that region.

The area is A(M) = pi * |sum_k k |c_k|^2| (Green's theorem), the orientation is
the sign of that sum (+1 counter-clockwise); the outward unit normal is
nu = orientation * (u2', -u1') / |u'|, hence |u'| nu = orientation * (u2', -u1')
without a division (the factor that eq. 21 needs).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import kernels
from .errors import ManifoldError

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True, eq=False)
class Manifold:
    """A closed dither curve u given by Fourier coefficients; see the module docstring.

    Build one with :func:`disk`, :func:`ellipse`, :func:`star` or
    :func:`from_fourier` (all validate the curve).
    """

    wavenumbers: np.ndarray      # int, shape (K,), no zero
    coefficients: np.ndarray     # complex, shape (K,)
    kind: str = 'fourier'
    offset: tuple = (0.0, 0.0)   # the constant term removed to make u zero-mean

    period: float = TWO_PI

    # -- evaluation (tau: array of any shape; result (..., 2)) -----------------
    @functools.cached_property
    def kernel(self) -> tuple:
        """(kw, cr, ci) of :func:`esdi_ros.core.kernels.series_point`: the wavenumbers and the
        real and imaginary parts of c_k (i k)^n for n = -1, 0, 1, 2 (flat, row n + 1)."""
        ik = 1j * self.wavenumbers
        rows = np.concatenate([self.coefficients / ik] + [self.coefficients * ik**n for n in (0, 1, 2)])
        return (np.ascontiguousarray(self.wavenumbers, dtype=float), np.ascontiguousarray(rows.real),
                np.ascontiguousarray(rows.imag))

    @functools.cached_property
    def _point_kernel(self) -> tuple:
        return tuple(tuple(a.tolist()) for a in self.kernel)

    def _series(self, tau, order):
        tau = np.asarray(tau, dtype=float)
        flat = np.ascontiguousarray(tau.ravel())
        out = np.empty((flat.size, 2))
        kernels.run_points('series_points', flat.size, *self.kernel, order + 1, flat, out)
        return out.reshape(tau.shape + (2,))

    def u(self, tau):
        """u(tau), the point of dM at parameter tau, shape (..., 2), metres."""
        return self._series(tau, 0)

    def du(self, tau):
        """u'(tau) = du/dtau, shape (..., 2)."""
        return self._series(tau, 1)

    def ddu(self, tau):
        """u''(tau), shape (..., 2)."""
        return self._series(tau, 2)

    def U(self, tau):
        """The zero-mean antiderivative U of u (eq. 26), shape (..., 2)."""
        return self._series(tau, -1)

    def speed(self, tau):
        """|u'(tau)|, shape (...)."""
        return np.linalg.norm(self.du(tau), axis=-1)

    def scaled_normal(self, tau):
        """|u'(tau)| nu(u(tau)), shape (..., 2): the boundary factor of eqs. (21) and (28)."""
        d = self.du(tau)
        return self.orientation * np.stack([d[..., 1], -d[..., 0]], axis=-1)

    def normal(self, tau):
        """The outward unit normal nu(u(tau)), shape (..., 2)."""
        n = self.scaled_normal(tau)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def point(self, tau: float, order: int = 0) -> tuple:
        """The ``order``-th derivative of u at one parameter tau (order -1: U), as a pair
        of floats: one call of the interpreted kernel (what a node computes per sample)."""
        return kernels.series_point(*self._point_kernel, order + 1, float(tau))

    # -- geometry ------------------------------------------------------------------
    @functools.cached_property
    def _signed_area(self):
        return float(np.pi * np.sum(self.wavenumbers * np.abs(self.coefficients) ** 2))

    @property
    def area(self):
        """A(M) in m^2 (exact)."""
        return abs(self._signed_area)

    @property
    def orientation(self):
        """+1 if u runs counter-clockwise around M, -1 otherwise."""
        return 1.0 if self._signed_area > 0 else -1.0

    @property
    def max_harmonic(self):
        """Largest |k|: the dither's highest angular frequency is max_harmonic / epsilon."""
        return int(np.max(np.abs(self.wavenumbers)))

    @property
    def extent(self):
        """max |u(tau)|, metres (bounds M around the origin)."""
        return float(np.max(np.linalg.norm(self.u(np.linspace(0, TWO_PI, 1024, endpoint=False)), axis=-1)))

    def scaled(self, factor):
        """The curve factor * u (the rescaling of eq. 24 with factor = mu/m)."""
        if not np.isfinite(factor) or factor <= 0:
            raise ManifoldError(f'scale factor must be > 0, got {factor!r}')
        return Manifold(self.wavenumbers, self.coefficients * factor, self.kind,
                        tuple(factor * np.asarray(self.offset)))

    def nodes(self, n):
        """n equispaced parameters tau_j = 2 pi j / n (the periodic trapezoidal rule)."""
        return np.arange(n) * (TWO_PI / n)


def from_fourier(wavenumbers, coefficients, kind='fourier', samples=None) -> Manifold:
    """Build and validate a curve from its complex Fourier coefficients.

    A constant term (k = 0) is removed and kept as ``offset`` (see module docstring).
    Raises :class:`ManifoldError` if the derivative vanishes somewhere, the area is
    zero, the curve is not traversed exactly once (turning number not +-1) or it
    intersects itself.  ``samples`` is the number of points of the polygon used for
    these checks (default ``max(1024, 32 * max|k|)``).
    """
    k = np.asarray(wavenumbers, dtype=int).ravel()
    c = np.asarray(coefficients, dtype=complex).ravel()
    if k.shape != c.shape or k.size == 0:
        raise ManifoldError(f'{kind}: wavenumbers and coefficients must have the same non-zero length')
    if not np.all(np.isfinite(c)):
        raise ManifoldError(f'{kind}: Fourier coefficients must be finite, got {c.tolist()}')
    offset = complex(np.sum(c[k == 0]))
    keep = (k != 0) & (np.abs(c) > 0)
    # merge duplicate wavenumbers
    uk, inv = np.unique(k[keep], return_inverse=True)
    uc = np.zeros(uk.size, dtype=complex)
    np.add.at(uc, inv, c[keep])
    if uk.size == 0:
        raise ManifoldError(f'{kind}: the curve is a single point (zero area)')
    m = Manifold(uk, uc, kind, (offset.real, offset.imag))
    _validate(m, samples or max(1024, 32 * m.max_harmonic))
    return m


def _validate(m: Manifold, n: int):
    tau = m.nodes(n)
    p = m.u(tau)
    d = m.du(tau)
    speed = np.linalg.norm(d, axis=-1)
    scale = float(np.max(np.linalg.norm(p, axis=-1)))
    if scale == 0 or not np.isfinite(scale):
        raise ManifoldError(f'{m.kind}: the curve is degenerate (zero size)')
    if np.min(speed) <= 1e-9 * np.max(speed):
        j = int(np.argmin(speed))
        raise ManifoldError(f"{m.kind}: the derivative u'(tau) vanishes at tau = {tau[j]:.6g} "
                            '(the dither must never stop)')
    if m.area <= 1e-12 * scale**2:
        raise ManifoldError(f'{m.kind}: the enclosed area A(M) is zero')
    # turning number: total change of the tangent angle over one period / 2 pi
    ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turning = (ang[-1] - ang[0] + np.angle(complex(*d[0]) / complex(*d[-1]))) / TWO_PI
    if abs(abs(turning) - 1) > 1e-6:
        raise ManifoldError(f'{m.kind}: the curve is not simple (its tangent turns '
                            f'{turning:.3g} times in one period; a simple closed curve turns once)')
    if _self_intersects(p):
        raise ManifoldError(f'{m.kind}: the curve intersects itself (u restricted to (0, T) '
                            'must be injective)')


def _self_intersects(p: np.ndarray) -> bool:
    """True if the closed polygon through the points p (n, 2) has two crossing,
    non-adjacent edges (proper crossings, vectorized O(n^2))."""
    a, b = p, np.roll(p, -1, axis=0)
    n = len(p)

    def cross(o, x, y):
        return (x[..., 0] - o[..., 0]) * (y[..., 1] - o[..., 1]) - (x[..., 1] - o[..., 1]) * (y[..., 0] - o[..., 0])

    for start in range(0, n, 256):                    # chunks keep memory at 256 x n
        ai, bi = a[start:start + 256, None], b[start:start + 256, None]
        d1 = cross(ai, bi, a[None])
        d2 = cross(ai, bi, b[None])
        d3 = cross(a[None], b[None], ai)
        d4 = cross(a[None], b[None], bi)
        hit = (d1 * d2 < 0) & (d3 * d4 < 0)
        i = np.arange(start, min(start + 256, n))[:, None]
        j = np.arange(n)[None]
        gap = np.abs(i - j)
        hit &= (gap > 1) & (gap < n - 1)
        if hit.any():
            return True
    return False


def _finite_positive(kind, name, value):
    if not np.isfinite(value) or value <= 0:
        raise ManifoldError(f'{kind}: {name} must be a finite number > 0 m, got {value!r}')


def disk(radius: float) -> Manifold:
    """The disk a*D of radius a, u = a [cos, sin] (Example 1, eq. 34)."""
    _finite_positive('disk', 'radius', radius)
    return from_fourier([1], [radius], 'disk')


def ellipse(semi_axes, rotation: float = 0.0) -> Manifold:
    """Ellipse with semi-axes (a, b) in metres, rotated by ``rotation`` radians:
    u = R(rotation) [a cos tau, b sin tau]."""
    a, b = (float(x) for x in semi_axes)
    _finite_positive('ellipse', 'semi_axes[0]', a)
    _finite_positive('ellipse', 'semi_axes[1]', b)
    if not np.isfinite(rotation):
        raise ManifoldError(f'ellipse: rotation must be finite, got {rotation!r}')
    r = np.exp(1j * rotation)
    return from_fourier([1, -1], [r * (a + b) / 2, r * (a - b) / 2], 'ellipse')


def star(radius: float, fourier_cos=(), fourier_sin=()) -> Manifold:
    """Star-shaped curve u(phi) = r(phi) [cos phi, sin phi] with

        r(phi) = radius + sum_n fourier_cos[n-1] cos(n phi) + fourier_sin[n-1] sin(n phi),

    shifted to zero mean (a first harmonic of r moves the mean).  r must stay > 0.
    """
    _finite_positive('star', 'radius', radius)
    ac = np.asarray(fourier_cos, dtype=float).ravel()
    bs = np.asarray(fourier_sin, dtype=float).ravel()
    n = max(ac.size, bs.size)
    ac = np.pad(ac, (0, n - ac.size))
    bs = np.pad(bs, (0, n - bs.size))
    phi = np.linspace(0, TWO_PI, max(1024, 64 * n), endpoint=False)
    r = radius + sum(ac[j] * np.cos((j + 1) * phi) + bs[j] * np.sin((j + 1) * phi) for j in range(n))
    if np.min(r) <= 0:
        raise ManifoldError(f'star: r(phi) must stay > 0, but min r = {np.min(r):.4g} m '
                            f'at phi = {phi[np.argmin(r)]:.4g} rad (reduce fourier_cos/fourier_sin)')
    ks, cs = [1], [complex(radius)]
    for j in range(n):
        m = j + 1
        ks += [m + 1, 1 - m]
        cs += [(ac[j] - 1j * bs[j]) / 2, (ac[j] + 1j * bs[j]) / 2]
    return from_fourier(ks, cs, 'star')


#: manifold type name -> constructor; the scenario key ``manifold.type``.
MANIFOLDS = {'disk': disk, 'ellipse': ellipse, 'star': star}


def make_manifold(kind: str, **params) -> Manifold:
    """Build the manifold ``kind`` (a key of :data:`MANIFOLDS`) from keyword parameters."""
    try:
        ctor = MANIFOLDS[kind]
    except KeyError:
        raise ManifoldError(f'unknown manifold type {kind!r}; allowed: {sorted(MANIFOLDS)}') from None
    try:
        return ctor(**params)
    except TypeError as err:
        raise ManifoldError(f'manifold {kind!r}: {err}') from err
