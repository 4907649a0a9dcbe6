"""``esdi check BAG``: where a recorded run ended, whether it converged, whether the
recording is whole, and (with --scenario / --resimulate) whether it matches an offline
re-simulation.  Either graph: source seeking (orbit centre, psi_bar_M) or classical ES
(mean of theta_hat over the last dither period, psi_bar_a of the final amplitude; see
:mod:`esdi_ros.core.checks`).  Exit code 0: every check passed, 1: a check failed, 2:
bad input."""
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
    p.add_argument('--expect', choices=checks.EXPECT, default='converged',
                   help='the outcome that passes: converged (default), trapped (ends near a local '
                        'maximum of psi_bar_M / psi_bar_a that is not the global one: source seeking, not the '
                        'global maximum of psi; classical ES, not the global maximizer of psi_bar_a) or any')
    p.add_argument('--namespace', default=None, help="the graph's namespace in the bag (default: the only one)")


def load_run(args):
    from ..core import recording, scenario
    run = recording.read_run(args.bag, args.namespace)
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
    run_, resim = load_run(args)
    report = checks.check_run(run_, resim, args.tolerance, args.match_tolerance, args.expect)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(summary(report))
    return 0 if report['passed'] else 1


def summary(r: dict) -> str:
    """The report as text (:func:`esdi_ros.core.checks.summary`)."""
    return checks.summary(r)
