"""Intra-process delivery in composed processes (esdi_ros/nodes/intraprocess.py): messages
between the nodes of one process are handed over directly, in publish order, and through
DDS once a subscriber outside the process is matched; a callback's exception is kept for
the runner; composed runs with and without it record the same bag, bit for bit."""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from esdi_ros import launch
from esdi_ros.core import recording, scenario
from esdi_ros.nodes import intraprocess

ROOT = Path(__file__).resolve().parents[1]
FIG4 = ROOT / 'config' / 'fig4_disk_a1.yaml'

#: one process: nodes a (publishes x and y), b (raw x, and y whose callback raises), c (x as
#: messages); then an outside subscriber e in a second context (its own DDS participant)
PROBE = textwrap.dedent('''
    import json, threading, time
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

    out = {'routed': sorted(routes)}
    spin_until(lambda: pub.get_subscription_count() == 2)
    for i in range(500):
        pub.publish(float64(float(i)))
    out['local'] = {'complete': spin_until(lambda: len(got_b) == 500 and len(got_c) == 500),
                    'b': got_b == list(map(float, range(500))), 'c': got_c == list(map(float, range(500))),
                    'through_dds': len(through_dds), 'dds': routes['/x'].dds}

    # another thread publishes (the realtime plant's stepping thread)
    t = threading.Thread(target=lambda: [pub.publish(float64(float(i))) for i in range(500, 1000)])
    t.start()
    t.join()
    out['thread'] = {'complete': spin_until(lambda: len(got_b) == 1000 and len(got_c) == 1000),
                     'b': got_b == list(map(float, range(1000))), 'through_dds': len(through_dds)}

    # a subscriber outside the process: from now on through DDS, every message once, in order
    ext = Context()
    rclpy.init(context=ext)
    e = rclpy.create_node('e', context=ext)
    e.create_subscription(Float64, 'x', lambda m: got_e.append(m.data), data_qos())
    ext_ex = SingleThreadedExecutor(context=ext)
    ext_ex.add_node(e)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ext_ex.spin_once(timeout_sec=0.02) for _ in iter(stop.is_set, True)])
    spinner.start()
    spin_until(lambda: pub.get_subscription_count() == 3)
    for i in range(1000, 1500):
        pub.publish(float64(float(i)))
    complete = spin_until(lambda: len(got_b) == 1500 and len(got_c) == 1500 and len(got_e) == 500)
    stop.set()
    spinner.join()
    out['outside'] = {'complete': complete, 'b': got_b == list(map(float, range(1500))),
                      'c': got_c == list(map(float, range(1500))), 'e': got_e == list(map(float, range(1000, 1500))),
                      'through_dds': len(through_dds), 'dds': routes['/x'].dds}

    # a callback that raises: kept for the runner, the spin woken
    pub_y.publish(float64(1.0))
    spin_until(lambda: local.failure() is not None, timeout=10.0)
    err = local.failure()
    import traceback
    frames = [f.name for f in traceback.extract_tb(err.__traceback__)] if err is not None else []
    out['failure'] = {'message': str(err), 'boom_frame': 'boom' in frames, 'woken': bool(woken)}
    print(json.dumps(out))
    e.destroy_node()
    rclpy.try_shutdown(context=ext)
    for n in (a, b, c):
        n.destroy_node()
    rclpy.try_shutdown()
''')


def test_enabled_by_environment():
    assert intraprocess.enabled({}) and intraprocess.enabled({intraprocess.ENV: '1'})
    assert not intraprocess.enabled({intraprocess.ENV: '0'})


@pytest.mark.ros
def test_local_then_outside_subscribers_and_failures():
    p = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out['routed'] == ['/x', '/y']                      # not /parameter_events, /rosout
    # 500 messages between nodes of the process: all delivered, in order, none through DDS
    assert out['local'] == {'complete': True, 'b': True, 'c': True, 'through_dds': 0, 'dds': False}
    assert out['thread'] == {'complete': True, 'b': True, 'through_dds': 0}
    # an outside subscriber: every later message through DDS, each once and in order everywhere
    assert out['outside'] == {'complete': True, 'b': True, 'c': True, 'e': True, 'through_dds': 500, 'dds': True}
    assert out['failure'] == {'message': 'boom in b', 'boom_frame': True, 'woken': True}


@pytest.mark.ros
@pytest.mark.slow
def test_single_process_bag_is_the_same_without_intraprocess_delivery(tmp_path, monkeypatch):
    """A single-process run (the recorder composed in) with intra-process delivery and one
    with every message through Fast DDS (ESDI_INTRAPROCESS=0) record the same bag: every
    topic's log times and bytes."""
    from esdi_ros.commands.bag import recorder_node
    sc = scenario.load(FIG4, ['plant.duration=2.0'])
    bags = {}
    for flag in ('1', '0'):
        monkeypatch.setenv(intraprocess.ENV, flag)
        bag = tmp_path / f'bag{flag}'
        res = launch.run_graph(sc, [recorder_node(bag)], run_dir=tmp_path / f'run{flag}', progress=False,
                               compose='single')
        assert res.ok, f'{res.message}\n{res.log_tail}'
        bags[flag] = recording.read_run(bag)
    on, off = bags['1'], bags['0']
    assert set(on.series) == set(off.series) == {t.name for t in sc.spec.step_topics}
    for rel in on.series:
        assert len(on.series[rel].log_time) == (401 if rel == '/clock' else 400), rel     # /clock: t_0 .. t_N
        assert np.array_equal(np.asarray(on.series[rel].log_time), np.asarray(off.series[rel].log_time)), rel
        assert np.array_equal(np.asarray(on.series[rel].values), np.asarray(off.series[rel].values)), rel
