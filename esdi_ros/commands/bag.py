"""``esdi bag``: inspect, repair and compare bags (rosbag2 directories with MCAP storage).

* ``esdi bag info PATH``     topics, types, QoS, counts, time range, scenario, state
* ``esdi bag repair PATH``   finish a bag that a killed recorder left (summary, metadata.yaml)
* ``esdi bag compare A B``   message-for-message comparison of two recordings of the graph
* ``esdi bag convert IN OUT`` a new bag from an existing one (``ros2 bag convert``): topics,
  time window, compression, split limits; attachments and custom_data copied

Every one reads bags split into several files (``PATH/<name>_0.mcap``, ``_1.mcap``, ...).
"""
from __future__ import annotations

import json

NAME = 'bag'
HELP = ('inspect (info), repair (after a crash), compare (message for message) or convert (topics, time window, '
        'compression, split) rosbag2 bags')


def add_arguments(p):
    sub = p.add_subparsers(dest='action', required=True, metavar='ACTION')
    info = sub.add_parser('info', help='topics, types, QoS, message counts and time range of a bag')
    info.add_argument('path', help='bag directory or .mcap file')
    info.add_argument('--json', action='store_true', help='print as JSON')
    rep = sub.add_parser('repair', help='make a bag left by a crashed or killed recorder readable by every '
                         'tool: finish the MCAP file in place (summary, indexes) and write metadata.yaml')
    rep.add_argument('path', help='bag directory or .mcap file')
    cmp_ = sub.add_parser('compare', help='compare two recordings of the graph message for message '
                          '(counts, log times, stamps, values)')
    cmp_.add_argument('a')
    cmp_.add_argument('b')
    cmp_.add_argument('--tolerance', type=float, default=1e-9, metavar='X',
                      help='largest allowed difference of any value (default 1e-9)')
    cmp_.add_argument('--json', action='store_true', help='print as JSON')
    cmp_.add_argument('--namespace', default=None, metavar='NS',
                      help="compare only this robot's topics (default: every robot of the bags, by namespace)")
    conv = sub.add_parser('convert', help='write a new bag from an existing one (split or not), like ros2 bag '
                          'convert: some topics, a log-time window, another compression, split into files; the '
                          'attachments (the scenario) and custom_data are copied')
    conv.add_argument('input', metavar='IN', help='bag directory or .mcap file')
    conv.add_argument('output', metavar='OUT', help='bag directory to write (refused if it exists)')
    conv.add_argument('--topics', nargs='+', default=None, metavar='TOPIC',
                      help='only these topics (absolute names; default all)')
    conv.add_argument('--start', type=float, default=None, metavar='S',
                      help='only messages with log time >= S seconds (the simulated time in these bags)')
    conv.add_argument('--end', type=float, default=None, metavar='S', help='only messages with log time <= S seconds')
    conv.add_argument('--compression', choices=('none', 'zstd', 'lz4'), default=None,
                      help="chunk compression (default: the input's)")
    add_split_arguments(conv, 'OUT')
    conv.add_argument('--chunk-size', type=int, default=None, metavar='BYTES',
                      help='uncompressed bytes per MCAP chunk (default 262144)')


def add_split_arguments(p, what: str = 'the bag'):
    """--max-bag-size / --max-bag-duration (``ros2 bag record``'s options of the same names)."""
    p.add_argument('--max-bag-size', type=int, default=0, metavar='BYTES',
                   help=f'split {what} into files <name>_0.mcap, _1.mcap, ... of about BYTES each (a file ends at the '
                   'first chunk boundary at or after BYTES; 0: no split, else >= 1024)')
    p.add_argument('--max-bag-duration', type=float, default=0.0, metavar='SECONDS',
                   help=f'split {what}: start the next file before a message more than SECONDS of log time after '
                   "the file's first (0: no split)")


def run(args) -> int:
    from ..core import bag, recording
    if args.action == 'repair':
        print(bag.repair(args.path))
        return 0
    if args.action == 'convert':
        kw = {} if args.chunk_size is None else {'chunk_size': args.chunk_size}
        if args.chunk_size is not None and args.chunk_size < 1024:
            raise bag.BagError(f'--chunk-size {args.chunk_size}: expected a number of bytes >= 1024')
        meta = bag.convert(args.input, args.output, args.topics, args.start, args.end, args.compression,
                           max_bag_size=args.max_bag_size, max_bag_duration=args.max_bag_duration, **kw)
        files = meta['relative_file_paths']
        start = meta['starting_time']['nanoseconds_since_epoch'] / 1e9
        print(f"wrote {args.output}: {meta['message_count']} messages on {len(meta['topics_with_message_count'])} "
              f"topics, log time {start:.6g} .. {start + meta['duration']['nanoseconds'] / 1e9:.6g} s, "
              f"{len(files)} file{'s' if len(files) != 1 else ''} ({', '.join(files)})")
        return 0
    if args.action == 'info':
        r = bag.BagReader(args.path)
        rep = info(r)
        if args.json:
            print(json.dumps(rep, indent=2))
        else:
            print_info(rep)
        return 0
    from ..core import checks
    if args.namespace is not None:
        runs = {args.namespace: (recording.read_run(args.a, args.namespace), recording.read_run(args.b, args.namespace))}
    else:
        fa, fb = recording.read_fleet(args.a), recording.read_fleet(args.b)
        if len(fa) == 1 and len(fb) == 1:           # one robot each, whatever their namespaces
            runs = {next(iter(fa)): (next(iter(fa.values())), next(iter(fb.values())))}
        elif set(fa) != set(fb):
            raise recording.BagError(f'{args.a} and {args.b} hold different robots ({", ".join(fa) or "/"} and '
                                     f'{", ".join(fb) or "/"}): compare one with --namespace')
        else:
            runs = {ns: (fa[ns], fb[ns]) for ns in fa}
    results = {ns: checks.compare_runs(a, b, args.tolerance) for ns, (a, b) in runs.items()}
    if args.json:
        print(json.dumps(results[next(iter(results))] if len(results) == 1 else
                         {'robots': results, 'passed': all(r['passed'] for r in results.values())}, indent=2))
        return 0 if all(r['passed'] for r in results.values()) else 1
    for ns, res in results.items():
        print(f"{res['a']} vs {res['b']}" + (f' (robot {ns})' if len(results) > 1 else '') + ':')
        for rel, t in res['topics'].items():
            if 'log_times_equal' not in t:
                print(f"  {rel:10s} counts {t['count'][0]} / {t['count'][1]}")
                continue
            print(f"  {rel:10s} {t['count'][0]} / {t['count'][1]} messages, log times "
                  f"{'equal' if t['log_times_equal'] else 'DIFFER'}, stamps {'equal' if t['stamps_equal'] else 'DIFFER'}, "
                  f"max |difference| {t['max_value_difference']:.3g}, {t['identical_payloads']} identical payloads")
        print(('PASSED' if res['passed'] else 'FAILED') + f" (tolerance {res['tolerance']:g})")
    return 0 if all(r['passed'] for r in results.values()) else 1


def info(r) -> dict:
    from ..core import recording
    meta = r.metadata or {}
    listed = {t['topic_metadata']['name']: t for t in meta.get('topics_with_message_count', [])}
    topics = []
    for name, t in r.topics.items():
        m = listed.get(name)
        topics.append({'name': name, 'type': t.type, 'serialization_format': t.serialization_format,
                       'messages': t.message_count,
                       'metadata_yaml_count': m['message_count'] if m else None,
                       'offered_qos_profiles': [q.as_dict() for q in t.offered_qos],
                       'type_description_hash': t.type_hash})
    return {'path': str(r.path), 'mcap': str(r.mcap_path), 'complete': r.complete, 'notes': r.notes,
            'files': [{'path': f.path, 'messages': f.message_count, 'start_s': f.start / 1e9,
                       'duration_s': (f.end - f.start) / 1e9} for f in r.files],
            'profile': r.header.profile, 'library': r.header.library, 'messages': r.message_count,
            'start_s': r.start_time / 1e9, 'end_s': r.end_time / 1e9,
            'scenario': recording.stored_scenario(r) is not None, 'topics': topics}


def print_info(rep):
    state = 'complete' if rep['complete'] else 'NOT FINISHED'
    print(f"{rep['path']}: {rep['messages']} messages, log time {rep['start_s']:.6g} .. {rep['end_s']:.6g} s "
          f"(simulated), {state}; MCAP profile {rep['profile']}, written by {rep['library']}")
    print(f"  scenario: {'stored' if rep['scenario'] else 'none'}")
    if len(rep['files']) > 1:
        print(f"  files: {len(rep['files'])} (split)")
        for f in rep['files']:
            print(f"    {f['path']:24s} {f['messages']:8d} msgs, log time {f['start_s']:.6g} s + {f['duration_s']:.6g} s")
    for n in rep['notes']:
        print(f'  note: {n}')
    for t in rep['topics']:
        qos = t['offered_qos_profiles'][0] if t['offered_qos_profiles'] else None
        q = f"{qos['reliability']}, {qos['durability']}" if qos else 'no QoS'
        mismatch = ''
        if t['metadata_yaml_count'] is not None and t['metadata_yaml_count'] != t['messages']:
            mismatch = f" (metadata.yaml says {t['metadata_yaml_count']})"
        print(f"  {t['name']:16s} {t['type']:34s} {t['messages']:8d} msgs{mismatch}  {q}")


# --- esdi run --bag ------------------------------------------------------------------------

def recorder_node(path, max_bag_size: int = 0, max_bag_duration: float = 0.0):
    """The recorder as an extra node of ``esdi run`` (:class:`esdi_ros.launch.NodeSpec`):
    the plant waits for its subscriptions before step 0; it stores the run's scenario
    (the params.yaml every node gets); it is stopped last, after every other node has
    exited (so it receives all they sent).  ``max_bag_size`` / ``max_bag_duration`` split
    the bag (0: no split).  Refuses an existing ``path`` and bad split limits before
    anything starts."""
    import os
    import pathlib

    from .. import launch
    from ..core import bag
    path = pathlib.Path(path).resolve()
    if os.path.lexists(path):
        raise bag.BagExistsError(f'--bag {path}: already exists; refusing to overwrite a bag '
                                 '(choose another path or remove it)')
    size, _ = bag.split_limits(max_bag_size, max_bag_duration)
    params = {'bag': str(path)}
    if size or max_bag_duration:
        params.update(max_bag_size=int(size), max_bag_duration=float(max_bag_duration))
    return launch.NodeSpec('recorder', params=params, wait=True, ends_itself=False, stop_last=True)


def report_recording(path, grid: int = 120, text: bool = True) -> tuple:
    """After ``esdi run --bag``: write the plot next to the bag (``PATH.png``) and print
    the check's summary (``text``); returns (exit code, check report): 1 if the
    recording is incomplete (gaps, duplicates), else 0."""
    import pathlib

    from ..core import checks, recording
    from ..core.errors import EsdiError
    from .. import figures
    from . import check
    png = pathlib.Path(str(pathlib.Path(path)).rstrip('/') + '.png')
    runs = recording.read_fleet(path)
    if recording.is_fleet(runs):                # a fleet's bag: a check per robot, one map
        reports = checks.check_fleet(runs, expect='any')
        try:
            plot = figures.plot_fleet(runs, png, grid=grid, reports=reports)
        except EsdiError as err:            # a fleet of a graph without a map (classical_es)
            plot = f'none ({err})'
        if text:
            print(checks.fleet_summary(reports))
            print(f'  plot             {plot}')
        whole = all(r.get('checks', {}).get('messages', False) for r in reports.values())
        return (0 if whole else 1), {'robots': reports, 'plot': plot}
    run = next(iter(runs.values()))
    report = checks.check_run(run, expect='any')
    report['plot'] = figures.plot_run(run, png, grid=grid, report=report)
    if text:
        print(check.summary(report))
        print(f'  plot             {png}')
    return (0 if report['checks']['messages'] else 1), report
