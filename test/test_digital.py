"""The digital loop's step functions (esdi_ros.core.digital) are exact for held inputs, and
the digital loop converges to the continuous-time model eq. (25) at first order in h."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from esdi_ros.core import digital, kernels, manifolds, scenario, simulate as sim
from esdi_ros.core.errors import ParameterError

from conftest import CONFIG

# solve_ivp references: DOP853 at rtol 1e-13, atol 1e-15 is accurate to ~1e-13 relative
# on these linear problems with smooth solutions; the exact steps must agree to 1e-11
# relative (two orders of margin over the reference, far below any discretization error:
# a first-order scheme would miss by ~h^2 = 1e-2 .. 1e-6).
RTOL, ATOL = 1e-13, 1e-15


def _ivp(rhs, x0, h):
    sol = solve_ivp(rhs, (0.0, h), np.asarray(x0, float), method='DOP853', rtol=RTOL, atol=ATOL)
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize('mass,damping', [(1.0, 1.0), (2.5, 0.3), (0.2, 4.0)])
@pytest.mark.parametrize('h', [1e-5, 0.005, 0.1, 2.0])
def test_plant_step_is_exact_for_a_held_force(mass, damping, h):
    # eq. (20) m q'' = -kappa q' + f with f constant over [0, h]; h = 1e-5 with kappa/m <= 20
    # exercises the series branch of phi2 (rate h < 1e-4)
    q0, v0, f = np.array([-9.0, 7.0]), np.array([0.3, -1.2]), np.array([12.0, -40.0])
    step = digital.PlantStep(mass, damping, h)
    q1, v1 = step(q0, v0, f)
    ref = _ivp(lambda t, x: np.r_[x[2:], (f - damping * x[2:]) / mass], np.r_[q0, v0], h)
    np.testing.assert_allclose(q1, ref[:2], rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(v1, ref[2:], rtol=1e-11, atol=1e-13)


def test_hold_coefficients_are_continuous_at_the_series_switch():
    # phi2 = (h - phi1)/rate for rate h >= 1e-4, a 3-term series below: the series error is
    # (rate h)^3 h^2 / 120 ~ 1e-14 h^2 at the switch, so both sides agree to 1e-11 relative
    h = 0.01
    lo, hi = digital.Hold(0.99999e-4 / h, h), digital.Hold(1.00001e-4 / h, h)
    assert lo.phi2 == pytest.approx(hi.phi2, rel=1e-9)
    assert digital.Hold(0.0, h).phi1 == h and digital.Hold(0.0, h).phi2 == pytest.approx(h * h / 2)


@pytest.mark.parametrize('omega_h,h', [(1.0, 0.005), (0.01, 0.1), (3.0, 1.0)])
def test_highpass_step_is_exact_for_a_held_input(omega_h, h):
    # eq. (22) eta' = -omega_h eta + omega_h y, y held
    eta0, y = 0.7, 8.0
    decay = digital.highpass_decay(omega_h, h)
    ref = _ivp(lambda t, x: -omega_h * x + omega_h * y, [eta0], h)[0]
    assert kernels.highpass_step(eta0, y, decay) == pytest.approx(ref, rel=1e-12)
    assert decay == pytest.approx(np.exp(-omega_h * h), rel=1e-15)


@pytest.mark.parametrize('decay_rate', [0.0, 1e-4])
@pytest.mark.parametrize('h', [0.1, 5.0])
def test_es_controller_step_is_exact_for_a_held_input(decay_rate, h):
    # eqs. (6b, 6c) with w = (y - eta) a sin(eps t_k) held over the step, and a' = -decay a
    eps, omega_l, k = 0.01, 0.01, 0.01
    t, th, xi, a, y_hp = 37.0, -1.0, 0.05, 0.7, -0.4
    ctrl = digital.EsControllerStep(eps, omega_l, k, h, decay_rate)
    w = y_hp * a * np.sin(eps * t)

    def rhs(s, x):
        return np.array([k * x[1], -omega_l * x[1] + omega_l * w, -decay_rate * x[2]])
    ref = _ivp(rhs, [th, xi, a], h)
    np.testing.assert_allclose(ctrl(t, th, xi, a, y_hp), ref, rtol=1e-11, atol=1e-14)
    assert ctrl.theta(t, th, a) == pytest.approx(th + a * np.sin(eps * t), rel=1e-15)


@pytest.mark.parametrize('h', [0.01, 0.1, 0.5, 3.0])
def test_siso_step_is_exact_for_a_held_set_point(h):
    # eq. (17) with u = -x1 - 4 x2 + theta: x' = [[-1, 1], [-1, -3]] x + [0, 1] theta
    x0, theta = np.array([0.3, -0.2]), 1.4
    step = digital.SisoStep(h)
    ref = _ivp(lambda t, x: digital.SISO_A @ x + digital.SISO_B * theta, x0, h)
    np.testing.assert_allclose(step(x0, theta), ref, rtol=1e-11, atol=1e-14)
    # the equilibrium l(theta) = theta/4 [1, 1] (Section 3.3) is a fixed point and maps to
    # the output argument x1 + 3 x2 = theta, so y = psi(theta) there (eq. 10)
    ell = theta / 4 * np.ones(2)
    np.testing.assert_allclose(step(ell, theta), ell, rtol=1e-14)
    assert digital.siso_output_argument(ell) == pytest.approx(theta, rel=1e-15)
    # double eigenvalue -2 (the plant time constant that the Section 3.3 sample period resolves)
    np.testing.assert_allclose(np.linalg.eigvals(digital.SISO_A), [-2.0, -2.0], atol=1e-7)


def test_force_law_without_hold_is_eq34_for_the_disk():
    # Example 1: f = a (-m / eps^2 + 2 c / a^2 (y - eta)) [cos(t/eps), sin(t/eps)]
    a, eps, c, m = 0.5, 0.1, 1.3, 2.0
    law = digital.ForceLaw(manifolds.disk(a), eps, c, m)
    t = np.linspace(0, 3, 17)
    y_hp = np.linspace(-1, 2, 17)
    expect = (a * (-m / eps**2 + 2 * c / a**2 * y_hp))[:, None] * np.c_[np.cos(t / eps), np.sin(t / eps)]
    np.testing.assert_allclose(law.force(t, y_hp), expect, rtol=1e-13, atol=1e-11)
    assert law.gain == pytest.approx(c * 2 * np.pi / (np.pi * a * a))


@pytest.mark.parametrize('kind', ['disk', 'star'])
def test_force_law_hold_terms_are_the_means_over_the_hold(kind):
    # with hold = h the two known dither terms are their exact means over [t, t + h):
    # compare with a 64-node Gauss-Legendre mean of eq. (21)'s terms (exact to rounding
    # for these trigonometric polynomials, whose phase advances <= 5 h / eps = 0.25 rad)
    m = manifolds.disk(1.0) if kind == 'disk' else manifolds.star(1.0, [0.0, 0.0, 0.0, 0.2])
    eps, h, mu = 0.1, 0.005, 1.3
    held = digital.ForceLaw(m, eps, 1.0, mu, phase=0.2, hold=h)
    point = digital.ForceLaw(m, eps, 1.0, mu, phase=0.2)
    x, w = np.polynomial.legendre.leggauss(64)
    for t in (0.0, 0.37, 5.001):
        s = t + h * (x + 1) / 2
        terms = point.terms_at(s)
        ff_mean, nrm_mean = (w @ terms[:, :2]) / 2, (w @ terms[:, 2:]) / 2
        hterms = held.terms(t)
        np.testing.assert_allclose(hterms[:2], ff_mean, rtol=1e-11, atol=1e-10)
        np.testing.assert_allclose(hterms[2:], nrm_mean, rtol=1e-11, atol=1e-13)
        # combine() is force()'s second half
        assert held.force(t, 0.3) == held.combine(hterms, 0.3)


@pytest.mark.parametrize('make,match', [
    (lambda: digital.PlantStep(0.0, 1.0, 0.01), 'plant: mass must be > 0'),
    (lambda: digital.PlantStep(1.0, -1.0, 0.01), 'plant: damping must be > 0'),
    (lambda: digital.PlantStep(1.0, 1.0, 0.0), 'sample period must be > 0 s'),
    (lambda: digital.highpass_decay(0.0, 0.01), 'highpass: omega_h must be > 0'),
    (lambda: digital.ForceLaw(manifolds.disk(1.0), 0.0, 1.0, 1.0), 'controller: epsilon must be > 0'),
    (lambda: digital.ForceLaw(manifolds.disk(1.0), 0.1, 1.0, 1.0, hold=-1.0), 'hold must be >= 0'),
    (lambda: digital.EsControllerStep(0.01, 0.0, 0.01, 0.1), 'es_controller: omega_l must be > 0'),
    (lambda: digital.SisoStep(float('nan')), 'sample period must be > 0 s'),
])
def test_bad_step_parameters(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


# --- convergence of the digital loop to eq. (25) ---------------------------------------

def _with_rate(sc, rate):
    return sc.with_overrides([f'{n}.sample_rate={rate}' for n in ('plant', 'controller', 'highpass')])


@pytest.fixture(scope='module')
def fig4_reference():
    """eq. (25) for Fig. 4, a = 1, over 40 s by DOP853 at rtol 1e-11 (differs from rtol
    1e-10 by 1.5e-8 m: negligible against the digital deviations >= 0.03 m below),
    sampled every 10 ms."""
    sc = _with_rate(scenario.load(CONFIG / 'fig4_disk_a1.yaml'), 100.0)
    return sc, sim.run_continuous(sc, duration=40.0, method='DOP853', rtol=1e-11, atol=1e-13)


RATES = (200, 400, 800)           # Hz: h = 5, 2.5, 1.25 ms


def _deviations(sc, ref, hold):
    out = []
    for rate in RATES:
        s = _with_rate(sc, float(rate)).with_overrides([f'controller.hold_average={hold}'])
        d = sim.run_digital(s, duration=40.0)
        out.append(float(np.max(np.abs(d.q[::rate // 100] - ref.q))))
    return np.array(out)


def test_digital_loop_converges_to_eq25_at_first_order(fig4_reference):
    # Max deviation of q over 40 s (the whole transit from (-9, 7) to the origin) between
    # the digital loop and eq. (25), at h = 5, 2.5, 1.25 ms.  The zero-order hold makes the
    # loop a first-order method: measured 0.147, 0.068, 0.033 m with the averaged hold
    # (~27 h) and 1.62, 0.85, 0.45 m with point samples (~340 h).  The fitted log-log slope
    # must be 1 within 0.2 for both, and the averaged hold at least 5x better at each h
    # (measured 11-14x).
    sc, ref = fig4_reference
    held = _deviations(sc, ref, 'true')
    point = _deviations(sc, ref, 'false')
    log_h = np.log(1.0 / np.array(RATES))
    for dev in (held, point):
        slope = np.polyfit(log_h, np.log(dev), 1)[0]
        assert 0.8 <= slope <= 1.2, (dev, slope)
    assert np.all(point >= 5 * held), (point, held)
