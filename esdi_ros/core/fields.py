"""Signal fields psi with value and gradient, over arrays of points.

A field maps points ``q`` of shape ``(..., dim)`` to ``psi(q)`` of shape ``(...)``
and ``grad(q)`` of shape ``(..., dim)``; the formulas are the kernels
:func:`esdi_ros.core.kernels.psi` and :func:`~esdi_ros.core.kernels.grad`.  ``dim`` is 2 for source seeking
(Section 4) and 1 for the steady-state map of the classical loop (Section 3),
where a point is an array of shape ``(..., 1)``.

Fields are selected by name (``FIELDS``) with keyword parameters, as a scenario
file's ``field.type`` and ``field.*`` keys do.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np
from numpy.polynomial import polynomial as P

from . import kernels
from .errors import ParameterError


class Field:
    """Base class: a smooth signal psi on R^dim.

    Every field is evaluated by the kernels :func:`esdi_ros.core.kernels.psi` and
    :func:`~esdi_ros.core.kernels.grad` (the formulas are written there, once);
    a subclass validates its parameters and packs them, :attr:`kernel`."""

    dim: int
    name: ClassVar[str]

    @functools.cached_property
    def kernel(self) -> tuple:
        """(kind, p): the kernels' field kind and its parameters as a float64 array."""
        kind, params = self._pack()
        return kind, np.ascontiguousarray(params, dtype=float)

    @functools.cached_property
    def _point_kernel(self) -> tuple:
        kind, p = self.kernel
        return kind, tuple(p.tolist())

    def _pack(self) -> tuple:
        raise NotImplementedError

    def _points(self, q):
        """(shape of the points, x1, x2): contiguous coordinates, x2 zeros in 1-D."""
        q = self._check(q)
        flat = q.reshape(-1, self.dim)
        x1 = np.ascontiguousarray(flat[:, 0])
        x2 = np.ascontiguousarray(flat[:, 1]) if self.dim == 2 else np.zeros_like(x1)
        return q.shape[:-1], x1, x2

    def psi(self, q):
        """psi at points q (..., dim), shape (...)."""
        shape, x1, x2 = self._points(q)
        out = np.empty(x1.size)
        kernels.run_points('psi_points', x1.size, *self.kernel, x1, x2, out)
        return out.reshape(shape)

    def grad(self, q):
        """grad psi at points q (..., dim), shape (..., dim)."""
        shape, x1, x2 = self._points(q)
        out = np.empty((x1.size, 2))
        kernels.run_points('grad_points', x1.size, *self.kernel, x1, x2, out)
        return out[:, :self.dim].reshape(shape + (self.dim,))

    def psi_point(self, q) -> float:
        """psi at one point q (a sequence of ``dim`` floats) as a Python float: one call
        of the interpreted kernel, what the sensor node computes per sample."""
        kind, p = self._point_kernel
        return kernels.psi(kind, p, float(q[0]), float(q[1]) if self.dim == 2 else 0.0)

    def hessian(self, q, step=1e-5):
        """Hessian by central differences of :meth:`grad`, shape ``(..., dim, dim)``."""
        q = np.asarray(q, dtype=float)
        cols = []
        for i in range(self.dim):
            e = np.zeros(self.dim)
            e[i] = step
            cols.append((self.grad(q + e) - self.grad(q - e)) / (2 * step))
        return np.stack(cols, axis=-1)

    def global_maximizer(self):
        """The global maximizer of psi, shape ``(dim,)``."""
        raise NotImplementedError

    #: whether the FFT of :func:`esdi_ros.core.landscape.psi_bar_grid` may sample psi on a
    #: periodic box beyond the region (a map has no data there: quadrature)
    fft_ok: ClassVar[bool] = True

    def domain(self):
        """(x0, x1, y0, y1): where psi is defined, or None (everywhere)."""
        return None

    def outside_message(self, q) -> str:
        """Why psi is NaN at the point q: the position and the domain (a grid's extent)."""
        return f'{self.name}: psi is not finite at q = ({", ".join(f"{float(v):.6g}" for v in q)}) m'

    def _check(self, q):
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.dim,):
            raise ParameterError(
                f'{self.name}: points must have shape (..., {self.dim}), got {q.shape}')
        return q


def _positive(owner, name, value):
    if not np.isfinite(value) or value <= 0:
        raise ParameterError(f'{owner}: {name} must be a finite number > 0, got {value!r}')


@dataclass(frozen=True)
class PaperField2D(Field):
    """The paper's 2-D signal, eq. (36), with its constants as parameters::

        psi(q) = (base + ripple*(cos(k q1) + cos(k q2))) * exp(-(|q|/length)**2)

    Defaults (base 6, ripple 1, wavenumber k = 3, length 5) are eq. (36): global
    maximizer at the origin and infinitely many local extrema around it.
    """

    base: float = 6.0
    ripple: float = 1.0
    wavenumber: float = 3.0
    length: float = 5.0
    dim: int = 2
    name: ClassVar[str] = 'paper_eq36'

    def __post_init__(self):
        _positive(self.name, 'length', self.length)
        _positive(self.name, 'wavenumber', self.wavenumber)
        if not (np.isfinite(self.base) and np.isfinite(self.ripple)):
            raise ParameterError(f'{self.name}: base and ripple must be finite')
        if self.base <= 2 * abs(self.ripple):
            raise ParameterError(
                f'{self.name}: base must exceed 2*|ripple| so that psi > 0 '
                f'(got base={self.base}, ripple={self.ripple})')

    def _pack(self):
        return kernels.PAPER_EQ36, (self.base, self.ripple, self.wavenumber, self.length)

    def global_maximizer(self):
        return np.zeros(2)


@dataclass(frozen=True)
class Polynomial1D(Field):
    """A 1-D polynomial steady-state map psi(theta) = sum_j coefficients[j] theta**j.

    The default coefficients are eq. (18): psi = -theta^4 + 8/15 theta^3 + 6/5 theta^2 + 10,
    with its global maximum at theta = 1 and a local maximum at theta = -0.6.
    """

    coefficients: tuple = (10.0, 0.0, 6.0 / 5.0, 8.0 / 15.0, -1.0)
    dim: int = 1
    name: ClassVar[str] = 'polynomial'

    def __post_init__(self):
        c = np.asarray(self.coefficients, dtype=float)
        if c.ndim != 1 or c.size < 1 or not np.all(np.isfinite(c)):
            raise ParameterError(f'{self.name}: coefficients must be a non-empty list of finite numbers')
        if c.size < 3 or c[-1] >= 0 or (c.size - 1) % 2:
            raise ParameterError(
                f'{self.name}: coefficients must describe an even degree >= 2 with a negative '
                f'leading coefficient (psi must have a global maximum), got {list(c)}')
        object.__setattr__(self, 'coefficients', tuple(float(x) for x in c))

    def _pack(self):
        return kernels.POLYNOMIAL, self.coefficients

    def critical_points(self):
        """Real roots of psi' (sorted)."""
        roots = P.polyroots(P.polyder(self.coefficients))
        return np.sort(roots[np.abs(roots.imag) < 1e-9].real)

    def global_maximizer(self):
        crit = self.critical_points()
        return np.array([crit[np.argmax(P.polyval(crit, self.coefficients))]])


@dataclass(frozen=True)
class Gaussians(Field):
    """A sum of Gaussian sources, in 1-D or 2-D::

        psi(q) = sum_i amplitudes[i] * exp(-|q - centres[i]|^2 / (2 widths[i]^2))

    ``centres`` has shape ``(n, dim)``; amplitudes and widths (the standard
    deviations, in metres) shape ``(n,)``.
    """

    amplitudes: tuple = (1.0,)
    centres: tuple = ((0.0, 0.0),)
    widths: tuple = (1.0,)
    name: ClassVar[str] = 'gaussians'

    def __post_init__(self):
        amp = np.asarray(self.amplitudes, dtype=float)
        cen = np.asarray(self.centres, dtype=float)
        wid = np.asarray(self.widths, dtype=float)
        if cen.ndim == 1:
            cen = cen[:, None]
        n = amp.size
        if n == 0 or amp.shape != (n,) or wid.shape != (n,) or cen.ndim != 2 or cen.shape[0] != n:
            raise ParameterError(
                f'{self.name}: amplitudes ({amp.size}), widths ({wid.size}) and centres '
                f'({cen.shape[0] if cen.ndim == 2 else cen.size}) must have the same number of sources >= 1')
        if cen.shape[1] not in (1, 2):
            raise ParameterError(f'{self.name}: centres must be 1-D or 2-D points, got dimension {cen.shape[1]}')
        for arr, what in ((amp, 'amplitudes'), (cen, 'centres'), (wid, 'widths')):
            if not np.all(np.isfinite(arr)):
                raise ParameterError(f'{self.name}: {what} must be finite, got {arr.tolist()}')
        if np.any(wid <= 0):
            raise ParameterError(f'{self.name}: widths must be > 0 m, got {wid.tolist()}')
        if not np.any(amp > 0):
            raise ParameterError(f'{self.name}: at least one amplitude must be > 0, got {amp.tolist()}')
        object.__setattr__(self, 'amplitudes', tuple(amp))
        object.__setattr__(self, 'centres', tuple(map(tuple, cen)))
        object.__setattr__(self, 'widths', tuple(wid))

    @property
    def dim(self):
        return len(self.centres[0])

    def _pack(self):
        n = len(self.amplitudes)
        return kernels.GAUSSIANS, (n, self.dim, *self.amplitudes, *np.ravel(self.centres), *self.widths)

    def global_maximizer(self):
        from scipy.optimize import minimize
        best = None
        for c in np.asarray(self.centres)[np.asarray(self.amplitudes) > 0]:
            res = minimize(lambda x: -self.psi(x), c, jac=lambda x: -self.grad(x),
                           method='BFGS', options={'gtol': 1e-12})
            if best is None or -res.fun > best[1]:
                best = (res.x, -res.fun)
        return np.asarray(best[0])


@dataclass(frozen=True, eq=False)
class GridField(Field):
    """psi from data: a map sampled on a uniform grid, interpolated by the bicubic B-spline
    through the data (:mod:`esdi_ros.core.gridmaps`: files, placement, the spline and its
    boundary; the kernel :func:`esdi_ros.core.kernels.grid_point`).

    ``file``: .npy, .npz (``array``), .csv or a map-server .yaml; ``origin`` (m) the centre
    of cell [0, 0] and ``resolution`` (m) the spacing of an array; ``value_min`` /
    ``value_max`` the signal of grey level 0 / the brightest of a map image.  Outside the
    grid's extent, ``outside``: 'error' (psi and grad are NaN; the sensor node and the
    simulator stop with :meth:`outside_message`), 'clamp' (the value at the nearest grid
    point) or 'value' (``outside_value``, gradient 0)."""

    file: str = ''
    origin: tuple = (0.0, 0.0)
    resolution: float = 1.0
    array: str = ''
    value_min: float = 0.0
    value_max: float = 1.0
    outside: str = 'error'
    outside_value: float = 0.0
    dim: int = 2
    name: ClassVar[str] = 'grid'
    fft_ok: ClassVar[bool] = False
    OUTSIDE: ClassVar[dict] = {'error': kernels.OUTSIDE_ERROR, 'clamp': kernels.OUTSIDE_CLAMP,
                               'value': kernels.OUTSIDE_VALUE}

    def __post_init__(self):
        from . import gridmaps
        if self.outside not in self.OUTSIDE:
            raise ParameterError(f'{self.name}: outside = {self.outside!r}: expected one of {list(self.OUTSIDE)}')
        if not np.isfinite(self.outside_value):
            raise ParameterError(f'{self.name}: outside_value must be finite, got {self.outside_value!r}')
        is_map = str(self.file).lower().endswith(('.yaml', '.yml'))
        defaults = {f: getattr(GridField, f) for f in ('origin', 'resolution', 'value_min', 'value_max')}
        unused = ('origin', 'resolution') if is_map else ('value_min', 'value_max')
        for f in unused:
            if tuple(np.atleast_1d(getattr(self, f))) != tuple(np.atleast_1d(defaults[f])):
                raise ParameterError(
                    f'{self.file}: field.{f} = {getattr(self, f)!r} does not apply to a '
                    + ('map-server YAML, which has its own origin and resolution' if is_map
                       else 'data array (only to the grey levels of a map image)'))
        data, coef = gridmaps.load(self.file, self.origin, self.resolution, self.array,
                                   self.value_min, self.value_max)
        object.__setattr__(self, 'data', data)
        object.__setattr__(self, '_coefficients', coef)

    def _pack(self):
        ny, nx = self.data.values.shape
        header = (nx, ny, *self.data.origin, self.data.resolution, self.OUTSIDE[self.outside],
                  self.outside_value)
        assert len(header) == kernels.GRID_HEADER
        return kernels.GRID, np.concatenate([header, self._coefficients.ravel()])

    def domain(self):
        """The grid's extent (x0, x1, y0, y1) with outside = 'error', else None."""
        return self.data.extent if self.outside == 'error' else None

    def outside_message(self, q) -> str:
        x0, x1, y0, y1 = self.data.extent
        return (f'{self.data.path}: the position q = ({float(q[0]):.6g}, {float(q[1]):.6g}) m is outside '
                f'the grid, x in [{x0:g}, {x1:g}] m, y in [{y0:g}, {y1:g}] m (field.outside = error; '
                "'clamp' or 'value' continue the field)")

    @functools.cached_property
    def _maximizer(self):
        from scipy.optimize import minimize
        v = self.data.values
        j, i = np.unravel_index(int(np.argmax(v)), v.shape)
        x0, x1, y0, y1 = self.data.extent
        h = self.data.resolution
        start = np.array([x0 + i * h, y0 + j * h])
        res = minimize(lambda x: -self.psi(x), start, jac=lambda x: -self.grad(x), method='L-BFGS-B',
                       bounds=[(x0, x1), (y0, y1)], options={'gtol': 1e-13, 'ftol': 1e-15})
        return res.x if -res.fun >= v[j, i] else start

    def global_maximizer(self):
        """The maximizer of the spline, from the largest data node (L-BFGS-B in the grid)."""
        return np.array(self._maximizer)


#: name -> field class; ``make_field(name, **params)`` builds one.
FIELDS: dict[str, Callable[..., Field]] = {
    PaperField2D.name: PaperField2D,
    Polynomial1D.name: Polynomial1D,
    Gaussians.name: Gaussians,
    GridField.name: GridField,
}


def make_field(name: str, **params) -> Field:
    """Build the field called ``name`` (a key of :data:`FIELDS`) with ``params``."""
    try:
        cls = FIELDS[name]
    except KeyError:
        raise ParameterError(f'unknown field type {name!r}; allowed: {sorted(FIELDS)}') from None
    try:
        return cls(**params)
    except TypeError as err:
        raise ParameterError(f'field {name!r}: {err}') from err
