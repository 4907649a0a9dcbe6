"""Benchmark of fleets and of a graph split over two hosts (issue 9; not a test).  Prints
two tables.

1. fleets: robot-steps per second (robots x steps / wall time of the stepping, start-up
   excluded; the slowest plant's) and resident memory per robot (the peak of the summed RSS
   of every process of the run, sampled every 0.2 s, over the robots), for ``--robots``
   (default 1, 4, 16, 64) robots of Fig. 4's gains (disk a = 1) on a grid of start points,
   in lockstep on one simulated time (fleet_clock), three ways:

   - ``separate``: one process per node (4 per robot; only up to ``--separate-max`` = 4
     robots by default: 16 robots, 65 processes on this 2-core machine, had not finished
     discovery and the readiness handshake after 300 s (load average up to 118, 2026-12-16:
     65 Fast DDS participants discovering each other); 64 robots would be 257 interpreters
     of ~300 MB; a row that fails prints ``failed: <reason>``);
   - ``robot``: one process per robot (``--compose robot``);
   - ``single``: every node of the fleet in one process (``--compose single``).

   Goal of the issue: 16 robots, composed (single), >= 2000 robot-steps/s.

2. two hosts: the Fig. 4 graph split as plant+sensor / highpass+controller (``esdi run
   --only``, each half composed), both halves on this host, and each half in its own network
   namespace joined by a veth (test/netns.py; SUBNET discovery), measured alternately
   ``--repeat`` times; steps/s (median) and their ratio.  Goal: two hosts / one host >= 0.5.
   Skipped with the reason where network namespaces are not available.

Tiny run (``make test``, test/test_bench.py): ``--robots 2 --steps 100 --repeat 1``.

    .venv/bin/python bench/fleet.py [--robots 1,4,16,64] [--steps 2000] [--repeat 2]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

from esdi_ros import launch  # noqa: E402
from esdi_ros.core import fleet  # noqa: E402

FIG4 = ROOT / 'config' / 'fig4_disk_a1.yaml'


def fleet_of(n: int, steps: int) -> fleet.Fleet:
    """n robots of Fig. 4 (a = 1) started on a grid over [-9, 9]^2, ``steps`` steps (start
    timeout 300 s: 16 robots as separate processes take more than the default 30 s to start
    here)."""
    side = max(1, int(round(n ** 0.5 + 0.4999)))
    doc = {'esdi': {'ros__parameters': {'graph': 'source_seeking', 'robots': [f'r{i:02d}' for i in range(n)]}},
           '/**': {'ros__parameters': {'sample_rate': 200.0}},
           '/**/plant': {'ros__parameters': {'duration': steps * 0.005, 'mode': 'lockstep',
                                             'start_timeout': 300.0}},      # 65 processes start on 2 cores
           '/**/sensor': {'ros__parameters': {'use_sim_time': True, 'field': {'type': 'paper_eq36'}}},
           '/**/highpass': {'ros__parameters': {'use_sim_time': True}},
           '/**/controller': {'ros__parameters': {'use_sim_time': True, 'epsilon': 0.1,
                                                  'manifold': {'type': 'disk', 'radius': 1.0}}}}
    for i in range(n):
        x, y = (i % side, i // side)
        pos = [-9.0 + 18.0 * x / max(side - 1, 1), -9.0 + 18.0 * y / max(side - 1, 1)]
        doc[f'/r{i:02d}/plant'] = {'ros__parameters': {'initial_position': pos}}
    return fleet.from_fleet_document(doc, f'<bench fleet of {n}>')


def rss_bytes(pids) -> int:
    total = 0
    for pid in pids:
        try:
            with open(f'/proc/{pid}/status') as fh:
                for line in fh:
                    if line.startswith('VmRSS:'):
                        total += int(line.split()[1]) * 1024
        except OSError:
            pass
    return total


def run_fleet(fl: fleet.Fleet, compose: str) -> tuple:
    """(robot-steps/s, peak RSS per robot in MB) of one lockstep run of ``fl``."""
    g = launch.Graph(fl, [], compose=compose, progress=False)
    out = {}
    t = threading.Thread(target=lambda: out.setdefault('res', g.run()), daemon=True)
    t.start()
    peak = 0
    while t.is_alive():
        peak = max(peak, rss_bytes(p.pid for p in list(g.procs.values())))
        t.join(0.2)
    res = out['res']
    res.check()
    wall = max(s['wall_s'] for s in res.summaries.values()) if res.summaries else res.summary['wall_s']
    return len(fl) * fl.steps / wall, peak / len(fl) / 2**20


def fleet_table(args):
    print(f'fleets: lockstep, {args.steps} steps of h = 0.005 s per robot (Fig. 4, a = 1), one simulated time')
    print(f"  {'robots':>6}  {'mode':<9} {'robot-steps/s':>14} {'steps/s':>9} {'RSS/robot MB':>13}")
    result = {}
    for n in args.robots:
        fl = fleet_of(n, args.steps)
        for mode in ('separate', 'robot', 'single'):
            if mode == 'separate' and n > args.separate_max:
                print(f"  {n:>6}  {mode:<9} skipped: {4 * n} processes (> --separate-max {args.separate_max} robots)")
                continue
            rates, mems = [], []
            try:
                for _ in range(args.repeat):
                    r, m = run_fleet(fl, mode)
                    rates.append(r)
                    mems.append(m)
            except launch.NodeFailure as err:        # a row that cannot run here says why
                print(f"  {n:>6}  {mode:<9} failed: {str(err).splitlines()[0]}")
                continue
            rate, mem = statistics.median(rates), statistics.median(mems)
            result[(n, mode)] = rate
            print(f'  {n:>6}  {mode:<9} {rate:>14.0f} {rate / n:>9.0f} {mem:>13.1f}')
    if (16, 'single') in result:
        print(f"  goal: 16 robots composed (single) >= 2000 robot-steps/s: {result[(16, 'single')]:.0f} "
              f"({'met' if result[(16, 'single')] >= 2000 else 'NOT met'})")


def split_rate(steps: int, hosts=None) -> float:
    """steps/s of the Fig. 4 graph split plant+sensor / highpass+controller, both halves on
    this host (``hosts`` None) or one in each network namespace."""
    domain = os.environ['ROS_DOMAIN_ID']
    common = [sys.executable, '-m', 'esdi_ros.cli', 'run', str(FIG4), '--duration', str(steps * 0.005),
              '--no-progress', '--domain-id', domain, '--discovery-range', 'SUBNET' if hosts else 'LOCALHOST',
              '--compose', 'single', '--json']
    wrap = (lambda ns, argv: hosts.cmd(ns, argv)) if hosts else (lambda ns, argv: argv)
    a_ns, b_ns = (hosts.a, hosts.b) if hosts else (None, None)
    from processes import die_with_parent, stop_all
    b = subprocess.Popen(wrap(b_ns, [*common, '--only', 'highpass,controller']), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, preexec_fn=die_with_parent)
    try:
        a = subprocess.run(wrap(a_ns, [*common, '--only', 'plant,sensor']), capture_output=True, text=True,
                           timeout=600)
        b.wait(timeout=60)
    finally:
        stop_all([b])
    if a.returncode != 0:
        raise SystemExit(f'fleet.py: the split run failed: {a.stderr[-2000:]}')
    import json
    return json.loads(a.stdout)['steps_per_s']


def two_host_table(args):
    import netns
    print(f'two hosts: Fig. 4 split plant+sensor / highpass+controller (esdi run --only, each half composed), '
          f'{args.steps} steps, median of {args.repeat}')
    why = netns.unavailable()
    if why:
        print(f'  skipped: network namespaces not available here: {why}')
        return
    one, two = [], []
    with netns.two_hosts() as hosts:
        for _ in range(args.repeat):
            one.append(split_rate(args.steps))
            two.append(split_rate(args.steps, hosts))
    a, b = statistics.median(one), statistics.median(two)
    print(f"  {'one host (both halves here)':<34} {a:>9.0f} steps/s")
    print(f"  {'two hosts (netns + veth)':<34} {b:>9.0f} steps/s")
    print(f"  {'two hosts / one host':<34} {b / a:>9.2f}  (goal >= 0.5: {'met' if b / a >= 0.5 else 'NOT met'})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--robots', default='1,4,16,64', type=lambda s: [int(x) for x in s.split(',')])
    ap.add_argument('--steps', type=int, default=2000)
    ap.add_argument('--repeat', type=int, default=2)
    ap.add_argument('--separate-max', type=int, default=4)
    args = ap.parse_args(argv)
    os.environ.setdefault('ROS_DOMAIN_ID', str(launch.choose_domain_id()))
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    fleet_table(args)
    two_host_table(args)


if __name__ == '__main__':
    main()
