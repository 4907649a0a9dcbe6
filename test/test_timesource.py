"""The nodes on /clock follow it through one shared, raw time source per process
(esdi_ros/nodes/timesource.py), which uses private attributes of rclpy's TimeSource: this
checks that they still exist and behave (a new rclpy would fail here first)."""
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = textwrap.dedent('''
    import json, time
    import rclpy
    from rclpy.clock import ROSClock
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from esdi_ros.nodes import timesource
    from esdi_ros.nodes.messages import clock, data_qos
    from esdi_ros.nodes.runtime import make_executor

    rclpy.init()
    sim = [rclpy.create_node(n, parameter_overrides=[Parameter('use_sim_time', value=True)]) for n in 'ab']
    plant = rclpy.create_node('p')
    timesource.share(sim + [plant])
    source = sim[0]._time_source
    subs = [s for n in sim for s in n.subscriptions if s.topic_name == '/clock']
    pub = plant.create_publisher(Clock, '/clock', data_qos())
    ex = make_executor()
    for n in sim + [plant]:
        ex.add_node(n)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.02)
    seen = []
    for t_ns in (5_000_000, 1_234_567_890_123):
        pub.publish(clock(t_ns))
        deadline = time.monotonic() + 10
        while sim[1].get_clock().now().nanoseconds != t_ns and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
        seen.append([n.get_clock().now().nanoseconds for n in sim])
    late = ROSClock()                                   # attached later: rclpy sets it from _last_time_set
    source.attach_clock(late)
    print(json.dumps({'subs': [(s.raw, s.qos_profile.depth) for s in subs], 'own': subs[0] is source._clock_sub,
                      'seen': seen, 'last': source._last_time_set.nanoseconds, 'late': late.now().nanoseconds,
                      'plant_on_wall_time': plant.get_clock().now().nanoseconds > 1_700_000_000 * 10**9}))
    for n in sim + [plant]:
        n.destroy_node()
    rclpy.try_shutdown()
''')


@pytest.mark.ros
def test_nodes_share_one_raw_clock_subscription_and_follow_clock():
    p = subprocess.run([sys.executable, '-c', PROBE], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out['subs'] == [[True, 1]]                   # one subscription for both nodes, raw, rclpy's QoS
    assert out['own'] is True                           # the time source's own (rclpy removes it if sim time goes off)
    assert out['seen'] == [[5_000_000, 5_000_000], [1_234_567_890_123, 1_234_567_890_123]]
    assert out['last'] == 1_234_567_890_123 and out['late'] == 1_234_567_890_123
    assert out['plant_on_wall_time'] is True
