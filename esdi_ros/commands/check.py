"""``esdi check BAG``: where a recorded run ended, whether it converged, whether the
recording is whole, and (with --scenario / --resimulate) whether it matches an offline
re-simulation.  Either graph: source seeking (orbit centre, psi_bar_M) or classical ES
(mean of theta_hat over the last dither period, psi_bar_a of the final amplitude; see
:mod:`esdi_ros.core.checks`).  Exit code 0: every check passed, 1: a check failed, 2:
bad input.

A fleet's bag (several robots, one namespace each; :func:`esdi_ros.core.recording.read_fleet`)
gets a verdict per robot (:func:`esdi_ros.core.checks.check_fleet`): text lines prefixed by
the namespace, ``--json`` {namespace: report}; exit code 1 if any robot fails.
``--namespace NS`` checks robot NS alone (as a single bag); ``--expect NS=OUTCOME`` sets
one robot's expected outcome (``--expect OUTCOME``: every robot's); ``--scenario`` then
takes a fleet file (each robot re-simulated with its own scenario)."""
from __future__ import annotations

import json

from ..core import checks

NAME = 'check'
HELP = ('check a recorded run (bag): final orbit centre and radius (classical ES: mean of theta_hat over the '
        'last dither period), distance to the global maximum of psi and to the nearest local maximum of '
        'psi_bar_M (psi_bar_a), convergence, message gaps and duplicates, optionally the deviation from an '
        'offline re-simulation; exit code 0 = passed, 1 = failed')


def add_arguments(p):
    p.add_argument('bag', help='bag directory (or .mcap file) written by the recorder or esdi simulate --bag')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    res = p.add_mutually_exclusive_group()
    res.add_argument('--scenario', metavar='FILE',
                     help='re-simulate this scenario offline and report the largest deviation from the '
                          'recorded positions (classical ES: theta_hat and state x; also used as the run\'s '
                          'scenario if the bag stores none)')
    res.add_argument('--resimulate', action='store_true',
                     help='re-simulate the scenario stored in the bag')
    p.add_argument('--set', dest='sets', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='override a parameter of the --scenario file (repeatable)')
    p.add_argument('--tolerance', type=float, default=None, metavar='X',
                   help='source seeking: converged = orbit centre within this distance of the global maximum of '
                        f'psi (default {checks.TOLERANCE:g} m); classical ES: converged = mean of theta_hat within '
                        'this distance of the global maximizer of psi_bar_a, a the final amplitude (default '
                        f'{checks.ES_TOLERANCE:g}); also the "within the final centre / mean" radius')
    p.add_argument('--match-tolerance', type=float, default=checks.MATCH_TOLERANCE, metavar='X',
                   help='largest allowed |q_bag - q_simulated| (classical ES: |theta_hat_bag - theta_hat_sim| and '
                        f'|x_bag - x_sim|) for the re-simulation check (default {checks.MATCH_TOLERANCE:g})')
    p.add_argument('--expect', action='append', default=[], metavar='[NS=]OUTCOME',
                   help='the outcome that passes: converged (default), trapped (ends near a local '
                        'maximum of psi_bar_M / psi_bar_a that is not the global one: source seeking, not the '
                        'global maximum of psi; classical ES, not the global maximizer of psi_bar_a) or any; '
                        'NS=OUTCOME: robot NS of a fleet bag (repeatable, e.g. --expect a05=trapped)')
    p.add_argument('--namespace', default=None, help="the graph's namespace in the bag (default: the only one)")


def expectations(values) -> tuple:
    """``--expect`` values -> (the outcome of every robot not named, {namespace: outcome})."""
    default, per = 'converged', {}
    for v in values:
        ns, sep, outcome = v.rpartition('=')
        if outcome not in checks.EXPECT:
            raise checks.CheckError(f'--expect {v}: expected [NS=]OUTCOME, OUTCOME one of {", ".join(checks.EXPECT)}')
        if sep:
            per[ns.strip('/')] = outcome
        else:
            default = outcome
    return default, per


def load_run(args, run=None):
    """The run to check (``run``, else the bag's at ``--namespace``) and the scenario to
    re-simulate (None: none)."""
    from ..core import recording, scenario
    run = recording.read_run(args.bag, args.namespace) if run is None else run
    resim = None
    if args.scenario:
        resim = scenario.load(args.scenario, args.sets)
        if run.scenario is None:
            run.scenario = resim
    elif args.sets:
        raise checks.CheckError('--set applies to a --scenario file; give --scenario')
    elif args.resimulate:
        resim = run.scenario
    return run, resim


def run(args) -> int:
    from ..core import recording
    default, per = expectations(args.expect)
    single = None
    if args.namespace is None:
        runs = recording.read_fleet(args.bag)
        if recording.is_fleet(runs):
            return _fleet(args, runs, default, per)
        (single,) = runs.values()
    run_, resim = load_run(args, single)
    ns = run_.namespace.strip('/')
    for other in set(per) - {ns}:
        raise checks.CheckError(f'--expect {other}=...: the bag holds one robot, in namespace /{ns}')
    report = checks.check_run(run_, resim, args.tolerance, args.match_tolerance, per.get(ns, default))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(summary(report))
    return 0 if report['passed'] else 1


def _fleet(args, runs: dict, default: str, per: dict) -> int:
    """Every robot of a fleet's bag (module docstring)."""
    resim = None
    if args.scenario:
        resim = _fleet_scenarios(args, runs)
        for ns, run in runs.items():
            if run.scenario is None:
                run.scenario = resim[ns]
    elif args.sets:
        raise checks.CheckError('--set applies to a --scenario file; give --scenario')
    elif args.resimulate:
        resim = {ns: run.scenario for ns, run in runs.items()}
    reports = checks.check_fleet(runs, resim, args.tolerance, args.match_tolerance,
                                 {ns: per.get(ns, default) for ns in runs} | per)
    if args.json:
        print(json.dumps(reports, indent=2))
    else:
        print(checks.fleet_summary(reports))
    return 0 if checks.fleet_passed(reports) else 1


def _fleet_scenarios(args, runs: dict) -> dict:
    """{namespace: Scenario} of ``--scenario`` for a fleet's bag: a fleet file naming
    every robot of the bag."""
    from ..core import fleet
    fl = fleet.load(args.scenario, args.sets)
    missing = [ns for ns in runs if ns not in fl.robots]
    if not fl.fleet or missing:
        has = f'a fleet of {", ".join(fl.robots)}' if fl.fleet else 'one robot\'s scenario'
        raise checks.CheckError(f'--scenario {args.scenario}: {has}, but the bag holds the robots '
                                f'{", ".join(runs)}: give their fleet file, or check one robot with --namespace NS')
    return {ns: fl.robots[ns] for ns in runs}


def summary(r: dict) -> str:
    """The report as text (:func:`esdi_ros.core.checks.summary`)."""
    return checks.summary(r)
