"""What every esdi_ros node shares: parameters from the core's table, QoS, stamps, the
readiness handshake and ``main``.

Parameters
    :func:`declare_parameters` declares a node's parameters from
    :func:`esdi_ros.core.params.specs_for` (``field.type`` / ``manifold.type`` first, then
    the keys of that type) with descriptors (type, description with unit, range, read-only)
    and validates every value with :meth:`~esdi_ros.core.params.Spec.validate`.  A bad
    value, a wrong type or a key that the node does not declare raises
    :class:`~esdi_ros.core.errors.ParameterError`; :func:`main` prints it as one line
    ``<node>: error: <param> = <value>: expected ...`` and exits with code 2.
    :func:`refuse_invalid_changes` refuses run-time changes that are read-only or invalid,
    with the reason.

Readiness handshake (how the plant knows that the graph is up and matched)
    Every node that the plant waits for (plant parameter ``wait_for``) publishes a
    :class:`ReadyReporter` report on the topic ``graph_ready`` (diagnostic_msgs/
    DiagnosticStatus, reliable, transient local, depth 1): its fully qualified name and,
    for each topic it publishes or subscribes, the number of its endpoints and their
    smallest matched count (``get_subscription_count`` / ``get_publisher_count``).  It
    re-publishes whenever these change (checked every 0.1 s on the steady clock).  The
    plant (:class:`ReadinessMonitor`) starts step 0 only when every waited-for node has
    reported and, among the plant and those nodes, every publisher is matched with every
    subscription of its topic and vice versa (matched counts >= the endpoints of the
    other side; extra listeners do not hurt).  Matching on the writer's side is what makes
    a reliable, volatile writer deliver its first sample, so no sample is lost at the
    start.  A node whose endpoints appear late (a recorder that subscribes on discovery)
    passes ``ready=`` so that it reports only when its set-up is complete.

Time stamps
    Sample k has the stamp t_k = k h in ns (:func:`esdi_ros.core.bag.step_stamp_ns`);
    the controller recovers k = round(t / h) (:func:`sample_index`) and evaluates the
    force law at the float k * h, exactly the time the offline simulator uses.
"""
from __future__ import annotations

import functools
from collections import deque
import math
import os
import re
import signal
import sys
import threading
import time

import rclpy
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..core import cdr
from ..core.bag import FRAME_ID, step_stamp_ns
from ..core.errors import EsdiError, ParameterError
from ..core.params import FIELD_OWNERS, FIELD_TYPE, MANIFOLD_OWNERS, MANIFOLD_TYPE, Spec, specs_for
from ..core.scenario import flatten

__all__ = ['FRAME_ID', 'READY_TOPIC', 'DATA_DEPTH', 'data_qos', 'ready_qos', 'step_stamp_ns', 'stamp_msg',
           'stamp_ns', 'sample_index', 'declare_parameters', 'refuse_invalid_changes', 'ReadyReporter',
           'ReadinessMonitor', 'EsdiNode', 'main', 'make_executor', 'steady_clock', 'guarded', 'params_files', 'spin']

#: the readiness handshake's topic (relative: it moves with the graph's namespace)
READY_TOPIC = 'graph_ready'
#: keep-last depth of every data topic; lockstep has one sample per topic in flight,
#: realtime tolerates a lag of this many samples before the queues drop any
DATA_DEPTH = 10000
#: topics that are no part of the graph's data flow (ignored by the handshake)
_INFRASTRUCTURE = ('/rosout', '/parameter_events')
#: how often a node looks at its matched counts (s, steady clock)
REPORT_PERIOD = 0.1
#: a node repeats an unchanged report this often (s): a lost transient-local delivery
#: costs at most this much delay at the start
REPORT_REPEAT = 1.0

_PTYPE = {'double': 'PARAMETER_DOUBLE', 'integer': 'PARAMETER_INTEGER', 'bool': 'PARAMETER_BOOL',
          'string': 'PARAMETER_STRING', 'double_array': 'PARAMETER_DOUBLE_ARRAY',
          'string_array': 'PARAMETER_STRING_ARRAY'}


# --- QoS and stamps -------------------------------------------------------------------

def data_qos():
    """Reliable, volatile, keep last :data:`DATA_DEPTH`: every data topic and /clock."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DATA_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def ready_qos():
    """Reliable, transient local, keep last 1: a late subscriber gets each node's last report."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp_msg(t_ns: int):
    """builtin_interfaces/Time of t_ns (ns)."""
    sec, nsec = cdr.split_ns(t_ns)
    return Time(sec=sec, nanosec=nsec)


def stamp_ns(stamp) -> int:
    """ns of a builtin_interfaces/Time."""
    return cdr.join_ns(stamp.sec, stamp.nanosec)


def stamped(t_ns: int, x: float, y: float, z: float = 0.0) -> bytes:
    """The serialized PointStamped / Vector3Stamped (frame ``world``) of (t_ns, x, y, z):
    the nodes publish CDR bytes made by :mod:`esdi_ros.core.cdr` (the bytes rclpy would
    send, and those of the offline bags) -- about 3x cheaper per message than rclpy's
    message objects, which matters in the lockstep chain (bench/graph.py)."""
    return cdr.encode_stamped(t_ns, FRAME_ID, x, y, z)


def float64(value: float) -> bytes:
    """The serialized std_msgs/Float64."""
    return cdr.encode_float64(value)


def clock(t_ns: int) -> bytes:
    """The serialized rosgraph_msgs/Clock."""
    return cdr.encode_clock(t_ns)


def read_stamped(data) -> tuple:
    """(t_ns, x, y, z) of a serialized PointStamped / Vector3Stamped."""
    return cdr.values(cdr.POINT_STAMPED, data)


def read_float64(data) -> float:
    """The value of a serialized std_msgs/Float64."""
    return cdr.values(cdr.FLOAT64, data)[0]


def sample_index(t_ns: int, h: float) -> int:
    """The sample k whose stamp is t_ns = round(k h 1e9) ns."""
    return int(round(t_ns / (h * 1e9)))


def guarded(callback):
    """Decorate a callback: an exception raised because the context was shut down meanwhile
    (SIGINT / SIGTERM arrived during the callback, e.g. "publisher's context is invalid")
    ends it quietly; any other exception propagates (a bug keeps its trace)."""
    @functools.wraps(callback)
    def run(*args, **kw):
        try:
            return callback(*args, **kw)
        except Exception:
            if rclpy.ok():
                raise
            return None
    return run


# --- parameters -------------------------------------------------------------------------

def _python(value):
    """rclpy parameter values as Spec.validate expects them (arrays as lists)."""
    if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
        return value
    return list(value)


def descriptor(spec: Spec):
    """The rclpy ParameterDescriptor of ``spec``: type, description with unit, what is
    allowed, range (FloatingPointRange with step 0 / IntegerRange) and read-only."""
    d = ParameterDescriptor(name=spec.name, type=getattr(ParameterType, _PTYPE[spec.type]),
                            description=spec.ros_description(), additional_constraints=spec.allowed(),
                            read_only=spec.read_only)
    if spec.low is not None or spec.high is not None:
        if spec.type == 'double':
            lo = -sys.float_info.max if spec.low is None else float(spec.low)
            hi = sys.float_info.max if spec.high is None else float(spec.high)
            d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
        elif spec.type == 'integer':
            lo = -2**63 if spec.low is None else int(math.ceil(spec.low + (1 if spec.low_open else 0)))
            hi = 2**63 - 1 if spec.high is None else int(math.floor(spec.high - (1 if spec.high_open else 0)))
            d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=1)]
    return d


def _ros_args(argv):
    """(params files, explicit -p names) from a command line's --ros-args sections."""
    files, inline, inside = [], [], False
    it = iter(argv or ())
    for a in it:
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a == '--params-file':
            files.append(next(it, ''))
        elif inside and a in ('-p', '--param'):
            inline.append(next(it, '').split(':=', 1)[0])
    return files, inline


def params_files(argv) -> list:
    """The ``--params-file`` paths of a command line's --ros-args sections."""
    return _ros_args(argv)[0]


def _section_pattern(section: str):
    """The node names a params-file section applies to, as rcl matches them: a fully
    qualified name ('sensor' means '/sensor'), '*' one name token, '**' any number."""
    parts = [t for t in str(section).strip('/').split('/') if t]
    rx = ''.join('(?:/[^/]+)*' if t == '**' else '/[^/]+' if t == '*' else '/' + re.escape(t) for t in parts)
    return re.compile(f'^{rx}$')


def _params_sections(node, argv) -> tuple:
    """(keys of the wildcard sections that apply to this node, keys of the sections that
    name it exactly, sections that name a node of its name elsewhere -- meant for it, but
    rcl does not apply them --, whether an exact one applies)."""
    files, inline = _ros_args(argv)
    fqn = node.get_fully_qualified_name()
    wild, mine, elsewhere, exact = set(), set(inline), [], False
    for path in files:
        try:
            with open(path, encoding='utf-8') as fh:
                doc = yaml.safe_load(fh) or {}
        except (OSError, yaml.YAMLError):
            continue                      # rcl has read it already; nothing to add here
        for section, body in doc.items() if isinstance(doc, dict) else ():
            section = str(section)
            if not _section_pattern(section).match(fqn):
                if '*' not in section and section.rstrip('/').rsplit('/', 1)[-1] == node.get_name():
                    elsewhere.append((section, path))
                continue
            params = flatten((body.get('ros__parameters') if isinstance(body, dict) else None) or {})
            if '*' in section:
                wild |= set(params)
            else:
                mine |= set(params)
                exact = True
    return wild, mine, elsewhere, exact


def declare_parameters(node, key: str, argv=None) -> dict:
    """Declare the parameters of NODE_SPECS[``key``] on ``node`` and return their
    validated values (module docstring).  ``argv``: the node's command line (for the
    params files, to tell shared ``/**`` keys from keys meant for this node)."""
    overrides = getattr(node, '_parameter_overrides', {})     # what rcl parsed for this node
    values: dict = {}

    def declare(spec: Spec):
        default = list(spec.default) if isinstance(spec.default, (list, tuple)) else spec.default
        try:
            value = node.declare_parameter(spec.name, default, descriptor(spec)).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as err:
            given = overrides[spec.name].value if spec.name in overrides else None
            spec.validate(_python(given))                      # raises the one-line message
            raise ParameterError(f'{spec.name} = {_python(given)!r}: expected {spec.allowed()} '
                                 f'({" ".join(str(err).split())})') from None
        values[spec.name] = spec.validate(_python(value))

    first = [t for owners, t in ((FIELD_OWNERS, FIELD_TYPE), (MANIFOLD_OWNERS, MANIFOLD_TYPE)) if key in owners]
    for spec in first:
        declare(spec)
    for spec in specs_for(key, values):
        if spec.name not in values:
            declare(spec)
    declared = set(values) | {'use_sim_time'}
    wild, mine, elsewhere, exact = _params_sections(node, argv)
    if elsewhere and not exact:
        section, path = elsewhere[0]
        name = node.get_name()
        node.get_logger().warning(
            f"section '{section}' of {path} does not apply to {node.get_fully_qualified_name()} (rcl reads it "
            f"as '/{section.lstrip('/')}'): its parameters keep their defaults; in a namespace name the "
            f'section /<namespace>/{name} or /**/{name}')
    unknown = sorted(k for k in overrides if not node.has_parameter(k) and not k.startswith('qos_overrides.')
                     and not (k in wild and k not in mine))
    if unknown:
        more = f' (and {len(unknown) - 1} more: {", ".join(unknown[1:])})' if len(unknown) > 1 else ''
        raise ParameterError(f'{unknown[0]}: unknown parameter{more}; {node.get_name()} declares: '
                             + ', '.join(sorted(declared)))
    return values


def refuse_invalid_changes(node, key: str, values: dict, sim_time: bool = True):
    """Install a set-parameters callback that refuses, with the reason, a change of a
    read-only parameter, of an unknown one, or to a value that Spec.validate rejects;
    ``sim_time=False``: also use_sim_time = true (the plant, which publishes /clock)."""
    table = {s.name: s for s in specs_for(key, values)}

    def check(params):
        for p in params:
            spec = table.get(p.name)
            if spec is None:
                if p.name == 'use_sim_time':
                    if p.value is True and not sim_time:
                        return SetParametersResult(successful=False, reason=f'use_sim_time: {node.get_name()} '
                                                   'publishes /clock and must run on wall-clock time')
                    continue
                return SetParametersResult(successful=False, reason=f'{p.name}: unknown parameter of {key}')
            if spec.read_only:
                return SetParametersResult(successful=False, reason=f'{p.name} is read-only: it cannot '
                                           f'change while {node.get_name()} runs')
            try:
                spec.validate(_python(p.value))
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    return check


# --- readiness handshake ------------------------------------------------------------------

def endpoint_counts(node, exclude=()) -> dict:
    """{('pub' | 'sub', topic): (endpoints, smallest matched count)} of ``node``'s data
    publishers and subscriptions (not /rosout, /parameter_events and ``exclude``)."""
    out: dict = {}
    skip = set(_INFRASTRUCTURE) | set(exclude)
    for kind, eps, count in (('pub', node.publishers, 'get_subscription_count'),
                             ('sub', node.subscriptions, 'get_publisher_count')):
        for ep in eps:
            topic = ep.topic_name
            if topic in skip:
                continue
            n, low = out.get((kind, topic), (0, None))
            c = getattr(ep, count)()
            out[(kind, topic)] = (n + 1, c if low is None else min(low, c))
    return out


def steady_clock():
    """A steady clock for timers: sim-time nodes have no /clock before step 0."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class ReadyReporter:
    """Publish this node's endpoints and matched counts on :data:`READY_TOPIC` whenever
    they change (module docstring).  ``ready()`` (optional) gates the reports: a node that
    creates endpoints later reports only once ``ready()`` is true."""

    def __init__(self, node, ready=None, period: float = REPORT_PERIOD):
        self.node, self.ready = node, ready
        self._pub = node.create_publisher(DiagnosticStatus, READY_TOPIC, ready_qos())
        self._exclude = (self._pub.topic_name,)
        self._last = None
        self._sent = 0
        self._timer = node.create_timer(period, self.report, clock=steady_clock())
        self.report()

    @guarded
    def report(self):
        if self.ready is not None and not self.ready():
            return
        counts = endpoint_counts(self.node, self._exclude)
        now = time.monotonic()
        if counts == self._last and now - self._sent < REPORT_REPEAT:
            return
        self._last, self._sent = counts, now
        msg = DiagnosticStatus(level=DiagnosticStatus.OK, name=self.node.get_fully_qualified_name(),
                               message='endpoints', hardware_id=f'pid {os.getpid()}')
        msg.values = [KeyValue(key=f'{kind} {topic}', value=f'{n} {low}')
                      for (kind, topic), (n, low) in sorted(counts.items())]
        self._pub.publish(msg)


def parse_report(msg) -> dict:
    """The endpoint counts of a :class:`ReadyReporter` message."""
    out = {}
    for kv in msg.values:
        kind, topic = kv.key.split(' ', 1)
        n, low = kv.value.split()
        out[(kind, topic)] = (int(n), int(low))
    return out


class ReadinessMonitor:
    """The plant's side of the handshake: collects reports of the ``wait_for`` nodes and
    decides whether the graph is up and matched (module docstring)."""

    def __init__(self, node, wait_for):
        self.node = node
        ns = node.get_namespace().rstrip('/')
        self.wanted = {w if w.startswith('/') else f'{ns}/{w}': w for w in wait_for}
        self.reports: dict = {}
        self.on_change = None
        self._sub = node.create_subscription(DiagnosticStatus, READY_TOPIC, self._on_report, ready_qos())

    @guarded
    def _on_report(self, msg):
        if msg.name in self.wanted:
            self.reports[msg.name] = parse_report(msg)
            if self.on_change is not None:
                self.on_change()

    def endpoints(self) -> dict:
        """{node fqn: counts}: the plant's own (live) and the reported ones."""
        own = endpoint_counts(self.node, (self._sub.topic_name,))
        return {self.node.get_fully_qualified_name(): own, **self.reports}

    def problems(self) -> list:
        """What is still missing; [] when every endpoint is matched."""
        missing = [(fqn, w) for fqn, w in self.wanted.items() if fqn not in self.reports]
        out = []
        if missing:
            present = {(ns.rstrip('/') + '/' + n) for n, ns in self.node.get_node_names_and_namespaces()}
            reporters = {i.node_namespace.rstrip('/') + '/' + i.node_name
                         for i in self.node.get_publishers_info_by_topic(self._sub.topic_name)}
            for fqn, w in missing:
                why = ('it publishes on ' + self._sub.topic_name + ', but nothing arrived' if fqn in reporters else
                       'it is in the graph but publishes no report' if fqn in present
                       else 'it is not in the graph: not started, or not discovered')
                out.append(f"no readiness report from node '{w}' ({why})")
        eps = self.endpoints()
        for name, counts in eps.items():
            for (kind, topic), (_, low) in sorted(counts.items()):
                other = 'sub' if kind == 'pub' else 'pub'
                peers = [(n, c[(other, topic)][0]) for n, c in eps.items() if n != name and (other, topic) in c]
                need = sum(k for _, k in peers)
                if low < need:
                    side = 'subscriptions' if kind == 'pub' else 'publishers'
                    out.append(f"{name} {'publisher' if kind == 'pub' else 'subscription'} {topic} matched "
                               f"{low} of {need} {side} ({', '.join(n for n, _ in peers)})")
        return out

    def publishers_of(self, topic: str) -> list:
        """Nodes (fqn) that reported a publisher of ``topic``."""
        return [n for n, c in self.endpoints().items() if ('pub', topic) in c]

    def subscriptions_of(self, name: str) -> list:
        return [t for (kind, t) in self.endpoints().get(name, {}) if kind == 'sub']

    def upstream(self, topic: str, seen=None) -> list:
        """[(node, topic)] of the chain that produces ``topic``: who publishes it, what that
        node subscribes, who publishes that, ... (for error messages)."""
        seen = set() if seen is None else seen
        out = []
        for name in self.publishers_of(topic):
            if name in seen or name == self.node.get_fully_qualified_name():
                continue
            seen.add(name)
            out.append((name, topic))
            for t in self.subscriptions_of(name):
                if t != '/clock':
                    out += self.upstream(t, seen)
        return out


# --- the node base class and main ---------------------------------------------------------

class StampPairing:
    """Pairs the k-th stamped input (its t_k and whatever the node derived from it) with the
    k-th ``signal_hp`` value, first in first out, and calls ``on_pair(stamped, y_hp)``.

    Both topics are reliable and ordered with one message per sample, so the pairs are exact
    in lockstep, and in realtime while the signal lags the stamps by fewer than
    :data:`DATA_DEPTH` samples; beyond that the oldest stamps are dropped with one warning.
    Used by the ``controller`` (position stamps) and the ``es_controller`` (state stamps).
    """

    def __init__(self, node, on_pair, stamp_topic: str):
        self.node, self.on_pair, self.stamp_topic = node, on_pair, stamp_topic
        self.stamps: deque = deque()
        self.signals: deque = deque()
        self.samples = 0
        self.dropped = 0

    def stamp(self, item):
        self.stamps.append(item)
        if len(self.stamps) > DATA_DEPTH:
            self.stamps.popleft()
            self.dropped += 1
            if self.dropped == 1:
                self.node.get_logger().warning(f'signal_hp lags {self.stamp_topic} by more than {DATA_DEPTH} '
                                               'samples: dropping the oldest stamps')
        self._drain()

    def signal(self, y_hp: float):
        self.signals.append(y_hp)
        self._drain()

    def _drain(self):
        while self.stamps and self.signals:
            self.on_pair(self.stamps.popleft(), self.signals.popleft())
            self.samples += 1


class EsdiNode(Node):
    """Base class of the esdi_ros nodes, created with the default name ``KEY``
    (remappable with ``--ros-args -r __node:=NAME``).

    ``KEY`` names the node's entry in NODE_SPECS; :meth:`setup` declares and validates the
    parameters, calls :meth:`build` (the subclass creates its core objects and endpoints)
    and starts the :class:`ReadyReporter`.  A node ends itself with :meth:`finish` or
    :meth:`fail` (``exit_code`` / ``error``), which :func:`main` turns into the exit code
    and one line on stderr."""

    KEY = ''
    REPORT = True           # run a ReadyReporter
    SIM_TIME = True         # may run on /clock (False: the plant)

    def __init__(self):
        super().__init__(self.KEY)
        self.exit_code = None
        self.error = None

    def setup(self, argv):
        self.values = declare_parameters(self, self.KEY, argv)
        self.build(self.values)
        refuse_invalid_changes(self, self.KEY, self.values, sim_time=self.SIM_TIME)
        self.reporter = ReadyReporter(self) if self.REPORT else None

    def build(self, values: dict):
        raise NotImplementedError

    def finish(self, code: int = 0):
        if self.exit_code is None:
            self.exit_code = code

    def fail(self, message: str, code: int = 1):
        if self.exit_code is None:
            self.error = message
            self.exit_code = code


def make_executor(context=None):
    """rclpy's EventsExecutor (about 3x the lockstep rate of the SingleThreadedExecutor on
    the 4-process ring here, bench/graph.py) unless ESDI_EXECUTOR=single.  Only its
    ``spin_once`` is used: its ``spin()`` does not run timers in this rclpy (7.1)."""
    if os.environ.get('ESDI_EXECUTOR', 'events') == 'single':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def spin(node, done=lambda: False, executor=None):
    """Spin ``node`` (on :func:`make_executor`'s executor unless given) until ``done()``
    or until SIGINT / SIGTERM shut the context down."""
    if executor is None:
        executor = make_executor()
        executor.add_node(node)
    try:
        while rclpy.ok() and not done():
            executor.spin_once(timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


#: how long (s) a node that gets SIGINT / SIGTERM waits for every reliable subscriber to
#: acknowledge what its publishers sent, before it exits (esdi run's launcher stops the
#: graph's nodes first and the recorder only after they have exited, so the recorder
#: gets every sample; Fast DDS acknowledges within ~0.06 s with esdi run's 50 ms
#: heartbeats).  The launcher escalates to SIGTERM after 5 s.
STOP_ACK_TIMEOUT = 2.0


def init_stoppable(argv) -> threading.Event:
    """rclpy.init without rclpy's signal handlers (which would shut the context down at
    once, dropping what the publishers have not delivered yet): SIGINT and SIGTERM set
    the returned Event instead; the caller stops spinning, waits for the acknowledgements
    (:func:`wait_acked`) and shuts rclpy down."""
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def wait_acked(node, timeout: float = STOP_ACK_TIMEOUT) -> list:
    """Wait (at most ``timeout`` s in all) until every reliable subscriber has acknowledged
    the messages of ``node``'s data publishers (not /rosout, /parameter_events and the
    readiness reports); returns the topics still unacknowledged."""
    deadline = time.monotonic() + timeout
    left = []
    for pub in list(node.publishers):
        topic = pub.topic_name
        if topic in _INFRASTRUCTURE or topic.rsplit('/', 1)[-1] == READY_TOPIC:
            continue
        try:
            if not pub.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 0.0))):
                left.append(topic)
        except _rclpy.RCLError:
            left.append(topic)
    return left


def main(cls, args=None) -> int:
    """Run the node class ``cls`` (an rclpy Node with :class:`EsdiNode`) until it
    finishes, fails, or gets SIGINT/SIGTERM; then wait until its messages are
    acknowledged (:func:`wait_acked`) and exit.  Exit codes: 0 done or stopped, 1 failed
    at run time, 2 bad parameters."""
    argv = sys.argv if args is None else args
    for path in params_files(argv):
        if not os.path.isfile(path):
            print(f'{cls.KEY}: error: --params-file {path}: no such file', file=sys.stderr)
            return 2
    try:
        stop = init_stoppable(argv)
    except Exception as err:                   # rcl's argument / params-file parser
        print(f'{cls.KEY}: error: bad command line: {" ".join(str(err).split())}', file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        try:
            node = cls()
            node.setup(argv)
        except EsdiError as err:
            name = node.get_name() if node is not None else cls.KEY
            print(f'{name}: error: {err}', file=sys.stderr)
            return 2
        spin(node, lambda: node.exit_code is not None or stop.is_set())
        code = node.exit_code or 0
        if node.error:
            print(f'{node.get_name()}: error: {node.error}', file=sys.stderr)
        left = wait_acked(node)
        if left:
            print(f'{node.get_name()}: warning: not acknowledged by every subscriber within {STOP_ACK_TIMEOUT:g} s: '
                  + ', '.join(left), file=sys.stderr)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
