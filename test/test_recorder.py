"""The recorder node against a stand-in publisher (this file run as a script): what it
records, how it ends (SIGINT, SIGTERM, SIGKILL, disk full), its parameters.

Run as a script, this file is the stand-in: ``python test_recorder.py STEPS RATE [--burst]``
publishes /clock (rosgraph_msgs/Clock), position (PointStamped, x = k) and signal
(Float64, data = k) for STEPS steps with stamps k h, h = 5 ms, RATE steps per second
(0: as fast as possible), after every topic has a subscriber.  Its queues are deep
(100 000) so that nothing is lost between it and the recorder: these tests are about
the recorder.  With --burst it publishes everything at once, then waits until every
message is acknowledged by the recorder's DDS readers and prints ACKED.  With
``--drop A B`` it publishes no signal for A <= k < B (a loss upstream).
"""
import os
import glob
import pathlib
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent
H_NS = 5_000_000
TOPICS = "['/clock','position','signal']"

pytestmark = pytest.mark.ros


def kill(proc):
    """SIGKILL, and remove the Fast DDS shared memory the process leaves (as esdi run does)."""
    from esdi_ros import launch
    launch.kill_and_clean(proc)


def publisher(steps, rate, *extra):
    return subprocess.Popen([sys.executable, __file__, str(steps), str(rate), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def recorder(path, *params, preexec_fn=None):
    args = [str(BIN / 'recorder'), '--ros-args', '-p', f'bag:={path}', '-p', f'topics:={TOPICS}']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn)


def wait_lines(proc, text, timeout=30.0):
    """Read proc's stdout until a line contains text."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if text in line:
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f'no {text!r} from the process (rc {proc.poll()}): {proc.stderr.read()}')


def stop(proc, sig=signal.SIGINT, timeout=20):
    proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        kill(proc)
        out, err = proc.communicate()
        raise AssertionError(f'process did not stop after {sig!r}: {err}')
    return proc.returncode, err


def samples(reader, topic):
    """The sample index k of each recorded message of a topic, from the payload."""
    from esdi_ros.core import bag, cdr
    out = []
    for m in reader.topic_messages(topic):
        data = m[bag.DATA]
        if topic == '/clock':
            out.append(cdr.leading_time_ns(data) // H_NS)
        elif topic == '/position':
            out.append(int(cdr.values(cdr.POINT_STAMPED, data)[1]))
        else:
            out.append(int(cdr.values(cdr.FLOAT64, data)[0]))
    return out


def assert_whole_prefix(reader, lockstep=True):
    """Every topic holds samples 0, 1, ..., n-1 with log time k h; returns the counts."""
    counts = {}
    for topic in ('/clock', '/position', '/signal'):
        ks = samples(reader, topic)
        assert ks == list(range(len(ks))), topic
        logs = [m[2] for m in reader.topic_messages(topic)]
        assert logs == [k * H_NS for k in ks], topic
        counts[topic] = len(ks)
    return counts


def test_records_raw_bytes_with_simulated_log_times(tmp_path):
    from esdi_ros.core import bag
    from rosbags.highlevel import AnyReader
    path = tmp_path / 'b'
    rec = recorder(path)
    pub = publisher(400, 800)
    assert pub.wait(timeout=60) == 0, pub.stderr.read()
    time.sleep(0.5)
    code, err = stop(rec)
    assert code == 0, err
    assert 'wrote 1200 messages' in err
    r = bag.BagReader(path)
    assert r.complete and assert_whole_prefix(r) == {'/clock': 400, '/position': 400, '/signal': 400}
    assert {t: i.type for t, i in r.topics.items()} == {
        '/clock': 'rosgraph_msgs/msg/Clock', '/position': 'geometry_msgs/msg/PointStamped',
        '/signal': 'std_msgs/msg/Float64'}
    # the offered QoS of the stand-in's publishers, as discovery reports them
    assert [(q.reliability, q.durability) for q in r.topics['/position'].offered_qos] == [('reliable', 'volatile')]
    assert r.topics['/signal'].type_hash.startswith('RIHS01_')
    with AnyReader([path]) as ar:
        xs = [ar.deserialize(raw, c.msgtype).point.x for c, t, raw in ar.messages() if c.topic == '/position']
    assert xs == [float(k) for k in range(400)]
    # the publish time is the wall-clock time of arrival: increasing within a topic
    pubs = [m[3] for m in r.topic_messages('/signal')]
    assert pubs == sorted(pubs) and abs(pubs[-1] / 1e9 - time.time()) < 60


def test_sigint_records_everything_received(tmp_path):
    """A burst of 3 x 10 000 messages, all acknowledged by the recorder's readers (so
    received), then SIGINT at once: the recorder drains its queues before finishing."""
    from esdi_ros.core import bag
    path = tmp_path / 'b'
    rec = recorder(path, 'queue_depth:=100000')
    pub = publisher(10000, 0, '--burst')
    wait_lines(pub, 'ACKED', timeout=90)
    code, err = stop(rec, timeout=60)
    assert code == 0, err
    pub.wait(timeout=30)
    r = bag.BagReader(path)
    assert r.complete and assert_whole_prefix(r) == {'/clock': 10000, '/position': 10000, '/signal': 10000}


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_stop_mid_run_finishes_the_bag(tmp_path, sig):
    from esdi_ros.core import bag
    path = tmp_path / 'b'
    rec = recorder(path)
    pub = publisher(100000, 1000)
    time.sleep(2.5)
    code, err = stop(rec, sig)
    kill(pub)
    assert code == 0, err
    r = bag.BagReader(path)
    assert r.complete and not r.notes
    counts = assert_whole_prefix(r)
    assert min(counts.values()) > 100 and max(counts.values()) - min(counts.values()) <= 1
    meta = r.metadata['topics_with_message_count']
    assert {t['topic_metadata']['name']: t['message_count'] for t in meta} == counts


def test_sigkill_keeps_the_flushed_chunks(tmp_path):
    from esdi_ros.core import bag
    from rosbags.highlevel import AnyReader
    path = tmp_path / 'b'
    rec = recorder(path, 'flush_interval:=0.2', 'chunk_size:=4096')
    pub = publisher(100000, 500)
    time.sleep(3.0)
    kill([rec, pub])                    # both at once: each maps the other's Fast DDS segment
    assert not (path / 'metadata.yaml').exists()
    r = bag.BagReader(path)
    assert not r.complete
    counts = assert_whole_prefix(r)
    # ~1.5 s of publishing before the kill, flushed every 0.2 s: at least a few hundred steps
    assert min(counts.values()) > 100
    fix = subprocess.run([str(BIN / 'esdi'), 'bag', 'repair', str(path)], capture_output=True, text=True, timeout=60)
    assert fix.returncode == 0 and 'in place' in fix.stdout and 'wrote metadata.yaml' in fix.stdout, fix.stderr
    with AnyReader([path]) as ar:
        assert {c.topic: c.msgcount for c in ar.connections} == counts


def test_write_error_is_one_line_and_the_bag_stays_readable(tmp_path):
    """RLIMIT_FSIZE stands in for a full disk: writes beyond 150 kB fail with EFBIG."""
    import resource
    from esdi_ros.core import bag

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (150_000, 150_000))
    path = tmp_path / 'b'
    before = set(glob.glob('/dev/shm/fastrtps_*'))
    rec = recorder(path, 'chunk_size:=8192', preexec_fn=limit)
    pub = publisher(100000, 2000)
    try:
        code = rec.wait(timeout=60)
    finally:
        kill(pub)
        # the file-size limit also stops Fast DDS from sizing the recorder's 0.5 MB segment: it
        # leaves a 1-byte /dev/shm/fastrtps_<id> that no lock file names; remove it once unused
        from esdi_ros import shm
        shm.remove_stale_shm(set(glob.glob('/dev/shm/fastrtps_*')) - before)
    err = rec.stderr.read()
    assert code == 1
    lines = [line for line in err.splitlines() if 'recorder: error:' in line]
    assert len(lines) == 1 and 'File too large (no space left for the bag)' in lines[0], err
    assert 'Traceback' not in err
    r = bag.BagReader(path)
    counts = assert_whole_prefix(r)
    assert min(counts.values()) > 100
    bag.repair(path)
    assert bag.BagReader(path).complete


def test_realtime_counts_restart_at_the_clock_after_a_loss(tmp_path):
    """Realtime: a Float64 message belongs to step n by count, checked against the latest
    /clock; 150 lost signals (more than the window of 100 steps) restart the count."""
    from esdi_ros.core import bag
    path = tmp_path / 'b'
    rec = recorder(path, 'mode:=realtime')
    pub = publisher(600, 400, '--drop', '200', '350')
    assert pub.wait(timeout=60) == 0, pub.stderr.read()
    time.sleep(0.3)
    code, err = stop(rec)
    assert code == 0 and 'count restarted at the latest /clock: /signal 1x' in err, err
    r = bag.BagReader(path)
    ks = samples(r, '/signal')
    assert ks == list(range(200)) + list(range(350, 600))
    assert [m[2] for m in r.topic_messages('/signal')] == [k * H_NS for k in ks]


def test_bad_parameters_stop_with_one_line(tmp_path):
    rec = recorder(tmp_path / 'b', 'chunk_size:=10')
    code, err = rec.wait(timeout=30), rec.stderr.read()
    assert code == 2 and 'recorder: error: chunk_size = 10: expected an integer >= 1024 [bytes]' in err
    (tmp_path / 'exists').mkdir()
    rec = recorder(tmp_path / 'exists')
    code, err = rec.wait(timeout=30), rec.stderr.read()
    assert code == 2 and 'already exists; refusing to overwrite' in err and 'Traceback' not in err
    rec = recorder(tmp_path / 'c', 'mode:=fast')
    code, err = rec.wait(timeout=30), rec.stderr.read()
    assert code == 2 and "recorder: error: mode = 'fast': expected one of 'lockstep', 'realtime'" in err


# --- the stand-in publisher --------------------------------------------------------------

def _publish(steps, rate, burst, drop=(0, 0)):
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64
    rclpy.init()
    node = Node('stand_in')
    pubs = [node.create_publisher(t, name, 100000) for t, name in
            ((Clock, '/clock'), (PointStamped, 'position'), (Float64, 'signal'))]
    deadline = time.monotonic() + 30
    while min(p.get_subscription_count() for p in pubs) < 1:
        if time.monotonic() > deadline:
            sys.exit('stand-in: no subscribers')
        time.sleep(0.01)
    time.sleep(0.2)
    start = time.monotonic()
    for k in range(steps):
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(k * H_NS, 10**9)
        pubs[0].publish(c)
        p = PointStamped()
        p.header.stamp, p.header.frame_id, p.point.x = c.clock, 'world', float(k)
        pubs[1].publish(p)
        if not drop[0] <= k < drop[1]:
            pubs[2].publish(Float64(data=float(k)))
        if rate > 0:
            time.sleep(max(0.0, start + (k + 1) / rate - time.monotonic()))
    if burst:
        for p in pubs:
            p.wait_for_all_acked(Duration(seconds=60))
        print('ACKED', flush=True)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    drop = (0, 0)
    if '--drop' in sys.argv:
        i = sys.argv.index('--drop')
        drop = (int(sys.argv[i + 1]), int(sys.argv[i + 2]))
    _publish(int(sys.argv[1]), float(sys.argv[2]), '--burst' in sys.argv, drop)
    os._exit(0)
