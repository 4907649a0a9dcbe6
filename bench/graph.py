"""Benchmark of the node graph (issue 3; not a test).  Prints two tables:

1. lockstep, steps/s (median of ``--repeat`` runs of ``--steps`` steps, the cases measured
   alternately in one run) and two ratios: to the bare 4-process ring and to the bare
   1-process graph.  Cases (one entry each in the list of ``lockstep_cases``; a row
   is one more entry, e.g. ``graph_rate(lock, compose='single')``):

   - ``bare 4-process ring``: four rclpy processes forwarding one std_msgs/Float64 as raw
     bytes round a ring (the transport's limit between processes here);
   - ``bare 1-process graph``: four bare rclpy nodes (plant, sensor, highpass, controller)
     in one process on one executor with the graph's message pattern per step: /clock to
     3 subscribers (best effort, depth 1: rclpy's TimeSource QoS), position to 2, velocity
     to none; signal, eta, signal_hp; force when the controller has the step's position and
     signal_hp -- raw subscriptions, pre-serialized bytes, published in the nodes' order
     (the transport's limit inside one process);
   - ``bare 4-process graph``: the same four bare nodes, one process each: the graph's
     messages between processes with no work per message (8 deliveries and 2 publishes
     without readers a step, against the ring's 4 deliveries), the floor of any separate
     graph with this message pattern;
   - ``bare 4-process graph + node work``: the same, each message computed as the nodes
     compute it, with their functions (codecs, kernels, the shared raw time source:
     ``NodeWork``) but none of their infrastructure (parameters, readiness, timers, status);
   - ``graph separate``: the source-seeking graph (Fig. 4, a = 1) by esdi_ros.launch, one
     process per node;
   - ``graph composed (groups)``: ``--compose plant+sensor,highpass+controller`` (two
     processes); ``graph composed (single)``: ``--compose single`` (one process; the
     messages between its nodes handed over directly, esdi_ros/nodes/intraprocess.py);
     ``graph composed (single, DDS)``: the same with every message through Fast DDS
     (``ESDI_INTRAPROCESS=0``).

   Goals of the issue: graph separate / bare 4-process ring >= 0.70 (the median of the
   runs' ratios, each separate run over the ring run of the same repeat, with their range;
   beside it, not a goal, the same ratios of the bare 4-process graph with and without the
   nodes' work); composed (single) / separate >= 5, Fig. 4 composed <= 10 s; moonshot
   composed / bare 1-process >= 0.5.

2. realtime, ``--realtime`` seconds per row, quiet and with 2 busy processes (``python -c
   'while True: pass'``, started and stopped by the bench): a bare timer in one process
   at 200 Hz (what this machine lets a timer do), and the graph (plant ``mode:
   realtime``) at 200 Hz and 1 kHz (``/**.sample_rate=1000.0``), separate, separate at 200 Hz
   with ``plant.rt_priority=50`` (SCHED_FIFO for the plant's stepping thread, 49 for its
   callbacks' thread; the other three processes at normal priority) and composed (``single``,
   ``plant.rt_priority=50``), and a bare thread sleeping to 1 kHz deadlines under SCHED_FIFO 50
   (no ROS, no work: this machine's wake-up latency, the floor of the plant's stepping
   thread; on this VM it is late more often when the machine is idle than when two busy
   processes keep both vCPUs running): target and achieved
   rate, their ratio, late_fraction ((late steps + missed slots) / slots), the largest
   tick lag, and the force age in samples (mean and max; from the plant's summary); then
   the goals: 200 Hz separate with 2 busy < 1 % late (with and without rt_priority; the
   bare timer beside them), 1 kHz composed rt 50 with 2 busy < 1 % late and force age
   <= 1.05.

Every process uses the nodes' executor (EventsExecutor, ``spin_until_future_complete``
with a timeout; ESDI_EXECUTOR=single: SingleThreadedExecutor) and QoS (reliable, volatile, keep last
10000), the domain $ROS_DOMAIN_ID if set (else one free domain for the whole run) and
esdi run's Fast DDS profile (50 ms heartbeats).  Rates count from step 0 to the last
step (start-up excluded).  Tiny run (test_bench.py): ``--steps 200 --repeat 1 --realtime 0.3``.

    .venv/bin/python bench/graph.py [--steps 4000] [--repeat 3] [--realtime 10]
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from processes import die_with_parent, init_ros, make_executor, stop_all  # noqa: E402  (bench/, this script's folder)

RING = 4
DEPTH = 10000            # keep-last depth of the data topics (as the nodes)
BUSY = 2                 # busy processes of the loaded realtime rows
MATCH_TIMEOUT = 60.0     # s a bare process waits for its endpoints to match


# --- what every bench process shares (its own code: no esdi_ros.nodes) -------------------------

def data_qos():
    """Reliable, volatile, keep last DEPTH: the QoS of the graph's data topics and /clock."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def step_timeout(steps: int) -> float:
    """How long (s) a bare run of ``steps`` steps may take: at 50 steps/s, or 60 s, the longer."""
    return max(MATCH_TIMEOUT, steps / 50.0)


def spin_until(ex, done, stop: threading.Event, timeout: float = math.inf) -> bool:
    """Spin until done() (True), a stop signal or ``timeout`` s (False), looking every
    0.05 s, as the nodes spin (esdi_ros.nodes.runtime.run_nodes: spin_until_future_complete
    with a timeout, not spin_once in a Python loop)."""
    from rclpy.task import Future
    deadline = time.monotonic() + timeout
    while not done():
        if stop.is_set() or time.monotonic() > deadline:
            return False
        ex.spin_until_future_complete(Future(), timeout_sec=0.05)   # new each time: executors add a callback
    return True


def start(args, **kw) -> subprocess.Popen:
    """Start ``args`` (this file's arguments, or a full command if it begins with '-c')."""
    cmd = [sys.executable] + (args if args[0] == '-c' else [__file__] + [str(a) for a in args])
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, preexec_fn=die_with_parent, **kw)


def measure(args, others=(), timeout: float = 600.0) -> str:
    """Start the processes ``others`` and then ``args`` (this file's arguments), wait for
    ``args`` to end and return the last line it printed; every process is stopped in the end."""
    procs = []
    try:
        for a in others:
            procs.append(start(a, stdout=subprocess.DEVNULL))
        p = start(args, stdout=subprocess.PIPE, text=True)
        procs.append(p)
        out, _ = p.communicate(timeout=timeout)
        if p.returncode != 0 or not out.strip():
            raise RuntimeError(f'bench/graph.py {" ".join(map(str, args))}: exit code {p.returncode}')
        return out.strip().splitlines()[-1]
    finally:
        stop_all(procs)


@contextlib.contextmanager
def busy(n: int):
    """``n`` processes that only burn CPU, for as long as the block runs."""
    procs = []
    try:
        procs = [start(['-c', 'while True: pass'], stderr=subprocess.DEVNULL) for _ in range(n)]
        yield
    finally:
        stop_all(procs, grace=2.0)


def ring_node(role: int, steps: int) -> int:
    """One process of the bare ring: role 0 starts and times ``steps`` round trips and
    prints the steps/s; the others forward until SIGINT."""
    import rclpy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64

    stop = init_ros()
    node = rclpy.create_node(f'ring{role}')
    qos = data_qos()
    pub = node.create_publisher(Float64, f'ring{role}', qos)
    state = {'k': 0, 'done': False}

    def forward(msg):
        if role == 0:
            state['k'] += 1
            if state['k'] >= steps:
                state['done'] = True
                print(f'{steps / (time.monotonic() - state["t0"]):.1f}', flush=True)
                return
        pub.publish(msg)

    sub = node.create_subscription(Float64, f'ring{(role - 1) % RING}', forward, qos, raw=True)
    ex = make_executor()
    ex.add_node(node)
    code = 0
    try:
        if role == 0:
            def closed():
                """Both own ends matched and every link's two ends in the graph: the first
                message on a link not yet matched is lost, and the ring hangs (seen once)."""
                return (pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1
                        and all(node.count_publishers(f'/ring{r}') >= 1 and node.count_subscribers(f'/ring{r}') >= 1
                                for r in range(RING)))
            if not spin_until(ex, closed, stop, MATCH_TIMEOUT):
                return 1
            t = time.monotonic() + 1.0            # then let those links match
            spin_until(ex, lambda: time.monotonic() > t, stop)
            state['t0'] = time.monotonic()
            pub.publish(serialize_message(Float64(data=1.0)))
            code = 0 if spin_until(ex, lambda: state['done'], stop, step_timeout(steps)) else 1
            if code:
                print(f'ring: stopped at round trip {state["k"]} of {steps} (a message lost?)', file=sys.stderr)
        else:
            spin_until(ex, lambda: False, stop)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code


#: the bare graph's nodes (the graph's message pattern, module docstring), in start order of
#: the 4-process variant: the plant, which times the run, last
BARE_ROLES = ('sensor', 'highpass', 'controller', 'plant')


class NodeWork:
    """What the package's four nodes compute per message, with the same functions (Fig. 4,
    a = 1): the CDR codecs of esdi_ros.nodes.messages, the kernels (plant_step, psi,
    highpass_step, the force law's sample_terms and combine) and the shared raw time source
    (esdi_ros.nodes.timesource) -- and nothing of their infrastructure (parameters,
    readiness reports, timers, the stepping machinery's checks, the status channel)."""

    def __init__(self):
        from esdi_ros.core import scenario
        from esdi_ros.core.digital import highpass_decay
        from esdi_ros.core.kernels import highpass_step, plant_step
        from esdi_ros.nodes import messages
        sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml')
        self.m, self.h = messages, sc.h
        self.field, self.law, self.coefficients = sc.field(), sc.force_law(), sc.plant_step().coefficients
        self.plant_step, self.highpass_step = plant_step, highpass_step
        self.decay = highpass_decay(sc.node('highpass')['omega_h'], sc.h)
        plant = sc.node('plant')
        self.k, self.eta = 0, float(sc.node('highpass')['eta0'])
        self.q, self.v = (tuple(float(x) for x in plant[key]) for key in ('initial_position', 'initial_velocity'))
        self.stamps, self.signals = collections.deque(), collections.deque()

    def sample(self) -> tuple:                  # the plant's (position, /clock, velocity) of step k
        ns = self.m.step_stamp_ns(self.k, self.h)
        return (self.m.stamped(ns, *self.q), self.m.clock(ns), self.m.stamped(ns, *self.v))

    def force(self, data):                      # the plant: one step under the force
        _, f1, f2, _ = self.m.read_stamped(data)
        (q1, q2), (v1, v2) = self.q, self.v
        q1, q2, v1, v2 = self.plant_step(q1, q2, v1, v2, f1, f2, self.coefficients)
        self.q, self.v, self.k = (q1, q2), (v1, v2), self.k + 1

    def signal(self, data) -> bytes:            # the sensor
        _, x, y, _ = self.m.read_stamped(data)
        return self.m.float64(self.field.psi_point((x, y)))

    def highpass(self, data) -> tuple:          # the highpass: (signal_hp, eta); then advance()
        self.y = y = self.m.read_float64(data)
        return self.m.float64(y - self.eta), self.m.float64(self.eta)

    def advance(self):                          # the highpass, after its publishes: eta_(k+1)
        self.eta = self.highpass_step(self.eta, self.y, self.decay)

    def position(self, data):                   # the controller, on position k
        t_ns = self.m.read_stamped(data)[0]
        self.stamps.append((t_ns, self.law.sample_terms(self.m.sample_index(t_ns, self.h), self.h)))

    def signal_hp(self, data):                  # the controller, on signal_hp k
        self.signals.append(self.m.read_float64(data))

    def pair(self) -> bytes:                    # the controller's force of the oldest pair
        t_ns, terms = self.stamps.popleft()
        return self.m.stamped(t_ns, *self.law.combine(terms, self.signals.popleft()))


def bare_graph_node(steps: int, role: str | None = None, work: bool = False) -> int:
    """The bare graph: four rclpy nodes with the graph's messages per step (module
    docstring), raw.  ``role`` None: all four in this process on one executor (the bare
    1-process graph); a name of :data:`BARE_ROLES`: that node alone in this process (the
    bare 4-process graph; the other three run in their own).  ``work``: each message is
    computed as the package's node computes it (:class:`NodeWork`) instead of fixed bytes,
    and the nodes on /clock follow it through the package's time source.  The process with
    the plant prints the steps/s of ``steps`` steps; the others forward until SIGINT."""
    import rclpy
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64, Header

    if role is not None and role not in BARE_ROLES:
        print(f'--bare-graph-node: role {role!r}: expected one of {", ".join(BARE_ROLES)}', file=sys.stderr)
        return 2
    stop = init_ros()
    qos = data_qos()
    roles = BARE_ROLES if role is None else (role,)
    sim = [Parameter('use_sim_time', value=True)] if work else []
    node = {r: rclpy.create_node(r, parameter_overrides=[] if r == 'plant' else sim) for r in roles}
    w = NodeWork() if work else None
    header = Header(frame_id='world')
    clock_b = serialize_message(Clock())
    point_b = serialize_message(PointStamped(header=header))
    vector_b = serialize_message(Vector3Stamped(header=header))
    float_b = serialize_message(Float64(data=1.0))
    state = {'k': 0, 'positions': 0, 'hp': 0, 'forces': 0, 't1': None}
    readers, subs = {}, []              # own publisher -> readers it must have; own subscriptions

    def publisher(r, msg_type, topic, n_readers):
        pub = node[r].create_publisher(msg_type, topic, qos)
        readers[pub] = n_readers
        return pub

    def subscribe(r, msg_type, topic, callback):
        subs.append(node[r].create_subscription(msg_type, topic, callback, qos, raw=True))

    if 'plant' in node:
        clock_pub = publisher('plant', Clock, '/clock', 3)
        position_pub = publisher('plant', PointStamped, 'position', 2)
        velocity_pub = publisher('plant', Vector3Stamped, 'velocity', 0)

        def plant_step():
            position, clock, velocity = w.sample() if w else (point_b, clock_b, vector_b)
            position_pub.publish(position)         # the plant's order (esdi_ros/nodes/plant.py)
            clock_pub.publish(clock)
            velocity_pub.publish(velocity)

        def on_force(data):
            if w:
                w.force(data)
            state['k'] += 1
            if state['k'] >= steps:
                state['t1'] = time.monotonic()
            else:
                plant_step()
        subscribe('plant', Vector3Stamped, 'force', on_force)
    if 'sensor' in node:
        signal_pub = publisher('sensor', Float64, 'signal', 1)
        subscribe('sensor', PointStamped, 'position', lambda d: signal_pub.publish(w.signal(d) if w else float_b))
    if 'highpass' in node:
        hp_pub = publisher('highpass', Float64, 'signal_hp', 1)
        eta_pub = publisher('highpass', Float64, 'eta', 0)

        def on_signal(data):
            hp, eta = w.highpass(data) if w else (float_b, float_b)
            hp_pub.publish(hp)                     # the highpass's order (esdi_ros/nodes/highpass.py)
            eta_pub.publish(eta)
            if w:
                w.advance()
        subscribe('highpass', Float64, 'signal', on_signal)
    if 'controller' in node:
        force_pub = publisher('controller', Vector3Stamped, 'force', 1)

        def pair():                               # the controller: a force per (position, signal_hp)
            if min(state['positions'], state['hp']) > state['forces']:
                state['forces'] += 1
                force_pub.publish(w.pair() if w else vector_b)

        def on_position(data):
            if w:
                w.position(data)
            state['positions'] += 1
            pair()

        def on_hp(data):
            if w:
                w.signal_hp(data)
            state['hp'] += 1
            pair()
        subscribe('controller', PointStamped, 'position', on_position)
        subscribe('controller', Float64, 'signal_hp', on_hp)
    on_clock = [n for r, n in node.items() if r != 'plant']
    if w:                                         # the nodes' shared raw time source
        from esdi_ros.nodes import timesource
        timesource.share(on_clock)
        subs.extend(n._time_source._clock_sub for n in on_clock[:1])
    else:                                         # with the QoS of rclpy's TimeSource, as the nodes'
        clock_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        for n in on_clock:
            subs.append(n.create_subscription(Clock, '/clock', lambda _: None, clock_qos, raw=True))

    def matched():
        """Own endpoints matched, and (the plant) every link of the graph in the ROS graph:
        a message on a link not yet matched would be lost."""
        own = all(p.get_subscription_count() >= n for p, n in readers.items()) and \
            all(s.get_publisher_count() >= 1 for s in subs)
        if not own or 'plant' not in node or role is None:
            return own
        count = node['plant']
        return all(count.count_subscribers(t) >= n and count.count_publishers(t) >= 1
                   for t, n in (('/clock', 3), ('/position', 2), ('/signal', 1), ('/signal_hp', 1), ('/force', 1)))

    ex = make_executor()
    for n in node.values():
        ex.add_node(n)
    try:
        if not spin_until(ex, matched, stop, MATCH_TIMEOUT):
            return 1
        if 'plant' not in node:
            spin_until(ex, lambda: False, stop)
            return 0
        if role is not None:                      # then let the other processes' links match (as the ring)
            t = time.monotonic() + 1.0
            spin_until(ex, lambda: time.monotonic() > t, stop)
        t0 = time.monotonic()
        plant_step()
        if not spin_until(ex, lambda: state['t1'] is not None, stop, step_timeout(steps)):
            print(f'bare graph: stopped at step {state["k"]} of {steps} (a message lost?)', file=sys.stderr)
            return 1
        print(f'{steps / (state["t1"] - t0):.1f}', flush=True)
        return 0
    finally:
        ex.shutdown()
        for n in node.values():
            n.destroy_node()
        rclpy.try_shutdown()


def timer_node(seconds: float, rate: float) -> int:
    """A bare timer at ``rate`` Hz on the nodes' executor in one process: how often this
    machine lets a tick come late (> half a period after its slot) or skips it."""
    import rclpy
    from rclpy.clock import Clock, ClockType

    from esdi_ros.nodes.stepping import tick_statistics

    period = 1.0 / rate
    stop = init_ros()
    node = rclpy.create_node('timer')
    ticks = []

    def tick():
        now = time.monotonic()
        ticks.append((now, now + timer.time_until_next_call() * 1e-9 - period))   # (when, slot time)

    ex = make_executor()
    ex.add_node(node)
    t0 = time.monotonic()
    timer = node.create_timer(period, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        if not spin_until(ex, lambda: len(ticks) >= seconds / period, stop):
            return 1
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    s = tick_statistics([when - slot for when, slot in ticks], period,
                        max(int(round((ticks[-1][1] - t0) / period)), len(ticks)))
    print(json.dumps({'target_rate_hz': rate, 'achieved_rate_hz': len(ticks) / (ticks[-1][0] - t0),
                      'late_fraction': s['late_fraction'], 'tick_lag_ms_max': s['tick_lag_ms_max']}))
    return 0


# --- the measurements (run in this process; each starts and stops its own processes) -------------

def deadline_node(seconds: float, rate: float, priority: int) -> int:
    """A bare thread sleeping to absolute deadlines (the plant's ``sleep_until``) under
    SCHED_FIFO ``priority``, no ROS, nothing to do per tick: what this machine lets the
    realtime plant's stepping thread do at best (its wake-up latency)."""
    from esdi_ros.nodes.stepping import request_realtime, sleep_until, tick_statistics

    period = 1.0 / rate
    refused = request_realtime(priority)
    lags, n = [], int(round(seconds * rate))
    t0 = time.monotonic()
    for k in range(1, n + 1):
        sleep_until(t0 + k * period)
        lags.append(time.monotonic() - (t0 + k * period))
    wall = time.monotonic() - t0
    s = tick_statistics(lags, period, n)
    print(json.dumps({'target_rate_hz': rate, 'achieved_rate_hz': n / wall, 'late_fraction': s['late_fraction'],
                      'tick_lag_ms_max': s['tick_lag_ms_max'], 'rt_priority_applied': refused is None}))
    return 0


def bare_deadline(seconds: float, rate: float, priority: int = 50) -> dict:
    return json.loads(measure(['--deadline-node', seconds, rate, priority], timeout=seconds + 60))


def bare_timer(seconds: float, rate: float = 200.0) -> dict:
    return json.loads(measure(['--timer-node', seconds, rate], timeout=seconds + 60))


def bare_ring(steps: int) -> float:
    return float(measure(['--ring-node', 0, steps], others=[['--ring-node', r, steps] for r in range(1, RING)]))


def bare_graph(steps: int) -> float:
    return float(measure(['--bare-graph-node', steps]))


def bare_graph_processes(steps: int, work: bool = False) -> float:
    """The bare graph as four processes (one node each), the plant started last; ``work``:
    with the nodes' work per message (:class:`NodeWork`)."""
    *others, plant = BARE_ROLES
    extra = ['work'] if work else []
    return float(measure(['--bare-graph-node', steps, plant, *extra],
                         others=[['--bare-graph-node', steps, r, *extra] for r in others]))


def graph_summary(sc, compose=None) -> dict:
    """The plant's summary of one run of ``sc``'s graph (esdi_ros.launch), on $ROS_DOMAIN_ID."""
    from esdi_ros import launch
    kw = {} if compose is None else {'compose': compose}
    run_dir = tempfile.mkdtemp(prefix='esdi_bench_run_')
    with launch.Graph(sc, run_dir=run_dir, progress=False, **kw) as g:
        summary = g.run().check().summary        # a failure keeps run_dir (its logs) and names it
    shutil.rmtree(run_dir, ignore_errors=True)
    return summary


def graph_rate(sc, compose=None) -> float:
    return graph_summary(sc, compose)['steps_per_s']


def graph_rate_through_dds(sc, compose: str) -> float:
    """A composed run with every message through Fast DDS (no intra-process delivery)."""
    from unittest import mock

    from esdi_ros.nodes import intraprocess
    with mock.patch.dict(os.environ, {intraprocess.ENV: '0'}):
        return graph_rate(sc, compose)


def lockstep_cases(sc, steps: int) -> list:
    """(label, function returning steps/s): one entry per measured configuration."""
    lock = sc.with_values('plant', duration=steps * sc.h, mode='lockstep')
    return [                      # the ring, the bare 4-process graph and separate one after the other
        ('bare 4-process ring', lambda: bare_ring(steps)),
        ('bare 4-process graph', lambda: bare_graph_processes(steps)),
        ('bare 4-process graph + node work', lambda: bare_graph_processes(steps, work=True)),
        ('graph separate', lambda: graph_rate(lock)),
        ('bare 1-process graph', lambda: bare_graph(steps)),
        ('graph composed (groups)', lambda: graph_rate(lock, 'plant+sensor,highpass+controller')),
        ('graph composed (single, DDS)', lambda: graph_rate_through_dds(lock, 'single')),
        ('graph composed (single)', lambda: graph_rate(lock, 'single')),
    ]


def realtime_cases(sc, seconds: float) -> list:
    """(label, busy processes, function returning a dict of the realtime columns)."""
    rt = sc.with_values('plant', duration=seconds, mode='realtime', real_time_factor=1.0)
    rt1k = rt.with_overrides(['/**.sample_rate=1000.0'])
    rt_prio, rt1k_prio = (x.with_values('plant', rt_priority=50) for x in (rt, rt1k))
    return [
        ('bare timer 200 Hz', 0, lambda: bare_timer(seconds, 200.0)),
        (f'bare timer 200 Hz, {BUSY} busy', BUSY, lambda: bare_timer(seconds, 200.0)),
        ('graph 200 Hz', 0, lambda: graph_summary(rt)),
        (f'graph 200 Hz, {BUSY} busy', BUSY, lambda: graph_summary(rt)),
        ('graph 1 kHz', 0, lambda: graph_summary(rt1k)),
        (f'graph 1 kHz, {BUSY} busy', BUSY, lambda: graph_summary(rt1k)),
        ('graph 200 Hz rt 50', 0, lambda: graph_summary(rt_prio)),
        (f'graph 200 Hz rt 50, {BUSY} busy', BUSY, lambda: graph_summary(rt_prio)),
        ('bare deadline 1 kHz rt 50', 0, lambda: bare_deadline(seconds, 1000.0)),
        (f'bare deadline 1 kHz rt 50, {BUSY} busy', BUSY, lambda: bare_deadline(seconds, 1000.0)),
        ('composed 200 Hz rt 50', 0, lambda: graph_summary(rt_prio, 'single')),
        (f'composed 200 Hz rt 50, {BUSY} busy', BUSY, lambda: graph_summary(rt_prio, 'single')),
        ('composed 1 kHz rt 50', 0, lambda: graph_summary(rt1k_prio, 'single')),
        (f'composed 1 kHz rt 50, {BUSY} busy', BUSY, lambda: graph_summary(rt1k_prio, 'single')),
    ]


def realtime_goals(rows: dict) -> str:
    """The issue's realtime goals, evaluated on the rows (label -> columns)."""
    def met(ok: bool) -> str:
        return 'met' if ok else 'NOT met'
    plain, prio = rows[f'graph 200 Hz, {BUSY} busy'], rows[f'graph 200 Hz rt 50, {BUSY} busy']
    fast = rows[f'composed 1 kHz rt 50, {BUSY} busy']
    age = fast.get('force_age_mean_samples')
    return (f'  goal: graph separate 200 Hz, {BUSY} busy: late_fraction < 0.01: {prio["late_fraction"]:.4f} with '
            f'plant.rt_priority 50 ({met(prio["late_fraction"] < 0.01)}), {plain["late_fraction"]:.4f} without '
            f'({met(plain["late_fraction"] < 0.01)}; the bare timer: '
            f'{rows[f"bare timer 200 Hz, {BUSY} busy"]["late_fraction"]:.4f})\n'
            f'  goal: composed 1 kHz rt 50, {BUSY} busy: late_fraction {fast["late_fraction"]:.4f} (< 0.01: '
            f'{met(fast["late_fraction"] < 0.01)}), force_age_mean {_num(age, ".3f")} (<= 1.05: '
            f'{met(age is not None and age <= 1.05)})')


def separate_goal(rates: dict) -> str:
    """The goal graph separate >= 0.7 x the ring, as the median of the runs' ratios (each
    separate run over the ring run of the same repeat, measured first, with only the two
    bare 4-process rows between them: this machine's speed drifts between minutes), and the
    same ratios for the bare 4-process graph (the graph's messages between four processes
    and nothing else: the floor of any separate graph with this message pattern), with and
    without the nodes' work."""
    def pairs(label):             # (median, min, max) of the runs' label / ring
        r = [x / ring for x, ring in zip(rates[label], rates['bare 4-process ring'])]
        return statistics.median(r), min(r), max(r)
    g, lo, hi = pairs('graph separate')
    b, blo, bhi = pairs('bare 4-process graph')
    w, wlo, whi = pairs('bare 4-process graph + node work')
    n = len(rates['graph separate'])
    return (f'  goal: graph separate / bare 4-process ring = {g:.2f} (>= 0.70: {"met" if g >= 0.7 else "NOT met"}; '
            f'median of {n} run(s), each over the ring of its repeat: {lo:.2f}-{hi:.2f})\n'
            f'  floor: bare 4-process graph / bare 4-process ring = {b:.2f} ({blo:.2f}-{bhi:.2f}: the graph\'s '
            f'messages, no work); with the nodes\' work per message {w:.2f} ({wlo:.2f}-{whi:.2f})\n')


def _num(x, fmt: str) -> str:
    return '-' if x is None else format(x, fmt)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--steps', type=int, default=4000, help='lockstep steps per measurement (default 4000)')
    ap.add_argument('--repeat', type=int, default=3, help='alternating measurements of each (default 3)')
    ap.add_argument('--realtime', type=float, default=10.0, metavar='SECONDS',
                    help='wall (= simulated) seconds of each realtime row (default 10; 0: skip)')
    ap.add_argument('--ring-node', nargs=2, type=int, help=argparse.SUPPRESS)
    ap.add_argument('--bare-graph-node', nargs='+', help=argparse.SUPPRESS)   # steps [role [work]]
    ap.add_argument('--timer-node', nargs=2, type=float, help=argparse.SUPPRESS)
    ap.add_argument('--deadline-node', nargs=3, type=float, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ring_node:
        return ring_node(*args.ring_node)
    if args.bare_graph_node:
        steps, *rest = args.bare_graph_node          # steps [role [work]]
        if len(rest) > 2 or rest[1:] not in ([], ['work']):
            ap.error(f'--bare-graph-node {" ".join(args.bare_graph_node)}: expected STEPS [ROLE [work]]')
        return bare_graph_node(int(steps), *rest[:1], work=rest[1:] == ['work'])
    if args.timer_node:
        return timer_node(*args.timer_node)
    if args.deadline_node:
        seconds, rate, priority = args.deadline_node
        return deadline_node(seconds, rate, int(priority))
    if args.steps < 1 or args.repeat < 1 or args.realtime < 0:
        ap.error('--steps and --repeat must be >= 1, --realtime >= 0')

    def on_term(signum, frame):                   # SIGTERM: run the finally blocks (stop the children)
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, on_term)

    from esdi_ros import launch
    from esdi_ros.core import scenario
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml')
    domain = launch.choose_domain_id(None)        # $ROS_DOMAIN_ID if set: every process of the bench uses it
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ['PYTHONPATH'] = os.pathsep.join([str(ROOT)] + [x for x in [os.environ.get('PYTHONPATH')] if x])
    work = Path(tempfile.mkdtemp(prefix='esdi_bench_graph_'))
    if not os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'):   # the bare cases get esdi run's profile too
        (work / 'fastdds.xml').write_text(launch.FASTDDS_PROFILE)
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(work / 'fastdds.xml')
    print(f'bench/graph.py: executor {os.environ.get("ESDI_EXECUTOR", "events")}, {os.cpu_count()} CPUs, '
          f'load average {os.getloadavg()[0]:.2f}, ROS_DOMAIN_ID {domain}', flush=True)
    try:
        cases = lockstep_cases(sc, args.steps)
        rates = {label: [] for label, _ in cases}
        for i in range(args.repeat):
            for label, fn in cases:
                rates[label].append(fn())
                print(f'  run {i + 1}/{args.repeat}: {label} {rates[label][-1]:.1f} steps/s', file=sys.stderr,
                      flush=True)
        med = {label: statistics.median(r) for label, r in rates.items()}
        ring, one = med['bare 4-process ring'], med['bare 1-process graph']
        print(f'lockstep: {args.steps} steps per run, median of {args.repeat} run(s)')
        print(f'  {"case":34s} {"steps/s":>9s} {"ratio to ring":>14s} {"ratio to 1-process":>19s}')
        for label, r in med.items():
            print(f'  {label:34s} {r:9.1f} {r / ring:14.2f} {r / one:19.2f}')
        print(separate_goal(rates), end='')
        c = med['graph composed (single)'] / med['graph separate']
        print(f'  goal: graph composed (single) / graph separate = {c:.2f} (>= 5: {"met" if c >= 5 else "NOT met"}); '
              f'Fig. 4 (40000 steps) composed would take {40000 / med["graph composed (single)"]:.1f} s (<= 10 s)')
        m = med['graph composed (single)'] / one
        print(f'  moonshot: graph composed (single) / bare 1-process graph = {m:.2f} (>= 0.5)', flush=True)

        if args.realtime > 0:
            rows = []
            for label, n, fn in realtime_cases(sc, args.realtime):
                with busy(n):
                    rows.append((label, fn()))
                print(f'  {label}: late_fraction {rows[-1][1]["late_fraction"]:.4f}', file=sys.stderr, flush=True)
            print(f'realtime: {args.realtime:g} s per row; busy = processes running "while True: pass"')
            print(f'  {"case":34s} {"target Hz":>9s} {"achieved Hz":>11s} {"ratio":>6s} {"late_fraction":>13s} '
                  f'{"max lag ms":>10s} {"force_age_mean":>14s} {"force_age_max":>13s}')
            for label, s in rows:
                print(f'  {label:34s} {s["target_rate_hz"]:9.1f} {s["achieved_rate_hz"]:11.1f} '
                      f'{s["achieved_rate_hz"] / s["target_rate_hz"]:6.3f} {s["late_fraction"]:13.4f} '
                      f'{s["tick_lag_ms_max"]:10.2f} {_num(s.get("force_age_mean_samples"), "14.3f"):>14s} '
                      f'{_num(s.get("force_age_max_samples"), "13d"):>13s}')
            print(realtime_goals(dict(rows)), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f'load average at the end {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
