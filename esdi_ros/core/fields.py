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


#: name -> field class; ``make_field(name, **params)`` builds one.
FIELDS: dict[str, Callable[..., Field]] = {
    PaperField2D.name: PaperField2D,
    Polynomial1D.name: Polynomial1D,
    Gaussians.name: Gaussians,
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
