"""The source-seeking node graph, run by esdi_ros.launch with a listener (graph_probe.py)
that the plant waits for: complete, deterministic, equal to esdi simulate, and the
Fig. 4 outcomes (paper Section 4.3) over horizons that already decide them."""
import sys
from pathlib import Path

import numpy as np
import pytest

from esdi_ros import launch
from esdi_ros.core import scenario, simulate
from esdi_ros.core.recording import step_stamp_ns

pytestmark = pytest.mark.ros

PROBE = Path(__file__).with_name('graph_probe.py')
#: the orbit centre of Fig. 4 (centre), a = 1/2, after the full 200 s
#: (esdi simulate config/fig4_disk_a05.yaml: (-1.9296, 1.9296), 2.729 m from the source)
TRAP_A05 = np.array([-1.9296, 1.9296])


def run_probed(sc, tmp_path, tag='run', compose=None):
    """Run the graph of ``sc`` with the probe; (RunResult, {topic: array}).  ``compose``:
    the launcher's (the probe always runs alone); the long outcome runs below compose the
    graph into one process, which test_compose.py shows gives the separate graph's bits."""
    out = tmp_path / f'{tag}.npz'
    probe = launch.NodeSpec('probe', argv=(sys.executable, str(PROBE)),
                            params={'steps': sc.steps, 'out': str(out)}, ends_itself=True)
    res = launch.run_graph(sc, [probe], run_dir=tmp_path / tag, progress=False, compose=compose)
    assert res.ok, f'{res.message}\n{res.log_tail}'
    assert res.exit_codes == {n: 0 for n in res.exit_codes}
    return res, dict(np.load(out))


def assert_complete(d, sc):
    """One message per sample on every topic, stamped t_k = k h in order: nothing lost,
    duplicated or reordered."""
    stamps = np.array([step_stamp_ns(k, sc.h) for k in range(sc.steps)])
    for topic in ('position', 'velocity', 'force'):
        assert np.array_equal(d[f'{topic}_stamp'], stamps), topic
    for topic in ('signal', 'eta', 'signal_hp', 'position', 'velocity', 'force'):
        assert len(d[topic]) == sc.steps, topic


def assert_equals_simulate(res, d, sc):
    """The graph's nodes call the kernels of the offline simulator's compiled loop in its
    order on the same float64 inputs: bit for bit what esdi simulate computes."""
    ref = simulate.run_digital(sc)
    for topic, key in (('position', 'q'), ('velocity', 'v'), ('force', 'f'), ('signal', 'y'), ('eta', 'eta'),
                       ('signal_hp', 'y_hp')):
        assert np.array_equal(d[topic], ref.data[key]), topic
    assert res.summary['final_position'] == [float(x) for x in ref.final['q']]


def last_period(q, sc):
    """(centre, rms radius) of the positions over the last dither period 2 pi epsilon."""
    n = int(round(sc.dither_period() / sc.h))
    w = q[-n:]
    c = w.mean(axis=0)
    return c, float(np.sqrt(np.mean(np.sum((w - c) ** 2, axis=1))))


def test_fig4_a1_reaches_the_source(config_dir, tmp_path):
    """a = 1: psi_bar_1 has one critical point; the mass circles the origin.  Horizon 40 s:
    with esdi simulate the centre of the last dither period is 0.010 m from the origin at
    40 s and stays within 0.025 m of it from 38 s to 200 s (radius 0.996 m); 0.05 m decides."""
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml', ['plant.duration=40.0'])
    res, d = run_probed(sc, tmp_path, compose='single')
    assert_complete(d, sc)
    assert_equals_simulate(res, d, sc)
    centre, radius = last_period(d['position'], sc)
    assert np.linalg.norm(centre) < 0.05
    assert abs(radius - 1.0) < 0.05           # the orbit is the dither circle of radius a = 1


def test_fig4_a05_is_trapped(config_dir, tmp_path):
    """a = 1/2: the mass is caught at a local maximum of psi_bar_1/2.  Horizon 30 s: with
    esdi simulate the centre of the last dither period stays within 0.017 m of its 200-s
    value (-1.9296, 1.9296) from 30 s on (within 0.067 m from 25 s), 2.7 m from the source."""
    sc = scenario.load(config_dir / 'fig4_disk_a05.yaml', ['plant.duration=30.0'])
    res, d = run_probed(sc, tmp_path, compose='single')
    assert_complete(d, sc)
    assert_equals_simulate(res, d, sc)
    centre, radius = last_period(d['position'], sc)
    assert np.linalg.norm(centre - TRAP_A05) < 0.05
    assert np.linalg.norm(centre) > 2.5
    assert abs(radius - 0.5) < 0.05


def test_lockstep_is_deterministic_with_noise(config_dir, tmp_path):
    """Two lockstep runs with measurement noise (same seed) give identical messages on every
    topic, equal to esdi simulate's with that seed."""
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml',
                       ['plant.duration=4.0', 'sensor.noise_std=0.05', 'sensor.noise_seed=11'])
    res1, a = run_probed(sc, tmp_path, 'first')
    res2, b = run_probed(sc, tmp_path, 'second')
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert_complete(a, sc)
    assert_equals_simulate(res1, a, sc)
    assert not np.array_equal(a['signal'], simulate.run_digital(sc.with_values('sensor', noise_std=0.0),
                                                                 per_node=True).y)   # the noise is on


def test_realtime_run_is_complete_and_reports_its_timing(config_dir, tmp_path):
    """realtime at 200 Hz for 2 s: every sample reaches every topic once, in order (reliable
    QoS), and the plant reports rate, late steps, jitter and force age (their values are
    machine-dependent: bench/graph.py measures them)."""
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml', ['plant.duration=2.0', 'plant.mode=realtime'])
    res, d = run_probed(sc, tmp_path)
    assert_complete(d, sc)
    s = res.summary
    assert s['mode'] == 'realtime' and s['steps'] == sc.steps
    assert s['target_rate_hz'] == pytest.approx(200.0)
    assert 0 <= s['late_steps'] <= sc.steps and s['missed_slots'] >= 0 and 0 <= s['late_fraction'] <= 1
    assert s['forces_received'] <= sc.steps and s['forces_out_of_order'] == 0
    assert 0 <= s['stale_steps'] <= sc.steps and s['force_age_max_samples'] >= 0
    assert np.array_equal(d['position'][0], [-9.0, 7.0])
    if s['stale_steps'] == 0:
        # every step applied the force of the previous sample: exactly the lockstep loop
        assert np.array_equal(d['position'], simulate.run_digital(sc, per_node=True).q)


def test_tick_statistics():
    """Late and missed steps of the realtime timer (stepping.tick_statistics), slots of 5 ms:
    steps on time, 0.1 ms late, 3 ms late (> half a period) and 10 ms late, when 6 slots
    had passed (two never got their step)."""
    from esdi_ros.nodes.stepping import tick_statistics
    s = tick_statistics([0.0, 0.0001, 0.003, 0.010], 0.005, 6)
    assert s['late_steps'] == 2
    assert s['missed_slots'] == 2
    assert s['late_fraction'] == pytest.approx(4 / 6)
    assert s['tick_lag_ms_max'] == pytest.approx(10.0)
    assert s['behind_ms'] == pytest.approx(10.0)
    assert tick_statistics([], 0.005, 0)['late_steps'] == 0


def test_running_stats_equal_numpy_in_constant_memory():
    """The plant's realtime bookkeeping (stepping.RunningStats, one per lags, ages,
    latencies) gives numpy's count, mean, std, max and the count above its threshold of
    the values it was fed, and keeps no list of them (a list per step grew the plant's
    memory with the run's length: bench/soak.py)."""
    from esdi_ros.nodes.stepping import RunningStats
    x = np.random.default_rng(3).exponential(0.002, 100_000)
    r = RunningStats(threshold=0.0025)
    for v in x:
        r.add(float(v))
    assert r.n == x.size and r.above == int(np.sum(x > 0.0025)) and r.max == x.max() and r.last == x[-1]
    assert r.mean == pytest.approx(x.mean(), rel=1e-12) and r.std == pytest.approx(x.std(), rel=1e-9)
    assert not hasattr(r, '__dict__') and all(not isinstance(getattr(r, a), list) for a in RunningStats.__slots__)
    empty = RunningStats()
    assert (empty.n, empty.std, empty.mean, empty.above) == (0, 0.0, 0.0, 0)


def test_progress_bar_counts_to_the_last_step(config_dir, tmp_path):
    """The launcher's progress display (tqdm, fed by the plant's progress lines) ends at N."""
    import io
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml', ['plant.duration=1.5'])
    out = io.StringIO()
    res = launch.run_graph(sc, run_dir=tmp_path, progress=True, stream=out)
    assert res.ok, res.message
    assert f'{sc.steps}/{sc.steps}' in out.getvalue() and 'esdi run (lockstep)' in out.getvalue()
