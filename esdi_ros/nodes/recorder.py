"""The ``recorder`` node: the graph's topics into a rosbag2 bag (MCAP), as serialized bytes.

Subscriptions are raw (``raw=True``): each message is written as the CDR bytes that
arrived, never deserialized.  A topic is subscribed when its first publisher is
discovered, with the QoS rosbag2 would request (reliable if every publisher offers it,
transient local likewise) and a keep-last queue of ``queue_depth``; the publishers'
offered profiles go into the bag.  Relative names resolve in the node's namespace.

Log time (the simulated time a message belongs to, ns):

* ``/clock``: its clock field; types whose first field is a std_msgs/Header
  (PointStamped, Vector3Stamped, ...): header.stamp (read from the first 12 bytes);
* other types (std_msgs/Float64: signal, eta, signal_hp) carry no time.  In
  ``lockstep`` mode every topic has exactly one message per step, so the n-th message
  of a topic belongs to step n: log time n h.  This needs the recorder to be up before
  the first step (``esdi run`` makes the plant wait for its subscriptions).  In
  ``realtime`` mode such a message gets the latest /clock received.

The publish time is the wall-clock time the message was taken (ns since the epoch) and
the sequence number the topic's receive counter (0, 1, ...): rclpy's EventsExecutor,
used for speed, does not pass message info.

``sample_rate`` (h = 1/sample_rate) and ``mode`` come from ``scenario_file`` if given
(the plant's values), which is also stored in the bag (see :mod:`esdi_ros.core.bag`).

Ending: SIGINT (Ctrl-C) or SIGTERM stops taking new work, records what is still
queued (until the subscriptions are quiet for 0.2 s, at most 2 s), then finishes the
bag (last chunk, summary, metadata.yaml).  Every ``chunk_size`` bytes or
``flush_interval`` seconds a chunk is handed to the OS, so a SIGKILL loses at most the
last chunk (``esdi bag repair`` finishes such a bag).  A write error (disk full) stops
the recorder with a one-line error; what was written stays readable.  Exit codes: 0,
1 write error, 2 bad parameters.
"""
from __future__ import annotations

import functools
import importlib
import re
import signal
import sys
import threading
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from ..core import bag, cdr, scenario
from ..core.errors import EsdiError, ParameterError

NODE = 'recorder'
DISCOVERY_PERIOD = 0.05       # s between looks at the graph for the topics' publishers
QUIET = 0.2                   # s without a message that ends the drain after a stop
DRAIN_LIMIT = 2.0             # s at most for the drain


_PTYPE = {'double': 'DOUBLE', 'integer': 'INTEGER', 'bool': 'BOOL', 'string': 'STRING',
          'double_array': 'DOUBLE_ARRAY', 'string_array': 'STRING_ARRAY'}


def declare_parameters(node: Node, name: str) -> dict:
    """Declare ``name``'s parameters from :data:`esdi_ros.core.params.NODE_SPECS` (type,
    description with unit, range, read-only) and return their validated values; a bad
    value raises ParameterError naming parameter, value and what is allowed."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    from ..core.params import NODE_SPECS
    values = {}
    for spec in NODE_SPECS[name]:
        d = ParameterDescriptor(name=spec.name, type=getattr(ParameterType, 'PARAMETER_' + _PTYPE[spec.type]),
                                description=spec.ros_description(), read_only=spec.read_only,
                                additional_constraints=spec.allowed())
        if spec.type == 'double' and spec.low is not None and spec.high is not None:
            d.floating_point_range = [FloatingPointRange(from_value=spec.low, to_value=spec.high, step=0.0)]
        elif spec.type == 'integer' and (spec.low is not None or spec.high is not None):
            d.integer_range = [IntegerRange(from_value=int(spec.low if spec.low is not None else -2**63),
                                            to_value=int(spec.high if spec.high is not None else 2**63 - 1),
                                            step=1)]
        default = list(spec.default) if isinstance(spec.default, (list, tuple)) else spec.default
        try:
            value = node.declare_parameter(spec.name, default, d).value
        except InvalidParameterValueException as err:
            m = re.search(r'Invalid parameter value \((.*?)\) for parameter', str(err))
            shown = m.group(1) if m else '?'
            raise ParameterError(f'{name}.{spec.name} = {shown}: expected {spec.allowed()}') from None
        except InvalidParameterTypeException as err:
            raise ParameterError(f'{name}.{spec.name}: {" ".join(str(err).split())}; expected '
                                 f'{spec.allowed()}') from None
        values[spec.name] = spec.validate(list(value) if isinstance(value, (list, tuple)) else value, f'{name}.')
    return values


def message_class(type_name: str):
    """The Python message class of 'pkg/msg/Type'."""
    pkg, ns, name = cdr.split_type(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError):
        raise ParameterError(f'message type {type_name}: the Python package {pkg} is not installed') from None


def request_qos(infos, depth: int) -> QoSProfile:
    """rosbag2's adapted request: reliable / transient local only if every publisher
    offers it (so the subscription matches them all)."""
    rel = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    tl = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if rel else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if tl else DurabilityPolicy.VOLATILE)


def offered_profile(info) -> bag.QosProfile:
    q = info.qos_profile
    return bag.QosProfile.from_enums(int(q.history), q.depth, int(q.reliability), int(q.durability),
                                     q.deadline.nanoseconds, q.lifespan.nanoseconds, int(q.liveliness),
                                     q.liveliness_lease_duration.nanoseconds, q.avoid_ros_namespace_conventions)


class Recorder(Node):
    """See the module docstring."""

    def __init__(self, **kw):
        super().__init__(NODE, **kw)
        p = declare_parameters(self, NODE)
        if not p['bag']:
            raise ParameterError('recorder.bag = \'\': expected the directory of the bag to write')
        self.h = 1.0 / p['sample_rate']
        self.mode = p['mode']
        attachments = {}
        if p['scenario_file']:
            sc = scenario.load(p['scenario_file'])
            self.h, self.mode = sc.h, sc.node(sc.plant_node)['mode']
            attachments[bag.SCENARIO_ATTACHMENT] = ('application/yaml', bag.scenario_yaml(sc).encode('utf-8'))
        self.depth = p['queue_depth']
        self.topics = list(dict.fromkeys(self.resolve_topic_name(t) for t in p['topics']))
        self.writer = bag.BagWriter(p['bag'], chunk_size=p['chunk_size'], compression=p['compression'],
                                    attachments=attachments, fsync=p['fsync'],
                                    custom_data={'esdi_ros.mode': self.mode,
                                                 'esdi_ros.sample_rate_hz': repr(1.0 / self.h)})
        self.flush_interval = p['flush_interval']
        self.last_flush = time.monotonic()
        self.count = {t: 0 for t in self.topics}
        self.clock_ns = 0
        self.failed: EsdiError | None = None
        self.last_message = time.monotonic()
        self._subs = {}
        self._pending = set(self.topics)
        self._timer = self.create_timer(DISCOVERY_PERIOD, self.discover)
        self.discover()
        self.get_logger().info(f'recording {", ".join(self.topics)} to {p["bag"]} ({self.mode}, h = {self.h:g} s)')

    # -- discovery -----------------------------------------------------------------------
    def discover(self):
        """Subscribe to every wanted topic that has publishers now."""
        if not self._pending:
            return
        types = dict(self.get_topic_names_and_types())
        for topic in sorted(self._pending):
            infos = self.get_publishers_info_by_topic(topic) if topic in types else []
            if not infos:
                continue
            type_name = infos[0].topic_type
            cls = message_class(type_name)
            self.writer.add_topic(topic, type_name, [offered_profile(i) for i in infos],
                                  str(infos[0].topic_type_hash) or None)
            kind = cdr.stamp_kind(type_name)
            cb = functools.partial(self.on_message, topic, kind)
            self._subs[topic] = self.create_subscription(cls, topic, cb, request_qos(infos, self.depth), raw=True)
            self._pending.discard(topic)
        if not self._pending:
            self._timer.cancel()

    @property
    def subscribed(self) -> list:
        return sorted(self._subs)

    # -- messages ------------------------------------------------------------------------
    def on_message(self, topic, kind, data):
        if self.failed is not None:
            return
        n = self.count[topic]
        if kind is not None:
            try:
                t = cdr.leading_time_ns(data)
            except cdr.CdrError as err:
                self.get_logger().warning(f'{topic}: dropped a malformed message: {err}')
                return
            if kind == 'clock':
                self.clock_ns = t
        elif self.mode == 'lockstep':
            t = bag.step_stamp_ns(n, self.h)
        else:
            t = self.clock_ns
        try:
            self.writer.write(topic, t, data, time.time_ns(), n)
        except bag.BagError as err:
            self.failed = err
            return
        self.count[topic] = n + 1
        self.last_message = time.monotonic()

    def maybe_flush(self):
        now = time.monotonic()
        if now - self.last_flush >= self.flush_interval and self.failed is None:
            self.last_flush = now
            try:
                self.writer.flush()
            except bag.BagError as err:
                self.failed = err

    def finish(self) -> dict | None:
        """Finish the bag; returns its metadata (None if the writer had failed)."""
        for sub in self._subs.values():
            self.destroy_subscription(sub)
        self._subs.clear()
        if self.failed is not None:
            return None
        try:
            return self.writer.close()
        except bag.BagError as err:
            self.failed = err
            return None


def spin_until(executor, node, stop: threading.Event):
    while not stop.is_set() and node.failed is None:
        executor.spin_once(timeout_sec=0.05)
        node.maybe_flush()


def drain(executor, node):
    """Take what is still queued: spin until QUIET s pass without a message."""
    start = time.monotonic()
    node.last_message = min(node.last_message, start)
    while node.failed is None and time.monotonic() - start < DRAIN_LIMIT:
        executor.spin_once(timeout_sec=0.02)
        if time.monotonic() - max(node.last_message, start) > QUIET:
            break


def install_stop_handlers(stop: threading.Event):
    """SIGINT and SIGTERM set ``stop`` (instead of rclpy's handlers, which would shut the
    context down before the queued messages are recorded)."""
    def handler(signum, frame):
        stop.set()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def main(args=None) -> int:
    from rclpy.experimental import EventsExecutor
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    install_stop_handlers(stop)
    node = None
    code = 0
    try:
        node = Recorder()
        executor = EventsExecutor()
        executor.add_node(node)
        spin_until(executor, node, stop)
        if node.failed is None:
            drain(executor, node)
    except EsdiError as err:
        print(f'{NODE}: error: {err}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            meta = node.finish()
            if node.failed is not None:
                print(f'{NODE}: error: {node.failed}', file=sys.stderr)
                code = 1
            elif meta is not None:
                counts = ', '.join(f'{t} {node.count.get(t, 0)}' for t in node.topics)
                print(f'{NODE}: wrote {meta["message_count"]} messages to {node.writer.path} ({counts})',
                      file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
