"""Offline benchmark: the compiled digital loop against the straightforward RK45 anchor, the
batch against a bare compiled kernel, and Dask sweeps of 1 and 2 workers.

Measured side by side in one run on the Fig. 4 scenario (config/fig4_disk_a1.yaml, Section
4.3, h = 1/200 s):

1. one trajectory over 200 s (40 000 samples):

   * ``digital (compiled loop)``: ``simulate.run_digital``, its ``compute_s`` (the loop
     kernel alone; the kernels are compiled and loaded before the clock starts);
   * ``digital (interpreted)``: the same loop interpreted, the nodes' per-message calls;
   * ``RK45 anchor (plain floats)``: the straightforward anchor -- ``solve_ivp`` RK45 at
     rtol 1e-6, atol 1e-9 on eq. (25) for the disk (eq. 34) written with ``math.cos`` /
     ``math.exp`` on plain floats in the right-hand side (this file's ``anchor_rhs``);
   * ``solve_ivp RK45 (project rhs)``: ``simulate.run_continuous`` (the project's
     right-hand side, through the kernels) at the same tolerances;

2. a batch (a grid of initial positions on [-10, 10]^2, the basin-map use case):
   ``simulate.run_batch`` over every CPU, and ``bare kernel``: the same step kernels in a
   minimal compiled loop that stores nothing (no orbit sums, no buffers), run on the same
   threads and chunks, in trajectory-steps per second; and ``the field alone``: psi
   evaluated at independent points (``compiled.psi_points``) on the same threads, the
   ceiling of any batch, which evaluates psi once per trajectory-step (for Fig. 4 libm's
   cos, cos and exp: measured 41, 41 and 14 ns per call in C here on 2026-12-16);

3. Dask sweeps (``esdi_ros.sweeps.run_batch_dask``) of the same size on a LocalCluster of 1
   and of 2 worker processes of one thread each (cluster start excluded), beside the local
   batch.

Goals (issue 10): the digital loop >= 100x the RK45 anchor; the batch >= 3e7
trajectory-steps/s and >= 0.8x the bare kernel; 2 Dask workers >= 1.6x one worker for a
sweep of >= 4e8 trajectory-steps.  Timings are the best of ``--repeat`` runs (the machine is
shared; the load average is printed).  Tiny run (``make test``): ``--steps 200 --repeat 1
--batch 16 --batch-duration 1 --sweep 16 --sweep-duration 1``.

    .venv/bin/python bench/offline.py [--duration 200 | --steps N] [--batch 10000] [--batch-duration 20]
                                      [--sweep 10000] [--sweep-duration 200] [--no-dask]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from scipy.integrate import solve_ivp

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from esdi_ros.core import compiled, scenario, simulate as sim  # noqa: E402

GOAL_ANCHOR, GOAL_BATCH, GOAL_BARE, GOAL_DASK, GOAL_SWEEP_SIZE = 100.0, 3e7, 0.8, 1.6, 4e8


def best_of(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def anchor_rhs(sc):
    """eq. (25) with the disk force of eq. (34), f = a (-mu/eps^2 + 2 c/a^2 (y - eta))
    [cos(t/eps), sin(t/eps)], and psi of eq. (36), on plain floats with ``math``."""
    p, hp, c = sc.node('plant'), sc.node('highpass'), sc.node('controller')
    m, kappa, omega_h = p['mass'], p['damping'], hp['omega_h']
    eps, gain, mu, a = c['epsilon'], c['c'], c['mu'], c['manifold.radius']
    f0 = sc.field()
    base, ripple, k, length2 = f0.base, f0.ripple, f0.wavenumber, f0.length ** 2
    cos, sin, exp = math.cos, math.sin, math.exp

    def rhs(t, x):
        q1, q2, v1, v2, eta = x
        y = (base + ripple * (cos(k * q1) + cos(k * q2))) * exp(-(q1 * q1 + q2 * q2) / length2)
        s = a * (-mu / (eps * eps) + 2.0 * gain / (a * a) * (y - eta))
        tau = t / eps
        return [v1, v2, (s * cos(tau) - kappa * v1) / m, (s * sin(tau) - kappa * v2) / m, omega_h * (y - eta)]
    x0 = [*p['initial_position'], *p['initial_velocity'], hp['eta0']]
    return rhs, x0


def run_anchor(sc, duration):
    rhs, x0 = anchor_rhs(sc)
    n = int(round(duration / sc.h))
    t = np.arange(n) * sc.h
    sol = solve_ivp(rhs, (0.0, t[-1]), x0, method='RK45', t_eval=t, rtol=1e-6, atol=1e-9)
    assert sol.success, sol.message
    return sol.y[0:2].T


def _bare(k0, k1, h, x, pc, hp_decay, fkind, fp, lp, kw, cr, ci):
    """The batch's step with nothing stored: per sample the dither terms once, then every
    trajectory's psi, force, plant step and filter step (the compiled kernels)."""
    gain = lp[4]
    for k in range(k0, k1):
        t1, t2, t3, t4 = compiled.dither_terms(lp, kw, cr, ci, k * h, (k + 1) * h)
        for b in range(x.shape[0]):
            q1, q2, v1, v2, eta = x[b, 0], x[b, 1], x[b, 2], x[b, 3], x[b, 4]
            y = compiled.psi(fkind, fp, q1, q2)
            f1, f2 = compiled.force(t1, t2, t3, t4, gain, y - eta, 1.0)
            q1, q2, v1, v2 = compiled.plant_step(q1, q2, v1, v2, f1, f2, pc)
            x[b, 0], x[b, 1], x[b, 2], x[b, 3], x[b, 4] = q1, q2, v1, v2, compiled.highpass_step(eta, y, hp_decay)


def bare_kernel():
    from numba import njit
    return njit(nogil=True)(_bare)


def run_bare(kernel, problem, threads):
    states = [problem.initial_state(lo, hi) for lo, hi in sim.chunk_bounds(problem.size, threads)]
    args = (problem.h, problem.pc, problem.hp_decay, *problem.field, *problem.law)
    kernel(0, 1, problem.h, states[0].x[:1].copy(), *args[1:])            # compile outside the clock
    t0 = time.perf_counter()
    with ThreadPoolExecutor(len(states)) as pool:
        for k0 in range(0, problem.steps, sim.BATCH_SLICE):
            k1 = min(problem.steps, k0 + sim.BATCH_SLICE)
            for f in [pool.submit(kernel, k0, k1, problem.h, st.x, *args[1:]) for st in states]:
                f.result()
    return time.perf_counter() - t0


def run_field_alone(problem, threads, points: int = 2_000_000) -> float:
    """psi evaluations per second of the batch's field alone (``compiled.psi_points``: one
    psi per point, the points independent of each other, nothing else), on the batch's
    threads: every trajectory-step evaluates psi once, so the batch cannot go faster than
    this (for Fig. 4: cos, cos, exp of libm and a few flops)."""
    kind, p = problem.field
    rng = np.random.default_rng(0)
    xs = [rng.uniform(-10, 10, (2, points // threads)) for _ in range(threads)]
    outs = [np.empty(points // threads) for _ in range(threads)]
    compiled.psi_points(kind, p, xs[0][0, :10].copy(), xs[0][1, :10].copy(), outs[0][:10])   # loaded outside the clock
    args = [(kind, p, np.ascontiguousarray(x[0]), np.ascontiguousarray(x[1]), o) for x, o in zip(xs, outs)]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(threads) as pool:
        for f in [pool.submit(compiled.psi_points, *a) for a in args]:
            f.result()
    return threads * (points // threads) / (time.perf_counter() - t0)


def grid(n):
    side = int(round(np.sqrt(n)))
    xs, ys = np.meshgrid(np.linspace(-10, 10, side), np.linspace(-10, 10, side))
    return np.c_[xs.ravel(), ys.ravel()]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--scenario', default=str(ROOT / 'config' / 'fig4_disk_a1.yaml'))
    p.add_argument('--duration', type=float, default=200.0, help='single-trajectory horizon (s)')
    p.add_argument('--steps', type=int, help='single-trajectory steps (instead of --duration)')
    p.add_argument('--batch', type=int, default=10000, help='batch size (a square number)')
    p.add_argument('--batch-duration', type=float, default=20.0, help='batch horizon (s)')
    p.add_argument('--sweep', type=int, default=10000, help='Dask sweep size (a square number)')
    p.add_argument('--sweep-duration', type=float, default=200.0, help='Dask sweep horizon (s)')
    p.add_argument('--no-dask', action='store_true', help='skip the Dask sweeps')
    p.add_argument('--repeat', type=int, default=3, help='timings are the best of this many runs')
    p.add_argument('--json', action='store_true')
    args = p.parse_args(argv)

    sc = scenario.load(args.scenario)
    if args.steps is not None:
        args.duration = args.steps * sc.h
    if min(args.duration, args.batch_duration, args.sweep_duration) < sc.h or min(args.batch, args.sweep) < 1 \
            or args.repeat < 1:
        p.error('--duration / --steps, --batch(-duration), --sweep(-duration) and --repeat must give at least one step')
    n = int(round(args.duration / sc.h))
    rows, centres = {}, {}
    runs = [sim.run_digital(sc, args.duration) for _ in range(args.repeat)]
    rows['digital (compiled loop)'] = min(r.compute_s for r in runs)
    centres['digital (compiled loop)'] = runs[0].q[-1]
    tr = sim.run_digital(sc, args.duration, per_node=True)
    rows['digital (interpreted)'], centres['digital (interpreted)'] = tr.compute_s, tr.q[-1]
    t, q = best_of(lambda: run_anchor(sc, args.duration), max(1, args.repeat - 1))
    rows['RK45 anchor (plain floats)'], centres['RK45 anchor (plain floats)'] = t, q[-1]
    tr = sim.run_continuous(sc, args.duration, method='RK45', rtol=1e-6, atol=1e-9)
    rows['solve_ivp RK45 (project rhs)'], centres['solve_ivp RK45 (project rhs)'] = tr.compute_s, tr.q[-1]
    digital = rows['digital (compiled loop)']

    threads = sim.default_threads()
    q0 = grid(args.batch)
    problem = sim.batch_problem(sc, initial_positions=q0, duration=args.batch_duration)
    batch = min((sim.run_batch(sc, initial_positions=q0, duration=args.batch_duration)
                 for _ in range(args.repeat)), key=lambda r: r.compute_s)
    kernel = bare_kernel()
    t_bare = min(run_bare(kernel, problem, threads) for _ in range(args.repeat))
    size = problem.size * problem.steps
    field_alone = max(run_field_alone(problem, threads) for _ in range(args.repeat))
    report = {
        'scenario': args.scenario, 'h_s': sc.h, 'duration_s': args.duration, 'steps': n,
        'load_average': os.getloadavg(), 'cpus': threads,
        'single': {k: {'seconds': v, 'steps_per_s': n / v, 'x_digital': v / digital,
                       'final_q': [float(x) for x in centres[k]]} for k, v in rows.items()},
        'batch': {'trajectories': problem.size, 'steps': problem.steps, 'threads': threads,
                  'batch_per_s': batch.trajectory_steps_per_s, 'bare_per_s': size / t_bare,
                  'batch_over_bare': batch.trajectory_steps_per_s / (size / t_bare),
                  'field_alone_per_s': field_alone},
    }
    sweep = None
    if not args.no_dask:
        from esdi_ros import sweeps
        q1 = grid(args.sweep)
        sweep = {'trajectories': int(q1.shape[0]), 'steps': int(round(args.sweep_duration / sc.h))}
        sweep['trajectory_steps'] = sweep['trajectories'] * sweep['steps']
        local = sim.run_batch(sc, initial_positions=q1, duration=args.sweep_duration)
        sweep[f'local batch ({threads} threads)'] = local.compute_s
        for w in (1, 2):
            with sweeps.Cluster(workers=w) as cl:
                res = sweeps.run_batch_dask(sc, initial_positions=q1, duration=args.sweep_duration, cluster=cl)
            assert np.array_equal(res.final_q, local.final_q), 'a Dask sweep differs from the local batch'
            sweep[f'dask {w} worker{"s" if w > 1 else ""}'] = res.compute_s
        sweep['two_over_one'] = sweep['dask 1 worker'] / sweep['dask 2 workers']
        report['dask'] = sweep
    anchor = rows['RK45 anchor (plain floats)'] / digital
    report['goals'] = {'digital_over_anchor': anchor, 'digital_met': anchor >= GOAL_ANCHOR,
                       'batch_met': batch.trajectory_steps_per_s >= GOAL_BATCH,
                       'batch_over_bare_met': report['batch']['batch_over_bare'] >= GOAL_BARE}
    if sweep:
        report['goals']['dask_met'] = (sweep['two_over_one'] >= GOAL_DASK
                                       and sweep['trajectory_steps'] >= GOAL_SWEEP_SIZE)
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    _print(report, args, n, sc)
    return 0


def _met(ok):
    return 'met' if ok else 'NOT met'


def _print(report, args, n, sc):
    print(f'{pathlib.Path(args.scenario).name}: {n} steps of h = {sc.h:g} s ({args.duration:g} s); '
          f'load average {report["load_average"][0]:.2f}; {report["cpus"]} CPUs')
    print(f'  {"method":30s} {"time [s]":>10s} {"steps/s":>10s} {"x digital":>10s}  final q [m]')
    for k, v in report['single'].items():
        q = v['final_q']
        print(f'  {k:30s} {v["seconds"]:10.4g} {v["steps_per_s"]:10.3g} {v["x_digital"]:10.4g}  '
              f'({q[0]:+.3e}, {q[1]:+.3e})')
    b = report['batch']
    print(f'  batch: {b["trajectories"]} trajectories x {b["steps"]} steps on {b["threads"]} threads')
    print(f'    run_batch {b["batch_per_s"]:.3g} trajectory-steps/s')
    print(f'    bare kernel {b["bare_per_s"]:.3g} trajectory-steps/s')
    print(f'    run_batch / bare kernel {b["batch_over_bare"]:.3f}')
    print(f'    the field alone (psi_points) {b["field_alone_per_s"]:.3g} evaluations/s: the ceiling of any batch '
          f'(one psi per trajectory-step); goal {GOAL_BATCH:.0e} / ceiling {GOAL_BATCH / b["field_alone_per_s"]:.2f}')
    if 'dask' in report:
        d = report['dask']
        print(f'  Dask sweep: {d["trajectories"]} trajectories x {d["steps"]} steps = {d["trajectory_steps"]:.3g} '
              'trajectory-steps (cluster start excluded)')
        for k, v in d.items():
            if k.startswith(('local', 'dask')):
                print(f'    {k} {v:.4g} s {d["trajectory_steps"] / v:.3g} trajectory-steps/s')
        print(f'    dask 1 worker / dask 2 workers {d["two_over_one"]:.3f}')
    g = report['goals']
    print(f'  goals: digital / RK45 anchor {g["digital_over_anchor"]:.1f}x (goal >= {GOAL_ANCHOR:g}x: '
          f'{_met(g["digital_met"])}); batch {b["batch_per_s"]:.3g}/s (goal >= {GOAL_BATCH:.0e}: '
          f'{_met(g["batch_met"])}); batch / bare {b["batch_over_bare"]:.2f} (goal >= {GOAL_BARE}: '
          f'{_met(g["batch_over_bare_met"])})')
    if 'dask_met' in g:
        d = report['dask']
        print(f'  goal: 2 Dask workers / 1 = {d["two_over_one"]:.2f} (goal >= {GOAL_DASK} for a sweep of '
              f'>= {GOAL_SWEEP_SIZE:.0e} trajectory-steps, this one {d["trajectory_steps"]:.3g}: '
              f'{_met(g["dask_met"])})')


if __name__ == '__main__':
    sys.exit(main())
