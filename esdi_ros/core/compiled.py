"""The kernels of :mod:`esdi_ros.core.kernels`, compiled with numba.

Importing this module compiles every kernel with an explicit signature (the arguments
are converted to float64 / int64 or must be C-contiguous float64 arrays; anything else
fails at the call), ``cache=True``, ``nogil=True`` (the batch runs chunks in threads) and
no ``fastmath``.  Each kernel is the function of :mod:`~esdi_ros.core.kernels` itself
(its code object, so numba's cache sits next to kernels.py and follows its source),
with the kernels it calls resolved to their compiled versions.

The first import on a machine compiles (about 10 s here, README) and writes numba's
cache (``esdi_ros/core/__pycache__``, or numba's user cache dir when that is read-only,
or ``$NUMBA_CACHE_DIR``); later imports load it (about 1.5 s, most of it numba's own
start).  Compilation and loading run under an exclusive lock on :data:`LOCK_PATH`:
processes that start together (Dask workers, parallel test runs) compile once -- the
first writes the cache, the others wait for it and load it.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import tempfile
import time
import types as pytypes

from numba import njit, types
from numba.types import UniTuple

from . import kernels

#: the exclusive lock held while the kernels are compiled or loaded from the cache
LOCK_PATH = os.path.join(tempfile.gettempdir(), f'esdi_ros-kernels-{os.getuid()}.lock')

f8, i8, void = types.float64, types.int64, types.void
A1 = types.Array(f8, 1, 'C')            # float64[::1]
A2 = types.Array(f8, 2, 'C')            # float64[:, ::1]
R2, R3, R4 = UniTuple(f8, 2), UniTuple(f8, 3), UniTuple(f8, 4)

#: kernel name -> signature, callees before their callers
SIGNATURES = {
    'plant_step': R4(f8, f8, f8, f8, f8, f8, A1),
    'highpass_step': f8(f8, f8, f8),
    'grid_row': f8(A1, i8, f8, f8, f8, f8),
    'grid_point': R3(A1, f8, f8, i8),
    'psi': f8(i8, A1, f8, f8),
    'grad': R2(i8, A1, f8, f8),
    'psi_points': void(i8, A1, A1, A1, A1),
    'grad_points': void(i8, A1, A1, A1, A2),
    'series_pair': R4(A1, A1, A1, i8, i8, f8),
    'series_point': R2(A1, A1, A1, i8, f8),
    'series_points': void(A1, A1, A1, i8, A1, A2),
    'dither_pair': R4(A1, A1, A1, A1, f8),
    'dither_combine': R4(A1, f8, f8, f8, f8, f8, f8, f8, f8),
    'dither_terms': R4(A1, A1, A1, A1, f8, f8),
    'force': R2(f8, f8, f8, f8, f8, f8, f8),
    'siso_step': R2(f8, f8, f8, A1),
    'siso_output': f8(f8, f8),
    'es_theta': f8(f8, f8, f8, f8),
    'es_step': R3(f8, f8, f8, f8, f8, A1),
    'forces': void(A1, A1, A1, A1, A1, A1, A2),
    'dither_terms_points': void(A1, A1, A1, A1, A1, A2),
    'es_thetas': void(A1, A1, A1, f8, A1),
    'ss_run': void(f8, A1, A1, f8, i8, A1, A1, A1, A1, A1, A1, A2),
    'es_run': void(f8, A1, A1, A1, f8, i8, A1, A2),
    'ss_batch': void(i8, i8, f8, i8, A2, A1, A1, A2, A1, f8, i8, A1, A1, A1, A1, A1, A2),
}

#: seconds the last import spent compiling or loading (waiting for the lock included)
load_seconds = 0.0


@contextlib.contextmanager
def compile_lock():
    """Hold the exclusive lock on :data:`LOCK_PATH` (released when the process dies)."""
    with open(LOCK_PATH, 'a') as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def build_key() -> str:
    """A hash of this module's and kernels.py's source: part of every cached kernel's name.
    numba's cache follows the source of the function it compiles (kernels.py) but not
    the signatures and options here; with the key, a change to either compiles anew."""
    digest = hashlib.sha256()
    for path in (__file__, kernels.__file__):
        with open(path, 'rb') as fh:
            digest.update(fh.read())
    return digest.hexdigest()[:12]


def _build(key: str) -> dict:
    scope = dict(vars(kernels))                 # math, the constants; kernels replaced as compiled
    out = {}
    for name, signature in SIGNATURES.items():
        py = getattr(kernels, name)
        fn = pytypes.FunctionType(py.__code__, scope, name, py.__defaults__, py.__closure__)
        fn.__qualname__, fn.__module__, fn.__doc__ = f'{name}_{key}', kernels.__name__, py.__doc__
        scope[name] = out[name] = njit(signature, cache=True, nogil=True, fastmath=False)(fn)
    return out


def _remove_stale(cache_dir: str, key: str) -> None:
    """Delete cached kernels of other build keys (earlier versions of the sources)."""
    names = '|'.join(SIGNATURES)
    stale = re.compile(rf'^kernels\.({names})_(?!{key})[0-9a-f]{{12}}-.*\.nb[ic]$')
    with contextlib.suppress(OSError):
        for entry in os.listdir(cache_dir):
            if stale.match(entry):
                with contextlib.suppress(OSError):
                    os.remove(os.path.join(cache_dir, entry))


_t0 = time.perf_counter()
with compile_lock():
    _key = build_key()
    _kernels = _build(_key)
    globals().update(_kernels)
    #: where numba keeps the compiled kernels
    cache_dir = _kernels['ss_run']._cache._cache_path
    _remove_stale(cache_dir, _key)
load_seconds = time.perf_counter() - _t0
#: kernels this import compiled (0: every kernel came from the cache)
compiled_here = sum(sum(d.stats.cache_misses.values()) for d in _kernels.values())
