"""The replay node / esdi replay: record -> replay -> record gives the same payloads in
the same order; timing, rate, topic filter, start offset, /clock publishing, loop.

Timing tolerance: the second recorder stamps each message with its wall-clock arrival
time (the publish time in the bag).  Against the schedule (t_k - t_0) / rate the median
absolute error must be below 3 ms and the replayed span within 5 % of the recorded
span / rate.  (Measured on this 2-core machine with other tests running: median 0.1 ms;
single messages can be tens of ms late when the replay process is not scheduled, so a
bound on the maximum would test the machine's load, not the replay.)
"""
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from esdi_ros.core import bag

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from test_recorder import (BIN, H_NS, assert_whole_prefix, publisher, recorder, samples,  # noqa: E402
                           stop)

pytestmark = pytest.mark.ros
STEPS = 600                      # 3 s of simulated time at h = 5 ms


@pytest.fixture(scope='module')
def original(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'original'
    rec = recorder(path)
    pub = publisher(STEPS, 400)                   # 1.5 s wall
    assert pub.wait(timeout=60) == 0, pub.stderr.read()
    time.sleep(0.3)
    code, err = stop(rec)
    assert code == 0, err
    r = bag.BagReader(path)
    assert assert_whole_prefix(r) == {t: STEPS for t in ('/clock', '/position', '/signal')}
    return path


def replay_into_recorder(src, dst, *options, recorder_params=()):
    rec = recorder(dst, *recorder_params)
    rp = subprocess.run([str(BIN / 'esdi'), 'replay', str(src), '--wait-for-subscribers', '1', *options],
                        capture_output=True, text=True, timeout=120)
    assert rp.returncode == 0, rp.stderr
    time.sleep(0.3)
    code, err = stop(rec)
    assert code == 0, err
    return bag.BagReader(dst), rp.stderr


def test_record_replay_record_gives_identical_payloads_and_timing(original, tmp_path):
    a = bag.BagReader(original)
    b, log = replay_into_recorder(original, tmp_path / 'again')
    assert 'played 1800 messages (1 round)' in log
    ma, mb = list(a.messages()), list(b.messages())
    assert [(m.topic, m.log_time, m.data) for m in ma] == [(m.topic, m.log_time, m.data) for m in mb]
    for topic in a.topics:
        assert [m[4] for m in a.topic_messages(topic)] == [m[4] for m in b.topic_messages(topic)]
        assert b.topics[topic].type == a.topics[topic].type
        assert [(q.reliability, q.durability) for q in b.topics[topic].offered_qos] == \
            [(q.reliability, q.durability) for q in a.topics[topic].offered_qos]
    log_a = np.array([m.log_time for m in ma]) / 1e9
    arr_b = np.array([m.publish_time for m in mb]) / 1e9           # arrival at the second recorder
    err = (arr_b - arr_b[0]) - (log_a - log_a[0])
    assert np.median(np.abs(err)) < 3e-3
    span = log_a[-1] - log_a[0]
    assert abs((arr_b[-1] - arr_b[0]) - span) < 0.05 * span


def test_rate_topics_and_start_offset(original, tmp_path):
    b, log = replay_into_recorder(original, tmp_path / 'filtered', '--rate', '3', '--topics', '/position',
                                  '--start-offset', '1.0')
    assert set(t for t, i in b.topics.items() if i.message_count) == {'/position'}
    ks = samples(b, '/position')
    assert ks == list(range(200, STEPS))                           # t >= 1.0 s: k >= 200
    arr = np.array([m[3] for m in b.topic_messages('/position')]) / 1e9
    span = (STEPS - 1 - 200) * H_NS / 1e9 / 3
    assert abs((arr[-1] - arr[0]) - span) < 0.05 * span + 0.01


def test_clock_publishing(original, tmp_path):
    b, _ = replay_into_recorder(original, tmp_path / 'clocked', '--clock', '50', '--topics', '/signal')
    clock = [m[2] for m in b.topic_messages('/clock')]
    # /clock from the playback time at 50 Hz: 3 s of bag at rate 1 -> ~150 ticks, increasing,
    # spaced ~20 ms of bag time, inside the bag's time range
    assert 120 < len(clock) < 180
    assert np.all(np.diff(clock) > 0) and clock[0] == 0 and clock[-1] <= (STEPS - 1) * H_NS
    assert np.median(np.diff(clock)) == pytest.approx(20e6, rel=0.1)
    assert samples(b, '/signal') == list(range(STEPS))


def test_loop_until_stopped(original, tmp_path):
    rec = recorder(tmp_path / 'looped', 'queue_depth:=100000')
    rp = subprocess.Popen([str(BIN / 'esdi'), 'replay', str(original), '--wait-for-subscribers', '1', '--loop',
                           '--rate', '4', '--topics', '/position'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and 'round 2 played' not in rp.stderr.readline():
        pass
    code, log = stop(rp)
    assert code == 0 and 'stopped' in log and ' rounds) in ' in log, log
    time.sleep(0.3)
    stop(rec)
    b = bag.BagReader(tmp_path / 'looped')
    # each round repeats the stamps: take the messages in arrival order (the recorder's
    # per-topic receive counter is the sequence number)
    msgs = sorted(b.topic_messages('/position'), key=lambda m: m[bag.SEQ])
    from esdi_ros.core import cdr
    ks = [int(cdr.values(cdr.POINT_STAMPED, m[bag.DATA])[1]) for m in msgs]
    rounds = ks.count(0)
    assert rounds >= 2
    assert ks[:2 * STEPS] == list(range(STEPS)) * 2


def test_bad_options_are_one_line_errors(original, tmp_path):
    for opts, text in ((['--topics', '/nope'], 'replay: error: topics: /nope not in'),
                       (['--rate', '0'], 'replay: error: rate = 0.0: expected a floating-point number > 0'),
                       (['--start-offset', '100'], 'no message of')):
        rp = subprocess.run([str(BIN / 'esdi'), 'replay', str(original), *opts], capture_output=True, text=True,
                            timeout=60)
        assert rp.returncode == 2 and text in rp.stderr and 'Traceback' not in rp.stderr, rp.stderr
