"""Intra-process delivery in composed processes (esdi_ros/nodes/intraprocess.py): messages
between the nodes of one process are handed over directly, in publish order, and through
DDS once a subscriber outside the process is matched; a callback's exception is kept for
the runner; composed runs with and without it record the same bag, bit for bit."""
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from esdi_ros import launch
from esdi_ros.core import recording, scenario
from esdi_ros.nodes import intraprocess

ROOT = Path(__file__).resolve().parents[1]
FIG4 = ROOT / 'config' / 'fig4_disk_a1.yaml'

#: one process: nodes a (publishes x, and y), b (x raw; y, whose callback raises), c (x as
#: messages); argv[1] 'order': local delivery, from another thread too, then an outside
#: subscriber e (a second context: its own DDS participant) that appears while a thread
#: publishes; 'failure': the callback of y raises
PROBE = textwrap.dedent('''
    import json, sys, threading, time, traceback
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64
    from esdi_ros.nodes import intraprocess
    from esdi_ros.nodes.messages import data_qos, float64, read_float64
    from esdi_ros.nodes.runtime import make_executor

    rclpy.init()
    a, b, c = (rclpy.create_node(n) for n in 'abc')
    pub = a.create_publisher(Float64, 'x', data_qos())
    pub_y = a.create_publisher(Float64, 'y', data_qos())
    got_b, got_c, got_e = [], [], []
    b.create_subscription(Float64, 'x', lambda d: got_b.append(read_float64(d)), data_qos(), raw=True)
    c.create_subscription(Float64, 'x', lambda m: got_c.append(m.data), data_qos())

    def boom(data):
        raise RuntimeError('boom in b')
    b.create_subscription(Float64, 'y', boom, data_qos(), raw=True)
    ex = make_executor()
    for n in (a, b, c):
        ex.add_node(n)
    woken = []
    local = intraprocess.LocalDelivery(ex, [a, b, c], wake=lambda: woken.append(1))
    routes = {r.topic: r for r in local.routes}
    through_dds = []
    dds_x = routes['/x'].dds_publish
    routes['/x'].dds_publish = lambda m: (through_dds.append(m), dds_x(m))

    def spin_until(done, timeout=30.0):
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        return done()

    def series(n):
        return list(map(float, range(n)))

    out = {'routed': sorted(routes)}
    spin_until(lambda: pub.get_subscription_count() == 2)
    if sys.argv[1] == 'failure':
        pub_y.publish(float64(1.0))
        spin_until(lambda: local.failure() is not None, timeout=10.0)
        err = local.failure()
        frames = [f.name for f in traceback.extract_tb(err.__traceback__)] if err is not None else []
        out['failure'] = {'message': str(err), 'boom_frame': 'boom' in frames, 'woken': bool(woken)}
    else:
        for i in range(500):
            pub.publish(float64(float(i)))
        out['local'] = {'complete': spin_until(lambda: len(got_b) == 500 and len(got_c) == 500),
                        'b': got_b == series(500), 'c': got_c == series(500), 'through_dds': len(through_dds),
                        'outside': local.outside}
        t = threading.Thread(target=lambda: [pub.publish(float64(float(i))) for i in range(500, 1000)])
        t.start()
        t.join()
        out['thread'] = {'complete': spin_until(lambda: len(got_b) == 1000 and len(got_c) == 1000),
                         'b': got_b == series(1000), 'through_dds': len(through_dds)}

        # an outside subscriber appears while another thread publishes 1000 .. 2999
        def publish_more():
            for i in range(1000, 3000):
                pub.publish(float64(float(i)))
                time.sleep(0.001)
        t = threading.Thread(target=publish_more)
        t.start()
        ext = Context()
        rclpy.init(context=ext)
        e = rclpy.create_node('e', context=ext)
        e.create_subscription(Float64, 'x', lambda m: got_e.append(m.data), data_qos())
        ext_ex = SingleThreadedExecutor(context=ext)
        ext_ex.add_node(e)
        stop = threading.Event()
        spinner = threading.Thread(target=lambda: [ext_ex.spin_once(timeout_sec=0.02) for _ in iter(stop.is_set, True)])
        spinner.start()
        complete = spin_until(lambda: not t.is_alive() and len(got_b) == 3000 and len(got_c) == 3000
                              and got_e and got_e[-1] == 2999.0, timeout=60.0)
        t.join()
        stop.set()
        spinner.join()
        out['outside'] = {'complete': complete, 'b': got_b == series(3000), 'c': got_c == series(3000),
                          'e': bool(got_e) and got_e == list(map(float, range(int(got_e[0]), 3000))),
                          'e_missed_at_most': int(got_e[0]) if got_e else None,
                          'outside': local.outside, 'direct': local.direct,
                          'dds_suffix': [read_float64(m) for m in through_dds] == list(
                              map(float, range(3000 - len(through_dds), 3000))) and len(through_dds) > 0}
        out['dropped'] = local.close()
        e.destroy_node()
        rclpy.try_shutdown(context=ext)
    print(json.dumps(out))
    for n in (a, b, c):
        n.destroy_node()
    rclpy.try_shutdown()
''')


def test_enabled_by_environment():
    assert intraprocess.enabled({}) and intraprocess.enabled({intraprocess.ENV: '1'})
    assert not intraprocess.enabled({intraprocess.ENV: '0'})


def _probe(mode: str) -> dict:
    p = subprocess.run([sys.executable, '-c', PROBE, mode], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.ros
def test_local_delivery_then_an_outside_subscriber():
    out = _probe('order')
    assert out['routed'] == ['/x', '/y']                      # not /parameter_events, /rosout
    # 500 messages between nodes of the process: all delivered, in order, none through DDS
    assert out['local'] == {'complete': True, 'b': True, 'c': True, 'through_dds': 0, 'outside': False}
    assert out['thread'] == {'complete': True, 'b': True, 'through_dds': 0}
    # an outside subscriber while a thread publishes: then everything through DDS; every
    # message once and in order everywhere; the outsider gets every message from some
    # point on (what it missed was published before it was seen)
    o = out['outside']
    assert o['complete'] and o['b'] and o['c'] and o['e'] and o['outside'] and o['direct'] and o['dds_suffix'], o
    assert 1000 <= o['e_missed_at_most'] < 3000
    assert out['dropped'] == 0


@pytest.mark.ros
def test_a_failing_callback_is_kept_for_the_runner():
    out = _probe('failure')
    assert out['failure'] == {'message': 'boom in b', 'boom_frame': True, 'woken': True}


@pytest.mark.ros
@pytest.mark.slow
def test_single_process_bag_is_the_same_without_intraprocess_delivery(tmp_path, monkeypatch):
    """A single-process run (the recorder composed in) with intra-process delivery and one
    with every message through Fast DDS (ESDI_INTRAPROCESS=0) record the same messages:
    every topic's log times and CDR bytes (the publish times are wall clock)."""
    from esdi_ros.commands.bag import recorder_node
    from esdi_ros.core import bag as bag_
    sc = scenario.load(FIG4, ['plant.duration=2.0'])
    bags = {}
    for flag in ('1', '0'):
        monkeypatch.setenv(intraprocess.ENV, flag)
        path = tmp_path / f'bag{flag}'
        res = launch.run_graph(sc, [recorder_node(path)], run_dir=tmp_path / f'run{flag}', progress=False,
                               compose='single')
        assert res.ok, f'{res.message}\n{res.log_tail}'
        reader = bag_.BagReader(path)
        bags[flag] = {t: [(m.log_time, bytes(m.data)) for m in reader.messages([t])] for t in reader.topics}
        assert recording.read_run(path).reader.complete
    on, off = bags['1'], bags['0']
    assert set(on) == set(off) == {'/' + t.name.lstrip('/') for t in sc.spec.step_topics}
    for topic in on:
        assert len(on[topic]) == (401 if topic == '/clock' else 400), topic        # /clock: t_0 .. t_N
        assert on[topic] == off[topic], topic
