"""Recorder benchmark: how many messages per second the recorder node writes (raw CDR into
MCAP with zstd), against the mcap library writing the same pre-serialized bytes with no
ROS in between; and the bag size per simulated minute.

Measured side by side in one run, on the messages of the Fig. 4 scenario
(config/fig4_disk_a1.yaml, 7 topics, h = 5 ms; CDR from ``esdi_ros.core.cdr``):

1. ``mcap only``: :class:`esdi_ros.core.bag.BagWriter` (mcap's Writer, zstd chunks of
   256 KiB, message indexes, summary) writing the pre-serialized messages in a loop;
2. ``bare subscriber``: a separate process with raw subscriptions on the same rclpy
   executor (EventsExecutor) that only counts what arrives -- the rate at which rclpy
   hands messages to Python here;
3. ``recorder``: the recorder node (a separate process) recording the same stream.

For 2 and 3 a publisher process sends the pre-serialized messages (``publish(bytes)``)
as fast as it can, all queues deep enough to hold everything (nothing is dropped); the
rate is the number of messages over the span of their arrival times at the receiver.
If the receiver's span is not clearly longer than the publisher's, the publisher was
the limit and the receiver's rate is a lower bound (flagged).  The machine is shared:
best of ``--repeat`` runs, load average printed.

Prints one row per case (msgs/s, the span in s, messages lost, the publisher's span,
and "publisher-bound" when that flag applies), the ratios recorder / mcap only and
recorder / bare subscriber, and the bag size per simulated minute (from a bag of
``--size-seconds`` simulated s, default 60; in MB and B/message).  The processes use
$ROS_DOMAIN_ID if set (else one free domain for the run) and esdi run's Fast DDS profile
(50 ms heartbeats; with the default 3 s a sample lost in transit costs ~3 s of span);
each is stopped in the end (SIGINT, SIGKILL after a timeout).  Tiny run: ``--steps 200
--repeat 1 --size-seconds 2``.

    .venv/bin/python bench/recorder.py [--steps 20000] [--repeat 2] [--size-seconds 60]
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from processes import die_with_parent, init_ros, make_executor, stop_all  # noqa: E402  (bench/, this script's folder)

# esdi_ros.core is imported where it is used: the publisher and counter processes need none of it

BIN = pathlib.Path(sys.executable).parent


def message_class(type_name: str):
    """The Python message class of 'pkg/msg/Type'."""
    pkg, ns, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{ns}'), name)


def messages(steps: int):
    """(topic, log_time, bytes) of `steps` samples of Fig. 4, in the graph's order."""
    from esdi_ros.core import bag, recording, scenario, simulate
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml', [f'plant.duration={steps / 200.0!r}'])
    tmp = pathlib.Path(tempfile.mkdtemp()) / 'src'
    recording.write_trajectory(tmp, simulate.run_digital(sc))
    r = bag.BagReader(tmp)
    out = [(m.topic, m.log_time, m.data) for m in r.messages()]
    types = {t: i.type for t, i in r.topics.items()}
    shutil.rmtree(tmp.parent)
    return out, types


def mcap_only(msgs, types, workdir):
    from esdi_ros.core import bag
    path = workdir / f'mcap_only_{random.randrange(1 << 30)}'
    t0 = time.perf_counter()
    with bag.BagWriter(path) as w:
        for topic, type_name in types.items():
            w.add_topic(topic, type_name)
        for topic, t, data in msgs:
            w.write(topic, t, data)
    dt = time.perf_counter() - t0
    shutil.rmtree(path)
    return {'messages': len(msgs), 'seconds': dt, 'msgs_per_s': len(msgs) / dt}


# --- the ROS side: a publisher and a counting subscriber (this file as a script) -------------

def _publisher(dump, types_json):
    import pickle

    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    types = json.loads(types_json)
    with open(dump, 'rb') as fh:
        msgs = pickle.load(fh)
    stop = init_ros()
    node = Node('bench_publisher')
    qos = QoSProfile(depth=len(msgs), reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: node.create_publisher(message_class(ty), t, qos) for t, ty in types.items()}
    deadline = time.monotonic() + 60
    while min(p.get_subscription_count() for p in pubs.values()) < 1:
        if time.monotonic() > deadline or stop.is_set():
            sys.exit('bench publisher: no subscriber')
        time.sleep(0.01)
    time.sleep(1.0)                                    # let every endpoint match both ways
    t0 = time.time_ns()
    for topic, _, data in msgs:
        pubs[topic].publish(data)
    t1 = time.time_ns()
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=120))
    print(json.dumps({'first_ns': t0, 'last_ns': t1}), flush=True)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.try_shutdown()


def _counter(types_json, expected):
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    types = json.loads(types_json)
    stop = init_ros()
    node = Node('bench_counter')
    state = {'n': 0, 'first': None, 'last': None}

    def cb(data):
        now = time.time_ns()
        if state['first'] is None:
            state['first'] = now
        state['last'] = now
        state['n'] += 1
    qos = QoSProfile(depth=expected, reliability=ReliabilityPolicy.RELIABLE)
    for t, ty in types.items():
        node.create_subscription(message_class(ty), t, cb, qos, raw=True)
    ex = make_executor()
    ex.add_node(node)
    deadline = time.monotonic() + 300
    while state['n'] < expected and time.monotonic() < deadline and not stop.is_set():
        ex.spin_once(timeout_sec=0.1)
    print(json.dumps({'count': state['n'], 'first_ns': state['first'], 'last_ns': state['last']}), flush=True)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def _env(workdir):
    """The children's environment: main() has fixed ROS_DOMAIN_ID; esdi run's Fast DDS profile."""
    from esdi_ros import launch
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
        profile = workdir / 'fastdds.xml'
        profile.write_text(launch.FASTDDS_PROFILE)
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(profile)
    return env


def through_ros(kind, msgs, types, workdir):
    import pickle

    from esdi_ros.core import bag
    dump = workdir / 'msgs.pkl'
    if not dump.exists():
        with open(dump, 'wb') as fh:
            pickle.dump(msgs, fh)
    env = _env(workdir)
    types_json = json.dumps(types)
    log = open(workdir / f'{kind}.log', 'w')
    procs = []
    try:
        if kind == 'recorder':
            path = workdir / f'rec_{random.randrange(1 << 30)}'
            topics = '[' + ','.join(f"'{t}'" for t in types) + ']'
            rx = subprocess.Popen([str(BIN / 'recorder'), '--ros-args', '-p', f'bag:={path}', '-p',
                                   f'topics:={topics}', '-p', f'queue_depth:={len(msgs)}'], env=env,
                                  stdin=subprocess.DEVNULL, stdout=log, stderr=log, preexec_fn=die_with_parent)
        else:
            rx = subprocess.Popen([sys.executable, __file__, '--counter', types_json, str(len(msgs))], env=env,
                                  stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log, text=True,
                                  preexec_fn=die_with_parent)
        procs.append(rx)
        tx = subprocess.Popen([sys.executable, __file__, '--publisher', str(dump), types_json], env=env,
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log, text=True,
                              preexec_fn=die_with_parent)
        procs.append(tx)
        out, _ = tx.communicate(timeout=600)
        if tx.returncode != 0:
            raise RuntimeError(f'bench publisher exited with {tx.returncode}: see the log above')
        pub = json.loads(out.strip().splitlines()[-1])
        if kind == 'recorder':
            time.sleep(0.5)
            rx.send_signal(signal.SIGINT)
            rx.wait(timeout=120)
            r = bag.BagReader(path)
            arrivals = [m.publish_time for m in r.messages()]
            count, first, last = r.message_count, min(arrivals), max(arrivals)
            size = sum(f.stat().st_size for f in path.iterdir())
            shutil.rmtree(path)
        else:
            out, _ = rx.communicate(timeout=300)
            res = json.loads(out.strip().splitlines()[-1])
            count, first, last, size = res['count'], res['first_ns'], res['last_ns'], None
    except BaseException:
        log.flush()
        sys.stderr.write((workdir / f'{kind}.log').read_text()[-3000:])
        raise
    finally:
        stop_all(procs, grace=30.0)
        log.close()
    span = (last - first) / 1e9
    pub_span = (pub['last_ns'] - pub['first_ns']) / 1e9
    return {'messages': count, 'lost': len(msgs) - count, 'seconds': span, 'msgs_per_s': count / span,
            'publisher_seconds': pub_span, 'publisher_bound': span < 1.2 * pub_span, 'bag_bytes': size}


def bag_size_per_minute(workdir, seconds=60.0):
    from esdi_ros.core import recording, scenario, simulate
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml', [f'plant.duration={seconds!r}'])
    path = workdir / 'size'
    recording.write_trajectory(path, simulate.run_digital(sc))
    size = sum(f.stat().st_size for f in path.iterdir())
    shutil.rmtree(path)
    return size * 60.0 / seconds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--steps', type=int, default=20000, help='samples of the 7 topics (default 20000)')
    ap.add_argument('--repeat', type=int, default=2, help='best of this many runs (default 2)')
    ap.add_argument('--size-seconds', type=float, default=60.0,
                    help='simulated seconds of the bag whose size gives the size per minute (default 60)')
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeat < 1 or args.size_seconds <= 0:
        ap.error('--steps and --repeat must be >= 1, --size-seconds > 0')

    def on_term(signum, frame):                   # SIGTERM: run the finally blocks (stop the children)
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, on_term)
    from esdi_ros import launch
    os.environ['ROS_DOMAIN_ID'] = str(launch.choose_domain_id(None))   # $ROS_DOMAIN_ID if set
    msgs, types = messages(args.steps)
    workdir = pathlib.Path(tempfile.mkdtemp(prefix='esdi_bench_'))
    try:
        res = {}
        for name, fn in (('mcap_only', lambda: mcap_only(msgs, types, workdir)),
                         ('bare_subscriber', lambda: through_ros('counter', msgs, types, workdir)),
                         ('recorder', lambda: through_ros('recorder', msgs, types, workdir))):
            runs = [fn() for _ in range(args.repeat)]
            res[name] = max(runs, key=lambda r: r['msgs_per_s'])
        res['ratio_recorder_to_mcap'] = res['recorder']['msgs_per_s'] / res['mcap_only']['msgs_per_s']
        res['ratio_recorder_to_bare_subscriber'] = res['recorder']['msgs_per_s'] / res['bare_subscriber']['msgs_per_s']
        res['bag_bytes_per_simulated_minute'] = bag_size_per_minute(workdir, args.size_seconds)
        res['messages_per_simulated_minute'] = 7 * 200 * 60 + 1
        res['load_average'] = os.getloadavg()
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f'{len(msgs)} messages ({args.steps} samples x 7 topics of Fig. 4), best of {args.repeat}; '
          f'load average {res["load_average"][0]:.2f}, ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}')
    for name in ('mcap_only', 'bare_subscriber', 'recorder'):
        r = res[name]
        flag = ' (publisher-bound: a lower bound)' if r.get('publisher_bound') else ''
        lost = f', {r["lost"]} lost' if 'lost' in r else ''
        pub = f', publisher {r["publisher_seconds"]:.2f} s' if 'publisher_seconds' in r else ''
        print(f'  {name:16s} {r["msgs_per_s"]:9.0f} msgs/s  ({r["seconds"]:.2f} s{lost}{pub}){flag}')
    print(f'  recorder / mcap only        = {res["ratio_recorder_to_mcap"]:.2f}')
    print(f'  recorder / bare subscriber  = {res["ratio_recorder_to_bare_subscriber"]:.2f}')
    mb = res['bag_bytes_per_simulated_minute'] / 1e6
    print(f'  bag size: {mb:.2f} MB per simulated minute ({res["messages_per_simulated_minute"]} messages, '
          f'{res["bag_bytes_per_simulated_minute"] / res["messages_per_simulated_minute"]:.1f} B/message)')
    return 0


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--publisher':
        _publisher(sys.argv[2], sys.argv[3])
    elif len(sys.argv) > 1 and sys.argv[1] == '--counter':
        _counter(sys.argv[2], int(sys.argv[3]))
    else:
        sys.exit(main())
