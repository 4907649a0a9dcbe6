"""Paper Section 4.3 reproduced: source seeking on eq. (36) with the disk dither of
Example 1, m = kappa = c = omega_H = 1, eps = 0.1, q(0) = (-9, 7), eta(0) = 0.

* a = 1/2: the mass is trapped at a local maximum of psi_bar_1/2 that is not global;
* a = 1: it ends in a circular orbit around the origin, of radius a / sqrt(1 + eps^2 kappa^2 / m^2);
* the initial drift in the direction a [1, -10] (eq. 37);
* the averaged system eq. (33) tracks the transformed full system (eq. 26) within O(eps);
* the digital loop at the default sample period agrees with the continuous model eq. (25);
* the ellipse and star examples reach the origin; a star without central symmetry ends
  at the maximizer of its own psi_bar_M.
"""
import numpy as np
import pytest
from scipy.optimize import minimize

from esdi_ros.core import averaging, dynamics, scenario, simulate as sim

from conftest import CONFIG

EPS, KAPPA, MASS = 0.1, 1.0, 1.0


@pytest.fixture(scope='module')
def runs():
    """Digital (200 s, the scenarios' duration) and continuous (100 s: the orbit is settled
    after 40 s) runs of both Fig. 4 scenarios.  Continuous: DOP853 at rtol 1e-9."""
    out = {}
    for a, name in ((1.0, 'fig4_disk_a1.yaml'), (0.5, 'fig4_disk_a05.yaml')):
        sc = scenario.load(CONFIG / name)
        out[a] = {'sc': sc, 'digital': sim.run_digital(sc),
                  'digital100': sim.run_digital(sc, duration=100.0),
                  'continuous': sim.run_continuous(sc, duration=100.0, method='DOP853', rtol=1e-9,
                                                   atol=1e-11)}
    return out


def _local_max_of_psi_bar(sc, start):
    f, m = sc.field(), sc.manifold()
    res = minimize(lambda q: -averaging.psi_bar(f, m, q), start,
                   jac=lambda q: -averaging.grad_psi_bar(f, m, q), method='BFGS', options={'gtol': 1e-11})
    return res.x


def _hessian_psi_bar(sc, q, s=1e-4):
    f, m = sc.field(), sc.manifold()
    cols = [(averaging.grad_psi_bar(f, m, q + e) - averaging.grad_psi_bar(f, m, q - e)) / (2 * s)
            for e in np.eye(2) * s]
    return np.stack(cols, axis=-1)


def test_a_half_is_trapped_at_a_non_global_local_maximum_of_psi_bar(runs):
    # The final orbit centre is within 0.01 m of a local maximizer of psi_bar_1/2 found by
    # BFGS from the centre (measured 6.7e-4 m: the averaged system's equilibrium is where
    # the full system's orbit centre sits up to O(eps) corrections, here much smaller than
    # eps; the neighbouring maxima of psi_bar_1/2 are 2 pi / 3 = 2.1 m apart).  There the
    # gradient (boundary integral, eqs. 28-30) vanishes to BFGS's 1e-11, the Hessian is
    # negative definite (eigenvalues -4.9, -4.7; we ask < -1) and psi_bar_1/2 is 2.06 below
    # its value at the origin (non-global; we ask > 1).
    sc, tr = runs[0.5]['sc'], runs[0.5]['digital']
    centre = tr.orbit().centre
    q_star = _local_max_of_psi_bar(sc, centre)
    assert np.linalg.norm(q_star - centre) < 0.01
    assert np.linalg.norm(averaging.grad_psi_bar(sc.field(), sc.manifold(), q_star)) < 1e-8
    hess = _hessian_psi_bar(sc, q_star)
    assert np.all(np.linalg.eigvalsh(0.5 * (hess + hess.T)) < -1.0)
    f, m = sc.field(), sc.manifold()
    assert averaging.psi_bar(f, m, q_star) < averaging.psi_bar(f, m, np.zeros(2)) - 1.0
    assert np.linalg.norm(centre) > 2.0                      # far from the source


def test_a_one_ends_in_a_circular_orbit_around_the_origin(runs):
    # Radius: near the maximizer the measurement term is small and q follows the forced
    # response of m q'' + kappa q' = m d^2/dt^2 u(t/eps) to u = a e^{i t/eps}:
    # q = a e^{i t/eps} / (1 - i eps kappa / m), of radius a / sqrt(1 + eps^2 kappa^2/m^2)
    # = 0.995037 for a = 1 (0.497519 for a = 1/2).  The continuous model matches to 2e-7
    # (tolerance 1e-5 relative).  The digital loop's sampled orbit is smaller by the hold's
    # attenuation ~ (h/eps)^2 / 12 = 2.1e-4 (measured 2.08e-4; tolerance 5e-4 relative).
    for a in (1.0, 0.5):
        expect = a / np.sqrt(1 + (EPS * KAPPA / MASS) ** 2)
        assert runs[a]['continuous'].orbit().radius == pytest.approx(expect, rel=1e-5)
        assert runs[a]['digital'].orbit().radius == pytest.approx(expect, rel=5e-4)
    # Centre: within 0.005 m of the origin (measured 2.9e-4 m for both models: the leakage
    # of the orbit into the window mean, <= r h / (2 n P) = 4e-4 m, test_simulate.py)
    o = runs[1.0]['digital'].orbit()
    assert o.distance < 0.005
    # circular: the distance to the centre over the last 10 periods varies by < 1 %
    # (measured 0.2 %)
    q = runs[1.0]['digital'].q[-1257:]
    r = np.linalg.norm(q - o.centre, axis=1)
    assert r.max() - r.min() < 0.01 * o.radius


@pytest.mark.parametrize('a', [1.0, 0.5])
def test_eq37_initial_velocity_of_the_transformed_system(runs, a):
    # eq. (37): q~'(0) = q'(0) - u'(0)/eps + (kappa/m) u(0) = a [1, -10] for q'(0) = 0
    sc = runs[a]['sc']
    law = sc.force_law()
    q0, v0 = np.array([-9.0, 7.0]), np.zeros(2)
    qt0, vt0 = dynamics.transformed(law, MASS, KAPPA, 0.0, q0, v0)
    np.testing.assert_allclose(vt0, a * np.array([1.0, -10.0]), rtol=1e-15, atol=1e-15)
    # eq. (26) at t = 0: q~(0) = q(0) - u(0) + eps kappa/m U(0) = (-9 - a, 7 - 0.1 a)
    np.testing.assert_allclose(qt0, [-9.0 - a, 7.0 - EPS * a], rtol=1e-15)


@pytest.mark.parametrize('a', [1.0, 0.5])
def test_initial_drift_along_a_1_minus_10(runs, a):
    # Over the first T = 5 s the transformed position q~ (eq. 26 of the digital run) moves
    # by the damped drift of its initial velocity, (m/kappa)(1 - e^{-kappa T/m}) a [1, -10]
    # (9.98 m for a = 1), plus the response to the averaged force c grad psi_bar_M, bounded
    # by (T - 1 + e^{-T}) max |c grad psi_bar_M(q~(s))| / m over the window (m = kappa = 1;
    # 0.76 m for a = 1, 1.12 m for a = 1/2, computed below from the trajectory), plus the
    # O(eps) ripple of q~ about the averaged solution (<= 0.07 m measured; we allow 0.15 m).
    # Measured deviations from the drift: 0.62 m and 0.69 m, i.e. 3.6 and 6.9 degrees.
    sc, tr = runs[a]['sc'], runs[a]['digital']
    law = sc.force_law()
    T = 5.0
    k = int(round(T / sc.h))
    qt, vt = dynamics.transformed(law, MASS, KAPPA, tr.t[:k + 1], tr.q[:k + 1], tr.v[:k + 1])
    drift = (MASS / KAPPA) * (1 - np.exp(-KAPPA * T / MASS)) * a * np.array([1.0, -10.0])
    grad = averaging.grad_psi_bar(sc.field(), sc.manifold(), qt)
    bound = (T - 1 + np.exp(-T)) * np.max(np.linalg.norm(grad, axis=1)) * sc.node('controller')['c'] / MASS
    bound += 0.15
    disp = qt[k] - qt[0]
    assert np.linalg.norm(disp - drift) <= bound
    cosine = disp @ drift / (np.linalg.norm(disp) * np.linalg.norm(drift))
    assert np.degrees(np.arccos(cosine)) <= np.degrees(np.arcsin(bound / np.linalg.norm(drift)))
    if a == 1.0:
        assert np.degrees(np.arccos(cosine)) < 6.0       # the paper's picture: along [1, -10]


def test_averaged_system_tracks_the_transformed_full_system_within_order_eps():
    # max over 20 s of |q~(t) - q_bar(t)|, q~ from eq. (25) (solve_ivp RK45, rtol 1e-7:
    # 5e-8 from DOP853 at 1e-8) through eq. (26), q_bar from eq. (33) started at the
    # transformed initial state: measured 0.0474 (eps = 0.05) and 0.0251 (eps = 0.025),
    # i.e. ~1.0 eps.  We ask <= 1.5 eps and a ratio 0.35 .. 0.7 (first order in eps).
    # (At the paper's eps = 0.1 the transit is not yet asymptotic -- 0.44 m at 20 s -- but
    # both end at the same orbit: see the next test.)
    devs = {}
    for eps in (0.05, 0.025):
        rate = 2.0 / eps * 5            # h = eps / 10 (only the sampling of the output)
        sc = scenario.load(CONFIG / 'fig4_disk_a1.yaml', [f'controller.epsilon={eps}'] + [
            f'{n}.sample_rate={rate}' for n in ('plant', 'controller', 'highpass')])
        c = sim.run_continuous(sc, duration=20.0, method='RK45', rtol=1e-7, atol=1e-9)
        qt, _ = dynamics.transformed(sc.force_law(), MASS, KAPPA, c.t, c.q, c.v)
        av = sim.run_averaged(sc, duration=20.0)
        devs[eps] = float(np.max(np.linalg.norm(qt - av.q, axis=1)))
        assert devs[eps] <= 1.5 * eps, devs
    assert 0.35 <= devs[0.025] / devs[0.05] <= 0.7, devs


@pytest.mark.parametrize('a', [1.0, 0.5])
def test_averaged_system_ends_where_the_full_system_orbits(runs, a):
    # eq. (33) from the transformed initial state over 200 s ends at the maximizer the
    # orbit centre found: 0.010 m (a = 1) and 0.0044 m (a = 1/2) apart; we ask < 0.02 m,
    # a fifth of eps (the O(eps) bound of the averaging theorem).
    av = sim.run_averaged(runs[a]['sc'])
    assert np.linalg.norm(av.final['q'] - runs[a]['digital'].orbit().centre) < 0.02


@pytest.mark.parametrize('a', [1.0, 0.5])
def test_digital_loop_at_the_default_sample_period_agrees_with_eq25(runs, a):
    # h = 5 ms.  Along the transit the deviation is first order in h (0.15 m at most for
    # a = 1, test_digital.py), but both models settle on the same attracting orbit: the
    # final orbit centres agree to 1e-7 m (a = 1) and 2e-5 m (a = 1/2) measured.  Tolerance
    # 1e-3 m, 1/1000 of the dither radius; the other local maxima are >= 2 m away.
    d, c = runs[a]['digital100'].orbit(), runs[a]['continuous'].orbit()
    assert np.linalg.norm(d.centre - c.centre) < 1e-3
    assert d.radius == pytest.approx(c.radius, rel=5e-4)       # the hold's (h/eps)^2/12


@pytest.mark.parametrize('name', ['ellipse_example.yaml', 'star_example.yaml'])
def test_ellipse_and_star_examples_reach_the_origin(name):
    # both regions are centrally symmetric (M = -M) and psi is even, so psi_bar_M peaks at
    # the origin; measured final centres 2.5e-4 m and 3.0e-4 m from it, tolerance 0.005 m
    o = sim.run_digital(scenario.load(CONFIG / name)).orbit()
    assert o.distance < 0.005


def test_a_star_without_central_symmetry_orbits_the_maximizer_of_its_psi_bar():
    # r = 1 + 0.15 cos 3 phi: psi_bar_M peaks at (0.112, 0), not at the origin; the orbit
    # centre after 200 s is (0.108, -0.015): 0.015 m from that maximizer (O(eps) = 0.1;
    # tolerance 0.05 m) and 0.11 m from the origin.
    sc = scenario.load(CONFIG / 'star_example.yaml', ['controller.manifold.fourier_cos=[0.0,0.0,0.15]'])
    centre = sim.run_digital(sc).orbit().centre
    q_star = _local_max_of_psi_bar(sc, np.zeros(2))
    assert np.linalg.norm(q_star - [0.112, 0.0]) < 1e-3
    assert np.linalg.norm(centre - q_star) < 0.05
    assert np.linalg.norm(centre) > 0.08
