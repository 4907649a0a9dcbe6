"""Paper Section 3.3 reproduced: classical extremum seeking, eq. (6) with the parameters
eq. (7) on the plant eq. (17), steady-state map psi of eq. (18).

* a = 0.4: theta_hat stays at the local maximum of psi_bar_0.4 near -0.5 (Fig. 2, left);
* a = 0.7: theta_hat settles near the global maximizer of psi_bar_0.7, 0.779 (the paper
  says 0.8), not at psi's maximizer 1 (Fig. 2, right);
* a' = -eps^2 a, a(0) = 1: theta_hat approaches psi's global maximizer theta = 1 (Fig. 3).

The maximizers come from the closed form of eq. (15) (averaging.psi_bar_polynomial, which
is eq. (19) with its constant term corrected).  theta_hat oscillates at the dither
frequency (0.67 .. 0.88 for a = 0.7), so outcomes are means over whole dither periods.
"""
import numpy as np
import pytest
from numpy.polynomial import polynomial as P

from esdi_ros.core import averaging, fields, scenario, simulate as sim

from conftest import CONFIG

EQ18 = fields.Polynomial1D()


def psi_bar_critical_points(a):
    """Real critical points of psi_bar_a (closed form) with their second derivatives."""
    c = averaging.psi_bar_polynomial(EQ18.coefficients, a)
    r = P.polyroots(P.polyder(c))
    r = np.sort(r[np.abs(r.imag) < 1e-9].real)
    return r, P.polyval(r, P.polyder(c, 2)), c


def period_means(tr, sc, periods):
    """Means of theta_hat over each of the last ``periods`` whole dither periods (oldest first)."""
    n = int(round(sc.dither_period() / sc.h))
    th = tr.theta_hat
    return np.array([th[len(th) - (j + 1) * n:len(th) - j * n].mean() for j in range(periods)][::-1])


def test_psi_bar_04_keeps_a_local_maximum_near_minus_half_and_psi_bar_07_does_not():
    r, d2, c = psi_bar_critical_points(0.4)
    assert len(r) == 3 and d2[0] < 0 and d2[1] > 0 and d2[2] < 0      # max, min, max
    assert r[0] == pytest.approx(-0.4985, abs=1e-4)                    # "persists at -0.5"
    assert P.polyval(r[0], c) < P.polyval(r[2], c)                     # ... and is not global
    r7, d27, _ = psi_bar_critical_points(0.7)
    assert len(r7) == 1 and d27[0] < 0                                 # Assumption 3 holds
    assert r7[0] == pytest.approx(0.7791, abs=1e-4)                    # the paper rounds to 0.8


# Tolerance of the outcomes: 0.02.  With delta = 1 in eq. (7) the filters are not slow
# against the dither, so theta_hat keeps a large oscillation and its period mean sits a
# little off the averaged equilibrium: measured -0.4966 (a = 0.4, maximizer -0.4985) and
# 0.7854 (a = 0.7, maximizer 0.7791) from 12 periods on, constant to 1e-4; the averaged
# system eq. (16) itself reaches the maximizers (test below).  The alternatives that the
# tests exclude are far: psi_bar_0.4's separating minimum -0.034 and other maximum 0.933,
# and psi's maximizer 1, 0.22 from 0.779.
OUTCOME_TOL = 0.02
SETTLE_PERIODS = 20             # 12566 s (the means are settled after 12 periods)


def _run(name, periods):
    sc = scenario.load(CONFIG / name)
    return sc, sim.run_digital(sc, duration=periods * sc.dither_period())


def test_a04_theta_hat_stays_at_the_local_maximum_of_psi_bar():
    r, _, _ = psi_bar_critical_points(0.4)
    local_max, separating_min = r[0], r[1]
    sc, tr = _run('fig2_a04.yaml', SETTLE_PERIODS)
    assert sc.node('es_controller')['amplitude'] == 0.4 and tr.theta_hat[0] == -1.0
    means = period_means(tr, sc, 5)
    assert np.all(np.abs(means - local_max) < OUTCOME_TOL), (means, local_max)
    # stuck: theta_hat never crossed into the basin of the global maximum
    assert tr.theta_hat.max() < separating_min, tr.theta_hat.max()


def test_a07_theta_hat_settles_at_the_global_maximizer_of_psi_bar_not_of_psi():
    r7, _, _ = psi_bar_critical_points(0.7)
    sc, tr = _run('fig2_a07.yaml', SETTLE_PERIODS)
    means = period_means(tr, sc, 5)
    assert np.all(np.abs(means - r7[0]) < OUTCOME_TOL), (means, r7[0])
    assert np.all(np.abs(means - EQ18.global_maximizer()[0]) > 0.15)
    # the oscillation around it is large (delta = 1): 0.67 .. 0.88 in the last period
    last = tr.theta_hat[-int(round(sc.dither_period() / sc.h)):]
    assert 0.15 < last.max() - last.min() < 0.3


def test_shrinking_amplitude_approaches_the_global_maximizer_of_psi():
    # a(t) = exp(-eps^2 t) = 0.05 after 48 periods (30159 s); the mean of theta_hat over
    # the last period is then 0.9938 (0.9948 at 60000 s).  The approach slows down as the
    # gain k a^2 / 2 of eq. (16a) shrinks, so we ask for 1 within 0.01 -- while a constant
    # a = 0.7 stays 0.22 away -- and a monotone approach over the last 20 periods.
    sc, tr = _run('fig3_decay.yaml', 48)
    assert sc.node('es_controller')['amplitude_decay'] is True
    assert tr.a[-1] == pytest.approx(np.exp(-1e-4 * tr.t[-1]), rel=1e-9)   # a' = -eps^2 a
    means = period_means(tr, sc, 20)
    assert abs(means[-1] - 1.0) < 0.01, means[-1]
    assert np.all(np.diff(means) > 0), means


def test_averaged_system_eq16_converges_to_the_closed_form_maximizers():
    # eq. (16) (solve_ivp, rtol 1e-8) from theta(0) = -1 over 20000 s reaches the critical
    # point of its basin; its residual distance decays exponentially (~1e-9 here), so 1e-6.
    for name, expect in (('fig2_a04.yaml', psi_bar_critical_points(0.4)[0][0]),
                         ('fig2_a07.yaml', psi_bar_critical_points(0.7)[0][0])):
        av = sim.run_averaged(scenario.load(CONFIG / name))
        assert av.final['theta_hat'] == pytest.approx(expect, abs=1e-6)


def test_digital_loop_agrees_with_the_continuous_model_eq6():
    # h = 0.1 s (the scenarios' sample period): the zero-order hold is a first-order error;
    # measured max |theta_hat digital - theta_hat eq. (6)| over 6000 s (the whole transit of
    # a = 0.7 from -1 to 0.78) 0.0042 (0.011 at h = 0.25 s, 0.019 at 0.4 s); tolerance 0.01.
    # The plant state x (which follows theta / 4 [1, 1]) deviates by 0.001.
    sc = scenario.load(CONFIG / 'fig2_a07.yaml')
    d = sim.run_digital(sc, duration=6000.0)
    c = sim.run_continuous(sc, duration=6000.0)
    assert np.max(np.abs(d.theta_hat - c.theta_hat)) < 0.01
    assert np.max(np.abs(d.x - c.x)) < 0.01
