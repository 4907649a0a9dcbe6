"""The kernels of esdi_ros.core.kernels: each against the formula it replaces, interpreted ==
compiled bit for bit (what makes a lockstep run of the graph equal ``esdi simulate``; the
loops: test_simulate.py), the compile cache shared by processes that start together, and
nodes that never load the compiler."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from esdi_ros.core import compiled, digital, fields, kernels, manifolds
from esdi_ros.core.sensor import SensorNoise

from conftest import CONFIG

RNG = np.random.default_rng(20261216)


def _grid_field():
    """A ``grid`` field (issue 12): eq. (36) plus a tilt sampled every 0.1 m on [-5, 5]^2,
    outside: clamp (the interpreted == compiled tests draw points beyond the grid too)."""
    import tempfile
    x = np.linspace(-5.0, 5.0, 101)
    X, Y = np.meshgrid(x, x)
    with tempfile.TemporaryDirectory(prefix='esdi-kernels-') as tmp:   # GridField loads the file at once
        path = os.path.join(tmp, 'grid.npy')
        np.save(path, fields.PaperField2D().psi(np.stack([X, Y], -1)) + 0.05 * X - 0.02 * Y)
        return fields.GridField(file=path, origin=(-5.0, -5.0), resolution=0.1, outside='clamp')


FIELDS = {
    'paper_eq36': fields.PaperField2D(),
    'paper_eq36 (other constants)': fields.PaperField2D(5.0, -1.5, 2.0, 3.0),
    'gaussians 2-D': fields.Gaussians((1.0, 2.0, -0.5), ((0.0, 0.0), (3.0, 1.0), (-2.0, 2.0)), (1.0, 0.5, 2.0)),
    'gaussians 1-D': fields.Gaussians((1.0, 0.7), ((0.0,), (2.5,)), (0.6, 1.1)),
    'polynomial (eq. 18)': fields.Polynomial1D(),
    'polynomial degree 6': fields.Polynomial1D((1.0, -2.0, 0.5, 0.3, -0.2, 0.01, -0.05)),
    'grid (bicubic spline, clamp)': _grid_field(),
}

MANIFOLDS = {
    'disk': manifolds.disk(0.7),
    'ellipse': manifolds.ellipse((1.2, 0.4), 0.3),
    'star': manifolds.star(1.0, [0.1, 0.0, 0.15], [0.0, 0.05]),
}


def _tuples(*arrays):
    return tuple(tuple(a.tolist()) if isinstance(a, np.ndarray) else a for a in arrays)


# --- each kernel against the formula it replaces ---------------------------------------

def _reference_psi(f, q):
    """The fields' formulas written with numpy (the vectorized code the kernels replaced)."""
    if isinstance(f, fields.PaperField2D):
        x, y = q[..., 0], q[..., 1]
        k = f.wavenumber
        return (f.base + f.ripple * (np.cos(k * x) + np.cos(k * y))) * np.exp(-(x * x + y * y) / f.length**2)
    if isinstance(f, fields.Gaussians):
        d = q[..., None, :] - np.asarray(f.centres)
        return np.sum(np.asarray(f.amplitudes) * np.exp(-np.sum(d * d, -1) / (2 * np.asarray(f.widths) ** 2)), -1)
    if isinstance(f, fields.GridField):             # scipy's spline of the same data and boundary
        from scipy import ndimage
        (x0, y0), h, (ny, nx) = f.data.origin, f.data.resolution, f.data.values.shape
        u = np.clip((q[..., 0] - x0) / h, 0, nx - 1)
        v = np.clip((q[..., 1] - y0) / h, 0, ny - 1)
        return ndimage.map_coordinates(f.data.values, [v, u], order=3, mode='mirror')
    return np.polynomial.polynomial.polyval(q[..., 0], f.coefficients)


@pytest.mark.parametrize('name', FIELDS)
def test_psi_kernel_is_the_field_formula_and_grad_its_derivative(name):
    # the formulas agree to rounding (a few ulp of the terms: 1e-13 relative of the largest
    # term); the gradient against central differences of psi with step 1e-6, whose error
    # (psi''' step^2 / 6 + eps psi / step ~ 1e-10 here) is covered by 1e-7 absolute
    f = FIELDS[name]
    q = RNG.uniform(-4, 4, (500, f.dim))
    scale = max(1.0, float(np.max(np.abs(_reference_psi(f, q)))))
    np.testing.assert_allclose(f.psi(q), _reference_psi(f, q), rtol=1e-13, atol=1e-13 * scale)
    step = 1e-6
    for i in range(f.dim):
        e = np.zeros(f.dim)
        e[i] = step
        fd = (_reference_psi(f, q + e) - _reference_psi(f, q - e)) / (2 * step)
        np.testing.assert_allclose(f.grad(q)[:, i], fd, rtol=1e-6, atol=1e-7 * scale)


@pytest.mark.parametrize('name', MANIFOLDS)
def test_series_kernel_is_the_fourier_series_and_its_derivatives(name):
    # u^(n)(tau) = sum_k c_k (i k)^n e^{i k tau} (n = -1: U), summed with complex numpy
    m = MANIFOLDS[name]
    tau = RNG.uniform(-50, 50, 300)
    for order in (-1, 0, 1, 2):
        coef = m.coefficients * (1j * m.wavenumbers) ** float(order)
        z = np.exp(1j * tau[:, None] * m.wavenumbers) @ coef
        np.testing.assert_allclose(m._series(tau, order), np.c_[z.real, z.imag], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('hold', [0.0, 0.005])
@pytest.mark.parametrize('name', MANIFOLDS)
def test_dither_terms_are_eq21_and_the_pair_is_reused_exactly(name, hold):
    # hold = 0: mu/eps^2 u''(tau) and orientation (u2', -u1'); hold = h: the closed-form means
    # (test_digital checks them against quadrature).  The pair at t1 = (k + 1) h is bit for
    # bit the pair of sample k + 1, which the loop kernels reuse.
    m = MANIFOLDS[name]
    law = digital.ForceLaw(m, 0.1, 1.3, 0.8, phase=0.4, hold=hold)
    lp, kw, cr, ci = law.kernel
    h = 0.005
    for k in RNG.integers(0, 10**6, 50):
        t = float(k) * h
        tau = t / 0.1 + 0.4
        terms = law.sample_terms(int(k), h)
        if hold == 0:
            ddu, du = m.ddu(tau), m.du(tau)
            expect = (*(0.8 / 0.1**2 * ddu), m.orientation * du[1], -m.orientation * du[0])
            np.testing.assert_allclose(terms, expect, rtol=1e-12, atol=1e-9)
        nxt = kernels.dither_pair(lp, kw, cr, ci, (int(k) + 1) * h)
        assert kernels.dither_pair(lp, kw, cr, ci, float(k + 1) * h) == nxt


def test_noise_draws_equal_the_sensors_samples():
    a = SensorNoise(0.3, 11)
    b = SensorNoise(0.3, 11)
    draws = a.draws(5000)
    assert draws.tolist() == [b.sample() for _ in range(5000)]
    assert SensorNoise(0.0, 1).draws(10).size == 0


# --- interpreted == compiled ----------------------------------------------------------------

def _check_equal(name, py_args, c_args):
    py, c = getattr(kernels, name), getattr(compiled, name)
    a, b = py(*py_args), c(*c_args)
    assert a == b, (name, py_args, a, b)


@pytest.mark.parametrize('name', FIELDS)
def test_field_kernels_interpreted_equal_compiled(name):
    f = FIELDS[name]
    kind, p = f.kernel
    pt = tuple(p.tolist())
    for x1, x2 in RNG.normal(0, 4, (2000, 2)):
        x1, x2 = float(x1), float(x2) if f.dim == 2 else 0.0
        _check_equal('psi', (kind, pt, x1, x2), (kind, p, x1, x2))
        _check_equal('grad', (kind, pt, x1, x2), (kind, p, x1, x2))
    q = RNG.normal(0, 4, (2000, f.dim))
    outs = []
    for impl in (kernels, compiled):
        out = np.empty(2000)
        impl.psi_points(kind, p, np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1]) if f.dim == 2 else np.zeros(2000), out)
        outs.append(out)
    np.testing.assert_array_equal(*outs)


@pytest.mark.parametrize('hold', [0.0, 0.005])
@pytest.mark.parametrize('name', MANIFOLDS)
def test_force_kernels_interpreted_equal_compiled(name, hold):
    law = digital.ForceLaw(MANIFOLDS[name], 0.1, 1.3, 0.8, phase=0.4, hold=hold)
    arrays = law.kernel
    points = _tuples(*arrays)
    for t, y in zip(RNG.uniform(0, 5000, 2000), RNG.normal(0, 3, 2000)):
        t, y = float(t), float(y)
        _check_equal('dither_terms', (*points, t, t + 0.005), (*arrays, t, t + 0.005))
        terms = kernels.dither_terms(*points, t, t + 0.005)
        _check_equal('force', (*terms, law.gain, y, 1.7), (*terms, law.gain, y, 1.7))
    for row in range(4):
        for tau in RNG.uniform(-1e3, 1e3, 200):
            _check_equal('series_point', (*points[1:], row, float(tau)), (*arrays[1:], row, float(tau)))


def test_step_kernels_interpreted_equal_compiled():
    pc = digital.PlantStep(1.3, 0.7, 0.005).coefficients
    sc = digital.SisoStep(0.1).coefficients
    ec = digital.EsControllerStep(0.01, 0.02, 0.03, 0.1, 1e-4).coefficients
    pca, sca, eca = (np.array(c) for c in (pc, sc, ec))
    for v in RNG.normal(0, 5, (2000, 6)):
        v = [float(x) for x in v]
        _check_equal('plant_step', (*v, pc), (*v, pca))
        _check_equal('highpass_step', (v[0], v[1], 0.99), (v[0], v[1], 0.99))
        _check_equal('siso_step', (v[0], v[1], v[2], sc), (v[0], v[1], v[2], sca))
        _check_equal('siso_output', (v[0], v[1]), (v[0], v[1]))
        _check_equal('es_theta', (abs(v[0]) * 100, v[1], v[2], 0.01), (abs(v[0]) * 100, v[1], v[2], 0.01))
        _check_equal('es_step', (abs(v[0]) * 100, *v[1:5], ec), (abs(v[0]) * 100, *v[1:5], eca))


# --- the compile cache ------------------------------------------------------------------------

PROBE = """
import json, sys, numpy as np
from esdi_ros.core import compiled, scenario, simulate as sim
tr = sim.run_digital(scenario.load(sys.argv[1]), duration=1.0)
print(json.dumps({'compiled': compiled.compiled_here, 'q': tr.q[-1].tolist(),
                  'cache': compiled.cache_dir}))
"""


def test_processes_that_start_together_compile_once(tmp_path):
    # three processes import the compiled kernels at once with an empty cache: one compiles
    # (under the lock) and writes the cache, the two others wait and load it; all compute
    # the same numbers
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / 'cache'))
    procs = [subprocess.Popen([sys.executable, '-c', PROBE, str(CONFIG / 'fig4_disk_a1.yaml')], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        outs.append(json.loads(out))
    counts = sorted(o['compiled'] for o in outs)
    assert counts[:2] == [0, 0] and counts[2] == len(compiled.SIGNATURES), counts
    assert all(o['q'] == outs[0]['q'] for o in outs)
    assert all(o['cache'].startswith(str(tmp_path / 'cache')) for o in outs)


def test_stale_cache_files_of_other_builds_are_removed(tmp_path):
    key = compiled.build_key()
    other = 'f' * 12 if key != 'f' * 12 else 'e' * 12
    keep = [f'kernels.ss_run_{key}-240.py311.nbi', f'kernels.psi_{key}-80.py311.1.nbc', 'unrelated.nbi',
            f'other.ss_run_{other}-1.py311.nbi']
    stale = [f'kernels.ss_run_{other}-240.py311.nbi', f'kernels.psi_{other}-80.py311.1.nbc']
    for name in keep + stale:
        (tmp_path / name).write_text('')
    compiled._remove_stale(str(tmp_path), key)
    assert sorted(os.listdir(tmp_path)) == sorted(keep)


def test_a_wrong_argument_type_fails_at_the_call():
    # explicit signatures: a non-contiguous or integer array is refused, not compiled anew
    kind, p = FIELDS['paper_eq36'].kernel
    with pytest.raises(TypeError):
        compiled.psi(kind, p.astype(np.int64), 0.0, 0.0)
    assert math.isfinite(compiled.psi(kind, p, 1, 2))       # ints convert to float64


NODE_PROBE = """
import sys, numpy as np
import esdi_ros.nodes.plant, esdi_ros.nodes.sensor, esdi_ros.nodes.highpass, esdi_ros.nodes.controller
import esdi_ros.nodes.siso_plant, esdi_ros.nodes.es_controller
from esdi_ros.core import scenario
from esdi_ros.core.dynamics import transformed
sc = scenario.load(sys.argv[1])
law = sc.force_law()
sc.field().psi_point((0.3, 0.4)), law.sample_terms(7, sc.h), law.combine(law.sample_terms(7, sc.h), 0.2)
curve = law.manifold.u(np.linspace(0.0, 2 * np.pi, 101))                 # the controller's marker
transformed(law, law.mu, 0.0, 0.35, np.zeros(2), np.zeros(2))
print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite') or m == 'esdi_ros.core.compiled'))
"""


def test_the_nodes_never_load_the_compiler():
    # the step nodes call the interpreted kernels: importing them and doing a sample's work
    # (and drawing the dither marker) loads neither numba nor the compiled kernels
    out = subprocess.run([sys.executable, '-c', NODE_PROBE, str(CONFIG / 'fig4_disk_a1.yaml')],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '[]'
