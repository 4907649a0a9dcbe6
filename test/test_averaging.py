"""Local averages (esdi_ros.core.averaging) against the paper's identities and against
independent quadratures.

1-D (Section 3.2): eq. (14) G_bar_a = a^2/2 psi_bar_a', eq. (15) against scipy.quad, the
closed form of eq. (19) -- the printed constant term is wrong (-a^2/8 should be -a^4/8)
-- and the semicircle (Catalan) moments behind psi_bar_polynomial.

2-D (Section 4.2): the divergence theorem, eqs. (28)-(30): the boundary integral equals
the gradient of the area average eq. (31), for a disk, an ellipse and star-shaped M (one
given with a non-zero-mean parametrization); eq. (31) against scipy.integrate.dblquad in
polar coordinates; the trapezoidal rule's geometric convergence as a measured sequence.
"""
from math import comb

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy import integrate

from esdi_ros.core import averaging, fields, manifolds

# QUADPACK reference values are requested at 1e-13..1e-15, near double precision; it warns
# that rounding limits it there.  Its actual error is what the tolerances below allow for.
pytestmark = pytest.mark.filterwarnings('ignore::scipy.integrate.IntegrationWarning')

EQ18 = fields.Polynomial1D()
GAUSS1D = fields.Gaussians((1.0, 0.7), ((0.0,), (1.2,)), (0.4, 0.3))   # not a polynomial
EQ36 = fields.PaperField2D()


# --- 1-D: eqs. (13)-(15), (19) ---------------------------------------------------------

def _psi_bar_quad(field, a, theta):
    """eq. (15) by adaptive quadrature (the sqrt endpoint singularity handled by QUADPACK's
    algebraic weight: weight='alg', wvar=(1/2, 1/2) integrates g(v) (v+a)^1/2 (a-v)^1/2)."""
    g = lambda v: float(field.psi(np.array([theta + v])))
    val, err = integrate.quad(g, -a, a, weight='alg', wvar=(0.5, 0.5), epsabs=1e-14, epsrel=1e-14)
    return val * 4 / (np.pi * 2 * a * a)      # (1/2a)(4/pi) sqrt(1-(v/a)^2) = (2/(pi a^2)) sqrt(a^2-v^2)


def _printed_eq19(a, t):
    """eq. (19) as printed in the paper (constant term 10 + 3/10 a^2 - 1/8 a^2)."""
    return -t**4 + 8 / 15 * t**3 + (6 / 5 - 1.5 * a * a) * t**2 + 0.4 * a * a * t + 10 + 0.3 * a * a - a * a / 8


def _corrected_eq19(a, t):
    """eq. (19) with the constant term 10 + 3/10 a^2 - a^4/8 (the 4th semicircle moment)."""
    return -t**4 + 8 / 15 * t**3 + (6 / 5 - 1.5 * a * a) * t**2 + 0.4 * a * a * t + 10 + 0.3 * a * a - a**4 / 8


A_VALUES = [0.25, 0.4, 0.5, 0.7, 1.3]
THETAS = np.array([-1.3, -0.6, -0.1, 0.35, 1.0, 1.7])


@pytest.mark.parametrize('a', A_VALUES)
def test_psi_bar_1d_matches_adaptive_quadrature_of_eq15(a):
    # Gauss-Chebyshev (2nd kind, 64 nodes) is exact for polynomials of degree <= 127, so
    # for eq. (18) only rounding remains; for the Gaussians it converges geometrically
    # (the integrand is entire).  QUADPACK is asked for 1e-14; tolerance 1e-12 absolute.
    for field in (EQ18, GAUSS1D):
        for th in THETAS:
            assert averaging.psi_bar_1d(field, a, th) == pytest.approx(_psi_bar_quad(field, a, th), abs=1e-12)


@pytest.mark.parametrize('a', A_VALUES)
def test_eq14_G_bar_is_half_a_squared_times_the_derivative_of_psi_bar(a):
    # G_bar_a by the trapezoidal rule on eq. (13a) (exact for eq. 18: a trigonometric
    # polynomial of degree 5 < 128 nodes) against psi_bar_a' in two independent ways:
    # the kernel average of psi' (differentiation under eq. 15) and a 4th-order central
    # difference of eq. (15) itself (step 1e-3: truncation ~ step^4 psi^(5)/30 ~ 1e-12,
    # rounding ~ 1e-16 * 10 / 1e-3 = 1e-12).  Tolerances 1e-12 and 1e-9.
    s = 1e-3
    for field in (EQ18, GAUSS1D):
        G = averaging.G_bar_1d(field, a, THETAS)
        dpb = averaging.dpsi_bar_1d(field, a, THETAS)
        pb = lambda th: averaging.psi_bar_1d(field, a, th)
        fd = (-pb(THETAS + 2 * s) + 8 * pb(THETAS + s) - 8 * pb(THETAS - s) + pb(THETAS - 2 * s)) / (12 * s)
        np.testing.assert_allclose(G, 0.5 * a * a * dpb, atol=1e-12)
        np.testing.assert_allclose(G, 0.5 * a * a * fd, atol=1e-9)


@pytest.mark.parametrize('a', A_VALUES)
def test_G_bar_and_z_bar_match_adaptive_quadrature_of_eq13(a):
    for field in (EQ18, GAUSS1D):
        for th in THETAS[::2]:
            G, _ = integrate.quad(lambda s: float(field.psi(np.array([th + a * np.sin(s)]))) * a * np.sin(s),
                                  0, 2 * np.pi, epsabs=1e-13, epsrel=1e-13, limit=200)
            z, _ = integrate.quad(lambda s: float(field.psi(np.array([th + a * np.sin(s)]))),
                                  0, 2 * np.pi, epsabs=1e-13, epsrel=1e-13, limit=200)
            assert averaging.G_bar_1d(field, a, th) == pytest.approx(G / (2 * np.pi), abs=1e-12)
            assert averaging.z_bar_1d(field, a, th) == pytest.approx(z / (2 * np.pi), abs=1e-12)


@pytest.mark.parametrize('a', [0.4, 0.7])
def test_eq19_printed_constant_is_wrong_and_the_corrected_formula_matches_eq15(a):
    # The printed eq. (19) ends in "+ 3/10 a^2 - 1/8 a^2"; the 4th moment of the semicircle
    # kernel of eq. (15) is E[v^4] = 2 (a/2)^4 = a^4/8, so the constant is 10 + 3/10 a^2 - a^4/8.
    # The printed one is lower by a^2 (1 - a^2) / 8 (0.0168 at a = 0.4, 0.0312 at a = 0.7; equal only
    # at a = 1): the printed formula must miss the quadrature by at least half of that,
    # the corrected one match it to 1e-12 (Gauss-Chebyshev is exact here; rounding only).
    quad = np.array([_psi_bar_quad(EQ18, a, t) for t in THETAS])
    gc = averaging.psi_bar_1d(EQ18, a, THETAS)
    np.testing.assert_allclose(_corrected_eq19(a, THETAS), quad, atol=1e-12)
    np.testing.assert_allclose(_corrected_eq19(a, THETAS), gc, atol=1e-12)
    gap = a * a * (1 - a * a) / 8
    assert np.all(np.abs(_printed_eq19(a, THETAS) - quad) > 0.5 * gap)
    np.testing.assert_allclose(_printed_eq19(a, THETAS) - quad, -gap, atol=1e-12)   # printed is low


def test_psi_bar_polynomial_is_eq19_corrected_and_uses_the_catalan_moments():
    for a in A_VALUES:
        c = averaging.psi_bar_polynomial(EQ18.coefficients, a)
        np.testing.assert_allclose(
            c, [10 + 0.3 * a * a - a**4 / 8, 0.4 * a * a, 1.2 - 1.5 * a * a, 8 / 15, -1.0], atol=1e-14)
    # the semicircle law on [-a, a] has the moments E[v^2i] = Catalan(i) (a/2)^2i: check the
    # closed form for the monomials theta^j against quadrature, j = 0 .. 10
    for a in (0.3, 1.0, 1.7):
        for j in range(11):
            # E[v^j] is psi_bar_a of psi = theta^j at theta = 0: the constant coefficient
            moment = averaging.psi_bar_polynomial([0.0] * j + [1.0], a)[0]
            expect = 0.0 if j % 2 else comb(j, j // 2) / (j // 2 + 1) * (a / 2) ** j
            v, _ = integrate.quad(lambda x: x**j, -a, a, weight='alg', wvar=(0.5, 0.5), epsabs=1e-15)
            assert moment == pytest.approx(expect, abs=1e-13)
            assert moment == pytest.approx(v * 2 / (np.pi * a * a), abs=1e-12)


def test_psi_bar_polynomial_matches_quadrature_for_random_polynomials():
    rng = np.random.default_rng(3)
    for deg in (2, 4, 6, 8):
        c = rng.normal(size=deg + 1)
        c[-1] = -abs(c[-1]) - 0.1
        f = fields.Polynomial1D(tuple(c))
        for a in (0.3, 0.9):
            closed = P.polyval(THETAS, averaging.psi_bar_polynomial(c, a))
            np.testing.assert_allclose(closed, averaging.psi_bar_1d(f, a, THETAS), rtol=1e-12, atol=1e-12)


# --- 2-D: eqs. (28)-(32) ---------------------------------------------------------------

MANIFOLDS = {
    'disk': manifolds.disk(1.0),
    'ellipse': manifolds.ellipse((1.2, 0.6), 0.4),
    'star': manifolds.star(0.8, [0.0, 0.1, 0.15], [0.0, 0.0, 0.05]),
    # r(phi) with a first harmonic: the parametrization has the mean (0.1, 0.05), which
    # from_fourier removes; M is the region of the shifted, zero-mean curve
    'star, non-zero mean': manifolds.star(0.8, [0.2, 0.0, 0.1], [0.1]),
}
POINTS = np.array([[0.7, -0.4], [0.0, 0.0], [-1.9, 1.9], [2.5, 0.3]])


def _grad_fd(m, q, s=1e-3):
    """4th-order central difference of the area average eq. (31) (cone quadrature)."""
    out = []
    for e in np.eye(2) * s:
        pb = lambda x: averaging.psi_bar(EQ36, m, x)
        out.append((-pb(q + 2 * e) + 8 * pb(q + e) - 8 * pb(q - e) + pb(q - 2 * e)) / (12 * s))
    return np.stack(out, axis=-1)


@pytest.mark.parametrize('name', MANIFOLDS)
def test_divergence_theorem_boundary_integral_is_the_gradient_of_the_area_average(name):
    # eqs. (28)-(30): (1/A) int_0^T psi(q + u) |u'| nu dtau = grad (1/A) int_M psi(q + p) dp.
    # Left: trapezoidal rule (128 nodes, converged to 1e-14, see the convergence test);
    # right: 4th-order differences of the cone quadrature (converged to 1e-15) with step
    # 1e-3, truncation ~ s^4 |psi^(5)| / 30 <= 1e-12 * 3^5 * 8 / 30 ~ 1e-10.  Tolerance 1e-9.
    m = MANIFOLDS[name]
    np.testing.assert_allclose(averaging.grad_psi_bar(EQ36, m, POINTS), _grad_fd(m, POINTS), atol=1e-9)


def _dblquad_average(q, name):
    """eq. (31) by scipy dblquad in polar coordinates around the centre of each region,
    with the region described by its constructor's formula (not by the Fourier series)."""
    g = lambda p1, p2: float(EQ36.psi(np.array([q[0] + p1, q[1] + p2])))
    if name == 'disk':
        c, area = np.zeros(2), np.pi
        fn = lambda rho, phi: g(rho * np.cos(phi), rho * np.sin(phi)) * rho
        r = lambda phi: 1.0
    elif name == 'ellipse':
        c, area = np.zeros(2), np.pi * 1.2 * 0.6
        R = np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])

        def fn(rho, phi):
            p = R @ np.array([1.2 * rho * np.cos(phi), 0.6 * rho * np.sin(phi)])
            return g(*p) * rho * 1.2 * 0.6
        r = lambda phi: 1.0
    else:
        ac, bs = ([0.0, 0.1, 0.15], [0.0, 0.0, 0.05]) if name == 'star' else ([0.2, 0.0, 0.1], [0.1])
        r = lambda phi: 0.8 + sum(a * np.cos((n + 1) * phi) for n, a in enumerate(ac)) \
            + sum(b * np.sin((n + 1) * phi) for n, b in enumerate(bs))
        # the curve r(phi) e^{i phi} has the mean (1/2pi) int r e^{i phi} = (a1 + i b1)/2 ...
        c = -np.array([ac[0] / 2, bs[0] / 2])            # ... which the manifold removes
        area, _ = integrate.quad(lambda phi: 0.5 * r(phi) ** 2, 0, 2 * np.pi, epsabs=1e-14)
        fn = lambda rho, phi: g(c[0] + rho * np.cos(phi), c[1] + rho * np.sin(phi)) * rho
    val, _ = integrate.dblquad(fn, 0, 2 * np.pi, 0, r, epsabs=1e-11, epsrel=1e-11)
    return val / area, area


@pytest.mark.parametrize('name', MANIFOLDS)
def test_psi_bar_and_area_match_an_independent_polar_dblquad(name):
    # eq. (31) by the cone quadrature (32 Gauss-Legendre x 128 trapezoid nodes, converged to
    # 1e-15) against scipy dblquad in polar coordinates about the region's own centre
    # (asked for 1e-11); tolerance 1e-9 relative.  Two points keep the test at ~2 s.
    m = MANIFOLDS[name]
    for q in POINTS[[0, 2]]:
        ref, area = _dblquad_average(q, name)
        assert m.area == pytest.approx(area, rel=1e-12)
        assert averaging.psi_bar(EQ36, m, q) == pytest.approx(ref, rel=1e-9)


def test_non_zero_mean_curve_is_averaged_over_its_shifted_region():
    # star(0.8, [0.2, 0, 0.1], [0.1]) has the mean (0.1, 0.05); M is the region of the
    # zero-mean curve, i.e. the region of r(phi) e^{i phi} moved by -(0.1, 0.05)
    m = MANIFOLDS['star, non-zero mean']
    assert m.offset == pytest.approx((0.1, 0.05), abs=1e-15)
    tau = m.nodes(64)
    r = 0.8 + 0.2 * np.cos(tau) + 0.1 * np.cos(3 * tau) + 0.1 * np.sin(tau)
    np.testing.assert_allclose(m.u(tau), np.c_[r * np.cos(tau), r * np.sin(tau)] - [0.1, 0.05], atol=1e-15)


@pytest.mark.parametrize('name', MANIFOLDS)
def test_trapezoidal_rule_converges_geometrically(name):
    # The boundary integral of eqs. (28)-(30) is a periodic analytic integrand, so the
    # n-node trapezoidal error decays like rho^-n.  Measured sequence n = 8, 16, 24, 32:
    # every step of 8 nodes gains at least a factor 30 until the rounding floor 1e-13
    # (disk: 4.7e-3, 6.1e-10, 3e-15; star: 4.8e-2, 3.9e-4, 3.5e-7, 4.6e-10), and from
    # n = 64 on the result is converged to 1e-13.
    m = MANIFOLDS[name]
    q = POINTS[0]
    ref = averaging.grad_psi_bar(EQ36, m, q, n_tau=1024)
    ns = [8, 16, 24, 32, 48, 64, 128]
    errs = [float(np.max(np.abs(averaging.grad_psi_bar(EQ36, m, q, n_tau=n) - ref))) for n in ns]
    above = [e for e in errs if e > 1e-13]
    assert len(above) >= 2, errs                               # something to measure
    for e0, e1 in zip(above, above[1:]):
        assert e1 < e0 / 30, errs
    assert max(errs[ns.index(64):]) < 1e-13, errs
    # the area average eq. (31) (cone quadrature) likewise: 32 x 128 is converged to 1e-14
    pb = [averaging.psi_bar(EQ36, m, q, n_tau=n, n_s=s) for n, s in ((32, 16), (128, 32), (512, 64))]
    assert abs(pb[1] - pb[2]) < 1e-14
    assert abs(pb[0] - pb[2]) < 1e-9


@pytest.mark.parametrize('name', ['disk', 'star'])
def test_z_bar_matches_adaptive_quadrature_of_eq32(name):
    m = MANIFOLDS[name]
    for q in POINTS[:2]:
        val, _ = integrate.quad(lambda t: float(EQ36.psi(q + m.u(t))), 0, 2 * np.pi,
                                epsabs=1e-13, epsrel=1e-13, limit=200)
        assert averaging.z_bar(EQ36, m, q) == pytest.approx(val / (2 * np.pi), abs=1e-12)


def test_grid_shapes_and_chunking():
    # (.., 2) grids of any shape; chunks must not change the values
    m = MANIFOLDS['disk']
    q = np.random.default_rng(0).uniform(-3, 3, (5, 7, 2))
    pb = averaging.psi_bar(EQ36, m, q)
    g = averaging.grad_psi_bar(EQ36, m, q)
    assert pb.shape == (5, 7) and g.shape == (5, 7, 2)
    np.testing.assert_allclose(pb[2, 3], averaging.psi_bar(EQ36, m, q[2, 3]), rtol=1e-15)
    old = averaging._CHUNK
    try:
        averaging._CHUNK = 300                                    # forces many chunks
        np.testing.assert_allclose(averaging.grad_psi_bar(EQ36, m, q), g, rtol=1e-15)
    finally:
        averaging._CHUNK = old
    np.testing.assert_allclose(averaging.G_bar(EQ36, m, q, 2.5), 2.5 * g, rtol=1e-15)
