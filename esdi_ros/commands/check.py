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


def _xy(p):
    return f'({p[0]:.6g}, {p[1]:.6g})'


def _head(r: dict) -> list:
    state = 'complete' if r['complete'] else 'NOT FINISHED (read what a crash left)'
    lines = [f"{r['bag']}: {r['mode']} run of {r['scenario']}, {r['samples']} samples, "
             f"{r['duration_s']:g} s ({state})"]
    return lines + [f'  note: {n}' for n in r['notes']]


def summary(r: dict) -> str:
    """The report as text (what esdi run prints at the end): ``impl['summary']`` of the
    report's graph (:func:`ss_summary`, :func:`es_summary`)."""
    from ..core import graphs
    return graphs.graph(r['graph']).function('summary')(r)


def ss_summary(r: dict) -> str:
    """A source-seeking report as text."""
    lines = _head(r)
    lines.append(f"  orbit centre     {_xy(r['centre'])} m  (mean over the last {r['periods']} dither periods, "
                 f"t = {r['window_s'][0]:.4g} .. {r['window_s'][1]:.4g} s)")
    lines.append(f"  orbit radius     {r['radius']:.6g} m")
    lines.append(f"  global maximum of psi {_xy(r['global_maximum'])}: distance {r['distance_to_source']:.6g} m")
    which = 'the global maximum' if r['local_maximum_is_global'] else 'not the global maximum'
    found = '' if r['local_maximum_found'] else ' (the ascent did not converge)'
    lines.append(f"  nearest local maximum of psi_bar_M {_xy(r['local_maximum_psi_bar'])} ({which}){found}: "
                 f"distance {r['distance_to_local_maximum']:.6g} m")
    tol = r['tolerance_m']
    lines += _convergence(r, 'the global maximum', f'{tol:g} m', 'q', 'centre', '.4g')
    if 'resimulation' in r:
        s = r['resimulation']
        lines.append(f"  re-simulation of {s['scenario']}: max |q_bag - q_sim| = {s['max_deviation_m']:.3g} m "
                     f"at t = {s['at_s']:.4g} s (tolerance {s['tolerance_m']:g} m)")
    return '\n'.join(lines + _tail(r))


def es_summary(r: dict) -> str:
    """A classical-ES report as text."""
    lines = _head(r)
    over = (f"the last {r['periods']} dither period{'s' if r['periods'] > 1 else ''}" if r['periods']
            else 'the whole run')
    lines.append(f"  theta_hat        mean {r['theta_hat_mean']:.6g} over {over} "
                 f"(t = {r['window_s'][0]:.6g} .. {r['window_s'][1]:.6g} s), "
                 f"range {r['theta_hat_range'][0]:.4g} .. {r['theta_hat_range'][1]:.4g}, final {r['theta_hat_final']:.6g}")
    decay = ' (shrinking: a\' = -eps^2 a)' if r['amplitude_decay'] else ''
    lines.append(f"  amplitude        a = {r['amplitude_final']:.6g} at the end{decay}")
    lines.append(f"  global maximizer of psi {r['psi_maximizer']:.6g}: distance {r['distance_to_psi_maximizer']:.6g}")
    maxima = ', '.join(f'{m:.6g}' for m in r['psi_bar_maxima']) or 'none'
    a3 = 'holds' if r['assumption_3_holds'] else 'does not hold'
    if r['psi_bar_maximizer'] is not None:
        lines.append(f"  global maximizer of psi_bar_a {r['psi_bar_maximizer']:.6g}: distance "
                     f"{r['distance_to_psi_bar_maximizer']:.6g}  (maxima of psi_bar_a: {maxima}; Assumption 3 {a3})")
    if r['local_maximum_found']:
        which = 'the global one' if r['local_maximum_is_global'] else 'not the global one'
        lines.append(f"  local maximizer of psi_bar_a uphill of the mean {r['local_maximum_psi_bar']:.6g} ({which}): "
                     f"distance {r['distance_to_local_maximum']:.6g}")
    lines += _convergence(r, 'the global maximizer of psi_bar_a', f"{r['tolerance']:g}", 'theta_hat', 'mean', '.6g')
    if 'resimulation' in r:
        s = r['resimulation']
        dev = {k: 'n/a' if s[f'max_deviation_{k}'] is None else f"{s[f'max_deviation_{k}']:.3g}"
               for k in ('theta_hat', 'state')}
        lines.append(f"  re-simulation of {s['scenario']}: max |theta_hat_bag - theta_hat_sim| = "
                     f"{dev['theta_hat']}, max |x_bag - x_sim| = {dev['state']} (tolerance {s['tolerance']:g})")
    return '\n'.join(lines + _tail(r))


def _convergence(r: dict, target: str, tol: str, what: str, final: str, fmt: str) -> list:
    """The "converged" and "first within" lines of a report."""
    lines = [f"  converged to {target}: {'yes' if r['converged'] else 'no'} (tolerance {tol})"]
    if r['first_within_tolerance_s'] is not None:
        stay = (f", stays within from t = {r['settled_within_tolerance_s']:{fmt}} s"
                if r['settled_within_tolerance_s'] is not None else ', but is outside again at the end')
        lines.append(f"  one-period mean of {what} first within {tol} of the final {final} at "
                     f"t = {r['first_within_tolerance_s']:{fmt}} s{stay}")
    return lines


def _tail(r: dict) -> list:
    """The message counts and the verdict lines of a report (either graph)."""
    lines = []
    msgs = r['messages']
    bad = {k: v for k, v in msgs.items() if not v['ok']}
    counts = sorted({v['count'] for v in msgs.values()})
    count_text = f'{counts[0]}' if len(counts) == 1 else f"{counts[0]} .. {counts[-1]}"
    if not bad:
        lines.append(f"  messages: {len(msgs)} topics, {count_text} each, no gaps, duplicates or off-grid times")
    else:
        lines.append(f"  messages: {len(msgs)} topics, {count_text} each; problems:")
        for rel, v in bad.items():
            what = []
            if v['count'] == 0:
                what.append('missing from the bag')
            if v['missing']:
                gaps = ', '.join(f'{a:.4g}..{b:.4g} s' for a, b in v['gaps_s'][:3])
                what.append(f"{v['missing']} samples missing ({gaps}{' ...' if len(v['gaps_s']) > 3 else ''})")
            if v['duplicates']:
                what.append(f"{v['duplicates']} duplicates")
            if v['off_grid']:
                what.append(f"{v['off_grid']} times off the grid k h")
            if v['stamp_mismatch']:
                what.append(f"{v['stamp_mismatch']} stamps differ from the log time")
            lines.append(f"    {v['topic']}: " + '; '.join(what))
    if r['message_count_spread'] > 1:
        lines.append(f"    message counts differ by {r['message_count_spread']} between topics")
    failed = [k for k, ok in r['checks'].items() if not ok]
    if failed:
        expl = {'messages': 'messages', 'outcome': f"outcome (expected {r['expect']})",
                'resimulation': 're-simulation'}
        lines.append('FAILED: ' + ', '.join(expl[k] for k in failed))
    else:
        lines.append('PASSED: ' + ', '.join(r['checks']))
    return lines
