"""Soak benchmark (issue 11; not a test): does a long run stay flat?  Prints two tables.

1. offline: one ``simulate.run_digital`` of the Fig. 4 scenario (config/fig4_disk_a1.yaml)
   over ``--steps`` samples (default 1e6, i.e. duration = 1e6 h = 5000 s): wall seconds
   with and without loading the compiled kernels, steps/s, the peak resident memory of
   this process, and whether the final state is finite.

2. realtime: the source-seeking graph (plant ``mode: realtime``, 200 Hz, real time)
   for ``--minutes`` minutes with the recorder (``esdi run --bag`` through
   :mod:`esdi_ros.launch`, one process per node).  The resident memory (VmRSS of
   /proc/PID/status) of every process -- each node's and this one, the launcher --
   is sampled every ``--sample`` s; the table gives, per process, the RSS at the
   end of the first ``--warmup`` s (default 60: start-up, imports and DDS discovery
   excluded), at the last sample and at most, and the growth last / warm-up (goal of
   the issue: < 5 %).  Then the bag: the message count of every recorded topic
   against the run's steps (``/clock`` may carry one more, the plant's final t_N),
   and per topic the samples k missing, duplicated and off the grid t_k = k h as
   ``esdi check`` counts them from the log times (for unstamped topics the recorder's
   /clock time: a recorder that falls behind /clock shows as duplicates and a gap).

The domain is $ROS_DOMAIN_ID if set, else one free domain; discovery stays on this
machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.  A free domain may be taken
later by a test session (test/conftest.py picks 1 + pid mod 200) whose graph then talks to
this one (more messages than steps; the bag table says so): for a long soak on a shared
machine set ROS_DOMAIN_ID to one in 201..232.  The bag is written to a
temporary directory and removed at the end (``--keep`` keeps it).  Exit code 0 when the
run completed and every topic is complete, 1 otherwise; the memory goal is reported
("met" / "NOT met"), not enforced.  Tiny run (``make test``): ``--steps 2000 --minutes
0.1 --sample 1 --warmup 2``.

    .venv/bin/python bench/soak.py [--steps 1000000] [--minutes 10] [--sample 10] [--warmup 60]
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GOAL_GROWTH = 0.05          # RSS growth after the warm-up (fraction)


def rss_kb(pid: int) -> int | None:
    """VmRSS of process ``pid`` in kB (None once it has exited)."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii', errors='replace') as fh:
            for line in fh:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


def offline(steps: int) -> dict:
    """One compiled digital run of ``steps`` samples (table 1)."""
    import numpy as np

    from esdi_ros.core import scenario, simulate
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml')
    t0 = time.perf_counter()
    from esdi_ros.core import compiled                  # load (or compile) the kernels before the clock
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr = simulate.run_digital(sc, steps * sc.h)
    wall = time.perf_counter() - t0
    q = np.asarray(tr.q)
    del compiled
    return {'steps': len(q), 'h': sc.h, 'load_s': load_s, 'wall_s': wall,
            'compute_s': tr.compute_s, 'steps_per_s': steps / tr.compute_s if tr.compute_s > 0 else math.nan,
            'peak_rss_mb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            'finite': bool(np.all(np.isfinite(q))), 'final': [float(x) for x in tr.final['q']]}


class Sampler(threading.Thread):
    """Samples the RSS of every process of ``graph`` (and of this one, ``launcher``)
    every ``period`` s from the moment they start until the plant has finished."""

    def __init__(self, graph, period: float):
        super().__init__(daemon=True)
        self.graph, self.period = graph, period
        self.samples: dict = {}                 # process -> [(s since start, kB)]
        self.t0 = None
        self.done = threading.Event()

    def run(self):
        while not self.graph.procs and not self.done.is_set():
            time.sleep(0.05)
        self.t0 = time.monotonic()
        while not self.done.is_set():
            t = time.monotonic() - self.t0
            pids = {name: p.pid for name, p in list(self.graph.procs.items())}
            pids['launcher'] = os.getpid()
            for name, pid in pids.items():
                kb = rss_kb(pid)
                if kb is not None:
                    self.samples.setdefault(name, []).append((t, kb))
            if self.graph.plant in self.graph.status.finished:
                return
            self.done.wait(self.period)


def growth_rows(samples: dict, warmup: float) -> list:
    """(process, RSS at warm-up MB, last MB, max MB, growth fraction, samples) per process:
    the baseline is the first sample at or after ``warmup`` s (the last one if the run
    was shorter)."""
    rows = []
    for name, s in samples.items():
        after = [kb for t, kb in s if t >= warmup] or [s[-1][1]]
        base, last = after[0], after[-1]
        rows.append((name, base / 1024, last / 1024, max(kb for _, kb in s) / 1024, (last - base) / base, len(s)))
    return rows


def realtime(minutes: float, period: float, warmup: float, bag_dir: Path) -> dict:
    """The realtime graph with the recorder (table 2)."""
    from esdi_ros import launch
    from esdi_ros.commands.bag import recorder_node
    from esdi_ros.core import checks, recording, scenario
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml')
    sc = sc.with_values('plant', duration=minutes * 60.0, mode='realtime', real_time_factor=1.0)
    bag = bag_dir / 'soak'
    g = launch.Graph(sc, [recorder_node(bag)], run_dir=bag_dir / 'run', progress=False)
    sampler = Sampler(g, period)
    sampler.start()
    try:
        res = g.run()
    finally:
        sampler.done.set()
        sampler.join()
    out = {'result': res, 'steps': sc.steps, 'bag': bag, 'rows': growth_rows(sampler.samples, warmup)}
    if not res.ok or not bag.exists():
        return out
    run = recording.read_run(bag)
    out['counts'] = {run.series[rel].topic if rel in run.series else rel: (len(run.series[rel]) if rel in run.series
                                                                            else 0) for rel in run.topics}
    out['checks'], _, out['whole'] = checks.message_checks(run, sc.h)
    return out


def complete(counts: dict, steps: int) -> bool:
    """Every topic has one message per step (``/clock`` may have the final t_N too)."""
    return bool(counts) and all(n == steps or (t == '/clock' and n == steps + 1) for t, n in counts.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--steps', type=int, default=1_000_000, help='samples of the offline run (default 1e6; 0: skip)')
    ap.add_argument('--minutes', type=float, default=10.0, help='minutes of the realtime run (default 10; 0: skip)')
    ap.add_argument('--sample', type=float, default=10.0, help='seconds between RSS samples (default 10)')
    ap.add_argument('--warmup', type=float, default=60.0,
                    help='seconds after the start that the growth is measured from (default 60)')
    ap.add_argument('--keep', action='store_true', help='keep the bag and the run directory (printed)')
    args = ap.parse_args(argv)
    if args.steps < 0 or args.minutes < 0 or args.sample <= 0 or args.warmup < 0:
        ap.error('--steps and --minutes must be >= 0, --sample > 0, --warmup >= 0')

    def on_term(signum, frame):                   # SIGTERM: run the finally blocks (stop the nodes)
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, on_term)

    from esdi_ros import launch
    domain = launch.choose_domain_id(None)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print(f'bench/soak.py: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, ROS_DOMAIN_ID {domain}',
          flush=True)
    code = 0
    if args.steps:
        o = offline(args.steps)
        print(f'offline: {args.steps} steps of h = {o["h"]:g} s ({args.steps * o["h"]:g} s simulated), compiled loop')
        print(f'  {"case":24s} {"load s":>8s} {"wall s":>8s} {"compute s":>10s} {"steps/s":>12s} {"peak RSS MB":>12s}')
        print(f'  {"run_digital":24s} {o["load_s"]:8.2f} {o["wall_s"]:8.2f} {o["compute_s"]:10.3g} '
              f'{o["steps_per_s"]:12.4g} {o["peak_rss_mb"]:12.1f}')
        q = o['final']
        print(f'  final state q = ({q[0]:.6g}, {q[1]:.6g}) m, finite: {"yes" if o["finite"] else "NO"}', flush=True)
        if not o['finite']:
            code = 1
    if args.minutes:
        work = Path(tempfile.mkdtemp(prefix='esdi_bench_soak_'))
        try:
            r = realtime(args.minutes, args.sample, args.warmup, work)
            res = r['result']
            if not res.ok:
                print(f'bench/soak.py: error: the realtime run failed: {res.message} (logs in {res.run_dir})',
                      file=sys.stderr)
                args.keep = True
                return 1
            s = res.summary
            print(f'realtime: {args.minutes:g} min at {s["target_rate_hz"]:g} Hz with the recorder, one process per '
                  f'node; {r["steps"]} steps, achieved {s["achieved_rate_hz"]:.1f} Hz, late_fraction '
                  f'{s["late_fraction"]:.4f}; RSS every {args.sample:g} s, growth from {args.warmup:g} s to the end '
                  f'(goal < {GOAL_GROWTH:.0%})')
            print(f'  {"process":14s} {"RSS warm MB":>11s} {"RSS end MB":>10s} {"max MB":>8s} {"growth %":>9s} '
                  f'{"samples":>8s}')
            for name, base, last, peak, grow, n in r['rows']:
                print(f'  {name:14s} {base:11.1f} {last:10.1f} {peak:8.1f} {100 * grow:9.2f} {n:8d}')
            worst = max(r['rows'], key=lambda x: x[4])
            print(f'  goal: largest growth = {100 * worst[4]:.2f} % ({worst[0]}) '
                  f'(< {100 * GOAL_GROWTH:g} %: {"met" if worst[4] < GOAL_GROWTH else "NOT met"})')
            counts = r.get('counts', {})
            ok = complete(counts, r['steps']) and r.get('whole', False)
            print(f'bag: {len(counts)} topics, {r["steps"]} steps; log times on the grid t_k = k h (esdi check)')
            print(f'  {"topic":14s} {"messages":>10s} {"- steps":>7s} {"missing k":>9s} {"duplicate k":>11s} '
                  f'{"off grid":>8s}')
            for (topic, n), c in zip(counts.items(), r['checks'].values()):
                print(f'  {topic:14s} {n:10d} {n - r["steps"]:+7d} {c.missing:9d} {c.duplicates:11d} {c.off_grid:8d}')
            print(f'  complete: {"yes" if ok else "NO"} (one message per step on every topic; no gaps, duplicates '
                  'or off-grid times)', flush=True)
            if any(n > r['steps'] + (t == '/clock') for t, n in counts.items()):
                print('  more messages than steps: another graph ran on this ROS domain (set ROS_DOMAIN_ID to '
                      'one no one else uses, e.g. in 201..232)')
            if not ok:
                args.keep = True
                code = 1
        finally:
            if args.keep:
                print(f'bench/soak.py: kept {work}', file=sys.stderr)
            else:
                shutil.rmtree(work, ignore_errors=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
