"""``esdi run``: run a scenario through the ROS 2 node graph (see :mod:`esdi_ros.launch`)."""
from __future__ import annotations

import json
import sys

from . import add_namespace_argument, add_scenario_arguments, load_fleet

NAME = 'run'
HELP = ('run a scenario through the ROS 2 node graph, each node its own process or composed into fewer '
        '(--compose; lockstep: the same numbers as esdi simulate; realtime: a fixed-rate loop); report the final '
        'state')


def add_arguments(p):
    add_scenario_arguments(p)
    add_namespace_argument(p)
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default=None,
                   help="lockstep (the plant waits for each force) or realtime (fixed-rate timer); "
                   "default: the scenario's plant.mode")
    p.add_argument('--domain-id', type=int, default=None, metavar='N',
                   help='ROS_DOMAIN_ID for the nodes (default: $ROS_DOMAIN_ID if set, else a random free one '
                   'in 1..200)')
    p.add_argument('--discovery-range', default=None, choices=('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT'),
                   help='ROS_AUTOMATIC_DISCOVERY_RANGE (default: $ROS_AUTOMATIC_DISCOVERY_RANGE if set, else LOCALHOST)')
    p.add_argument('--compose', default=None, metavar='MODE',
                   help="which nodes share a process: 'separate' (default: one process per node), 'single' (every "
                   "node of the graph, the recorder included, in one process on one executor), 'robot' (a fleet: one "
                   "process per robot) or groups such as 'plant+sensor,highpass+controller' (per robot; nodes not "
                   "named run alone)")
    p.add_argument('--run-dir', default=None, metavar='DIR',
                   help='directory for the parameter file and the node logs (default: a new esdi-run-* directory under '
                   '$ROS_LOG_DIR if set, else in the temporary directory)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--json', action='store_true', help="print the plant's summary as JSON")
    p.add_argument('--field-map', action='store_true',
                   help='also start the field_map node: psi_bar_M as nav_msgs/OccupancyGrid (field_map) for '
                   "Foxglove / RViz; with --bag record it, the plant's trajectory (path) and the controller's "
                   'dither curve (dither marker)')
    p.add_argument('--bag', metavar='PATH', help='record the run with the recorder node into this rosbag2 bag '
                   '(refused if it exists); at the end print esdi check\'s summary and write the plot PATH.png')
    p.add_argument('--only', default=None, metavar='NODE[,NODE...]',
                   help='start only these nodes of the graph (a05/plant for a robot of a fleet); the others run '
                   'elsewhere, e.g. on another host with the same --domain-id and --discovery-range SUBNET: '
                   'together they form one lockstep graph over DDS; the recorder runs where --bag is given (on '
                   "the plant's host)")
    p.add_argument('--peers', nargs='+', default=(), metavar='ADDR',
                   help='hosts to discover directly (ROS_STATIC_PEERS, Fast DDS initial peers), for networks '
                   'without multicast; works with --discovery-range LOCALHOST or SUBNET')
    from .bag import add_split_arguments
    add_split_arguments(p, 'the --bag')


def scenario_of(args):
    """The scenario or fleet of ``args`` with --set, --duration, --mode and --namespace
    applied (:func:`esdi_ros.commands.load_fleet`): a Fleet."""
    return load_fleet(args)


def check_bag_parent(path):
    """``--bag PATH``: refuse (before anything starts) a PATH whose directory cannot be
    created: its nearest existing ancestor is not a directory, or not writable."""
    import os
    from pathlib import Path

    from ..core.errors import ParameterError
    parent = Path(os.path.abspath(path)).parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ParameterError(f'--bag {path}: cannot create the bag: {parent} is not a directory; '
                             'choose a path in a writable directory')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f'--bag {path}: cannot create the bag: no permission to write in {parent}; '
                             'choose a path in a writable directory')


def run(args, extra=()) -> int:
    from .. import launch
    from ..core.errors import ParameterError
    fl = scenario_of(args)
    sc = fl.first
    if getattr(args, 'field_map', False):
        if fl.namespaces != ('',):
            raise ParameterError('--field-map: only for a single robot in the root namespace')
        extra = [*extra, launch.NodeSpec('field_map', wait=True, ends_itself=False)]
    if not args.bag and (args.max_bag_size or args.max_bag_duration):
        raise ParameterError(f"--max-bag-{'size' if args.max_bag_size else 'duration'} splits a recording: give --bag")
    if args.bag:
        from .bag import recorder_node
        check_bag_parent(args.bag)
        rec = recorder_node(args.bag, args.max_bag_size, args.max_bag_duration)
        if getattr(args, 'field_map', False):
            from ..core.recording import graph_topics
            from ..nodes import field_map, visual
            default = list(graph_topics(sc.graph))
            rec.params = {**(rec.params or {}), 'topics': [*(rec.params or {}).get('topics', default),
                                                           *field_map.TOPICS, *visual.topics_of(sc)]}
        extra = [*extra, rec]
    if args.only is not None and args.bag:
        plants = {launch.NodeSpec(sc.plant_node, namespace=ns).key for ns in fl.robots}
        if not plants & {n.strip().strip('/') for n in args.only.split(',')}:
            raise ParameterError(f"--bag with --only {args.only}: record on the plant's host (the plant waits for "
                                 'the recorder there before step 0)')
    g = launch.Graph(fl, extra, run_dir=args.run_dir, domain_id=args.domain_id, discovery=args.discovery_range,
                     progress=False if args.no_progress else None, compose=args.compose, only=args.only,
                     peers=args.peers)
    elsewhere = [s.key for s in launch.node_specs(g.fleet, []) if g.only is not None and s.key not in g.only]
    procs = ', '.join(f'[{p.name}]' if p.composed else p.name for p in g.processes)
    robots = '' if fl.namespaces == ('',) else \
        f"{len(fl)} robot{'s' if len(fl) > 1 else ''} ({', '.join(fl.namespaces)}), "
    print(f'esdi run: {sc.source}: {robots}{len(g.processes)} processes ({procs}) on ROS_DOMAIN_ID={g.domain_id} '
          f'({g.discovery}); logs in {g.run_dir}', file=sys.stderr)
    res = g.run()
    for name in res.teardown_killed:
        print(f"esdi run: warning: process '{name}' was killed in Fast DDS's teardown, after its nodes had "
              'stopped and their messages were acknowledged (a Fast DDS 2.14 deadlock when many processes leave '
              f'at once; the launcher kills it {launch.TEARDOWN_LIMIT:g} s + {launch.STOP_PER_NODE:g} s a node '
              'after its teardown began)' + (': the run is complete' if res.ok else ''), file=sys.stderr)
    if res.removed_shm:
        print(f'esdi run: removed {len(res.removed_shm)} Fast DDS shared-memory files its nodes left',
              file=sys.stderr)
    if res.returncode == 130:
        print('esdi run: interrupted; all nodes stopped', file=sys.stderr)
        return 130
    if not res.ok:
        hint = ''
        if elsewhere and ('not in the graph' in res.message or 'no /clock from the plant' in res.message):
            hint = (f"; the nodes not started here ({', '.join(elsewhere)}) must run with --domain-id {g.domain_id} "
                    f'and a discovery range that reaches this host (here {g.discovery}; SUBNET across hosts), or '
                    'name the hosts with --peers')
        print(f'esdi run: error: {res.message}{hint}', file=sys.stderr)
        if res.log_tail:
            print(f'--- last lines of {res.logs[res.failed]}:\n{res.log_tail}', file=sys.stderr)
        return 1
    s = res.summary
    if s is None:                       # --only without the plant: its host reports the run
        if args.json:
            print(json.dumps({'scenario': sc.source, 'run_dir': str(res.run_dir), 'domain_id': res.domain_id,
                              'nodes': [n for p in g.processes for n in p.nodes], 'elsewhere': elsewhere,
                              't_end': sc.duration}, indent=2))
            return 0
        print(f"{sc.source}: {', '.join(p.name for p in g.processes)} ran to t = {sc.duration:g} s with the plant "
              f"elsewhere ({', '.join(elsewhere)} not started here)")
        return 0
    named = fl.namespaces != ('',)
    if args.json:
        out, code = {'scenario': sc.source, 'run_dir': str(res.run_dir), 'domain_id': res.domain_id}, 0
        if named:
            out['robots'] = res.summaries
        else:
            out.update(s)
        if args.bag:
            from .bag import report_recording
            code, out['bag_check'] = report_recording(args.bag, text=False)
        print(json.dumps(out, indent=2))
        return code
    how = 'separate processes' if g.compose == 'separate' else f'composed: {procs}'
    print(f"{sc.source}: {s['mode']} run of the node graph ({how}), {s['steps']} steps, {s['t_end']:g} s simulated "
          f"in {s['wall_s']:.2f} s ({s['steps_per_s']:.0f} steps/s, {s['real_time_factor']:.3g}x real time)"
          + (f', {len(fl)} robots ({len(fl) * s["steps"] / s["wall_s"]:.0f} robot-steps/s)' if len(fl) > 1 else ''))
    if named:
        width = max(len(ns) for ns in res.summaries)
        for ns, rs in res.summaries.items():        # the robots whose plants ran here (--only)
            print(f"  /{ns:<{width}}  final state  {rs['final_text']}")
    else:
        print(f"  final state      {s['final_text']}")
    if s['mode'] == 'realtime':
        print(f"  realtime         {s['achieved_rate_hz']:.1f} of {s['target_rate_hz']:g} Hz, "
              f"{s['late_steps']} late steps, {s['missed_slots']} missed slots ({100 * s['late_fraction']:.2f} %), "
              f"timer jitter {s['tick_jitter_ms']:.3f} ms, max lag {s['tick_lag_ms_max']:.2f} ms")
        print(f"  force age        {s['stale_steps']} steps applied an older force (max "
              f"{s['force_age_max_samples']} samples); round trip {s['round_trip_ms_mean']:.2f} ms mean, "
              f"{s['round_trip_ms_max']:.2f} ms max")
    if args.bag:
        from .bag import report_recording
        return report_recording(args.bag)[0]
    return 0
