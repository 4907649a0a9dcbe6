"""The landscape of psi_bar (esdi_ros.core.landscape) against independent computations.

Reference values: the paper's Section 3.3 (eq. 18/19: a = 0.4 keeps a local maximum at
theta = -0.5, a = 0.7 leaves one maximum near 0.8) and Section 4.3 (eq. 36: a = 1/2
is trapped at a local maximum, a = 1 removes every other extremum).
"""
import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from esdi_ros.core import averaging, fields, landscape as L, manifolds
from esdi_ros.core.errors import ParameterError

EQ36 = fields.PaperField2D()
EQ18 = fields.Polynomial1D()
BOX = L.Region(-12.0, 12.0, -12.0, 12.0)


def discrete_maxima(z):
    """Number of strict 8-neighbour maxima of a grid (interior points): an estimate of
    the local maxima that uses neither the gradient nor Newton."""
    c = z[1:-1, 1:-1]
    ok = np.ones_like(c, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx or dy:
                ok &= c > z[1 + dy:z.shape[0] - 1 + dy, 1 + dx:z.shape[1] - 1 + dx]
    return int(ok.sum())


@pytest.fixture(scope='module')
def half():
    return L.analyze(EQ36, manifolds.disk(0.5), BOX, 121)


# --- values on the grid ------------------------------------------------------------------

@pytest.mark.parametrize('manifold, region', [
    (manifolds.disk(0.5), BOX),
    (manifolds.disk(1.0), BOX),
    # an ellipse (exact multiplier 2 J1(|A^T k|)/|A^T k|) on a region off-centre of the field
    (manifolds.ellipse([1.2, 0.4], 0.7), L.Region(-3.0, 15.0, -10.0, 2.0)),
])
def test_fft_matches_quadrature(manifold, region):
    gv = L.psi_bar_grid(EQ36, manifold, region, 121)
    assert gv.method == 'fft'
    assert gv.edge <= L.EDGE_TOL and gv.tail < 1e-12          # padding and resolution estimates
    rng = np.random.default_rng(5)
    iy, ix = rng.integers(0, 121, 40), rng.integers(0, 121, 40)
    quad = averaging.psi_bar(EQ36, manifold, gv.points[iy, ix])
    # the periodic-extension error is <~ edge * max|psi| = 8e-12, the quadrature's ~1e-14
    assert np.max(np.abs(gv.psi_bar[iy, ix] - quad)) < 1e-10


def test_fft_falls_back_for_a_field_that_does_not_decay_in_the_box():
    # a Gaussian 50 m wide does not fall to 1e-12 of its peak within a 4096-point box at this
    # spacing: the periodic extension would jump at the box edge, so auto uses the quadrature
    wide = fields.Gaussians(amplitudes=(1.0,), centres=((0.0, 0.0),), widths=(50.0,))
    region = L.Region(-5.0, 5.0, -5.0, 5.0)
    gv = L.psi_bar_grid(wide, manifolds.disk(1.0), region, 17, max_box=256)
    assert gv.method == 'quadrature'
    with pytest.raises(ParameterError, match='FFT box would exceed'):
        L.psi_bar_grid(wide, manifolds.disk(1.0), region, 17, method='fft', max_box=256)
    with pytest.raises(ParameterError, match='disk or an ellipse'):
        L.psi_bar_grid(wide, manifolds.star(1.0, [0.2]), region, 17, method='fft')


# --- eq. (36): the paper's 2-D example ----------------------------------------------------

def test_eq36_half_radius_keeps_25_local_maxima(half):
    c = half.counts()
    assert c == {'maximum': 25, 'minimum': 16, 'saddle': 40, 'degenerate': 0}
    # Poincare-Hopf: the gradient winds once along the boundary = index sum 25 + 16 - 40
    assert half.checks['winding_number'] == 1 and half.checks['index_sum'] == 1
    # the same count from the FFT values alone (no gradient, no Newton) on a finer grid
    assert discrete_maxima(L.psi_bar_grid(EQ36, manifolds.disk(0.5), BOX, 241).psi_bar) == 25
    # the global maximum of psi_bar_{1/2} is the origin; Assumption 4 fails by (i) and (ii)
    assert np.linalg.norm(half.maximizer) < 1e-9
    assert not half.holds
    assert not half.checks['i_unique_maximizer'] and not half.checks['ii_no_other_critical_point']


def test_eq36_critical_points_are_independent_of_the_grid(half):
    finer = L.analyze(EQ36, manifolds.disk(0.5), BOX, 181)
    a = np.array(sorted(map(tuple, np.round([p.q for p in half.critical], 6))))
    b = np.array(sorted(map(tuple, np.round([p.q for p in finer.critical], 6))))
    assert a.shape == b.shape
    assert np.max(np.abs(a - b)) < 1e-5           # Newton converges to 1e-13; rounding 1e-6


def test_eq36_critical_points_are_zeros_of_the_quadrature_gradient(half):
    # central differences of the area quadrature (eq. 31), not the boundary integral:
    # truncation ~ h^2 psi''' / 6 ~ 1e-8 with h = 1e-4, rounding ~ 1e-16 / h ~ 1e-12
    h = 1e-4
    for p in half.critical[::5]:
        q = p.q
        pts = np.array([q + [h, 0], q - [h, 0], q + [0, h], q - [0, h]])
        v = averaging.psi_bar(EQ36, manifolds.disk(0.5), pts)
        g = np.array([v[0] - v[1], v[2] - v[3]]) / (2 * h)
        assert np.linalg.norm(g) < 1e-6


def test_eq36_unit_radius_has_a_single_critical_point():
    res = L.analyze(EQ36, manifolds.disk(1.0), BOX, 121)
    assert len(res.critical) == 1 and res.critical[0].kind == 'maximum'
    assert np.linalg.norm(res.maximizer) < 1e-9 and res.distance < 1e-9
    assert res.holds and res.checks['iii_r_C'] == 0.0 and res.checks['index_check']
    assert discrete_maxima(res.values.psi_bar) == 1


def test_eq36_conditions_are_not_monotone_in_the_radius():
    # 2 J1(3a)/(3a) < 0 for a in (1.28, 2.34): the ripple returns inverted, the origin
    # becomes a minimum surrounded by maxima (why min_radius scans before it bisects)
    res = L.analyze(EQ36, manifolds.disk(1.7), BOX, 121)
    assert not res.holds
    origin = min(res.critical, key=lambda p: np.linalg.norm(p.q))
    assert np.linalg.norm(origin.q) < 1e-9 and origin.kind == 'minimum'
    assert res.counts()['maximum'] == 4


def test_eq36_smallest_radius_is_just_below_one():
    def holds(a):
        return L.analyze(EQ36, manifolds.disk(a), BOX, 121).holds
    s = L.min_radius(holds, 0.90, 1.05, scan=4, tol=2e-3)
    assert s.a_fail is not None and s.a_hold - s.a_fail <= 2e-3
    # independent bracket from the discrete maxima of the FFT values (241 points):
    # 5 local maxima at a = 0.97, one at a = 0.98
    assert 0.97 <= s.a_fail and s.a_hold <= 0.98 + 2e-3
    for a, expected in ((0.97, 5), (0.98, 1)):
        z = L.psi_bar_grid(EQ36, manifolds.disk(a), BOX, 241).psi_bar
        assert discrete_maxima(z) == expected


def test_other_manifolds_use_quadrature_and_find_the_shifted_maximizer():
    # an asymmetric star: the maximizer of psi_bar_M moves away from the source
    g = fields.Gaussians(amplitudes=(1.0,), centres=((0.5, -0.3),), widths=(1.0,))
    m = manifolds.star(0.8, [0.2, 0.1], [0.0, 0.15])
    res = L.analyze(g, m, L.Region(-4.0, 4.0, -4.0, 4.0), 41)
    assert res.info['method'] == 'quadrature' and res.holds and len(res.critical) == 1
    assert res.distance > 0.05
    # the maximizer is a zero of the quadrature gradient (differences of eq. 31, see above)
    h = 1e-4
    q = res.maximizer
    v = averaging.psi_bar(g, m, np.array([q + [h, 0], q - [h, 0], q + [0, h], q - [0, h]]))
    assert np.hypot(v[0] - v[1], v[2] - v[3]) / (2 * h) < 1e-7


# --- eq. (18): the paper's 1-D example -----------------------------------------------------

def test_closed_form_psi_bar_matches_quadrature():
    for a in (0.4, 0.7):
        res = L.analyze_1d(EQ18, a, (-2.0, 2.0))
        # Gauss-Chebyshev with 64 nodes is exact for this quartic up to rounding
        assert res.info['closed_form_vs_quadrature'] < 1e-12


def test_section33_outcomes():
    low, high = L.analyze_1d(EQ18, 0.4), L.analyze_1d(EQ18, 0.7)
    assert not low.holds and [p.kind for p in low.critical].count('maximum') == 2
    trap = min((p for p in low.maxima), key=lambda p: p.q[0])
    assert abs(trap.q[0] - (-0.5)) < 0.01             # "persists at theta = -0.5" (paper)
    assert high.holds and len(high.critical) == 1
    assert abs(high.maximizer[0] - 0.8) < 0.025         # "global maximizer ... at theta = 0.8"
    # Assumption 3 on a dense grid: psi_bar'(theta) (theta - theta*) < 0 away from theta*
    theta = np.linspace(-5, 5, 20001)
    d = averaging.dpsi_bar_1d(EQ18, 0.7, theta)
    away = np.abs(theta - high.maximizer[0]) > 1e-3
    assert np.all(d[away] * (theta[away] - high.maximizer[0]) < 0)


def test_cubic_threshold_against_the_search_and_the_discriminant():
    a_c = L.cubic_threshold(EQ18.coefficients)
    # independently: psi_bar_a' of eq. (19) written out, -4t^3 + 8/5 t^2 + (12/5 - 3a^2) t + 2/5 a^2
    def cubic(a):
        return np.array([0.4 * a**2, 2.4 - 3 * a**2, 1.6, -4.0])
    assert L.cubic_discriminant(cubic(a_c - 1e-6)) > 0 > L.cubic_discriminant(cubic(a_c + 1e-6))
    def real_roots(a):
        r = P.polyroots(cubic(a))
        return int(np.sum(np.abs(r.imag) < 1e-9))
    assert real_roots(a_c - 1e-3) == 3 and real_roots(a_c + 1e-3) == 1
    assert 0.4 < a_c < 0.7
    s = L.min_radius(lambda a: L.analyze_1d(EQ18, a).holds, 0.05, 1.0, scan=20, tol=1e-5)
    assert s.a_fail < a_c <= s.a_hold and s.a_hold - s.a_fail <= 1e-5


def test_1d_non_polynomial_field_uses_brentq():
    two = fields.Gaussians(amplitudes=(1.0, 0.7), centres=((0.0,), (3.0,)), widths=(0.8, 0.8))
    small, big = L.analyze_1d(two, 0.3, (-3, 6)), L.analyze_1d(two, 3.0, (-3, 6))
    assert small.checks['scope'] == '[-3, 6]'
    assert [p.kind for p in small.critical].count('maximum') == 2 and not small.holds
    assert big.holds and len(big.critical) == 1
    for p in small.critical:
        assert abs(float(averaging.dpsi_bar_1d(two, 0.3, p.q[0]))) < 1e-10


def test_bad_input_is_rejected():
    with pytest.raises(ParameterError, match='X0 < X1'):
        L.Region(1.0, 0.0, 0.0, 1.0)
    with pytest.raises(ParameterError, match='grid'):
        L.analyze(EQ36, manifolds.disk(1.0), BOX, 3)
    with pytest.raises(ParameterError, match='0 < low < high'):
        L.min_radius(lambda a: True, 1.0, 0.5)
    with pytest.raises(ParameterError, match='amplitude'):
        L.analyze_1d(EQ18, -1.0)


def test_occupancy_map_cells_and_scaling():
    region = L.Region(-3.0, 3.0, -2.0, 2.0)
    gv, w, h = L.map_grid(EQ36, manifolds.disk(1.0), region, 0.25)
    assert (w, h) == (24, 16) and gv.psi_bar.shape == (16, 24)
    assert gv.x[0] == pytest.approx(-3.0 + 0.125) and gv.y[-1] == pytest.approx(2.0 - 0.125)
    # the cell values are psi_bar at the cell centres (quadrature, 1e-10 as above)
    assert np.max(np.abs(gv.psi_bar[::5, ::5]
                         - averaging.psi_bar(EQ36, manifolds.disk(1.0), gv.points[::5, ::5]))) < 1e-10
    cells, lo, hi = L.occupancy(gv.psi_bar)
    assert cells.dtype == np.int8 and cells.min() == 0 and cells.max() == 100
    assert lo == gv.psi_bar.min() and hi == gv.psi_bar.max()
    # inverse of the documented scaling recovers psi_bar to half a step, (hi - lo) / 200
    assert np.max(np.abs(lo + cells * (hi - lo) / 100 - gv.psi_bar)) <= (hi - lo) / 200 + 1e-12
    assert L.occupancy(np.full((3, 3), 2.0))[0].max() == 0
