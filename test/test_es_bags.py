"""Recorded runs of the classical extremum-seeking graph (Section 3): the offline bag of
``esdi simulate --bag``, ``esdi check`` / ``esdi plot`` / ``esdi bag compare`` on it, and
(marked ros) the lockstep ROS bag through ``esdi run --bag`` and the launcher, equal to
the offline bag message for message, and replayed into a fresh recorder.

Sample period and horizons as in test_es_graph.py: h = 0.4 s (``/**.sample_rate=2.5``;
the outcomes there equal those at h = 0.1 s), a = 0.4 for 2500 s (theta_hat's last-period
mean -0.5207, 0.022 from psi_bar_0.4's local maximizer -0.4985: trapped) and a = 0.7 for
6000 s (0.7866, 0.0074 from psi_bar_0.7's only maximizer 0.7791: converged), as
``esdi simulate ... --set /**.sample_rate=2.5 --duration D --bag B && esdi check B`` shows.
"""
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from esdi_ros import cli
from esdi_ros.core import bag, cdr, checks, landscape, recording, scenario, simulate
from esdi_ros.core.fields import Polynomial1D

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
BIN = pathlib.Path(sys.executable).parent
RATE = '/**.sample_rate=2.5'
CASES = {'a04': ('fig2_a04.yaml', 2500.0), 'a07': ('fig2_a07.yaml', 6000.0), 'decay': ('fig3_decay.yaml', 3000.0)}
# the maximizers of psi_bar_a (closed form, eq. 19 corrected): a = 0.4 local -0.4985 and
# global 0.9329; a = 0.7 the only one, 0.7791
LOCAL_04 = min(p.q[0] for p in landscape.analyze_1d(Polynomial1D(), 0.4).maxima)
ONLY_07 = landscape.analyze_1d(Polynomial1D(), 0.7).maximizer[0]


def _scenario(name):
    cfg, duration = CASES[name]
    return scenario.load(CONFIG / cfg, [RATE, f'siso_plant.duration={duration!r}'])


@pytest.fixture(scope='module')
def offline(tmp_path_factory):
    """The offline bags (esdi simulate --bag) and trajectories of the three scenarios."""
    d = tmp_path_factory.mktemp('es_offline')
    out = {}
    for name, (cfg, duration) in CASES.items():
        assert cli.main(['simulate', str(CONFIG / cfg), '--set', RATE, '--duration', str(duration),
                         '--bag', str(d / name)]) == 0
        out[name] = (d / name, simulate.run_digital(_scenario(name)))
    return out


def _check(capsys, *args):
    capsys.readouterr()
    code = cli.main(['check', *map(str, args), '--json'])
    return code, json.loads(capsys.readouterr().out)


def test_offline_classical_bag_opens_with_rosbags_and_mcap(offline):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    path, tr = offline['a04']
    n = len(tr.t)
    cols = {}
    with AnyReader([path]) as r:
        assert {c.topic: (c.msgtype, c.msgcount) for c in r.connections} == {
            recording.resolve_topic(rel): (t, n + (rel == '/clock')) for rel, (t, _) in recording.TOPICS['classical_es'].items()}
        for conn, t, raw in r.messages():
            cols.setdefault(conn.topic, []).append((t, r.deserialize(raw, conn.msgtype)))
    # the offline bag encodes the trajectory's own floats: equal, not just close
    for rel, key in (('signal', 'y'), ('eta', 'eta'), ('signal_hp', 'y_hp'), ('theta', 'theta'),
                     ('theta_hat', 'theta_hat'), ('amplitude', 'a')):
        assert [m.data for _, m in cols['/' + rel]] == tr.data[key].tolist(), rel
    assert [(m.point.x, m.point.y, m.point.z) for _, m in cols['/state']] == [(x1, x2, 0.0) for x1, x2 in tr.x]
    grid = [recording.step_stamp_ns(k, 0.4) for k in range(n)]
    assert [t for t, _ in cols['/theta_hat']] == grid                      # log time t_k = k h
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in cols['/state']] == grid
    assert [t for t, _ in cols['/clock']] == grid + [recording.step_stamp_ns(n, 0.4)]   # and t_N at the end
    with open(path / bag.mcap_name(path), 'rb') as fh:
        mr = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert mr.get_header().profile == 'ros2' and mr.get_summary().statistics.message_count == 8 * n + 1
        amp = [d.data for _, _, _, d in mr.iter_decoded_messages(topics=['/amplitude'])]
    assert amp == [0.4] * n


def test_check_verdicts_a04_trapped_a07_converged(offline, capsys):
    code, r = _check(capsys, offline['a04'][0])
    assert code == 1 and r['graph'] == 'classical_es' and r['checks'] == {'messages': True, 'outcome': False}
    assert not r['converged'] and r['amplitude_final'] == 0.4 and r['periods'] == 1
    assert r['psi_bar_maxima'] == pytest.approx([LOCAL_04, 0.9329], abs=1e-4) and not r['assumption_3_holds']
    # trapped: the mean (-0.5207) is 0.022 from the local maximizer -0.4985, which the ascent
    # from it reaches; 0.1 (the default tolerance) < 1.43, the distance between the maxima
    assert r['local_maximum_psi_bar'] == pytest.approx(LOCAL_04, abs=1e-12) and not r['local_maximum_is_global']
    assert r['distance_to_local_maximum'] < 0.03 and r['theta_hat_mean'] == pytest.approx(-0.5207, abs=1e-4)
    assert r['distance_to_psi_maximizer'] > 1.5 and r['psi_maximizer'] == pytest.approx(1.0, abs=1e-12)
    assert _check(capsys, offline['a04'][0], '--expect', 'trapped')[0] == 0
    code, r = _check(capsys, offline['a07'][0])
    assert code == 0 and r['converged'] and r['assumption_3_holds'] and r['local_maximum_is_global']
    assert r['psi_bar_maximizer'] == pytest.approx(ONLY_07, abs=1e-12) and r['distance_to_psi_bar_maximizer'] < 0.01
    assert 0.21 < r['distance_to_psi_maximizer'] < 0.22               # psi_bar_0.7 peaks 0.22 below psi's 1
    # the one-period mean of theta_hat arrives within 0.1 of its final value at ~5046 s (and stays)
    assert 4800 < r['first_within_tolerance_s'] == r['settled_within_tolerance_s'] < 5300
    assert _check(capsys, offline['a07'][0], '--expect', 'trapped')[0] == 1
    # a tolerance of 1.5 > 1.4536 makes a = 0.4 "converged" to psi_bar_0.4's global maximizer
    assert _check(capsys, offline['a04'][0], '--tolerance', '1.5')[0] == 0


def test_check_shrinking_amplitude_uses_the_final_amplitude(offline, capsys):
    code, r = _check(capsys, offline['decay'][0], '--expect', 'any')
    a_end = offline['decay'][1].a[-1]
    # a_k = exp(-eps^2 t_k): 0.7408 at the last sample k = 7499; psi_bar of that a has its one
    # maximizer 0.7492 (a_k is a product of k factors: 1e-12 covers its rounding)
    assert code == 0 and r['amplitude_decay'] and r['amplitude_final'] == a_end
    assert a_end == pytest.approx(np.exp(-1e-4 * 7499 * 0.4), rel=1e-12)
    assert r['psi_bar_maximizer'] == pytest.approx(landscape.analyze_1d(Polynomial1D(), a_end).maximizer[0], abs=1e-12)
    assert r['psi_bar_maximizer'] == pytest.approx(0.7492, abs=1e-4)


def test_check_messages_resimulation_and_short_runs(offline, tmp_path, capsys):
    path = offline['a04'][0]
    code, r = _check(capsys, path, '--resimulate', '--expect', 'trapped')
    # the same arithmetic offline: the recorded theta_hat and x are the simulated ones exactly
    res = r['resimulation']
    assert code == 0 and res['max_deviation_theta_hat'] == 0.0 and res['max_deviation_state'] == 0.0
    assert {rel: m['count'] for rel, m in r['messages'].items()} == {
        rel: 6250 + (rel == '/clock') for rel in recording.TOPICS['classical_es']}
    code, r = _check(capsys, path, '--scenario', CONFIG / 'fig2_a04.yaml', '--set', RATE, '--set',
                     'es_controller.k=0.0101', '--expect', 'trapped')
    assert code == 1 and r['checks']['resimulation'] is False and r['resimulation']['max_deviation_theta_hat'] > 1e-4
    # a lost theta_hat sample and a duplicated amplitude are found
    src = bag.BagReader(path)

    def edited():
        for m in src.messages():
            k = round(m.log_time / 4e8)
            if m.topic == '/theta_hat' and k == 1000:
                continue
            yield m
            if m.topic == '/amplitude' and k == 2000:
                yield m
    bag.rewrite(src, tmp_path / 'edited', edited())
    code, r = _check(capsys, tmp_path / 'edited', '--expect', 'trapped')
    m = r['messages']
    assert code == 1 and r['checks'] == {'messages': False, 'outcome': True}
    assert m['theta_hat']['missing'] == 1 and m['theta_hat']['gaps_s'] == [[400.0, 400.0]]
    assert m['amplitude']['duplicates'] == 1 and m['state']['ok'] and m['theta']['ok']
    # shorter than one dither period (628 s): the mean over the whole run, said in a note
    short = tmp_path / 'short'
    assert cli.main(['simulate', str(CONFIG / 'fig2_a07.yaml'), '--set', RATE, '--duration', '400',
                     '--bag', str(short)]) == 0
    code, r = _check(capsys, short, '--expect', 'any')
    assert code == 0 and r['periods'] == 0 and 'shorter than one dither period' in r['notes'][0]
    assert r['theta_hat_mean'] == pytest.approx(np.mean(recording.read_run(short)['theta_hat'].values), abs=1e-15)
    cli.main(['check', str(short)])
    assert 'mean -0.9686 over the whole run' in capsys.readouterr().out.replace('-0.968595', '-0.9686')


def test_compare_and_text_report(offline, capsys):
    assert cli.main(['bag', 'compare', str(offline['a04'][0]), str(offline['a04'][0])]) == 0
    capsys.readouterr()
    assert cli.main(['bag', 'compare', str(offline['a04'][0]), str(offline['a07'][0]), '--json']) == 1
    res = json.loads(capsys.readouterr().out)['topics']
    assert set(res) == set(recording.TOPICS['classical_es']) and not res['theta_hat']['passed']
    assert res['amplitude']['max_value_difference'] == pytest.approx(0.3, abs=1e-12)
    assert cli.main(['check', str(offline['a04'][0]), '--expect', 'trapped']) == 0
    text = capsys.readouterr().out
    assert 'maxima of psi_bar_a: -0.498501, 0.932906; Assumption 3 does not hold' in text
    assert 'converged to the global maximizer of psi_bar_a: no (tolerance 0.1)' in text
    assert 'messages: 8 topics, 6250 .. 6251 each, no gaps' in text and 'PASSED: messages, outcome' in text


def test_plot_classical_bags(offline, tmp_path):
    from matplotlib.image import imread
    for name in ('a04', 'decay'):                       # Fig. 2 style (constant a) and Fig. 3 style
        out = tmp_path / f'{name}.png'
        assert cli.main(['plot', str(offline[name][0]), '--out', str(out), '--dpi', '50']) == 0
        assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
        img = imread(out)
        assert img.shape[:2] == (round(11.5 * 50), 12 * 50)          # the figure size at 50 dpi
        rgb = img[..., :3]
        assert rgb.std() > 0.1                                       # not blank
        # coloured pixels (curves; the heat map for Fig. 3): measured 1.1 % and 13 % at 50 dpi
        assert np.mean(rgb.max(axis=-1) - rgb.min(axis=-1) > 0.2) > (0.08 if name == 'decay' else 0.006)


def test_recorder_default_topics_per_graph():
    from esdi_ros.nodes.recorder import default_topics
    from esdi_ros.core.params import NODE_SPECS
    assert next(s.default for s in NODE_SPECS['recorder'] if s.name == 'topics') == ['']
    classical = scenario.load(CONFIG / 'fig2_a04.yaml')
    source = scenario.load(CONFIG / 'fig4_disk_a1.yaml')
    assert default_topics([''], classical) == ['/clock', 'state', 'signal', 'eta', 'signal_hp', 'theta',
                                               'theta_hat', 'amplitude']
    assert default_topics([''], source) == default_topics([''], None) == [
        '/clock', 'position', 'velocity', 'signal', 'eta', 'signal_hp', 'force']
    assert default_topics(['/clock', 'theta'], source) == ['/clock', 'theta']       # a given list is kept
    # the types of the table are the ones the nodes publish
    assert {t for t, _ in recording.TOPICS['classical_es'].values()} == {cdr.CLOCK, cdr.POINT_STAMPED, cdr.FLOAT64}


# --- through the node graph ------------------------------------------------------------------

def _record_ros(name, d):
    """a07 through `esdi run --bag --compose single` (the command line; the longest run of
    this file, 15 000 steps), a04 through the launcher's API, one process per node."""
    from esdi_ros import launch
    from esdi_ros.commands.bag import recorder_node
    cfg, duration = CASES[name]
    domain = str(launch.choose_domain_id(env={}))
    if name == 'a07':
        r = subprocess.run([str(BIN / 'esdi'), 'run', str(CONFIG / cfg), '--set', RATE, '--duration', str(duration),
                            '--bag', str(d / 'ros'), '--no-progress', '--domain-id', domain, '--compose', 'single'],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return r.stdout
    res = launch.run_graph(_scenario(name), [recorder_node(d / 'ros')], progress=False, domain_id=int(domain),
                           run_dir=d / 'run')
    assert res.ok, res.message + '\n' + res.log_tail
    return json.loads((d / 'run' / 'run.json').read_text())


@pytest.fixture(scope='module')
def ros_a04(offline, tmp_path_factory):
    d = tmp_path_factory.mktemp('es_ros_a04')
    return 'a04', d / 'ros', _record_ros('a04', d)


@pytest.fixture(scope='module')
def ros_a07(offline, tmp_path_factory):
    d = tmp_path_factory.mktemp('es_ros_a07')
    return 'a07', d / 'ros', _record_ros('a07', d)


@pytest.fixture(params=['a04', 'a07'])
def ros_bag(request):
    return request.getfixturevalue(f'ros_{request.param}')


@pytest.mark.ros
def test_ros_classical_bag_equals_the_offline_bag(ros_bag, offline):
    name, ros, stdout = ros_bag
    path, tr = offline[name]
    a, b = bag.BagReader(path), bag.BagReader(ros)
    # the same topics, types, type hashes, offered QoS (as discovery reports them) and counts
    assert {t: (i.type, i.type_hash, i.offered_qos, i.message_count) for t, i in a.topics.items()} == \
        {t: (i.type, i.type_hash, i.offered_qos, i.message_count) for t, i in b.topics.items()}
    assert a.schema_text('/state') == b.schema_text('/state')
    res = checks.compare_runs(recording.read_run(path), recording.read_run(ros), tolerance=1e-9)
    # 1e-9: the nodes and the offline loop do the same float operations (measured <= 9e-15;
    # the fast offline loop groups a few products differently)
    assert res['passed'] and set(res['topics']) == set(recording.TOPICS['classical_es']), res
    for rel, t in res['topics'].items():
        assert t['log_times_equal'] and t['stamps_equal'] and t['max_value_difference'] <= 1e-9, rel
    run = recording.read_run(ros)
    expect = 'trapped' if name == 'a04' else 'converged'
    r = checks.check_run(run, resim=run.scenario, expect=expect)
    assert r['passed'] and r['resimulation']['max_deviation'] <= 1e-9, r
    # every topic exactly one message per step, /clock one more (t_N): nothing lost at the end
    assert {rel: m['count'] for rel, m in r['messages'].items()} == {
        rel: len(tr.t) + (rel == '/clock') for rel in recording.TOPICS['classical_es']}
    if name == 'a04':
        assert abs(r['theta_hat_mean'] - LOCAL_04) < 0.03 and not r['converged']
        # the launcher stopped the recorder only after the graph's nodes had exited (each
        # once its messages were acknowledged: no warning in the logs)
        stop = stdout['stop']
        assert stop['recorder']['SIGINT'] >= max(stop[n]['exited'] for n in ('highpass', 'es_controller'))
        logs = (ros.parent / 'run').glob('*.log')
        assert not any('not acknowledged' in f.read_text() for f in logs)
    else:                                # esdi run printed the check's summary and wrote the plot
        assert abs(r['theta_hat_mean'] - ONLY_07) < 0.01 and r['converged']
        assert 'converged to the global maximizer of psi_bar_a: yes' in stdout and 'PASSED: messages' in stdout
        png = pathlib.Path(str(ros) + '.png')
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 50_000


@pytest.mark.ros
def test_replay_of_a_classical_bag_into_a_recorder(ros_a04, tmp_path):
    """Record -> replay -> record: the second recorder (default topics: those of the
    scenario's graph, from its scenario_file) gets the same payloads at the same log times."""
    import os
    import signal
    import time
    from esdi_ros import launch
    _, ros, _ = ros_a04
    env = {**os.environ, 'ROS_DOMAIN_ID': str(launch.choose_domain_id(env={}))}
    dst = tmp_path / 'again'
    # queues as deep as the bag: a reliable keep-last writer drops what the reader has not
    # acknowledged once its history is full (at 2500x, 20 000 messages/s)
    rec = subprocess.Popen([str(BIN / 'recorder'), '--ros-args', '-p', f'bag:={dst}', '-p',
                            f'scenario_file:={ros / recording.SCENARIO_ATTACHMENT}', '-p', 'queue_depth:=60000'],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        # 2500 s of simulated time at 2500x: ~1 s of playback
        rp = subprocess.run([str(BIN / 'esdi'), 'replay', str(ros), '--rate', '2500', '--wait-for-subscribers', '1',
                             '--queue-depth', '60000'],
                            capture_output=True, text=True, timeout=120, env=env)
        assert rp.returncode == 0, rp.stderr
        assert f'played {8 * 6250 + 1} messages' in rp.stderr
        time.sleep(0.5)
    finally:
        rec.send_signal(signal.SIGINT)
        _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err
    a, b = bag.BagReader(ros), bag.BagReader(dst)
    assert set(b.topics) == set(a.topics) == {recording.resolve_topic(t) for t in recording.TOPICS['classical_es']}
    for topic in a.topics:
        assert [(m[2], m[4]) for m in a.topic_messages(topic)] == [(m[2], m[4]) for m in b.topic_messages(topic)], topic


@pytest.mark.ros
def test_nodes_wait_for_acknowledgements_before_the_recorder_stops(tmp_path):
    """A frozen recorder (SIGSTOP) acknowledges nothing: stopped mid-run, the graph's nodes
    wait runtime.STOP_ACK_TIMEOUT = 2 s for it and say so, and the launcher sends the
    recorder its SIGINT (and SIGCONT) only after they exited; the bag is then finished."""
    import os
    import signal
    import time
    from esdi_ros import launch
    from esdi_ros.commands.bag import recorder_node
    from esdi_ros.nodes.runtime import STOP_ACK_TIMEOUT
    sc = scenario.load(CONFIG / 'fig2_a04.yaml', [RATE, 'siso_plant.duration=2000.0', 'siso_plant.mode="realtime"',
                                                 'siso_plant.real_time_factor=100.0'])
    g = launch.Graph(sc, [recorder_node(tmp_path / 'bag')], run_dir=tmp_path / 'run', progress=False,
                     domain_id=launch.choose_domain_id(env={}))
    try:
        g.start()
        deadline = time.monotonic() + 60
        while g.step[0] < 200 and time.monotonic() < deadline:      # realtime steps under way
            time.sleep(0.1)
        assert g.step[0] >= 200, 'the realtime run did not start'
        os.kill(g.procs['recorder'].pid, signal.SIGSTOP)
        time.sleep(0.3)                                           # unacknowledged samples pile up
    finally:
        g.stop()
    log = g.stop_log
    for n in ('siso_plant', 'highpass', 'es_controller'):
        # they waited the whole timeout (the recorder was frozen) but not much longer: 2.3-2.5 s
        # from SIGINT to exit on a quiet machine, 4.24 s once in a full run (the wait, Fast DDS's
        # teardown and the interpreter's exit); the launcher's SIGTERM would come at 5 s
        assert STOP_ACK_TIMEOUT - 0.1 < log[n]['exited'] - log[n]['SIGINT'] < STOP_ACK_TIMEOUT + 2.9, (n, log)
        assert 'not acknowledged by every subscriber within 2 s' in (tmp_path / 'run' / f'{n}.log').read_text(), n
        assert g.procs[n].returncode == 0
    assert log['recorder']['SIGINT'] >= max(log[n]['exited'] for n in ('siso_plant', 'highpass', 'es_controller'))
    assert g.procs['recorder'].returncode == 0
    r = bag.BagReader(tmp_path / 'bag')
    assert r.complete and r.metadata is not None and r.topics['/theta_hat'].message_count >= 200


@pytest.mark.ros
def test_realtime_classical_run_is_recorded_whole(tmp_path):
    """Realtime mode (250 steps/s: h = 0.4 s at real_time_factor 100, 3 s of wall time):
    every sample of every topic once, at its time (the recorder counts the Float64
    topics against the latest /clock)."""
    from esdi_ros import launch
    from esdi_ros.commands.bag import recorder_node
    sc = scenario.load(CONFIG / 'fig2_a04.yaml', [RATE, 'siso_plant.duration=300.0', 'siso_plant.mode="realtime"',
                                                 'siso_plant.real_time_factor=100.0'])
    res = launch.run_graph(sc, [recorder_node(tmp_path / 'rt')], progress=False,
                           domain_id=launch.choose_domain_id(env={}))
    assert res.ok and res.summary['mode'] == 'realtime', res.message
    r = checks.check_run(recording.read_run(tmp_path / 'rt'), expect='any')
    assert r['mode'] == 'realtime' and r['checks']['messages'], r['messages']
    assert {rel: m['count'] for rel, m in r['messages'].items()} == {
        rel: 750 + (rel == '/clock') for rel in recording.TOPICS['classical_es']}
