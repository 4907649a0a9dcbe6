"""The offline simulator's reports and its loops (esdi_ros.core.simulate).

* the compiled loop kernels compute what the same kernels compute interpreted, one call
  per sample as the nodes make them (``per_node=True``), bit for bit;
* orbit_summary on a synthetic circle whose centre and radius are known;
* a batch run equals the single runs it batches, over initial positions and over scales.
"""
import numpy as np
import pytest

from esdi_ros.core import scenario, simulate as sim
from esdi_ros.core.errors import ParameterError

from conftest import CONFIG

def _close(fast, ref, name):
    """Bit for bit: the compiled and the interpreted kernels do the same IEEE operations in
    the same order with the same C library's cos/sin/exp (esdi_ros.core.kernels)."""
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(ref), err_msg=f'{name}: compiled and interpreted differ')


SOURCE_SEEKING_CASES = {
    'fig4_a1 (hold average)': ('fig4_disk_a1.yaml', []),
    'fig4_a05 point sample + noise': ('fig4_disk_a05.yaml', ['controller.hold_average=false',
                                                              'sensor.noise_std=0.05',
                                                              'sensor.noise_seed=7']),
    'ellipse': ('ellipse_example.yaml', []),
    'star': ('star_example.yaml', []),
    'mu != m (eq. 23)': ('fig4_disk_a1.yaml', ['controller.mu=1.7', 'controller.phase=0.3']),
}


@pytest.mark.parametrize('case', SOURCE_SEEKING_CASES)
def test_compiled_source_seeking_loop_equals_the_interpreted_one(case):
    name, sets = SOURCE_SEEKING_CASES[case]
    sc = scenario.load(CONFIG / name, sets)
    fast = sim.run_digital(sc, duration=15.0)
    ref = sim.run_digital(sc, duration=15.0, per_node=True)
    assert set(fast.data) == set(ref.data)
    np.testing.assert_array_equal(fast.t, ref.t)
    for key in ref.data:
        assert fast.data[key].shape == ref.data[key].shape, key
        _close(fast.data[key], ref.data[key], key)
    for key in ('q', 'v', 'eta'):
        _close(fast.final[key], ref.final[key], 'final ' + key)


@pytest.mark.parametrize('name', ['fig2_a07.yaml', 'fig3_decay.yaml'])
def test_compiled_classical_loop_equals_the_interpreted_one(name):
    sc = scenario.load(CONFIG / name)
    fast = sim.run_digital(sc, duration=2000.0)       # 20000 samples, 3 dither periods
    ref = sim.run_digital(sc, duration=2000.0, per_node=True)
    assert set(fast.data) == set(ref.data)
    for key in ref.data:
        _close(fast.data[key], ref.data[key], key)
    for key in ('theta_hat', 'xi', 'a', 'eta', 'x'):
        _close(fast.final[key], ref.final[key], 'final ' + key)


# --- orbit_summary -------------------------------------------------------------------

def _circle(centre, radius, period, h, duration):
    t = np.arange(int(round(duration / h))) * h
    w = 2 * np.pi / period
    return t, np.asarray(centre) + radius * np.c_[np.cos(w * t + 0.4), np.sin(w * t + 0.4)]


def test_orbit_summary_of_a_circle_whose_period_is_a_whole_number_of_samples():
    # 100 samples per period: the window holds exactly 10 periods, so the sample means of
    # cos and sin vanish to rounding (1e-15) and the summary is exact to ~1e-12.
    t, q = _circle((0.3, -0.2), 0.8, 1.0, 0.01, 30.0)
    o = sim.orbit_summary(t, q, 0.01, 1.0, np.zeros(2), periods=10)
    np.testing.assert_allclose(o.centre, [0.3, -0.2], atol=1e-12)
    assert o.radius == pytest.approx(0.8, abs=1e-12)
    assert o.distance == pytest.approx(np.hypot(0.3, 0.2), abs=1e-12)
    assert o.periods == 10
    assert o.window == (pytest.approx(20.0), pytest.approx(29.99))


def test_orbit_summary_of_a_circle_with_a_fractional_number_of_samples_per_period():
    # Fig. 4 timing: P = 2 pi eps = 0.628 s, h = 5 ms (125.66 samples per period).  The
    # window of round(n P / h) samples misses a whole number of periods by <= h/2, so the
    # circle leaks into the mean by at most ~r h / (2 n P) (orbit_window docstring); we allow
    # r h / (n P) = 8e-4 m.  Observed here: 2.9e-4 m for the centre, 4e-8 m for the radius.
    period, h, r, n = 2 * np.pi * 0.1, 0.005, 1.0, 10
    t, q = _circle((-1.9, 1.9), r, period, h, 50.0)
    o = sim.orbit_summary(t, q, h, period, np.zeros(2), periods=n)
    bound = r * h / (n * period)
    assert np.linalg.norm(o.centre - [-1.9, 1.9]) <= bound
    assert abs(o.radius - r) <= bound
    assert o.periods == n


def test_orbit_summary_uses_the_whole_periods_that_fit_and_refuses_less_than_one():
    t, q = _circle((0.0, 0.0), 1.0, 1.0, 0.01, 3.5)
    o = sim.orbit_summary(t, q, 0.01, 1.0, np.zeros(2), periods=10)
    assert o.periods == 3
    assert o.window[0] == pytest.approx(0.5)
    with pytest.raises(ParameterError, match='shorter than one dither period'):
        sim.orbit_summary(t[:50], q[:50], 0.01, 1.0, np.zeros(2))


def test_trajectory_orbit_is_orbit_summary_of_its_positions():
    sc = scenario.load(CONFIG / 'fig4_disk_a1.yaml')
    tr = sim.run_digital(sc, duration=10.0)
    o = tr.orbit(periods=5)
    ref = sim.orbit_summary(tr.t, tr.q, sc.h, 2 * np.pi * 0.1, np.zeros(2), periods=5)
    np.testing.assert_array_equal(o.centre, ref.centre)
    assert o.radius == ref.radius and o.periods == 5


# --- batch ---------------------------------------------------------------------------

# The batch keeps running sums of q and |q|^2 over the window instead of the samples, so
# its radius sqrt(E|q|^2 - |centre|^2) differs from the RMS of the single run by rounding
# amplified by the cancellation (|q|^2 ~ 10 m^2): ~1e-14 m observed, 1e-11 m allowed.
BATCH_TOL = 1e-11


def test_batch_over_initial_positions_equals_single_runs():
    sc = scenario.load(CONFIG / 'fig4_disk_a05.yaml')
    q0 = np.array([[-9.0, 7.0], [3.0, 2.0], [0.5, -4.0]])
    res = sim.run_batch(sc, initial_positions=q0, duration=20.0)
    assert res.steps == 4000 and res.centre.shape == (3, 2)
    for i, p in enumerate(q0):
        tr = sim.run_digital(sc.with_values('plant', initial_position=tuple(p)), duration=20.0,
                             per_node=True)
        o = tr.orbit()
        np.testing.assert_allclose(res.centre[i], o.centre, atol=BATCH_TOL)
        assert res.radius[i] == pytest.approx(o.radius, abs=BATCH_TOL)
        assert res.distance[i] == pytest.approx(o.distance, abs=BATCH_TOL)
        # the same kernels in the same order: the batch's final positions are the single
        # runs' bit for bit
        np.testing.assert_array_equal(res.final_q[i], tr.final['q'])
    assert list(res.converged(0.5)) == list(res.distance <= 0.5)


@pytest.mark.parametrize('threads', [1, 2, 3])
def test_batch_result_does_not_depend_on_its_chunks(threads):
    # 7 trajectories in 1, 2 or 3 chunks (threads), 2.5 slices of BATCH_SLICE samples, the
    # orbit window starting inside a TERMS_BLOCK: every array equal to the 1-chunk run
    sc = scenario.load(CONFIG / 'fig4_disk_a05.yaml')
    q0 = np.random.default_rng(3).uniform(-8, 8, (7, 2))
    duration = 2.5 * sim.BATCH_SLICE * sc.h
    one = sim.run_batch(sc, initial_positions=q0, duration=duration, threads=1)
    res = sim.run_batch(sc, initial_positions=q0, duration=duration, threads=threads)
    for name in ('centre', 'radius', 'distance', 'final_q'):
        np.testing.assert_array_equal(getattr(res, name), getattr(one, name))
    assert res.compute_s > 0 and res.trajectory_steps_per_s == 7 * res.steps / res.compute_s


def test_batch_over_scales_equals_single_runs_with_scaled_disks():
    # scale s multiplies the dither curve: for the disk of radius a it is the disk of radius s a
    sc = scenario.load(CONFIG / 'fig4_disk_a05.yaml')
    scales = [0.8, 1.0, 2.0]
    res = sim.run_batch(sc, scales=scales, duration=20.0)
    np.testing.assert_array_equal(res.scale, scales)
    for i, s in enumerate(scales):
        tr = sim.run_digital(sc.with_overrides([f'controller.manifold.radius={0.5 * s}']), duration=20.0)
        np.testing.assert_allclose(res.centre[i], tr.orbit().centre, atol=BATCH_TOL)
        assert res.radius[i] == pytest.approx(tr.orbit().radius, abs=BATCH_TOL)
        np.testing.assert_allclose(res.final_q[i], tr.final['q'], atol=BATCH_TOL)


def test_batch_rejects_bad_input():
    sc = scenario.load(CONFIG / 'fig4_disk_a1.yaml')
    with pytest.raises(ParameterError, match='scales: expected finite numbers > 0'):
        sim.run_batch(sc, scales=[1.0, -1.0], duration=1.0)
    with pytest.raises(ParameterError, match='noise'):
        sim.run_batch(sc.with_overrides(['sensor.noise_std=0.1']), duration=1.0)
    with pytest.raises(ParameterError, match='source_seeking'):
        sim.run_batch(scenario.load(CONFIG / 'fig2_a04.yaml'), duration=10.0)
