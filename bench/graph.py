"""Benchmark of the node graph (issue 3; not a test):

1. lockstep: steps per second of the source-seeking graph (esdi_ros.launch, Fig. 4 a = 1)
   and of a bare ring of four rclpy processes that only forward a std_msgs/Float64 as
   raw bytes (the transport's own limit here), measured alternately in one run, and the
   ratio of the medians;
2. realtime at 200 Hz: achieved rate, timer jitter, late steps and missed slots, force age,
   next to a bare 200 Hz timer in one process (how late this machine lets a timer be).

Both use the nodes' executor (EventsExecutor; ESDI_EXECUTOR=single for the
SingleThreadedExecutor) and QoS (esdi_ros.nodes.common.data_qos).  Rates count from
step 0 to the last step (start-up excluded).  Goals of the issue: lockstep >= 50 % of
the ring, realtime 200 Hz with < 1 % late steps.

    .venv/bin/python bench/graph.py [--steps 4000] [--repeat 2] [--realtime 10]
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RING = 4


def ring_node(role: int, steps: int) -> int:
    """One process of the bare ring: role 0 starts and times ``steps`` round trips."""
    import rclpy
    from std_msgs.msg import Float64

    from esdi_ros.nodes import common
    signal.signal(signal.SIGINT, common._quiet_sigint)       # the nodes' quiet stop
    rclpy.init()
    node = rclpy.create_node(f'ring{role}')
    qos = common.data_qos()
    pub = node.create_publisher(Float64, f'ring{role}', qos)
    state = {'k': 0, 'done': False}

    def forward(msg):
        if role == 0:
            state['k'] += 1
            if state['k'] >= steps:
                state['done'] = True
                print(f'{steps / (time.monotonic() - state["t0"]):.1f}', flush=True)
                return
        pub.publish(msg)

    sub = node.create_subscription(Float64, f'ring{(role - 1) % RING}', forward, qos, raw=True)
    ex = common.make_executor()
    ex.add_node(node)
    if role == 0:                                 # start when the ring is closed (both ends matched)
        while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)                           # let the other links match too
        state['t0'] = time.monotonic()
        pub.publish(common.float64(1.0))
    try:
        common.spin(node, lambda: state['done'], ex)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def timer_node(seconds: float) -> int:
    """A bare 200 Hz timer on the nodes' executor in one process: how often this machine
    lets a tick come late (> half a period after its slot) or skips it."""
    import json

    import numpy as np
    import rclpy

    from esdi_ros.nodes import common
    period = 0.005
    signal.signal(signal.SIGINT, common._quiet_sigint)
    rclpy.init()
    node = rclpy.create_node('timer')
    ticks = []

    def tick():
        now = time.monotonic()
        ticks.append((now, now + timer.time_until_next_call() * 1e-9 - period))   # (when, slot time)

    t0 = time.monotonic()
    timer = node.create_timer(period, tick, clock=common.steady_clock())
    common.spin(node, lambda: len(ticks) >= seconds / period)
    node.destroy_node()
    rclpy.try_shutdown()
    a = np.array(ticks)
    lag = a[:, 0] - a[:, 1]
    slots = int(round((a[-1, 1] - t0) / period))
    late, missed = int(np.sum(lag > period / 2)), max(slots - len(a), 0)
    print(json.dumps({'late': late, 'missed': missed, 'slots': slots, 'fraction': (late + missed) / slots,
                      'max_lag_ms': float(lag.max() * 1e3)}))
    return 0


def bare_timer(seconds: float) -> dict:
    import json
    out = subprocess.run([sys.executable, __file__, '--timer-node', str(seconds)], capture_output=True, text=True,
                         timeout=seconds + 60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return json.loads(out.stdout.strip().splitlines()[-1])


def bare_ring(steps: int, domain: int) -> float:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONPATH=str(ROOT))
    cmd = [sys.executable, __file__, '--ring-node']
    others = [subprocess.Popen(cmd + [str(r), str(steps)], env=env, stdout=subprocess.DEVNULL)
              for r in range(1, RING)]
    try:
        out = subprocess.run(cmd + ['0', str(steps)], env=env, capture_output=True, text=True, timeout=600)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        for p in others:
            p.send_signal(2)
        for p in others:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def graph(sc, **kw) -> dict:
    from esdi_ros import launch
    res = launch.run_graph(sc, progress=False, **kw)
    res.check()
    return res.summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--steps', type=int, default=4000, help='lockstep steps per measurement (default 4000)')
    ap.add_argument('--repeat', type=int, default=2, help='alternating measurements of each (default 2)')
    ap.add_argument('--realtime', type=float, default=10.0, metavar='SECONDS',
                    help='simulated (= wall) seconds of the realtime run at 200 Hz (default 10; 0: skip)')
    ap.add_argument('--ring-node', nargs=2, type=int, help=argparse.SUPPRESS)
    ap.add_argument('--timer-node', type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ring_node:
        return ring_node(*args.ring_node)
    if args.timer_node:
        return timer_node(args.timer_node)

    from esdi_ros import launch
    from esdi_ros.core import scenario
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml')
    h = sc.h
    lock = sc.with_values('plant', duration=args.steps * h, mode='lockstep')
    domain = launch.choose_domain_id(None, env={})
    print(f'bench/graph.py: executor {os.environ.get("ESDI_EXECUTOR", "events")}, {os.cpu_count()} CPUs, '
          f'load average {os.getloadavg()[0]:.2f}, ROS_DOMAIN_ID {domain}', flush=True)
    rings, graphs = [], []
    for i in range(args.repeat):
        rings.append(bare_ring(args.steps, domain))
        print(f'  bare 4-process ring  {rings[-1]:8.1f} steps/s', flush=True)
        graphs.append(graph(lock, domain_id=domain)['steps_per_s'])
        print(f'  node graph lockstep  {graphs[-1]:8.1f} steps/s', flush=True)
    ring, g = statistics.median(rings), statistics.median(graphs)
    print(f'lockstep: graph {g:.1f} steps/s, bare ring {ring:.1f} steps/s, ratio {g / ring:.2f} '
          f'(goal >= 0.50; medians of {args.repeat}, {args.steps} steps each)')
    if args.realtime > 0:
        b = bare_timer(args.realtime)
        print(f"bare 200 Hz timer (one process, no messages): {b['late']} late + {b['missed']} skipped of "
              f"{b['slots']} slots ({100 * b['fraction']:.2f} %), max lag {b['max_lag_ms']:.2f} ms: what this "
              "machine allows now")
        rt = sc.with_values('plant', duration=args.realtime, mode='realtime', real_time_factor=1.0)
        s = graph(rt, domain_id=domain)
        print(f"realtime: {s['achieved_rate_hz']:.2f} of {s['target_rate_hz']:g} Hz over {s['wall_s']:.2f} s, "
              f"{s['late_steps']} late + {s['missed_slots']} missed slots of {s['steps']} steps "
              f"({100 * s['late_fraction']:.2f} %, goal < 1 %), jitter {s['tick_jitter_ms']:.3f} ms "
              f"(max lag {s['tick_lag_ms_max']:.2f} ms), {s['stale_steps']} steps with an older force "
              f"(max age {s['force_age_max_samples']} samples), round trip {s['round_trip_ms_mean']:.2f} ms mean "
              f"/ {s['round_trip_ms_max']:.2f} ms max")
    print(f'load average at the end {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
