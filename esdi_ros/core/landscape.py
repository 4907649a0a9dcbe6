"""The landscape of the averaged signal: does the dither wash out the local maxima?

Before a long run one wants to know whether the dither can make the averaged system
converge to the global maximum.  This module computes the locally averaged signal,
finds all its critical points in a region and checks the paper's sufficient
conditions numerically:

* source seeking (Section 4): psi_bar_M (eq. 31, eq. 35 for the disk) on a grid and
  Assumption 4 (unique maximizer, no other critical point, inward gradient outside a
  compact set), which makes the averaged system eq. (33) GAS (Proposition 2);
* classical ES (Section 3): psi_bar_a (eq. 15, closed form eq. 19 for a polynomial)
  and Assumption 3, psi_bar_a'(theta) (theta - theta*) < 0 for theta != theta*, which
  makes eq. (16) GAS (Proposition 1).

Values on a grid (:func:`psi_bar_grid`)
---------------------------------------
For a disk (and any ellipse, i.e. a curve with harmonics +-1 only: M = A D, A a 2x2
matrix, D the unit disk) psi_bar_M is a convolution whose multiplier is exact:

    psi_bar_M^(k) = psi^(k) * m(k),   m(k) = 2 J1(|A^T k|) / |A^T k|

(for the disk of radius a, |A^T k| = a |k|; M is the region of the zero-mean curve, as
in :mod:`averaging`, so there is no shift).  psi is sampled on the region's grid
extended by a padding of whole grid cells on every side, transformed with an FFT,
multiplied by m and transformed back.  The FFT treats the padded box as periodic;
the result at a region point q is exact up to

* the periodic-extension error: the periodic continuation of psi jumps at the box
  edge by at most ``edge`` = max |psi| on the box boundary; the jump's Gibbs
  oscillation perturbs the trigonometric interpolant, hence the average, by at most
  about that amount.  Fields that decay (eq. 36 like exp(-(|q|/5)^2), Gaussians) make
  ``edge`` as small as wished: the padding is grown until ``edge`` <= 1e-12 max |psi|
  (for eq. 36 on [-12, 12]^2: ~14 m of padding).  A field that does not decay in the
  box falls back to quadrature (``method = 'quadrature'``).  The padding is at least
  the extent of M, so that q + M lies inside the box for every region point q.
* aliasing: psi's spectrum above the grid's Nyquist wavenumber pi/dx.  It is
  estimated by ``tail``, the largest |psi^| in the outer 10 % of the wavenumbers
  relative to the largest |psi^|; refine the grid if it is not small.

Measured against the quadrature :func:`averaging.psi_bar` (test_landscape.py): for
eq. (36), disk radii 1/2 and 1, [-12, 12]^2, 241 x 241: |FFT - quadrature| < 1e-12.
Other manifolds use the cone quadrature :func:`averaging.psi_bar` at every grid point,
and so does a ``grid`` field (a map, :class:`~esdi_ros.core.fields.GridField`) for every
manifold: the FFT would sample psi on the padded periodic box, ~14 m beyond the region for
eq. (36), where a map has no data (its extension by ``outside: clamp`` or ``value`` is
not continuous in the gradient, and a jump at the grid's edge spreads Gibbs oscillations
into the region), and its trigonometric interpolant of the samples is not the spline the
sensor measures; the quadrature averages exactly that spline.  ``method='fft'`` with a
grid field is an error.  psi_bar_M needs psi on the region grown by the extent of M: for
a grid with ``outside: error`` that must lie in the grid (:func:`check_inside`; the
default region is cut to it).

Critical points (:func:`critical_points`)
-----------------------------------------
The gradient always comes from the boundary integral :func:`averaging.grad_psi_bar`
(eqs. 28-30; trapezoidal rule, geometric convergence), on the grid and during the
refinement.  A grid cell is a candidate when each gradient component takes both
signs (or zero) on the cell's four corners -- necessary for a zero inside unless a
zero curve of a component enters and leaves the cell through one edge, which a grid
fine compared with psi_bar's features excludes.  From each candidate cell Newton's
method (scipy.optimize.root, 'hybr', with the Hessian by central differences of the
boundary-integral gradient) converges to the critical point; roots are kept if they
lie in the cell grown by one cell on each side and in the region, and merged when
closer than 1e-6 of the grid spacing.  Two critical points closer than a cell (near a
bifurcation) need not show the sign changes on the cell's corners, so the search is
repeated with REFINE = 8 times finer spacing in the 3 x 3 cells around every point
found and around every small local minimum of |grad psi_bar_M| (:func:`ghost_points`:
the gradient nearly vanishes between two close critical points).  Without it the
grid decided where the conditions start or stop to hold: for eq. (36) at a = 1.36,
1.3e-3 above the pitchfork at the origin (a_c = 1.358695, below), the four maxima
0.11 m from the origin were missed on the 61-, 121- and 201-point grids (tested), and
without the local minima of |grad| the saddle-minimum pairs that annihilate at
a = 0.979126 were missed on the 121-point grid from a = 0.97876 on.  With both, the
window edges below agree on grids of 61, 121 and 201 points to 1e-5.  A pair closer
than a cell / REFINE can still be missed; a missed pair of index sum 0 passes the
Poincare-Hopf check below.  The points are classified by the Hessian's eigenvalues:
both < 0 maximum, both > 0 minimum, opposite signs saddle, otherwise degenerate.

Consistency check (Poincare-Hopf): the winding number of grad psi_bar along the
region's boundary equals the sum of the indices of the critical points inside
(+1 for maxima and minima, -1 for saddles).  A mismatch means a critical point was
missed (or sits on the boundary); it is reported as a warning and fails the verdict.

What exactly is checked for Assumption 4 (:func:`analyze`)
---------------------------------------------------------
In the region R (a rectangle) only -- nothing outside R can be checked numerically:

1. (i)  exactly one local maximum q* of psi_bar_M in R, and psi_bar_M(q*) is at least
        the largest grid value (so the maximum of psi_bar_M over R is at q*);
2. (ii) no other critical point in R (and the index check above passes);
3. (iii) grad psi_bar_M(q) . (q - q*) <= 0 at every grid point and every boundary
        sample q with |q - q*| > r_C, where r_C is the largest |q - q*| among the
        points that violate it (0 if none).  The condition is said to hold if
        r_C < d_edge, the distance from q* to the boundary of R: then it holds on the
        whole boundary ring {q in R : |q - q*| > r_C}, which contains the boundary of R.
        (C is the disk of radius r_C around q*; whether the condition continues beyond
        R is not checked.)

Windows of radii (:func:`min_radius`)
-------------------------------------
The conditions are not monotone in the radius in general.  For eq. (36) and a disk
the ripple cos(3 q1) + cos(3 q2) is averaged by the factor 2 J1(3a)/(3a), which
vanishes at 3a = 3.83 and is negative for a in (1.28, 2.34): the ripple returns,
inverted, and the origin becomes a local minimum surrounded by a ring of maxima
(tested at a = 1.6 and 1.7).  Where exactly: by symmetry the Hessian of psi_bar_M at
the origin is h I, and h = Laplacian / 2 = C'(a) / a with C(r) = exp(-r^2/25) (6 +
2 J0(3r)) the mean of psi over the circle of radius r (divergence theorem), so the
origin is a maximum while

    C'(a) = -exp(-a^2/25) (6 J1(3a) + (2a/25) (6 + 2 J0(3a))) < 0,

which fails on (1.358695, 2.130249) (the zeros of C').  The conditions hold from the
saddle-node at a = 0.979126 (the last saddle-minimum pairs on the diagonals
annihilate, at (t, t) with t = 1.5256 and its mirror images) to a_c = 1.358695, and
again from 2.130249 (scanned to a = 6 at spacing 0.025: one window, open above).

So the search scans the radius on a grid and bisects every bracket [a_i-1, a_i] whose
ends differ, assuming one transition inside it (the scan spacing must be finer than
the features of the pattern), and reports each window of radii in which the
conditions hold with both edges bracketed to the tolerance.  In 1-D for a quartic
psi, psi_bar_a' is a cubic and Assumption 3 holds iff its discriminant is negative
(one simple real root); :func:`cubic_threshold` gives that threshold in closed form,
and the discriminant, a cubic in a^2 with one real root, makes (a_c, inf) the only
window.
"""
from __future__ import annotations

from dataclasses import dataclass, field as dc_field

import numpy as np
from numpy.polynomial import polynomial as P

from . import averaging
from .errors import ParameterError
from .fields import Field, Polynomial1D
from .manifolds import Manifold

#: the FFT padding is grown until max |psi| on the padded box's boundary <= EDGE_TOL max |psi|
EDGE_TOL = 1e-12
#: relative step of the central differences for the Hessian (times the region's size)
HESSIAN_STEP = 1e-6
#: sub-cells per grid cell in the patch searched again around each critical point found
REFINE = 8
#: a local minimum of |grad psi_bar| at most this fraction of the largest |grad| within two
#: cells is searched again with the finer patch (:func:`ghost_points`)
GHOST_RATIO = 0.25


# --- regions and grids ---------------------------------------------------------------

@dataclass(frozen=True)
class Region:
    """The rectangle [x0, x1] x [y0, y1] (m) in which the landscape is examined."""

    x0: float
    x1: float
    y0: float
    y1: float

    def __post_init__(self):
        vals = (self.x0, self.x1, self.y0, self.y1)
        if not all(np.isfinite(v) for v in vals) or self.x1 <= self.x0 or self.y1 <= self.y0:
            raise ParameterError(f'region = {" ".join(f"{v:g}" for v in vals)}: expected finite '
                                 'X0 < X1 and Y0 < Y1', 'region')

    @property
    def size(self) -> float:
        return max(self.x1 - self.x0, self.y1 - self.y0)

    def axes(self, n):
        """The grid axes: n equispaced points on [x0, x1] and on [y0, y1] (n an int, or
        (nx, ny))."""
        nx, ny = (n, n) if np.isscalar(n) else n
        return np.linspace(self.x0, self.x1, nx), np.linspace(self.y0, self.y1, ny)

    def contains(self, q, margin: float = 0.0) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(self.x0 - margin <= q[0] <= self.x1 + margin
                    and self.y0 - margin <= q[1] <= self.y1 + margin)

    def distance_to_boundary(self, q) -> float:
        """Distance from an inside point q to the boundary of the rectangle (m)."""
        q = np.asarray(q, dtype=float)
        return float(min(q[0] - self.x0, self.x1 - q[0], q[1] - self.y0, self.y1 - q[1]))

    def boundary(self, n: int):
        """n points per side along the boundary, counter-clockwise, shape (4 n, 2)."""
        s = np.linspace(0.0, 1.0, n, endpoint=False)
        x0, x1, y0, y1 = self.x0, self.x1, self.y0, self.y1
        sides = [np.c_[x0 + s * (x1 - x0), np.full(n, y0)], np.c_[np.full(n, x1), y0 + s * (y1 - y0)],
                 np.c_[x1 - s * (x1 - x0), np.full(n, y1)], np.c_[np.full(n, x0), y1 - s * (y1 - y0)]]
        return np.concatenate(sides)


def default_region(field: Field, manifold: Manifold, start) -> Region:
    """The square around psi's global maximizer q_psi that ``esdi landscape`` and the
    field_map node use by default: half-width max(4 extent(M), 4/3 |q(0) - q_psi|_inf),
    rounded up to whole metres ([-12, 12]^2 for Fig. 4: q(0) = (-9, 7)); for a field with
    a domain (:meth:`Field.domain`: a grid with outside = error) cut to the domain shrunk
    by the extent of M, so that psi_bar_M is defined on all of it."""
    star = field.global_maximizer()
    start = np.asarray(start, dtype=float)
    half = float(np.ceil(max(4.0 * manifold.extent, 4.0 / 3.0 * float(np.max(np.abs(start - star))))))
    box = [star[0] - half, star[0] + half, star[1] - half, star[1] + half]
    dom = field.domain()
    if dom is not None:
        e = manifold.extent
        box = [max(box[0], dom[0] + e), min(box[1], dom[1] - e), max(box[2], dom[2] + e), min(box[3], dom[3] - e)]
    return Region(*box)


def check_inside(field: Field, manifold: Manifold, region: Region) -> None:
    """psi_bar_M on ``region`` needs psi on the region grown by M's extent: raise
    ParameterError if that leaves the field's domain (a ``grid`` field with outside =
    error, :meth:`Field.domain`)."""
    dom = field.domain()
    if dom is None:
        return
    e = manifold.extent
    if region.x0 - e < dom[0] or region.x1 + e > dom[1] or region.y0 - e < dom[2] or region.y1 + e > dom[3]:
        raise ParameterError(
            f'region = {region.x0:g} {region.x1:g} {region.y0:g} {region.y1:g}: psi_bar_M there needs psi up '
            f'to the extent of M ({e:g} m) beyond it, outside the grid x in [{dom[0]:g}, {dom[1]:g}] m, y in '
            f'[{dom[2]:g}, {dom[3]:g}] m (choose a smaller region or field.outside clamp / value)', 'region')


def _check_grid(n):
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 8:
        raise ParameterError(f'grid = {n!r}: expected a whole number of grid points >= 8', 'grid')
    return int(n)


def affine_matrix(manifold: Manifold):
    """A (2, 2) with u(tau) = A [cos tau, sin tau] if the curve has only the harmonics
    +-1 (a disk or an ellipse: M = A D), else None."""
    if not set(manifold.wavenumbers.tolist()) <= {1, -1}:
        return None
    tau = np.array([0.0, np.pi / 2])
    return manifold.u(tau).T.copy()                # columns u(0), u(pi/2)


def ellipse_multiplier(A, kx, ky):
    """The exact Fourier multiplier of the average over the ellipse M = A D:
    (1/|M|) int_M exp(i k.p) dp = 2 J1(r)/r, r = |A^T k| (k in rad/m, A in m)."""
    from scipy.special import j1
    r = np.hypot(A[0, 0] * kx + A[1, 0] * ky, A[0, 1] * kx + A[1, 1] * ky)
    safe = np.where(r == 0, 1.0, r)
    return np.where(r == 0, 1.0, 2.0 * j1(safe) / safe)


@dataclass
class GridValues:
    """psi and psi_bar_M on the grid ``x`` (nx,) by ``y`` (ny,); arrays indexed [iy, ix].

    ``method`` 'fft' or 'quadrature'; for the FFT ``pad`` (m) of padding on each side,
    ``edge`` (max |psi| on the padded box boundary / max |psi|) and ``tail`` (aliasing
    estimate), see the module docstring."""

    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    psi_bar: np.ndarray
    method: str
    pad: float = 0.0
    edge: float = 0.0
    tail: float = 0.0

    @property
    def points(self):
        X, Y = np.meshgrid(self.x, self.y)
        return np.stack([X, Y], axis=-1)


def psi_bar_grid(field: Field, manifold: Manifold, region: Region, n,
                 method: str = 'auto', max_box: int = 4096) -> GridValues:
    """psi (eq. 36 or any field) and psi_bar_M (eq. 31) on an n x n grid over ``region``
    (n an int, or (nx, ny) points along x and y).

    ``method``: 'fft' (disk/ellipse only), 'quadrature' (:func:`averaging.psi_bar`) or
    'auto' (FFT when possible and the padded box of at most ``max_box`` points per axis
    reaches the edge tolerance, else quadrature).  See the module docstring for the
    FFT's accuracy.
    """
    from scipy import fft
    nx, ny = (_check_grid(v) for v in ((n, n) if np.isscalar(n) else n))
    if method not in ('auto', 'fft', 'quadrature'):
        raise ParameterError(f'method {method!r}: expected auto, fft or quadrature')
    x, y = region.axes((nx, ny))
    X, Y = np.meshgrid(x, y)
    pts = np.stack([X, Y], axis=-1)
    psi = field.psi(pts)
    A = affine_matrix(manifold)
    if method == 'fft' and A is None:
        raise ParameterError(f'the FFT needs a disk or an ellipse, not a {manifold.kind} curve')
    if method == 'fft' and not field.fft_ok:
        raise ParameterError(f'the FFT samples psi on a periodic box beyond the region; a {field.name} '
                             'field has no data there: use the quadrature')
    check_inside(field, manifold, region)
    if A is not None and method != 'quadrature' and field.fft_ok:
        dx, dy = x[1] - x[0], y[1] - y[0]
        pad = max(manifold.extent, 0.25 * region.size)
        while True:
            px, py = int(np.ceil(pad / dx)), int(np.ceil(pad / dy))
            mx, my = fft.next_fast_len(nx + 2 * px), fft.next_fast_len(ny + 2 * py)
            if max(mx, my) > max_box:
                break
            bx = x[0] + dx * (np.arange(mx) - px)
            by = y[0] + dy * (np.arange(my) - py)
            BX, BY = np.meshgrid(bx, by)
            big = field.psi(np.stack([BX, BY], axis=-1))
            scale = float(np.max(np.abs(big))) or 1.0
            edge = max(np.max(np.abs(big[0])), np.max(np.abs(big[-1])),
                       np.max(np.abs(big[:, 0])), np.max(np.abs(big[:, -1]))) / scale
            if edge <= EDGE_TOL:
                spec = fft.fft2(big)
                kx = 2 * np.pi * fft.fftfreq(mx, dx)
                ky = 2 * np.pi * fft.fftfreq(my, dy)
                KX, KY = np.meshgrid(kx, ky)
                out = fft.ifft2(spec * ellipse_multiplier(A, KX, KY)).real
                kn = np.maximum(np.abs(KX) / np.abs(kx).max(), np.abs(KY) / np.abs(ky).max())
                mag = np.abs(spec)
                tail = float(mag[kn > 0.9].max() / mag.max())
                return GridValues(x, y, psi, out[py:py + ny, px:px + nx], 'fft',
                                  float(min(px * dx, py * dy)), float(edge), tail)
            pad *= 1.5
        if method == 'fft':
            raise ParameterError(f'the FFT box would exceed {max_box} points per axis before psi '
                                 f'decays to {EDGE_TOL:g} of its maximum at the box edge; '
                                 'use the quadrature')
    return GridValues(x, y, psi, averaging.psi_bar(field, manifold, pts), 'quadrature')


# --- critical points ------------------------------------------------------------------

@dataclass(frozen=True)
class CriticalPoint:
    """A zero of grad psi_bar_M: position ``q`` (m), ``kind`` ('maximum', 'minimum',
    'saddle', 'degenerate'), ``value`` psi_bar_M(q) (quadrature, eq. 31), Hessian
    ``eigenvalues`` (ascending), ``gradient_norm`` |grad psi_bar_M(q)| after Newton."""

    q: np.ndarray
    kind: str
    value: float
    eigenvalues: np.ndarray
    gradient_norm: float

    @property
    def index(self) -> int:
        """Poincare-Hopf index: +1 extremum, -1 saddle, 0 degenerate (unknown)."""
        return {'maximum': 1, 'minimum': 1, 'saddle': -1}.get(self.kind, 0)

    def as_dict(self):
        return {'q': [float(v) for v in self.q], 'kind': self.kind, 'value': float(self.value),
                'hessian_eigenvalues': [float(v) for v in self.eigenvalues],
                'gradient_norm': float(self.gradient_norm)}


def hessian_psi_bar(field: Field, manifold: Manifold, q, step: float):
    """Hessian of psi_bar_M at q (2,) by central differences of the boundary-integral
    gradient (eqs. 28-30), symmetrized; shape (2, 2), 1/m^2 units of psi."""
    q = np.asarray(q, dtype=float)
    e = np.eye(2) * step
    g = averaging.grad_psi_bar(field, manifold, np.stack([q + e[0], q - e[0], q + e[1], q - e[1]]))
    H = np.stack([(g[0] - g[1]) / (2 * step), (g[2] - g[3]) / (2 * step)], axis=-1)
    return 0.5 * (H + H.T)


def classify(eigenvalues, scale: float) -> str:
    """Kind of a critical point from its Hessian eigenvalues; |lambda| <= 1e-6 scale
    counts as zero (degenerate)."""
    lo, hi = np.sort(eigenvalues)
    tol = 1e-6 * scale
    if hi < -tol:
        return 'maximum'
    if lo > tol:
        return 'minimum'
    if lo < -tol and hi > tol:
        return 'saddle'
    return 'degenerate'


def gradient_grid(field: Field, manifold: Manifold, x, y):
    """grad psi_bar_M on the grid x (nx,) by y (ny,), shape (ny, nx, 2) (boundary integral)."""
    X, Y = np.meshgrid(x, y)
    return averaging.grad_psi_bar(field, manifold, np.stack([X, Y], axis=-1))


def candidate_cells(grad):
    """Indices (iy, ix) of the cells [x_ix, x_ix+1] x [y_iy, y_iy+1] on whose four
    corners both gradient components take both signs (or vanish)."""
    ok = np.ones(grad.shape[0] - 1, bool)[:, None] & np.ones(grad.shape[1] - 1, bool)[None]
    for c in range(2):
        g = grad[..., c]
        corners = np.stack([g[:-1, :-1], g[1:, :-1], g[:-1, 1:], g[1:, 1:]])
        ok &= (corners.min(axis=0) <= 0) & (corners.max(axis=0) >= 0)
    return np.argwhere(ok)


def _newton_in_cells(g, H, region, x, y, cells, gscale, found, merge):
    """Newton (scipy.optimize.root, 'hybr') from the centre and the corners of each cell
    [x_ix, x_ix+1] x [y_iy, y_iy+1] of ``cells``; appends to ``found`` the first root of
    each cell that lies in the cell grown by one cell on each side and in ``region`` and
    is farther than ``merge`` (dx, dy) from every root already found."""
    from scipy.optimize import root
    dx, dy = x[1] - x[0], y[1] - y[0]
    for iy, ix in cells:
        lo = np.array([x[ix] - dx, y[iy] - dy])
        hi = np.array([x[ix + 1] + dx, y[iy + 1] + dy])
        starts = [np.array([x[ix] + dx / 2, y[iy] + dy / 2])]
        starts += [np.array([x[ix + i], y[iy + j]]) for i in (0, 1) for j in (0, 1)]
        for q0 in starts:
            sol = root(g, q0, jac=H, method='hybr', options={'xtol': 1e-13})
            q = sol.x
            if (np.all(q >= lo) and np.all(q <= hi) and region.contains(q)
                    and np.linalg.norm(g(q)) <= 1e-9 * gscale):
                if not any(abs(q[0] - p[0]) < merge[0] and abs(q[1] - p[1]) < merge[1] for p in found):
                    found.append(q)
                break


def ghost_points(x, y, grad, ratio: float = GHOST_RATIO):
    """Grid points (list of (2,) arrays) where |grad| (grad: (ny, nx, 2)) has a local
    minimum over its 3 x 3 neighbours and is at most ``ratio`` times the largest |grad|
    within two cells: where two critical points closer than a cell may hide."""
    from scipy.ndimage import maximum_filter, minimum_filter
    gn = np.linalg.norm(grad, axis=-1)
    low = (gn == minimum_filter(gn, 3, mode='nearest')) & (gn <= ratio * maximum_filter(gn, 5, mode='nearest'))
    return [np.array([x[j], y[i]]) for i, j in np.argwhere(low)]


def _patch_axis(x, c, refine):
    """The axis of the patch around c: [c - 1.5 dx, c + 1.5 dx] clipped to [x0, x_-1],
    spacing dx / refine (at least 2 points)."""
    dx = x[1] - x[0]
    lo, hi = max(c - 1.5 * dx, x[0]), min(c + 1.5 * dx, x[-1])
    return np.linspace(lo, hi, max(2, int(round((hi - lo) / dx * refine)) + 1))


def critical_points(field: Field, manifold: Manifold, region: Region, x, y, grad, refine: int = REFINE):
    """Every critical point of psi_bar_M found from the grid gradient ``grad`` (ny, nx, 2)
    on x, y (module docstring), then again with ``refine`` times finer spacing in the
    patch of 3 x 3 cells around each point found and each :func:`ghost_points` point;
    sorted by decreasing psi_bar_M.  Returns (list of :class:`CriticalPoint`, number of
    candidate cells on the grid)."""
    dx, dy = x[1] - x[0], y[1] - y[0]
    step = HESSIAN_STEP * region.size
    gscale = float(np.max(np.linalg.norm(grad, axis=-1))) or 1.0
    merge = (1e-6 * dx, 1e-6 * dy)

    def g(q):
        return averaging.grad_psi_bar(field, manifold, q)

    def H(q):
        return hessian_psi_bar(field, manifold, q, step)

    cells = candidate_cells(grad)
    found: list[np.ndarray] = []
    _newton_in_cells(g, H, region, x, y, cells, gscale, found, merge)
    if refine > 1:
        # two critical points closer than a cell (near a bifurcation: the ring of maxima born
        # at the origin for eq. 36 just above a = 1.3587, the saddle-minimum pairs that
        # annihilate near a = 0.9791) need not show the sign changes on a cell's corners;
        # the patches of finer spacing around each point found and each small local minimum
        # of |grad psi_bar| (the gradient nearly vanishes between two close critical points)
        # resolve them
        seeds = list(found)
        seeds += [c for c in ghost_points(x, y, grad)          # not already in a point's patch
                  if not any(abs(c[0] - p[0]) <= dx and abs(c[1] - p[1]) <= dy for p in found)]
        for q in seeds:
            sx, sy = _patch_axis(x, q[0], refine), _patch_axis(y, q[1], refine)
            sub = gradient_grid(field, manifold, sx, sy)
            _newton_in_cells(g, H, region, sx, sy, candidate_cells(sub), gscale, found, merge)
    if not found:
        return [], len(cells)
    Q = np.array(found)
    vals = averaging.psi_bar(field, manifold, Q)
    hess = [H(q) for q in Q]
    eig = [np.linalg.eigvalsh(h) for h in hess]
    hscale = max(float(np.max(np.abs(e))) for e in eig) or 1.0
    pts = [CriticalPoint(q, classify(e, hscale), float(v), e, float(np.linalg.norm(g(q))))
           for q, v, e in zip(Q, vals, eig)]
    pts.sort(key=lambda p: -p.value)
    return pts, len(cells)


def winding_number(field: Field, manifold: Manifold, region: Region, n: int = 256, max_n: int = 1 << 14):
    """Winding number of grad psi_bar_M along the region's boundary (counter-clockwise)
    and the boundary samples and gradients used.  Sampling is doubled until consecutive
    gradient directions differ by less than pi/4.  Returns (winding, points, grads);
    winding is None if the gradient (nearly) vanishes on the boundary."""
    while True:
        pts = region.boundary(n)
        gr = averaging.grad_psi_bar(field, manifold, pts)
        norm = np.linalg.norm(gr, axis=-1)
        ang = np.arctan2(gr[:, 1], gr[:, 0])
        d = np.angle(np.exp(1j * np.diff(np.r_[ang, ang[0]])))
        if np.max(np.abs(d)) < np.pi / 4 or 4 * n >= max_n:
            break
        n *= 2
    if np.min(norm) <= 1e-9 * np.max(norm) or np.max(np.abs(d)) >= np.pi / 2:
        return None, pts, gr
    return int(round(d.sum() / (2 * np.pi))), pts, gr


# --- Assumption 4 ----------------------------------------------------------------------

_PLURAL = {'maximum': 'maxima', 'minimum': 'minima', 'saddle': 'saddles', 'degenerate': 'degenerate'}


def describe_counts(points) -> str:
    """'24 maxima, 16 minima, 40 saddles' for a list of :class:`CriticalPoint`."""
    parts = []
    for kind in ('maximum', 'minimum', 'saddle', 'degenerate'):
        k = sum(p.kind == kind for p in points)
        if k:
            parts.append(f'{k} {kind if k == 1 else _PLURAL[kind]}')
    return ', '.join(parts) or 'none'


@dataclass
class Landscape:
    """The result of :func:`analyze` (2-D) or :func:`analyze_1d`; see :meth:`as_dict`."""

    dim: int
    region: tuple
    grid: int
    critical: list
    maximizer_psi: np.ndarray
    maximizer: np.ndarray | None
    checks: dict
    holds: bool
    reasons: list
    info: dict = dc_field(default_factory=dict)
    #: GridValues (2-D) or the arrays (theta, psi, psi_bar_a, psi', psi_bar_a') on the grid (1-D)
    values: object = None

    @property
    def maxima(self):
        return [p for p in self.critical if p.kind == 'maximum']

    def counts(self):
        out = {'maximum': 0, 'minimum': 0, 'saddle': 0, 'degenerate': 0}
        for p in self.critical:
            out[p.kind] += 1
        return out

    @property
    def distance(self):
        """|maximizer of psi_bar - maximizer of psi| (m), None without a maximizer."""
        if self.maximizer is None:
            return None
        return float(np.linalg.norm(np.asarray(self.maximizer) - np.asarray(self.maximizer_psi)))

    def as_dict(self):
        return {
            'dimension': self.dim, 'region': [float(v) for v in self.region], 'grid': self.grid,
            'assumption': 4 if self.dim == 2 else 3,
            'holds': self.holds, 'reasons': list(self.reasons),
            'maximizer_psi': [float(v) for v in np.atleast_1d(self.maximizer_psi)],
            'maximizer_psi_bar': (None if self.maximizer is None
                                  else [float(v) for v in np.atleast_1d(self.maximizer)]),
            'distance': self.distance,
            'counts': self.counts(),
            'local_maxima': [p.as_dict() for p in self.maxima],
            'critical_points': [p.as_dict() for p in self.critical],
            'checks': _jsonable(self.checks), **_jsonable(self.info)}


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj


def analyze(field: Field, manifold: Manifold, region: Region, n: int = 201,
            method: str = 'auto') -> Landscape:
    """psi_bar_M on an n x n grid over ``region``, its critical points and the checks of
    Assumption 4 (module docstring: what exactly is checked)."""
    if field.dim != 2:
        raise ParameterError(f'analyze: needs a 2-D field, got dimension {field.dim}')
    n = _check_grid(n)
    gv = psi_bar_grid(field, manifold, region, n, method)
    grad = gradient_grid(field, manifold, gv.x, gv.y)
    crit, ncells = critical_points(field, manifold, region, gv.x, gv.y, grad)
    wind, bpts, bgrad = winding_number(field, manifold, region, max(64, n))
    index_sum = sum(p.index for p in crit)
    maxima = [p for p in crit if p.kind == 'maximum']
    q_star = maxima[0].q if maxima else None
    grid_max = float(np.max(gv.psi_bar))
    # accuracy of the grid values against quadrature at the critical points
    tol_val = 1e-9 * (float(np.max(np.abs(gv.psi_bar))) or 1.0)
    checks = {'candidate_cells': ncells, 'winding_number': wind, 'index_sum': index_sum,
              'index_check': wind is not None and wind == index_sum}
    reasons = []
    if not checks['index_check']:
        reasons.append(f'index check failed: the gradient winds {wind} times along the boundary '
                       f'but the critical points found have index sum {index_sum} (refine --grid)')
    checks['i_unique_maximizer'] = bool(len(maxima) == 1 and maxima[0].value >= grid_max - tol_val)
    if len(maxima) != 1:
        reasons.append(f'(i) {len(maxima)} local maxima of psi_bar in the region, need exactly 1')
    elif not checks['i_unique_maximizer']:
        reasons.append(f'(i) the grid maximum {grid_max:.6g} exceeds psi_bar at the only local maximum '
                       f'{maxima[0].value:.6g}: the maximum over the region is on its boundary')
    others = [p for p in crit if q_star is None or p is not maxima[0]]
    checks['ii_no_other_critical_point'] = not others
    if others:
        reasons.append('(ii) other critical points in the region: ' + describe_counts(others))
    if q_star is not None:
        pts = np.concatenate([gv.points.reshape(-1, 2), bpts])
        gr = np.concatenate([grad.reshape(-1, 2), bgrad])
        rel = pts - q_star
        dot = np.einsum('ij,ij->i', gr, rel)
        dist = np.linalg.norm(rel, axis=-1)
        bad = dot > 0
        r_c = float(dist[bad].max()) if bad.any() else 0.0
        d_edge = region.distance_to_boundary(q_star)
        checks.update({'iii_r_C': r_c, 'iii_distance_to_boundary': d_edge,
                       'iii_inward_outside_C': bool(r_c < d_edge)})
        if r_c >= d_edge:
            reasons.append(f'(iii) grad psi_bar . (q - q*) > 0 at a point {r_c:.4g} m from q*, not inside '
                           f'the largest disk around q* in the region (radius {d_edge:.4g} m)')
    else:
        checks['iii_inward_outside_C'] = False
        reasons.append('(iii) not checked: no maximizer of psi_bar in the region')
    holds = not reasons
    info = {'method': gv.method, 'manifold': manifold.kind, 'area': manifold.area,
            'extent': manifold.extent}
    if gv.method == 'fft':
        info.update({'fft_padding_m': gv.pad, 'fft_edge': gv.edge, 'fft_tail': gv.tail})
    return Landscape(2, (region.x0, region.x1, region.y0, region.y1), n, crit,
                     field.global_maximizer(), q_star, checks, holds, reasons, info, gv)


# --- one dimension: Assumption 3 ------------------------------------------------------

def _real_roots(coef, tol=1e-9):
    """Real roots (sorted, with multiplicity merged within tol*scale) of an ascending polynomial."""
    r = P.polyroots(coef)
    scale = max(1.0, float(np.max(np.abs(r)))) if r.size else 1.0
    real = np.sort(r[np.abs(r.imag) <= tol * scale].real)
    out = []
    for v in real:
        if out and abs(v - out[-1]) <= 1e-7 * scale:
            continue
        out.append(float(v))
    return np.array(out)


def analyze_1d(field: Field, a: float, interval=None, n: int = 801) -> Landscape:
    """psi_bar_a (eq. 15) and Assumption 3 for the dither amplitude ``a``.

    For a :class:`Polynomial1D` field the critical points are the real roots of
    psi_bar_a' from the closed form :func:`averaging.psi_bar_polynomial` (eq. 19), and
    Assumption 3 is decided on all of R: it holds iff psi_bar_a' has exactly one real
    root theta* and changes sign there from + to - (a polynomial of odd degree with a
    negative leading coefficient does so iff the root has odd multiplicity).  Otherwise
    the roots of psi_bar_a' (kernel average of psi', :func:`averaging.dpsi_bar_1d`) are
    bracketed on an n-point grid over ``interval`` and refined with brentq, and the
    assumption is checked on the interval only.
    ``interval`` (t0, t1) sets the plotted/examined range (default: [-3, 3] around psi's
    maximizer).
    """
    from scipy.optimize import brentq
    if field.dim != 1:
        raise ParameterError(f'analyze_1d: needs a 1-D field, got dimension {field.dim}')
    if not (np.isfinite(a) and a > 0):
        raise ParameterError(f'amplitude a = {a!r}: expected a number > 0')
    theta_star_psi = field.global_maximizer()
    if interval is None:
        interval = (float(theta_star_psi[0]) - 3.0, float(theta_star_psi[0]) + 3.0)
    t0, t1 = (float(v) for v in interval)
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
        raise ParameterError(f'region = {t0:g} {t1:g}: expected finite T0 < T1', 'region')
    n = _check_grid(n)
    theta = np.linspace(t0, t1, n)
    pb_quad = averaging.psi_bar_1d(field, a, theta)
    reasons = []
    if isinstance(field, Polynomial1D):
        cb = averaging.psi_bar_polynomial(field.coefficients, a)
        d1, d2 = P.polyder(cb), P.polyder(cb, 2)
        roots = _real_roots(d1)
        values = P.polyval(roots, cb)
        curv = P.polyval(roots, d2)
        scope = 'R'
        pb = P.polyval(theta, cb)
        dpb = P.polyval(theta, d1)
        info = {'psi_bar_coefficients': cb.tolist(), 'closed_form_vs_quadrature':
                float(np.max(np.abs(pb - pb_quad)))}
    else:
        d = averaging.dpsi_bar_1d(field, a, theta)
        roots = []
        for i in np.nonzero(np.sign(d[:-1]) * np.sign(d[1:]) <= 0)[0]:
            if d[i] == 0:
                roots.append(theta[i])
            elif d[i + 1] != 0:
                roots.append(brentq(lambda s: float(averaging.dpsi_bar_1d(field, a, s)),
                                    theta[i], theta[i + 1], xtol=1e-14))
        roots = np.unique(np.round(np.array(roots, float), 12))
        values = averaging.psi_bar_1d(field, a, roots)
        hstep = 1e-5 * (t1 - t0)
        curv = (averaging.dpsi_bar_1d(field, a, roots + hstep)
                - averaging.dpsi_bar_1d(field, a, roots - hstep)) / (2 * hstep)
        scope = f'[{t0:g}, {t1:g}]'
        pb = pb_quad
        dpb = averaging.dpsi_bar_1d(field, a, theta)
        info = {}
    # kind from the sign change of psi_bar' across the root (also right for a degenerate
    # root such as a triple one); the curvature is reported as the 'eigenvalue'
    deriv = ((lambda s: P.polyval(s, d1)) if isinstance(field, Polynomial1D)
             else (lambda s: averaging.dpsi_bar_1d(field, a, s)))
    roots = np.asarray(roots, float)
    gaps = np.diff(np.r_[-np.inf, roots, np.inf])
    delta = np.minimum(1e-6 * (1 + np.abs(roots)), 0.25 * np.minimum(gaps[:-1], gaps[1:]))
    left, right = np.sign(deriv(roots - delta)), np.sign(deriv(roots + delta))
    kinds = np.where((left > 0) & (right < 0), 'maximum',
                     np.where((left < 0) & (right > 0), 'minimum', 'degenerate'))
    crit = [CriticalPoint(np.array([r]), str(k), float(v), np.array([c]), float(abs(deriv(r))))
            for r, k, v, c in zip(roots, kinds, values, curv)]
    crit.sort(key=lambda p: -p.value)
    maxima = [p for p in crit if p.kind == 'maximum']
    theta_star = maxima[0].q if maxima else None
    if len(crit) != 1 or not maxima:
        kinds = ', '.join(f'{p.kind} at {p.q[0]:.6g}' for p in crit) or 'none'
        reasons.append(f"psi_bar_a' has {len(crit)} zeros on {scope} ({kinds}); Assumption 3 needs "
                       'exactly one, a maximum')
    checks = {'scope': scope, 'zeros_of_derivative': len(crit)}
    if theta_star is not None and not isinstance(field, Polynomial1D):
        d = averaging.dpsi_bar_1d(field, a, theta)
        viol = (d * (theta - theta_star[0]) >= 0) & (np.abs(theta - theta_star[0]) > (t1 - t0) / (n - 1))
        checks['sign_violations_on_grid'] = int(viol.sum())
        if viol.any():
            reasons.append(f"psi_bar_a'(theta) (theta - theta*) >= 0 at {int(viol.sum())} grid points")
    info.update({'amplitude': a, 'kernel': 'semicircle (4/pi) sqrt(1 - (v/a)^2) / (2a), eq. 15'})
    return Landscape(1, (t0, t1), n, crit, theta_star_psi, theta_star, checks, not reasons, reasons,
                     info, (theta, field.psi(theta[:, None]), pb, field.grad(theta[:, None])[:, 0], dpb))


def cubic_discriminant(cubic):
    """Discriminant of the cubic with ascending coefficients (d, c, b, a):
    18abcd - 4b^3 d + b^2 c^2 - 4ac^3 - 27a^2 d^2 (> 0: three simple real roots,
    < 0: one real root and a complex pair).  Works on numbers or numpy Polynomials."""
    d, c, b, a = cubic
    return 18 * a * b * c * d - 4 * b**3 * d + b**2 * c**2 - 4 * a * c**3 - 27 * a**2 * d**2


def cubic_threshold(coefficients) -> float:
    """The smallest amplitude a > 0 at which Assumption 3 starts to hold for the quartic
    psi with ascending ``coefficients`` (eq. 18 by default): psi_bar_a' is a cubic whose
    coefficients are polynomials in b = a^2 (from :func:`averaging.psi_bar_polynomial`,
    linear in the moments E[v^2] = a^2/4, E[v^4] = 2 (a/2)^4); its discriminant Delta(b)
    is a polynomial in b, and the threshold is sqrt(b) at the smallest positive root of
    Delta after which Delta < 0.  Returns 0.0 if Delta(0) < 0 already, nan if never."""
    c = np.asarray(coefficients, dtype=float)
    if c.size != 5 or c[-1] >= 0:
        raise ParameterError('cubic_threshold: needs a quartic psi with a negative leading coefficient')
    # psi_bar_a coefficients as polynomials in b = a^2: evaluate at three b values and fit
    # (each coefficient is a polynomial of degree <= 2 in b for a quartic)
    bs = np.array([0.0, 1.0, 2.0])
    table = np.array([P.polyder(averaging.psi_bar_polynomial(c, np.sqrt(b))) for b in bs])  # (3, 4)
    polys = [P.Polynomial(P.polyfit(bs, table[:, j], 2)) for j in range(4)]
    delta = cubic_discriminant(polys)
    if delta(0.0) < 0:
        return 0.0
    roots = _real_roots(delta.coef)
    for r in roots[roots > 0]:
        if delta(r * (1 + 1e-9) + 1e-12) < 0:
            return float(np.sqrt(r))
    return float('nan')


# --- windows of radii -----------------------------------------------------------------------

@dataclass(frozen=True)
class Window:
    """An interval of dither sizes (disk radius a, amplitude a in 1-D, or scale factor of M)
    in which the conditions hold.

    ``lower`` = (fail, hold): the conditions fail at ``fail`` and hold at ``hold``,
    hold - fail <= tol, so they start to hold in (fail, hold]; None if they already
    hold at the low end of the searched range.  ``upper`` = (hold, fail): they hold at
    ``hold`` and fail at ``fail``, fail - hold <= tol, so they fail again in (hold,
    fail]; None if they still hold at the high end.  ``first``, ``last``: the smallest
    and largest size at which they were seen to hold (the inner ends of the brackets,
    or the range's ends)."""

    lower: tuple | None
    upper: tuple | None
    first: float
    last: float

    def as_dict(self):
        return {'holds_from': self.first, 'holds_to': self.last,
                'lower': None if self.lower is None else [float(v) for v in self.lower],
                'upper': None if self.upper is None else [float(v) for v in self.upper],
                'open_below': self.lower is None, 'open_above': self.upper is None}


@dataclass
class RadiusSearch:
    """Result of :func:`min_radius`: the scan [(radius, holds)], every :class:`Window` of
    the searched range in which the conditions hold (ascending), and, for compatibility,
    the first window's lower bracket a_fail < a_hold, a_hold - a_fail <= tol, in which
    the conditions start to hold (a_fail None if they hold at the first scan point,
    both None if they hold nowhere)."""

    scan: list
    a_fail: float | None
    a_hold: float | None
    tol: float
    evaluations: int
    windows: list = dc_field(default_factory=list)
    range: tuple = (None, None)

    def as_dict(self):
        return {'scan': [[float(a), bool(h)] for a, h in self.scan], 'a_fail': self.a_fail,
                'a_hold': self.a_hold, 'tolerance': self.tol, 'evaluations': self.evaluations,
                'range': None if None in self.range else [float(v) for v in self.range],
                'windows': [w.as_dict() for w in self.windows],
                'holds_again_after_failing': _later_failures(self.scan)}


def _later_failures(scan):
    seen = False
    out = []
    for a, h in scan:
        if h:
            seen = True
        elif seen:
            out.append(float(a))
    return out


def _bisect(holds, a, b, ha: bool, tol: float):
    """Bisect [a, b] with holds(a) = ha != holds(b) down to b - a <= tol; returns (a, b,
    evaluations) with holds(a) = ha still (one transition assumed inside)."""
    count = 0
    while b - a > tol:
        mid = 0.5 * (a + b)
        count += 1
        if bool(holds(mid)) == ha:
            a = mid
        else:
            b = mid
    return a, b, count


def _check_scan(scan):
    if isinstance(scan, bool) or not isinstance(scan, (int, np.integer)) or scan < 2:
        raise ParameterError(f'scan = {scan!r}: expected a whole number >= 2', 'scan')
    return int(scan)


def min_radius(holds, lo: float, hi: float, scan: int = 16, tol: float = 1e-3) -> RadiusSearch:
    """Every interval of radii in [lo, hi] in which ``holds(radius) -> bool`` is true.

    Scans ``scan`` equispaced radii, then bisects each bracket of consecutive scan points
    with different verdicts down to ``tol``: (fails, holds) gives a window's lower edge,
    (holds, fails) its upper edge (module docstring: why not a plain bisection).  One
    transition per bracket is assumed: a window (or a gap) narrower than the scan
    spacing between two scan points of the other verdict is not seen.  The first
    window's lower bracket is also returned as (a_fail, a_hold): the smallest radius."""
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        raise ParameterError(f'radius_range = {lo:g} {hi:g}: expected finite 0 < low < high',
                             'radius_range')
    if not (np.isfinite(tol) and tol > 0):
        raise ParameterError(f'tol = {tol!r}: expected a number > 0', 'tol')
    grid = np.linspace(lo, hi, _check_scan(scan))
    res = [(float(a), bool(holds(a))) for a in grid]
    count = len(res)
    edges = {}                       # index i of the bracket [grid i, grid i+1] -> bisected bracket
    for i in range(len(res) - 1):
        if res[i][1] != res[i + 1][1]:
            a, b, k = _bisect(holds, res[i][0], res[i + 1][0], res[i][1], tol)
            edges[i] = (a, b)
            count += k
    windows = []
    i = 0
    while i < len(res):
        if not res[i][1]:
            i += 1
            continue
        j = i
        while j + 1 < len(res) and res[j + 1][1]:
            j += 1
        lower = None if i == 0 else edges[i - 1]               # (fails, holds)
        upper = None if j == len(res) - 1 else edges[j]        # (holds, fails)
        windows.append(Window(lower, upper, res[i][0] if lower is None else lower[1],
                              res[j][0] if upper is None else upper[0]))
        i = j + 1
    if not windows:
        a_fail = a_hold = None
    else:
        w = windows[0]
        a_fail, a_hold = (None, w.first) if w.lower is None else w.lower
    return RadiusSearch(res, a_fail, a_hold, tol, count, windows, (float(lo), float(hi)))


# --- a scenario's dither size -----------------------------------------------------------------

class ScenarioLandscape:
    """What a scenario asks the landscape to examine: its field psi, the dither size and how
    to rebuild the dither at another size (what ``esdi landscape`` and the sweep figures
    share, so that both search the same windows).

    * 2-D (Section 4): M is the curve the mass traces, (mu/m) M (eq. 24, ``base``); the
      ``size`` is the disk radius a of that curve (its extent) for a disk, else a scale
      factor of M (1 = the scenario's curve); :meth:`manifold_for` scales ``base``.
      Dither scales s of :func:`esdi_ros.core.simulate.run_batch` (the curve s u) are the
      sizes s * ``size``.
    * 1-D (Section 3): the size is the dither amplitude a of eq. (6a) (psi_bar_a, eq. 15).

    ``region``: 2-D (X0, X1, Y0, Y1) or 1-D (T0, T1) (default :func:`default_region` in
    2-D; in 1-D the interval holding theta_hat(0) and psi's maximizer, widened by
    max(a, |theta_hat(0) - theta*| / 4)); ``grid`` points per axis (default 201 in 2-D,
    801 in 1-D); ``method`` as in :func:`psi_bar_grid`."""

    def __init__(self, sc, region=None, grid=None, method: str = 'auto'):
        self.sc = sc
        self.field = sc.field()
        self.dim = self.field.dim
        if self.dim == 1:                   # the classical graph (Section 3): a dither amplitude
            c = sc.node('es_controller')
            self.size = float(c['amplitude'])
            self.size_name = 'amplitude a'
            self.start = np.array([c['theta_hat0']])
            self.decaying = bool(c['amplitude_decay'])
            self.manifold = self.base = None
            self.ratio = 1.0
            self.is_disk = False
        else:
            m = sc.manifold()
            self.ratio = sc.mass_ratio()
            self.base = sc.traced_manifold()                                   # eq. (24)
            self.manifold = self.base
            self.is_disk = m.kind == 'disk'
            self.size = float(self.base.extent) if self.is_disk else 1.0
            self.size_name = 'disk radius a' if self.is_disk else 'scale factor of M'
            self.start = np.asarray(sc.node('plant')['initial_position'], float)
            self.decaying = False
        self.grid = _check_grid(grid) if grid is not None else (801 if self.dim == 1 else 201)
        self.method = method
        self.region = self._region(region)

    def _region(self, vals):
        star = self.field.global_maximizer()
        if self.dim == 1:
            if vals is None:
                m = max(self.size, 0.25 * abs(self.start[0] - star[0]))
                return (min(self.start[0], star[0]) - m, max(self.start[0], star[0]) + m)
            if len(vals) != 2:
                raise ParameterError(f'region = {" ".join(f"{v:g}" for v in vals)}: a 1-D scenario '
                                     'needs two values T0 T1', 'region')
            return tuple(vals)
        if vals is None:
            return default_region(self.field, self.manifold, self.start)
        if len(vals) != 4:
            raise ParameterError(f'region = {" ".join(f"{v:g}" for v in vals)}: a 2-D scenario needs '
                                 'four values X0 X1 Y0 Y1', 'region')
        return Region(*vals)

    def manifold_for(self, size):
        """The traced curve at dither size ``size`` (2-D only)."""
        return self.base.scaled(size / self.size)

    def analyze(self, size=None) -> Landscape:
        """:func:`analyze` (2-D) or :func:`analyze_1d` at ``size`` (default the scenario's)."""
        size = self.size if size is None else size
        if self.dim == 1:
            return analyze_1d(self.field, size, self.region, self.grid)
        return analyze(self.field, self.manifold_for(size), self.region, self.grid, self.method)

    def holds(self, size) -> bool:
        return self.analyze(size).holds

    def windows(self, lo=None, hi=None, scan: int = 16, tol: float = 1e-3) -> RadiusSearch:
        """:func:`min_radius` over the sizes [lo, hi] (default 2/scan .. 2 times the
        scenario's size): every window in which the conditions hold."""
        scan = _check_scan(scan)
        lo = 2 * self.size / scan if lo is None else lo
        hi = 2 * self.size if hi is None else hi
        return min_radius(self.holds, lo, hi, scan, tol)


# --- the map for RViz / Foxglove --------------------------------------------------------------

def occupancy(values):
    """psi_bar on a grid scaled to the occupancy values of nav_msgs/OccupancyGrid:

        cell = round(100 (v - v_min) / (v_max - v_min)),   v_min, v_max over the grid,

    so 0 is the lowest and 100 the highest averaged signal (all 0 for a constant grid).
    Returns (int8 array of the same shape, v_min, v_max)."""
    v = np.asarray(values, dtype=float)
    lo, hi = float(np.min(v)), float(np.max(v))
    if hi > lo:
        cells = np.rint(100.0 * (v - lo) / (hi - lo))
    else:
        cells = np.zeros_like(v)
    return np.clip(cells, 0, 100).astype(np.int8), lo, hi


def map_grid(field: Field, manifold: Manifold, region: Region, resolution: float, method: str = 'auto'):
    """psi_bar_M at the cell centres of an occupancy grid with square cells of side
    ``resolution`` (m) covering ``region`` from its lower-left corner: width =
    ceil((x1 - x0) / resolution) cells, centres x0 + (i + 1/2) resolution.
    Returns (GridValues, width, height)."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise ParameterError(f'resolution = {resolution!r}: expected a number > 0 m')
    w = int(np.ceil((region.x1 - region.x0) / resolution - 1e-9))
    hgt = int(np.ceil((region.y1 - region.y0) / resolution - 1e-9))
    if min(w, hgt) < 8 or w * hgt > 4096 * 4096:
        raise ParameterError(f'resolution = {resolution:g} m gives a {w} x {hgt} grid over the region; '
                             'expected 8 .. 4096 cells per axis')
    half = 0.5 * resolution
    cells = Region(region.x0 + half, region.x0 + (w - 0.5) * resolution,
                   region.y0 + half, region.y0 + (hgt - 0.5) * resolution)
    return psi_bar_grid(field, manifold, cells, (w, hgt), method), w, hgt
