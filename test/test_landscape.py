"""The landscape of psi_bar (esdi_ros.core.landscape) against independent computations.

Reference values: the paper's Section 3.3 (eq. 18/19: a = 0.4 keeps a local maximum at
theta = -0.5, a = 0.7 leaves one maximum near 0.8) and Section 4.3 (eq. 36: a = 1/2
is trapped at a local maximum, a = 1 removes every other extremum).  Not in the paper:
the window of disk radii in which Assumption 4 holds for eq. (36), from the saddle-node
A_SN (:func:`saddle_node`) to the pitchfork at the origin A_C (:func:`origin_pitchforks`),
both computed here without the critical-point search.
"""
import functools

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy.optimize import brentq, fsolve, minimize_scalar
from scipy.special import j0, j1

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


def circle_mean_slope(a):
    """C'(a) for C(r) = exp(-r^2/25) (6 + 2 J0(3r)), the mean of psi (eq. 36) over the circle
    of radius r (the mean of cos(3 r cos t) over t is J0(3r))."""
    return -np.exp(-a * a / 25) * (6 * j1(3 * a) + (2 * a / 25) * (6 + 2 * j0(3 * a)))


def origin_curvature(a):
    """h with Hessian psi_bar_M(0) = h I for the disk of radius a (eq. 36 is symmetric under
    q1 <-> q2 and q_i -> -q_i): h = Laplacian / 2 = (1 / (2 pi a^2)) int_circle d_r psi ds
    (divergence theorem) = C'(a) / a."""
    return circle_mean_slope(a) / a


@functools.lru_cache
def origin_pitchforks():
    """The radii in (1, 3) where the origin turns from a maximum into a minimum of psi_bar
    and back: the zeros of C' (closed form, brentq to 1e-14)."""
    a = np.linspace(1.0, 3.0, 2001)
    v = circle_mean_slope(a)
    return tuple(brentq(circle_mean_slope, a[i], a[i + 1], xtol=1e-14)
                 for i in np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0])


@functools.lru_cache
def saddle_node():
    """(t, a) of the saddle-node on the diagonal in which the last saddle and minimum that
    psi_bar_a has besides the maximum annihilate, as the radius grows (at (t, t) and its
    mirror images): f'(t) = f''(t) = 0 for f(t) = psi_bar_a(t, t), from the area
    quadrature of eq. (31) alone (central differences, step h; no gradient, no Newton on
    grad psi_bar).  The solution moves like h^2 (h = 1e-3 -> 5e-4: by 2.7e-7 in a), so
    h = 5e-4 is within 1e-7 of the limit."""
    h = 5e-4

    def eqs(z):
        t, a = z
        v = averaging.psi_bar(EQ36, manifolds.disk(a), np.array([[t - h] * 2, [t] * 2, [t + h] * 2]))
        return [(v[2] - v[0]) / (2 * h), (v[2] - 2 * v[1] + v[0]) / h ** 2]
    t, a = fsolve(eqs, [1.53, 0.979], xtol=1e-12)
    return float(t), float(a)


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
    # the saddle-node computed without the critical-point search; slack 1e-4 for the grid
    # (the edges agree on 61, 121, 201 points to 6e-6), a twentieth of tol
    assert s.a_fail - 1e-4 < saddle_node()[1] <= s.a_hold + 1e-4
    assert len(s.windows) == 1 and s.windows[0].upper is None      # holds up to 1.05
    # independent bracket from the discrete maxima of the FFT values (241 points):
    # 5 local maxima at a = 0.97, one at a = 0.98
    assert 0.97 <= s.a_fail and s.a_hold <= 0.98 + 2e-3
    for a, expected in ((0.97, 5), (0.98, 1)):
        z = L.psi_bar_grid(EQ36, manifolds.disk(a), BOX, 241).psi_bar
        assert discrete_maxima(z) == expected


def test_eq36_origin_curvature_closed_form_and_its_zeros():
    # the closed form h = C'(a)/a against central differences (step 1e-4) of the
    # boundary-integral gradient (landscape.hessian_psi_bar): truncation ~ step^2 |4th derivative| / 6
    # ~ 1e-8 times the ripple's 3^4, rounding 1e-16 / 1e-4
    for a in (0.5, 1.0, 1.3, 1.7, 2.2):
        H = L.hessian_psi_bar(EQ36, manifolds.disk(a), np.zeros(2), 1e-4)
        assert np.allclose(H, origin_curvature(a) * np.eye(2), rtol=0, atol=1e-6)
    a_c, a_2 = origin_pitchforks()
    assert abs(a_c - 1.358695) < 1e-6 and abs(a_2 - 2.130249) < 1e-6
    # the ripple factor 2 J1(3a)/(3a) changes sign at 1.2772 < a_c: the origin stays a maximum
    # a little longer, while the envelope's curvature outweighs the inverted ripple's
    assert brentq(lambda a: j1(3 * a), 1.2, 1.3) < a_c


@pytest.mark.parametrize('n', [61, 121, 201])
def test_eq36_pitchfork_at_the_origin_is_resolved_on_every_grid(n):
    # 1.3e-3 above a_c the four new maxima are 0.11 m from the origin, inside the cells
    # around it (spacing 0.4 .. 0.12 m): found by the refined patches, not by the grid
    # (before the patches all three grids reported a single maximum and "holds")
    a_c = origin_pitchforks()[0]
    above = L.analyze(EQ36, manifolds.disk(1.36), BOX, n)
    assert above.counts() == {'maximum': 4, 'minimum': 1, 'saddle': 4, 'degenerate': 0}
    assert not above.holds
    origin = min(above.critical, key=lambda p: np.linalg.norm(p.q))
    assert np.linalg.norm(origin.q) < 1e-9 and origin.kind == 'minimum'
    # the Hessian found at the origin is the closed form's (h > 0: a minimum)
    assert np.allclose(origin.eigenvalues, origin_curvature(1.36), rtol=0, atol=1e-6)
    assert 1.36 - a_c < 1.5e-3 and L.analyze(EQ36, manifolds.disk(a_c - 2e-4), BOX, n).holds


@pytest.mark.parametrize('n', [61, 121])
def test_eq36_saddle_node_on_the_diagonals_is_resolved(n):
    t, a_sn = saddle_node()
    assert abs(a_sn - 0.979126) < 1e-6 and abs(t - 1.5256) < 1e-4
    # 3e-4 below, the pairs are ~0.05 m apart (inside one cell): still found
    below = L.analyze(EQ36, manifolds.disk(a_sn - 3e-4), BOX, n)
    assert below.counts() == {'maximum': 1, 'minimum': 4, 'saddle': 4, 'degenerate': 0}
    near = [p for p in below.critical if p.kind != 'maximum']
    # each pair straddles (t, t) on a diagonal, within 0.05 m
    assert all(abs(abs(p.q[0]) - t) < 0.05 and abs(abs(p.q[1]) - t) < 0.05 for p in near)
    assert not below.holds
    assert L.analyze(EQ36, manifolds.disk(a_sn + 3e-4), BOX, n).holds


def test_eq36_radius_1_6_has_four_maxima_and_a_minimum_at_the_source():
    res = L.analyze(EQ36, manifolds.disk(1.6), BOX, 61)
    assert res.counts() == {'maximum': 4, 'minimum': 1, 'saddle': 4, 'degenerate': 0}
    assert not res.holds
    # independent: on the diagonal grad psi_bar is along it (mirror symmetry), so the
    # maxima are the maxima of f(t) = psi_bar(t, t) (area quadrature, eq. 31; bounded Brent)
    def f(t):
        return -float(averaging.psi_bar(EQ36, manifolds.disk(1.6), np.array([t, t])))
    t_star = minimize_scalar(f, bounds=(0.3, 1.2), method='bounded', options={'xatol': 1e-10}).x
    assert abs(t_star - 0.675296) < 1e-6
    got = np.array(sorted(map(tuple, np.round([p.q for p in res.maxima], 6))))
    want = np.array(sorted((sx * t_star, sy * t_star) for sx in (-1, 1) for sy in (-1, 1)))
    # Newton converges to 1e-13, Brent's t* to ~1e-8 (a flat maximum); rounding 5e-7
    assert np.max(np.abs(got - want)) < 1e-6
    assert np.ptp([p.value for p in res.maxima]) < 1e-12
    # none at the source: the origin is a minimum (h > 0 from the closed form)
    origin = min(res.critical, key=lambda p: np.linalg.norm(p.q))
    assert np.linalg.norm(origin.q) < 1e-9 and origin.kind == 'minimum' and origin_curvature(1.6) > 0


def test_min_radius_finds_every_window_of_a_known_pattern():
    # holds on [0.3, 0.5] and [0.8, 0.9] and from 1.2 on; the scan 0.1, 0.2, ..., 1.5
    edges = (0.3, 0.5, 0.8, 0.9, 1.2)

    def holds(a):
        return 0.3 <= a <= 0.5 or 0.8 <= a <= 0.9 or a >= 1.2
    s = L.min_radius(holds, 0.1, 1.5, scan=15, tol=1e-4)
    assert len(s.windows) == 3
    brackets = [e for w in s.windows for e in (w.lower, w.upper) if e is not None]
    assert len(brackets) == len(edges)
    for (a, b), edge in zip(brackets, edges):
        assert a <= edge <= b and b - a <= 1e-4
    assert s.windows[-1].upper is None and s.windows[-1].last == 1.5
    assert (s.a_fail, s.a_hold) == s.windows[0].lower
    # a window that holds at the low end is open below; a_fail None as before
    s = L.min_radius(lambda a: a < 0.55, 0.1, 1.5, scan=15, tol=1e-4)
    assert s.windows[0].lower is None and s.a_fail is None and s.a_hold == 0.1
    assert s.windows[0].upper[0] <= 0.55 <= s.windows[0].upper[1]
    # a window narrower than the scan spacing between two failing scan points is not seen
    # (documented: the scan must be finer than the pattern)
    s = L.min_radius(lambda a: 0.52 <= a <= 0.58, 0.1, 1.5, scan=15, tol=1e-4)
    assert s.windows == [] and s.a_fail is None and s.a_hold is None
    assert s.as_dict()['windows'] == []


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


def test_1d_assumption_3_holds_in_one_window_open_above():
    """Section 3: why the 1-D search finds one window.  The discriminant Delta(b), b = a^2,
    of the cubic psi_bar_a' (eq. 19) is a cubic in b with one real root b_c = a_c^2 and
    a negative leading coefficient: Delta < 0 (one real root of psi_bar_a', Assumption 3)
    for every a > a_c, so no later failure exists."""
    a_c = L.cubic_threshold(EQ18.coefficients)

    def cubic(a):                # psi_bar_a' written out, as in the test above
        return np.array([0.4 * a**2, 2.4 - 3 * a**2, 1.6, -4.0])
    # Delta(b) has degree <= 3 in b (cubic_discriminant is of degree 4 in the coefficients,
    # which are of degree <= 1 in b, and the b^4 terms cancel): 7 samples fit it exactly
    bs = np.linspace(0.0, 3.0, 7)
    coef = P.polyfit(bs, [L.cubic_discriminant(cubic(np.sqrt(b))) for b in bs], 6)
    assert np.all(np.abs(coef[4:]) < 1e-8 * np.abs(coef).max()) and coef[3] < 0
    roots = P.polyroots(coef[:4])
    real = roots[np.abs(roots.imag) < 1e-9].real
    assert real.size == 1 and abs(real[0] - a_c**2) < 1e-9
    s = L.min_radius(lambda a: L.analyze_1d(EQ18, a).holds, 0.05, 3.0, scan=12, tol=1e-4)
    assert len(s.windows) == 1 and s.windows[0].upper is None
    lo, hi = s.windows[0].lower
    assert lo < a_c <= hi and hi - lo <= 1e-4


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
    with pytest.raises(ParameterError, match='0 < low < high') as err:
        L.min_radius(lambda a: True, 1.0, 0.5)
    assert err.value.argument == 'radius_range'
    for kwargs, arg in (({'scan': 1}, 'scan'), ({'tol': 0.0}, 'tol'), ({'scan': 2.5}, 'scan')):
        with pytest.raises(ParameterError, match=rf'^{arg} = ') as err:
            L.min_radius(lambda a: True, 0.5, 1.0, **kwargs)
        assert err.value.argument == arg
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
