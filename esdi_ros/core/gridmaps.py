"""Gridded signal maps: reading the data files and the B-spline of a ``grid`` field.

A ``grid`` field (:class:`esdi_ros.core.fields.GridField`) is psi sampled on nx x ny
nodes (x0 + i h, y0 + j h), i = 0 .. nx-1, j = 0 .. ny-1, interpolated by the uniform
bicubic B-spline through the data (:func:`esdi_ros.core.kernels.grid_point`): C^2, with
exact first derivatives, reproducing the data at the nodes, error O(h^4) in the value and
O(h^3) in the gradient for a smooth field (``test/test_grid_fields.py`` measures both
slopes).  The spline's coefficients solve the interpolation conditions with the
``mirror`` boundary (:data:`MODE`: the data continued symmetrically about the first and
last node, d c b | a b c d | c b a, as ``scipy.ndimage`` calls it): they are computed
once here by ``scipy.ndimage.spline_filter`` and the kernel evaluates exactly what
``scipy.ndimage.map_coordinates(order=3, mode='mirror')`` does (to 1e-12, tested).  The
mirror makes the normal derivative vanish at the edge nodes; for a field whose normal
derivative does not vanish there the interpolant's error near the edge is O(h |grad psi|)
and decays inward by the factor 2 - sqrt(3) = 0.27 per cell (the pole of the prefilter).

Files (:func:`read`); the array is indexed [j, i] (rows along y, row 0 at y0):

* ``.npy``: one 2-D array;
* ``.npz``: the array named by ``field.array`` (may be empty when the file holds one);
* ``.csv``: numbers separated by commas, one row per y (the first row at y0), one
  column per x;
* ``.yaml``: a ROS map-server map (``image``, ``resolution``, ``origin`` [x, y, yaw]
  of the lower-left pixel's corner, optional ``negate``; the occupancy keys
  ``occupied_thresh``, ``free_thresh``, ``mode`` are read by map_server but mean
  nothing here): a PGM or PNG image (8 or 16 bit grey; the first row is the top, i.e.
  the largest y) whose grey level g in [0, g_max] becomes value_min + (g / g_max)
  (value_max - value_min) (``negate: 1``: g_max - g instead of g).  The cell centres
  are origin + (i + 1/2) resolution.

For arrays ``field.origin`` is the centre of cell [0, 0] and ``field.resolution`` the
spacing; a map-server YAML brings its own (the parameters must then keep their
defaults).  Every bad file is an :class:`~esdi_ros.core.errors.ParameterError` of one
line that names the file and what is wrong: no such file, unreadable, not a 2-D array of
numbers, NaN or infinite cells, fewer than :data:`MIN_CELLS` nodes along an axis, a
resolution <= 0, a YAML map whose image is missing or unreadable.
"""
from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError

#: the boundary mode of the spline's prefilter (module docstring)
MODE = 'mirror'
#: nodes per axis at least: the 4 x 4 neighbourhood of the bicubic spline
MIN_CELLS = 4
#: file suffixes :func:`read` understands
SUFFIXES = ('.npy', '.npz', '.csv', '.yaml', '.yml')


@dataclass(frozen=True, eq=False)
class GridData:
    """A map read from a file: ``values`` (ny, nx) indexed [j, i], node (i, j) at
    (x0 + i h, y0 + j h); ``origin`` (x0, y0), ``resolution`` h (m)."""

    values: np.ndarray
    origin: tuple
    resolution: float
    path: str

    @property
    def extent(self) -> tuple:
        """(x0, x1, y0, y1): the rectangle of the nodes (m)."""
        ny, nx = self.values.shape
        x0, y0 = self.origin
        h = self.resolution
        return x0, x0 + (nx - 1) * h, y0, y0 + (ny - 1) * h


def _fail(path, what):
    raise ParameterError(f'{path}: {what}')


def _check_values(path, a, what='the array') -> np.ndarray:
    try:
        a = np.asarray(a)
    except Exception:                       # ragged lists and the like
        _fail(path, f'{what} is not a 2-D array of numbers')
    if a.dtype.kind not in 'biuf' or a.ndim != 2:
        _fail(path, f'{what} is not a 2-D array of numbers (got {a.ndim}-D, dtype {a.dtype})')
    a = a.astype(float)
    if min(a.shape) < MIN_CELLS:
        _fail(path, f'{what} has {a.shape[0]} x {a.shape[1]} cells (rows x columns); the bicubic spline '
                    f'needs at least {MIN_CELLS} x {MIN_CELLS}')
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        j, i = bad[0]
        _fail(path, f'{what} has {len(bad)} NaN or infinite cell(s), the first at row {j}, column {i} '
                    f'({float(a[j, i])!r})')
    return a


def _check_resolution(path, h, where='resolution'):
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not np.isfinite(h) or h <= 0:
        _fail(path, f'{where} = {h!r}: expected a number of metres > 0')
    return float(h)


def _read_array(path, array_name):
    suffix = os.path.splitext(path)[1].lower()
    try:
        if suffix == '.npy':
            return np.load(path, allow_pickle=False)
        if suffix == '.npz':
            with np.load(path, allow_pickle=False) as z:
                names = list(z.files)
                if not array_name:
                    if len(names) != 1:
                        _fail(path, f'holds the arrays {names}; set field.array to one of them')
                    array_name = names[0]
                if array_name not in names:
                    _fail(path, f'has no array {array_name!r} (field.array); it holds {names}')
                return z[array_name]
        rows = []
        with open(path, encoding='utf-8') as fh:
            for n, line in enumerate(fh, 1):
                if line.strip() and not line.lstrip().startswith('#'):
                    try:
                        rows.append([float(x) for x in line.split(',')])
                    except ValueError:
                        _fail(path, f'line {n}: expected numbers separated by commas, got {line.strip()[:60]!r}')
        if len({len(r) for r in rows}) > 1:
            _fail(path, f'rows of different lengths ({sorted({len(r) for r in rows})}): expected one column per x')
        return np.array(rows, dtype=float).reshape(len(rows), -1)
    except ParameterError:
        raise
    except (OSError, ValueError, EOFError) as err:
        _fail(path, f'cannot read it as {suffix[1:]}: {" ".join(str(err).split())}')


def _read_map_yaml(path, value_min, value_max):
    import yaml
    try:
        with open(path, encoding='utf-8') as fh:
            doc = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError) as err:
        _fail(path, f'cannot read the map YAML: {" ".join(str(err).split())}')
    if not isinstance(doc, dict) or not {'image', 'resolution', 'origin'} <= set(doc):
        _fail(path, 'expected a map-server YAML with the keys image, resolution, origin')
    h = _check_resolution(path, doc['resolution'])
    origin = doc['origin']
    if (not isinstance(origin, list) or len(origin) not in (2, 3)
            or not all(isinstance(v, (int, float)) and np.isfinite(v) for v in origin)):
        _fail(path, f'origin = {origin!r}: expected [x, y, yaw] in m, m, rad')
    if len(origin) == 3 and origin[2] != 0:
        _fail(path, f'origin yaw = {origin[2]!r}: rotated maps are not supported (expected 0)')
    image = os.path.join(os.path.dirname(path), str(doc['image']))
    if not os.path.isfile(image):
        _fail(path, f'image {doc["image"]!r}: no such file ({image})')
    from PIL import Image
    try:
        with Image.open(image) as im:
            im.load()
            if im.mode not in ('L', 'I;16', 'I;16B', 'I;16L', 'I'):
                im = im.convert('L')
            maxval = 255.0 if im.mode == 'L' else _pnm_maxval(image) or 65535.0
            g = np.asarray(im, dtype=float)
    except OSError as err:
        _fail(path, f'image {doc["image"]!r}: cannot read it: {" ".join(str(err).split())}')
    g = _check_values(image, g, 'the image')
    if doc.get('negate', 0):
        g = maxval - g
    values = value_min + (g[::-1] / maxval) * (value_max - value_min)      # row 0 at the bottom
    return values, (float(origin[0]) + 0.5 * h, float(origin[1]) + 0.5 * h), h


def _pnm_maxval(image) -> float | None:
    """The maxval of a binary PGM's header (Pillow reads a 16-bit PGM's levels unscaled), else None."""
    with open(image, 'rb') as fh:
        head = fh.read(512)
    if head[:2] != b'P5':
        return None
    tokens = []
    for line in head[2:].split(b'\n'):
        tokens += line.split(b'#', 1)[0].split()
        if len(tokens) >= 3:
            return float(tokens[2])
    return None


def read(path, origin=(0.0, 0.0), resolution=1.0, array='', value_min=0.0, value_max=1.0) -> GridData:
    """The map in ``path`` (module docstring); ``origin`` and ``resolution`` place an array,
    ``value_min`` / ``value_max`` scale an image's grey levels, ``array`` names the array of
    a .npz.  Raises ParameterError naming the file."""
    path = os.fspath(path)
    if not path:
        raise ParameterError("field.file = '': expected the path of a .npy, .npz, .csv or map-server "
                             '.yaml file')
    suffix = os.path.splitext(path)[1].lower()
    if suffix not in SUFFIXES:
        _fail(path, f'unknown suffix {suffix!r}: expected one of {", ".join(SUFFIXES)}')
    if not os.path.isfile(path):
        _fail(path, 'no such file')
    if suffix in ('.yaml', '.yml'):
        values, origin, h = _read_map_yaml(path, value_min, value_max)
    else:
        values = _check_values(path, _read_array(path, array))
        h = _check_resolution(path, resolution, 'field.resolution')
    return GridData(values, (float(origin[0]), float(origin[1])), h, path)


@functools.lru_cache(maxsize=8)
def _load(path, mtime, size, origin, resolution, array, value_min, value_max):
    data = read(path, origin, resolution, array, value_min, value_max)
    return data, coefficients(data.values)


def load(path, origin=(0.0, 0.0), resolution=1.0, array='', value_min=0.0, value_max=1.0):
    """(:class:`GridData`, spline coefficients) of ``path``, cached while the file is
    unchanged (a scenario builds its field many times)."""
    path = os.path.abspath(os.fspath(path)) if path else ''
    try:
        st = os.stat(path)
        key = (st.st_mtime_ns, st.st_size)
    except OSError:
        key = (0, 0)                       # read() names what is wrong
    return _load(path, *key, tuple(map(float, origin)), resolution, array, value_min, value_max)


def coefficients(values) -> np.ndarray:
    """The bicubic B-spline coefficients of ``values`` (ny, nx) with the :data:`MODE`
    boundary, padded by one node on every side by the same mirror, shape (ny + 2, nx + 2):
    the nodes -1 .. n the kernel's 4 x 4 neighbourhoods reach."""
    from scipy import ndimage
    c = ndimage.spline_filter(np.asarray(values, dtype=float), order=3, mode=MODE)
    return np.pad(c, 1, mode='reflect')         # numpy's 'reflect' is ndimage's 'mirror'
