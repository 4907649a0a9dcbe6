"""The recorder with the node graph (esdi_ros.launch): lockstep bags of the Fig. 4
scenarios -- esdi check's verdicts, agreement with the offline bag of ``esdi simulate
--bag`` message for message, and the independent readers (rosbags, mcap).

Horizons: 40 s for a = 1 (then 0.014 m from the source; at 30 s still 1.3 m) and 30 s
for a = 1/2 (trapped at (-1.93, 1.93) since ~20 s), as `esdi simulate --duration` shows.
"""
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from esdi_ros.core import bag, checks, recording, scenario, simulate

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent
pytestmark = pytest.mark.ros

CASES = {'a1': ('fig4_disk_a1.yaml', 40.0, 'converged'), 'a05': ('fig4_disk_a05.yaml', 30.0, 'trapped')}


def _record(name, tmp_path_factory):
    """a1 through ``esdi run --bag --compose single`` (the command line, as ``make demo``),
    a05 through the launcher's API, one process per node."""
    from esdi_ros import launch
    from esdi_ros.commands.bag import recorder_node
    cfg, horizon, expect = CASES[name]
    d = tmp_path_factory.mktemp(name)
    sc = scenario.load(ROOT / 'config' / cfg, [f'plant.duration={horizon!r}'])
    if name == 'a1':
        cmd = [str(BIN / 'esdi'), 'run', str(ROOT / 'config' / cfg), '--duration', str(horizon), '--bag',
               str(d / 'ros'), '--no-progress', '--compose', 'single']
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        # the check's summary and the plot next to the bag
        assert 'PASSED: messages, outcome' in r.stdout and 'converged to the global maximum: yes' in r.stdout
        assert (d / 'ros.png').stat().st_size > 10_000
        again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert again.returncode == 2 and 'already exists; refusing to overwrite' in again.stderr
    else:
        res = launch.run_graph(sc, [recorder_node(d / 'ros')], progress=False)
        assert res.ok, res.message + '\n' + res.log_tail
    tr = simulate.run_digital(sc)
    recording.write_trajectory(d / 'offline', tr)
    return name, d / 'ros', d / 'offline', tr, expect


@pytest.fixture(scope='module')
def a1(tmp_path_factory):
    return _record('a1', tmp_path_factory)


@pytest.fixture(scope='module')
def a05(tmp_path_factory):
    return _record('a05', tmp_path_factory)


@pytest.fixture(params=sorted(CASES))
def recorded(request):
    return request.getfixturevalue(request.param)


def test_check_verdicts_on_the_ros_bags(recorded):
    name, ros, _, _, expect = recorded
    run = recording.read_run(ros)
    assert run.scenario is not None and run.scenario.source.startswith(str(ROOT / 'config' / CASES[name][0]))
    r = checks.check_run(run, expect=expect)
    assert r['passed'] and r['checks'] == {'messages': True, 'outcome': True}, r
    if name == 'a1':
        assert r['converged'] and r['distance_to_source'] < 0.02
    else:
        assert not r['converged'] and np.allclose(r['centre'], [-1.93, 1.93], atol=0.01)
        assert r['distance_to_local_maximum'] < 0.01 and not r['local_maximum_is_global']
    n = r['samples']
    assert {rel: m['count'] for rel, m in r['messages'].items()} == {
        rel: n + (rel == '/clock') for rel in recording.TOPICS['source_seeking']}


def test_ros_bag_equals_the_offline_bag(recorded):
    _, ros, offline, _, _ = recorded
    a, b = bag.BagReader(offline), bag.BagReader(ros)
    # the same topics, types, type hashes and offered QoS (as discovery reports the graph's)
    assert {t: (i.type, i.type_hash, i.offered_qos, i.message_count) for t, i in a.topics.items()} == \
        {t: (i.type, i.type_hash, i.offered_qos, i.message_count) for t, i in b.topics.items()}
    assert a.schema_text('/position') == b.schema_text('/position')
    res = checks.compare_runs(recording.read_run(offline), recording.read_run(ros), tolerance=1e-9)
    assert res['passed'], res
    for rel, t in res['topics'].items():
        assert t['log_times_equal'] and t['stamps_equal'] and t['max_value_difference'] <= 1e-9, rel


def test_ros_bag_opens_with_rosbags_and_mcap(a05):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    _, ros, _, tr, _ = a05
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    n = len(tr.t)
    cols = {}
    with AnyReader([ros]) as r:
        assert {c.topic: c.msgcount for c in r.connections} == {
            recording.resolve_topic(rel): n + (rel == '/clock') for rel in recording.TOPICS['source_seeking']}
        for conn, t, raw in r.messages():
            m = r.deserialize(raw, conn.msgtype)                 # its type store from the bag's msgdefs
            j = jazzy.deserialize_cdr(raw, conn.msgtype)         # the stock Jazzy one
            cols.setdefault(conn.topic, []).append((t, m, j))
    # 1e-9: the graph and the offline loop compute the same operations; they agree to rounding
    for topic, key, get in (('/position', 'q', lambda m: (m.point.x, m.point.y)),
                            ('/velocity', 'v', lambda m: (m.vector.x, m.vector.y)),
                            ('/force', 'f', lambda m: (m.vector.x, m.vector.y))):
        assert np.max(np.abs(np.array([get(m) for _, m, _ in cols[topic]]) - tr.data[key])) <= 1e-9, topic
        assert np.max(np.abs(np.array([get(j) for _, _, j in cols[topic]]) - tr.data[key])) <= 1e-9, topic
    for topic, key in (('/signal', 'y'), ('/eta', 'eta'), ('/signal_hp', 'y_hp')):
        assert np.max(np.abs(np.array([m.data for _, m, _ in cols[topic]]) - tr.data[key])) <= 1e-9, topic
    assert [t for t, _, _ in cols['/signal']] == [recording.step_stamp_ns(k, tr.scenario.h) for k in range(n)]
    with open(ros / bag.mcap_name(ros), 'rb') as fh:
        mr = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        s = mr.get_summary()
        assert mr.get_header().profile == 'ros2' and s.statistics.message_count == 7 * n + 1
        xs = [d.point.x for _, _, _, d in mr.iter_decoded_messages(topics=['/position'])]
    assert np.max(np.abs(np.array(xs) - tr.q[:, 0])) <= 1e-9


def test_realtime_run_is_recorded_whole(tmp_path):
    """Realtime mode (fixed-rate plant, 200 Hz, 3 s): every sample of every topic once,
    at its stamp; positions carry the stamps the plant gave them."""
    out = tmp_path / 'rt'
    r = subprocess.run([str(BIN / 'esdi'), 'run', str(ROOT / 'config' / 'fig4_disk_a1.yaml'), '--duration', '3',
                        '--mode', 'realtime', '--bag', str(out), '--no-progress', '--json'],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    import json
    rep = json.loads(r.stdout)['bag_check']
    assert rep['mode'] == 'realtime' and rep['checks']['messages'], rep['messages']
    assert {rel: m['count'] for rel, m in rep['messages'].items()} == {
        rel: 600 + (rel == '/clock') for rel in recording.TOPICS['source_seeking']}
    assert pathlib.Path(rep['plot']).is_file()


def test_sigterm_of_esdi_run_finishes_the_bag(tmp_path):
    """SIGTERM to `esdi run --bag` mid-run: the launcher stops the nodes (SIGINT), the
    recorder records what it received and finishes the bag: complete, metadata.yaml,
    every topic a gap-free prefix of the run."""
    import signal
    import time
    out = tmp_path / 'stopped'
    p = subprocess.Popen([str(BIN / 'esdi'), 'run', str(ROOT / 'config' / 'fig4_disk_a1.yaml'), '--duration', '200',
                          '--bag', str(out), '--no-progress'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    mcap = out / bag.mcap_name(out)
    while time.monotonic() < deadline and not (mcap.exists() and mcap.stat().st_size > 300_000):
        time.sleep(0.2)                                   # the run is under way: chunks on disk
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and 'interrupted; all nodes stopped' in err, err
    r = bag.BagReader(out)
    assert r.complete and r.metadata is not None and not r.notes
    rep = checks.check_run(recording.read_run(out), expect='any')
    assert rep['checks']['messages'], rep['messages']
    assert 1000 < rep['samples'] < 40000
