"""Offline benchmark: the digital loop against solve_ivp, and the batch throughput.

Measured side by side in one run on the Fig. 4 scenario (config/fig4_disk_a1.yaml,
Section 4.3, h = 1/200 s):

1. one trajectory over 200 s: the digital loop (``simulate.run_digital``, the fast path,
   and for reference the per-node path that calls each node function once per sample)
   against the continuous model eq. (25) by ``solve_ivp`` RK45 and DOP853 at rtol 1e-6
   (``simulate.run_continuous``; atol = 1e-8, max_step = dither period / 20);
2. a batch of 10 000 initial conditions (a 100 x 100 grid on [-10, 10]^2, the basin-map
   use case) by ``simulate.run_batch``, in trajectory-steps per second.

Prints a table with one row per method (time in s, steps/s, time as a multiple of the
fast digital loop's = the ratio, the final orbit centre), the batch row
(trajectory-steps/s) and whether the goals are met.

Goals (issue 2): the single digital loop >= 10x faster than RK45; the batch >= 1e7
trajectory-steps/s on this 2-core machine.  Timings are the best of ``--repeat`` runs
(the machine is shared; the load average is printed).  Tiny run: ``--steps 200 --repeat 1
--batch 16 --batch-duration 1``.

    .venv/bin/python bench/offline.py [--duration 200 | --steps N] [--batch 10000] [--batch-duration 20]
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from esdi_ros.core import scenario, simulate as sim  # noqa: E402

GOAL_RATIO, GOAL_BATCH = 10.0, 1e7


def best_of(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--scenario', default=str(ROOT / 'config' / 'fig4_disk_a1.yaml'))
    p.add_argument('--duration', type=float, default=200.0, help='single-trajectory horizon (s)')
    p.add_argument('--steps', type=int, help='single-trajectory steps (instead of --duration)')
    p.add_argument('--batch', type=int, default=10000, help='batch size (a square number)')
    p.add_argument('--batch-duration', type=float, default=20.0, help='batch horizon (s)')
    p.add_argument('--repeat', type=int, default=3, help='timings are the best of this many runs')
    p.add_argument('--json', action='store_true')
    args = p.parse_args(argv)

    sc = scenario.load(args.scenario)
    if args.steps is not None:
        args.duration = args.steps * sc.h
    if args.duration < sc.h or args.batch < 1 or args.batch_duration < sc.h or args.repeat < 1:
        p.error('--duration / --steps, --batch, --batch-duration and --repeat must give at least one step')
    n = int(round(args.duration / sc.h))
    rows, res = {}, {}
    t, tr = best_of(lambda: sim.run_digital(sc, args.duration), args.repeat)
    rows['digital (fast path)'], res['digital (fast path)'] = t, tr.orbit()
    t, tr = best_of(lambda: sim.run_digital(sc, args.duration, per_node=True), 1)
    rows['digital (per-node calls)'], res['digital (per-node calls)'] = t, tr.orbit()
    for method in ('RK45', 'DOP853'):
        t, tr = best_of(lambda: sim.run_continuous(sc, args.duration, method=method, rtol=1e-6, atol=1e-8),
                        max(1, args.repeat - 1))
        rows[f'solve_ivp {method} rtol 1e-6'], res[f'solve_ivp {method} rtol 1e-6'] = t, tr.orbit()

    side = int(round(np.sqrt(args.batch)))
    xs, ys = np.meshgrid(np.linspace(-10, 10, side), np.linspace(-10, 10, side))
    q0 = np.c_[xs.ravel(), ys.ravel()]
    tb, br = best_of(lambda: sim.run_batch(sc, initial_positions=q0, duration=args.batch_duration), 1)
    batch_rate = q0.shape[0] * br.steps / tb

    digital = rows['digital (fast path)']
    report = {
        'scenario': args.scenario, 'h_s': sc.h, 'duration_s': args.duration, 'steps': n,
        'load_average': os.getloadavg(),
        'single': {k: {'seconds': v, 'steps_per_s': n / v, 'ratio_to_digital': v / digital,
                       'orbit_centre': res[k].centre.tolist()} for k, v in rows.items()},
        'batch': {'trajectories': int(q0.shape[0]), 'steps': br.steps, 'seconds': tb,
                  'trajectory_steps_per_s': batch_rate,
                  'reached_global_maximum (0.5 m)': int(br.converged(0.5).sum())},
    }
    ratio = rows['solve_ivp RK45 rtol 1e-6'] / digital
    report['goals'] = {'digital_vs_RK45': ratio, 'digital_vs_RK45_met': ratio >= GOAL_RATIO,
                       'batch_met': batch_rate >= GOAL_BATCH}
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f'{pathlib.Path(args.scenario).name}: {n} steps of h = {sc.h:g} s ({args.duration:g} s); '
          f'load average {report["load_average"][0]:.2f}')
    print(f'  {"method":28s} {"time [s]":>9s} {"steps/s":>10s} {"x digital":>10s}  final orbit centre [m]')
    for k, v in report['single'].items():
        c = v['orbit_centre']
        print(f'  {k:28s} {v["seconds"]:9.3f} {v["steps_per_s"]:10.3g} {v["ratio_to_digital"]:10.1f}  '
              f'({c[0]:+.2e}, {c[1]:+.2e})')
    b = report['batch']
    print(f'  batch: {b["trajectories"]} trajectories x {b["steps"]} steps in {b["seconds"]:.2f} s = '
          f'{b["trajectory_steps_per_s"]:.3g} trajectory-steps/s '
          f'({b["reached_global_maximum (0.5 m)"]} reached the global maximum)')
    print(f'  goals: digital {ratio:.1f}x faster than RK45 (goal >= {GOAL_RATIO:g}x: '
          f'{"met" if ratio >= GOAL_RATIO else "NOT met"}); batch {batch_rate:.3g}/s '
          f'(goal >= {GOAL_BATCH:.0e}: {"met" if batch_rate >= GOAL_BATCH else "NOT met"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
