"""``esdi simulate``: run a scenario offline, without ROS.

A fleet file (:mod:`esdi_ros.core.fleet`: ``esdi.robots`` lists the robots' namespaces)
runs every robot's loop, one run each (:func:`esdi_ros.core.simulate.run_fleet`), and
prints a report per robot (``--json``: {namespace: report}); ``--bag`` writes the fleet's
ONE bag, every robot's topics under its namespace and one /clock
(:func:`esdi_ros.core.recording.write_fleet`).  ``--namespace NS`` runs a single-robot
scenario as robot NS: its bag's topics under /NS."""
from __future__ import annotations

import json
import sys

import numpy as np

from . import add_namespace_argument, add_scenario_arguments, load_fleet, load_scenario
from ..core.errors import ParameterError

NAME = 'simulate'
HELP = ('run the digital loop of the node graph without ROS (or the continuous / averaged model); '
        'report the final orbit centre, radius and distance to the source')


def add_arguments(p):
    add_scenario_arguments(p)
    model = p.add_mutually_exclusive_group()
    model.add_argument('--continuous', action='store_true',
                       help='integrate the continuous-time model (eq. 25 / eq. 6) with solve_ivp instead')
    model.add_argument('--averaged', action='store_true', help='integrate the averaged system (eq. 33 / eq. 16)')
    p.add_argument('--method', default='RK45', choices=('RK45', 'DOP853', 'Radau', 'LSODA'),
                   help='solve_ivp method for --continuous (default RK45)')
    p.add_argument('--rtol', type=float, default=1e-8, help='solve_ivp rtol (default 1e-8)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.add_argument('--bag', metavar='PATH', help='digital model: also write the run as a rosbag2 bag (MCAP), '
                   'the same topics, types and time stamps as a lockstep run of the node graph records (a fleet '
                   'file: one bag, every robot\'s topics under its namespace, one /clock)')
    add_namespace_argument(p)
    batch = p.add_argument_group('batch mode (source seeking; many trajectories, compiled, in threads)')
    batch.add_argument('--grid', nargs=5, type=float, metavar=('X0', 'X1', 'Y0', 'Y1', 'N'),
                       help='basin map: N x N initial positions on [X0, X1] x [Y0, Y1]')
    batch.add_argument('--scales', nargs=3, type=float, metavar=('S0', 'S1', 'N'),
                       help='sweep the dither size: N scale factors of u from S0 to S1 (disk: radii S a)')
    batch.add_argument('--tolerance', type=float, default=0.5,
                       help='batch: a run reaches the global maximum if its centre is this close (m)')
    batch.add_argument('--save', metavar='FILE.npz', help='batch: save the per-run results')
    batch.add_argument('--png', metavar='FILE', help='batch: draw the basin map (--grid) or the outcome '
                       'against the dither scale (--scales)')
    batch.add_argument('--threads', type=int, metavar='N',
                       help='batch on this machine: threads (default: every CPU)')
    dask = p.add_argument_group('sweeps on Dask (a batch\'s chunks of trajectories as tasks)')
    where = dask.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, metavar='N',
                       help='run the sweep on a local Dask cluster of N worker processes (one thread each)')
    where.add_argument('--scheduler', metavar='ADDRESS',
                       help='run the sweep on the Dask cluster whose scheduler is at ADDRESS (tcp://HOST:PORT)')
    dask.add_argument('--chunk', type=int, metavar='B',
                      help='trajectories per task (default: B / (4 x workers))')


def run(args) -> int:
    fl = _fleet(args)
    if fl is not None:
        return _fleet_run(fl, args)
    sc = load_scenario(args)
    if args.grid or args.scales:
        if args.bag:
            raise ParameterError('--bag records one run; it cannot be combined with --grid / --scales')
        return _batch(sc, args)
    _one_run_only(args)
    from ..core import simulate as sim
    if args.continuous:
        tr = sim.run_continuous(sc, method=args.method, rtol=args.rtol, atol=args.rtol * 1e-2)
    elif args.averaged:
        tr = sim.run_averaged(sc)
    else:
        tr = sim.run_digital(sc)
    if args.bag:
        if tr.kind != 'digital':
            raise ParameterError('--bag records the digital model; drop --continuous / --averaged')
        from ..core import recording
        recording.write_trajectory(args.bag, tr)
    report = _report(tr, args.bag)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print('\n'.join(_report_lines(report)))
    return 0


def _one_run_only(args):
    """The flags of a sweep are refused without --grid / --scales; an existing --bag is
    refused before anything runs."""
    for flag in ('workers', 'scheduler', 'chunk', 'threads', 'png', 'save'):
        if getattr(args, flag) is not None:
            raise ParameterError(f'--{flag} belongs to a sweep: give --grid or --scales')
    if args.bag:
        import os

        from ..core import bag
        if os.path.lexists(args.bag):
            raise bag.BagExistsError(f'--bag {args.bag}: already exists; refusing to overwrite a bag '
                                     '(choose another path or remove it)')
        if args.continuous or args.averaged:
            raise ParameterError('--bag records the digital model; drop --continuous / --averaged')


def _report(tr, bag_path=None, namespace=None) -> dict:
    """``esdi simulate``'s report of one run (one robot's of a fleet: with its namespace)."""
    from ..core import simulate as sim
    sc = tr.scenario
    report = {'scenario': sc.source, 'model': tr.kind, 'duration_s': float(tr.t[-1] + sc.h),
              'steps': len(tr.t), 'compute_s': tr.compute_s}
    if namespace is not None:
        report['namespace'] = namespace
    if bag_path:
        report['bag'] = bag_path
    report.update(sim.report(tr))
    return report


def _report_lines(r) -> list:
    lines = [f"{r['scenario']}: {r['model']} model, {r['steps']} steps, {r['duration_s']:g} s "
             f"(computed in {r['compute_s']:.3g} s)"]
    if 'namespace' in r:
        lines.append(f"  namespace        /{r['namespace']}")
    if 'centre' in r:
        c = r['centre']
        lines.append(f"  orbit centre     ({c[0]:.6g}, {c[1]:.6g}) m  (mean over the last {r['periods']} "
                     f"dither periods, t = {r['window_s'][0]:.4g} .. {r['window_s'][1]:.4g} s)")
        lines.append(f"  orbit radius     {r['radius']:.6g} m")
        lines.append(f"  distance to the global maximum of psi  {r['distance_to_source']:.6g} m")
    else:
        lines.append(f"  final theta_hat  {r['final_theta_hat']:.6g}")
        if 'theta_hat_mean_last_period' in r:
            lines.append(f"  mean of theta_hat over the last dither period  {r['theta_hat_mean_last_period']:.6g}")
    if 'bag' in r:
        lines.append(f"  bag              {r['bag']}")
    return lines


# --- fleets --------------------------------------------------------------------------------

def _fleet(args):
    """The :class:`~esdi_ros.core.fleet.Fleet` of a fleet file or of ``--namespace NS``
    (``--set`` and ``--duration`` applied to every robot: :func:`load_fleet`); None for a
    plain single scenario (the path above, unchanged)."""
    fl = load_fleet(args)
    if not fl.fleet and args.namespace is None:
        return None
    if args.grid or args.scales:
        what = (f'{args.scenario} is a fleet of {len(fl)} robots ({", ".join(fl.robots)})' if fl.fleet
                else '--namespace names where one run\'s topics go, and a sweep writes no bag')
        raise ParameterError(f'--grid / --scales sweep one scenario: {what}')
    return fl


def _fleet_run(fl, args) -> int:
    """Every robot of the fleet offline (module docstring): a report per robot, the
    fleet's bag."""
    from ..core import recording, simulate as sim
    _one_run_only(args)
    if args.continuous:
        trajs = sim.run_fleet(fl, 'continuous', method=args.method, rtol=args.rtol, atol=args.rtol * 1e-2)
    else:
        trajs = sim.run_fleet(fl, 'averaged' if args.averaged else 'digital')
    if args.bag:
        recording.write_fleet(args.bag, {'/' + ns: tr for ns, tr in trajs.items()}, fl)
    reports = {ns: _report(tr, args.bag, ns) for ns, tr in trajs.items()}
    if not fl.fleet:                     # one robot under --namespace: its report as a single run's
        (report,) = reports.values()
        print(json.dumps(report, indent=2) if args.json else '\n'.join(_report_lines(report)))
        return 0
    if args.json:
        print(json.dumps(reports, indent=2))
        return 0
    first = next(iter(trajs.values()))
    print(f"{fl.source}: fleet of {len(fl)} robots ({', '.join(fl.robots)}), {first.kind} model, "
          f"{len(first.t)} steps each, {first.t[-1] + fl.h:g} s (computed in "
          f"{sum(tr.compute_s for tr in trajs.values()):.3g} s)")
    for ns, r in reports.items():
        lines = _report_lines({k: v for k, v in r.items() if k not in ('namespace', 'bag')})
        for line in lines[1:]:
            print(f'{ns}: {line.strip()}')
    if args.bag:
        print(f'bag: {args.bag} (one bag: every robot\'s topics under /<robot>/, one /clock)')
    return 0


def _batch(sc, args) -> int:
    from ..core import simulate as sim
    if args.grid and args.scales:
        raise ParameterError('use either --grid or --scales')
    if args.threads is not None and (args.workers is not None or args.scheduler is not None):
        raise ParameterError('--threads sets the local batch; a Dask sweep runs one thread per worker')
    if args.chunk is not None and args.workers is None and args.scheduler is None:
        raise ParameterError('--chunk sets the tasks of a Dask sweep: give --workers or --scheduler')
    if args.grid:
        x0, x1, y0, y1, n = args.grid
        if n < 1 or n != int(n):
            raise ParameterError(f'--grid N must be a whole number >= 1, got {n:g}')
        xs, ys = np.meshgrid(np.linspace(x0, x1, int(n)), np.linspace(y0, y1, int(n)))
        kw = {'initial_positions': np.c_[xs.ravel(), ys.ravel()]}
    else:
        s0, s1, n = args.scales
        if n < 1 or n != int(n):
            raise ParameterError(f'--scales N must be a whole number >= 1, got {n:g}')
        kw = {'scales': np.linspace(s0, s1, int(n))}
    if args.workers is not None or args.scheduler is not None:
        from .. import sweeps
        if args.workers is not None:
            sweeps.check_workers(args.workers)
        else:
            sweeps.check_address(args.scheduler)
        res = sweeps.run_batch_dask(sc, **kw, workers=args.workers, scheduler=args.scheduler, chunk=args.chunk,
                                    progress=True)
        where = {'workers': args.workers} if args.workers is not None else {'scheduler': args.scheduler}
    else:
        res = sim.run_batch(sc, **kw, progress=True, threads=args.threads)
        where = {'threads': args.threads or sim.default_threads()}
    ok = res.converged(args.tolerance)
    summary = {'scenario': sc.source, 'runs': int(ok.size), 'steps': res.steps,
               'reached_global_maximum': int(ok.sum()), 'tolerance_m': args.tolerance,
               'compute_s': res.compute_s, 'trajectory_steps_per_s': res.trajectory_steps_per_s, **where}
    if args.save:
        np.savez(args.save, centre=res.centre, radius=res.radius, distance=res.distance, final_q=res.final_q,
                 initial_position=res.initial_position, scale=res.scale, converged=ok, steps=res.steps,
                 compute_s=res.compute_s)
        summary['saved'] = args.save
    if args.png:
        from ..figures import sweep_figure
        sweep_figure(sc, res, args.tolerance, args.png)
        summary['png'] = args.png
    if args.json:
        summary['runs_detail'] = [{'initial_position': res.initial_position[i].tolist(),
                                   'scale': float(res.scale[i]), 'centre': res.centre[i].tolist(),
                                   'distance_to_source': float(res.distance[i]), 'converged': bool(ok[i])}
                                  for i in range(ok.size)]
        print(json.dumps(summary, indent=2))
    else:
        print(f"{sc.source}: {summary['reached_global_maximum']} of {summary['runs']} runs reached the "
              f"global maximum (centre within {args.tolerance:g} m) after {res.steps} steps; "
              f"{res.compute_s:.3g} s, {res.trajectory_steps_per_s:.3g} trajectory-steps/s", file=sys.stdout)
    return 0
