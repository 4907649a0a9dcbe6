"""Dither manifolds M (Section 4.1, esdi_ros.core.manifolds): geometry against independent
computations, rejection of invalid curves, the zero-mean shift, and the rescaling of
Remark 4 / eq. (24) in the digital loop."""
import numpy as np
import pytest
from matplotlib.path import Path

from esdi_ros.core import manifolds, scenario, simulate as sim
from esdi_ros.core.errors import ManifoldError

from conftest import CONFIG

CURVES = {
    'disk': manifolds.disk(0.5),
    'ellipse': manifolds.ellipse((1.2, 0.8), 0.5),
    'star': manifolds.star(1.0, [0.0, 0.0, 0.0, 0.2]),
    'star odd harmonics': manifolds.star(0.8, [0.0, 0.1, 0.15], [0.0, 0.0, 0.05]),
    'star non-zero mean': manifolds.star(0.8, [0.2, 0.0, 0.1], [0.1]),
    'clockwise fourier': manifolds.from_fourier([-1, 2], [1.0, 0.1]),
}


def _polygon(m, n=20000):
    return m.u(m.nodes(n))


def _shoelace(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.mark.parametrize('name', CURVES)
def test_area_and_orientation_match_the_shoelace_formula(name):
    # The shoelace area of the inscribed 20000-gon of a smooth curve differs from A(M) by
    # O(n^-2) ~ A (2 pi / n)^2 * curvature terms; for these curves and all harmonics <= 5
    # that is < 1e-6 A.  Tolerance 1e-6 relative; the sign gives the orientation.
    m = CURVES[name]
    signed = _shoelace(_polygon(m))
    assert m.area == pytest.approx(abs(signed), rel=1e-6)
    assert m.orientation == np.sign(signed)


def test_areas_of_disk_and_ellipse_are_exact():
    assert manifolds.disk(0.5).area == pytest.approx(np.pi / 4, rel=1e-15)
    assert manifolds.ellipse((1.2, 0.8), 0.5).area == pytest.approx(np.pi * 0.96, rel=1e-15)
    # star: A = (1/2) int r^2 dphi = pi (r0^2 + (1/2) sum a_n^2 + b_n^2)
    assert manifolds.star(1.0, [0.0, 0.0, 0.0, 0.2]).area == pytest.approx(np.pi * (1 + 0.02), rel=1e-14)


@pytest.mark.parametrize('name', CURVES)
def test_outward_unit_normal(name):
    # nu is a unit vector, orthogonal to u', and points away from the interior: a step of
    # 1e-4 * size along +nu leaves M, along -nu enters it (point-in-polygon of a 20000-gon,
    # whose distance to the curve, < 1e-6 * size, is far below the step).
    m = CURVES[name]
    tau = m.nodes(333) + 0.01
    nu, du = m.normal(tau), m.du(tau)
    np.testing.assert_allclose(np.linalg.norm(nu, axis=-1), 1.0, rtol=1e-15)
    np.testing.assert_allclose(np.sum(nu * du, axis=-1), 0.0, atol=1e-14 * np.abs(du).max())
    np.testing.assert_allclose(m.scaled_normal(tau), m.speed(tau)[:, None] * nu, atol=1e-14)
    path = Path(_polygon(m))
    step = 1e-4 * m.extent
    assert not path.contains_points(m.u(tau) + step * nu).any()
    assert path.contains_points(m.u(tau) - step * nu).all()


@pytest.mark.parametrize('name', CURVES)
def test_derivatives_and_antiderivative(name):
    # u', u'' against 4th-order central differences (step 1e-3: error ~ 1e-12 * k^5 |c_k|),
    # U' = u, and u, U zero-mean (trapezoidal mean over 64 nodes: exact for |k| < 64).
    m = CURVES[name]
    tau = m.nodes(97) + 0.3
    s = 1e-3

    def d(fn):
        return (-fn(tau + 2 * s) + 8 * fn(tau + s) - 8 * fn(tau - s) + fn(tau - 2 * s)) / (12 * s)
    tol = 1e-9 * m.max_harmonic**5 * m.extent
    np.testing.assert_allclose(d(m.u), m.du(tau), atol=tol)
    np.testing.assert_allclose(d(m.du), m.ddu(tau), atol=tol * m.max_harmonic)
    np.testing.assert_allclose(d(m.U), m.u(tau), atol=tol)
    np.testing.assert_allclose(m.speed(tau), np.linalg.norm(m.du(tau), axis=-1), rtol=1e-15)
    nodes = m.nodes(64)
    np.testing.assert_allclose(m.u(nodes).mean(axis=0), 0.0, atol=1e-15)
    np.testing.assert_allclose(m.U(nodes).mean(axis=0), 0.0, atol=1e-15)
    np.testing.assert_allclose(m.u(tau + m.period), m.u(tau), atol=1e-13)


def test_disk_is_example_1():
    m = manifolds.disk(0.5)
    tau = np.linspace(0, 7, 50)
    np.testing.assert_allclose(m.u(tau), 0.5 * np.c_[np.cos(tau), np.sin(tau)], atol=1e-16)
    np.testing.assert_allclose(m.U(tau), 0.5 * np.c_[np.sin(tau), -np.cos(tau)], atol=1e-16)
    np.testing.assert_allclose(m.normal(tau), np.c_[np.cos(tau), np.sin(tau)], atol=1e-15)
    assert m.max_harmonic == 1 and m.extent == pytest.approx(0.5)


def test_non_zero_mean_parametrization_is_shifted_to_zero_mean():
    # from_fourier with a constant term: the term is removed and kept as `offset`
    m = manifolds.from_fourier([0, 1, 2], [0.3 + 0.2j, 1.0, 0.1])
    assert m.offset == (0.3, 0.2)
    assert 0 not in m.wavenumbers.tolist()
    tau = m.nodes(16)
    z = np.exp(1j * tau) + 0.1 * np.exp(2j * tau)
    np.testing.assert_allclose(m.u(tau), np.c_[z.real, z.imag], atol=1e-15)
    # a star whose r(phi) has a first harmonic: r e^{i phi} has the mean (a1 + i b1) / 2
    s = manifolds.star(1.0, [0.4], [0.2])
    assert s.offset == pytest.approx((0.2, 0.1), abs=1e-15)
    np.testing.assert_allclose(s.u(s.nodes(256)).mean(axis=0), 0.0, atol=1e-15)
    r = 1.0 + 0.4 * np.cos(tau) + 0.2 * np.sin(tau)
    np.testing.assert_allclose(s.u(tau), np.c_[r * np.cos(tau), r * np.sin(tau)] - [0.2, 0.1], atol=1e-15)


@pytest.mark.parametrize('ks,cs,match', [
    # lemniscate (cos t, sin 2t / 2): derivative never vanishes, the two lobes' signed
    # areas cancel
    ([1, -1, 2, -2], [0.5, 0.5, 0.25, -0.25], r'the enclosed area A\(M\) is zero'),
    # deltoid e^{it} + e^{-2it}/2: u' = i(e^{it} - e^{-2it}) = 0 at t = 0, 2pi/3, 4pi/3
    ([1, -2], [1.0, 0.5], r"the derivative u'\(tau\) vanishes at tau = 0"),
    # the circle traversed twice: turning number 2
    ([2], [1.0], 'the curve is not simple .*turns 2 times'),
    # a limacon with an inner loop (turning number 2)
    ([1, 2], [1.0, 0.8], 'the curve is not simple'),
    # turning number 1 but a crossing (found by a random search over harmonics 1, 2, -1, 3, -2)
    ([1, 2, -1, 3, -2], [1.0, 0.1, -0.23, 0.12, 0.38], 'the curve intersects itself'),
    ([0], [1.0], r'the curve is a single point \(zero area\)'),
    ([1, 2], [1.0], 'the same non-zero length'),
    ([1], [np.nan], 'must be finite'),
])
def test_invalid_curves_are_rejected_with_a_clear_message(ks, cs, match):
    with pytest.raises(ManifoldError, match=match):
        manifolds.from_fourier(ks, cs)


@pytest.mark.parametrize('make,match', [
    (lambda: manifolds.disk(0.0), 'disk: radius must be a finite number > 0 m, got 0.0'),
    (lambda: manifolds.disk(float('inf')), 'disk: radius must be a finite number > 0'),
    (lambda: manifolds.ellipse((1.0, -0.5)), r'ellipse: semi_axes\[1\] must be a finite number > 0'),
    (lambda: manifolds.ellipse((1.0, 0.5), float('nan')), 'ellipse: rotation must be finite'),
    (lambda: manifolds.star(1.0, [0.0, 1.2]), r'star: r\(phi\) must stay > 0, but min r = -0.2'),
    (lambda: manifolds.make_manifold('square'), "unknown manifold type 'square'"),
    (lambda: manifolds.make_manifold('disk', size=1.0), "manifold 'disk'"),
    (lambda: manifolds.disk(1.0).scaled(-2.0), 'scale factor must be > 0'),
])
def test_invalid_constructor_arguments(make, match):
    with pytest.raises(ManifoldError, match=match):
        make()


@pytest.mark.parametrize('name', CURVES)
def test_scaled_curve(name):
    m = CURVES[name]
    s = m.scaled(1.7)
    tau = m.nodes(50)
    np.testing.assert_allclose(s.u(tau), 1.7 * m.u(tau), rtol=1e-15, atol=1e-16)
    assert s.area == pytest.approx(1.7**2 * m.area, rel=1e-15)
    assert s.orientation == m.orientation
    np.testing.assert_allclose(s.normal(tau), m.normal(tau), atol=1e-15)
    np.testing.assert_allclose(s.offset, 1.7 * np.asarray(m.offset), atol=1e-16)


@pytest.mark.parametrize('base,scaled_sets', [
    ('fig4_disk_a05.yaml', ['controller.manifold.radius=0.85']),
    ('ellipse_example.yaml', ['controller.manifold.semi_axes=[2.04,1.36]']),
])
def test_eq24_unknown_mass_equals_the_rescaled_manifold(base, scaled_sets):
    # Remark 4: the force eq. (23) with mu != m is eq. (21) for the manifold (mu/m) M and
    # the gain (mu/m) c (eq. 24).  Here m = 1, mu = 1.7: the digital loop with mu = 1.7
    # equals the loop with mu = m = 1 on 1.7 M and c = 1.7 -- to rounding: the two compute
    # mu u'' and m (1.7 u)'' (one rounding apart), so the runs differ by ~1e-14 relative;
    # tolerance 1e-11 over 20 s (4000 steps of a contracting loop).
    sc = scenario.load(CONFIG / base)
    a = sim.run_digital(sc.with_overrides(['controller.mu=1.7']), duration=20.0)
    b = sim.run_digital(sc.with_overrides(scaled_sets + ['controller.c=1.7']), duration=20.0)
    assert sc.node('plant')['mass'] == 1.0
    for key in ('q', 'v', 'f', 'y', 'eta'):
        scale = max(1.0, float(np.max(np.abs(a.data[key]))))
        np.testing.assert_allclose(a.data[key], b.data[key], rtol=0, atol=1e-11 * scale, err_msg=key)
