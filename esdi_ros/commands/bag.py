"""``esdi bag``: inspect, repair and compare bags (rosbag2 directories with MCAP storage).

* ``esdi bag info PATH``     topics, types, QoS, counts, time range, scenario, state
* ``esdi bag repair PATH``   finish a bag that a killed recorder left (summary, metadata.yaml)
* ``esdi bag compare A B``   message-for-message comparison of two recordings of the graph
"""
from __future__ import annotations

import json

NAME = 'bag'
HELP = 'inspect (info), repair (after a crash) or compare (message for message) rosbag2 bags'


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


def run(args) -> int:
    from ..core import bag, recording
    if args.action == 'repair':
        print(bag.repair(args.path))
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
    res = checks.compare_runs(recording.read_run(args.a), recording.read_run(args.b), args.tolerance)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['a']} vs {res['b']}:")
        for rel, t in res['topics'].items():
            if 'log_times_equal' not in t:
                print(f"  {rel:10s} counts {t['count'][0]} / {t['count'][1]}")
                continue
            print(f"  {rel:10s} {t['count'][0]} / {t['count'][1]} messages, log times "
                  f"{'equal' if t['log_times_equal'] else 'DIFFER'}, stamps {'equal' if t['stamps_equal'] else 'DIFFER'}, "
                  f"max |difference| {t['max_value_difference']:.3g}, {t['identical_payloads']} identical payloads")
        print(('PASSED' if res['passed'] else 'FAILED') + f" (tolerance {res['tolerance']:g})")
    return 0 if res['passed'] else 1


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
            'profile': r.header.profile, 'library': r.header.library, 'messages': r.message_count,
            'start_s': r.start_time / 1e9, 'end_s': r.end_time / 1e9,
            'scenario': recording.stored_scenario(r) is not None, 'topics': topics}


def print_info(rep):
    state = 'complete' if rep['complete'] else 'NOT FINISHED'
    print(f"{rep['path']}: {rep['messages']} messages, log time {rep['start_s']:.6g} .. {rep['end_s']:.6g} s "
          f"(simulated), {state}; MCAP profile {rep['profile']}, written by {rep['library']}")
    print(f"  scenario: {'stored' if rep['scenario'] else 'none'}")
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

def recorder_node(path):
    """The recorder as an extra node of ``esdi run`` (:class:`esdi_ros.launch.NodeSpec`):
    the plant waits for its subscriptions before step 0; it stores the run's scenario
    (the params.yaml every node gets); it is stopped last, after every other node has
    exited (so it receives all they sent).  Refuses an existing ``path`` before anything starts."""
    import os
    import pathlib

    from .. import launch
    from ..core import bag
    path = pathlib.Path(path).resolve()
    if os.path.lexists(path):
        raise bag.BagExistsError(f'--bag {path}: already exists; refusing to overwrite a bag '
                                 '(choose another path or remove it)')
    return launch.NodeSpec('recorder', params={'bag': str(path)}, wait=True, ends_itself=False, stop_last=True)


def report_recording(path, grid: int = 120, text: bool = True) -> tuple:
    """After ``esdi run --bag``: write the plot next to the bag (``PATH.png``) and print
    the check's summary (``text``); returns (exit code, check report): 1 if the
    recording is incomplete (gaps, duplicates), else 0."""
    import pathlib

    from ..core import checks, recording
    from .. import figures
    from . import check
    run = recording.read_run(path)
    report = checks.check_run(run, expect='any')
    png = pathlib.Path(str(pathlib.Path(path)).rstrip('/') + '.png')
    report['plot'] = figures.plot_run(run, png, grid=grid, report=report)
    if text:
        print(check.summary(report))
        print(f'  plot             {png}')
    return (0 if report['checks']['messages'] else 1), report
