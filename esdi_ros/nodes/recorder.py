"""The ``recorder`` node: the graph's topics into a rosbag2 bag (MCAP), as serialized bytes.

Topics: ``topics``, by default (``['']``) the recorded topics of the stored scenario's
graph (its description in :mod:`esdi_ros.core.graphs`: ``recorded_topics``; source
seeking /clock, position, velocity, signal, eta, signal_hp, force; classical ES /clock,
state, signal, eta, signal_hp, theta, theta_hat, amplitude), the source-seeking ones
without a scenario.

Subscriptions are raw (``raw=True``): each message is written as the CDR bytes that
arrived, never deserialized.  A topic is subscribed when its first publisher is
discovered, with the QoS rosbag2 would request (reliable if every publisher offers it,
transient local likewise) and a keep-last queue of ``queue_depth``; the publishers'
offered profiles go into the bag.  Relative names resolve in the node's namespace.

Log time (the simulated time a message belongs to, ns):

* ``/clock``: its clock field; types whose first field is a std_msgs/Header
  (PointStamped, Vector3Stamped, ...): header.stamp (read from the first 12 bytes);
* other types (std_msgs/Float64: signal, eta, signal_hp; theta, theta_hat, amplitude)
  carry no time.  Every node of
  the graph publishes one message per message it receives, so every topic has exactly
  one message per step and the n-th message of a topic belongs to step n: log time n h.
  This needs the recorder to be up before the first step (``esdi run`` makes the plant
  wait for its subscriptions; the readiness handshake).  In ``lockstep`` mode that is
  exact (nothing can be lost: the plant waits for every step).  In ``realtime`` mode a
  message could be lost under overload, which would shift every later count; so there the
  count must stay within [s - RESYNC_WINDOW, s + 1], s the step of the latest /clock
  received, else it restarts at s (counted as a resync in the end report).  (Simply
  taking the latest /clock mislabels ~10 % of the messages in a realtime run at 200 Hz
  here: /clock k+1 often arrives before the signal of step k.)

The publish time is the wall-clock time the message was taken (ns since the epoch) and
the sequence number the topic's receive counter (0, 1, ...): rclpy's EventsExecutor,
used for speed, does not pass message info.

The scenario is stored in the bag (see :mod:`esdi_ros.core.recording`): ``scenario_file``, or
by default the ``--params-file`` that is a scenario (has the ``esdi`` section: the
config files, and the params.yaml ``esdi run`` gives every node;
:func:`esdi_ros.nodes.parameters.scenario_of`).  ``sample_rate``
(h = 1/sample_rate) and ``mode`` then come from it (the plant's values).

Ending: SIGINT (Ctrl-C) or SIGTERM stops taking new work, records what is still
queued (until the subscriptions are quiet for 0.2 s, at most 3 s), then finishes the
bag (last chunk, summary, metadata.yaml).  ``max_bag_size`` / ``max_bag_duration`` split
the bag into several files as ``ros2 bag record`` does (:class:`esdi_ros.core.bag.BagWriter`;
each file finished when the next starts).  Every ``chunk_size`` bytes or
``flush_interval`` seconds a chunk is handed to the OS, so a SIGKILL loses at most the
last chunk (``esdi bag repair`` finishes such a bag).  A write error (disk full) stops
the recorder with a one-line error; what was written stays readable.  Exit codes: 0,
1 write error, 2 bad parameters.
"""
from __future__ import annotations

import functools
import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import bag, cdr, graphs, recording
from ..core.errors import EsdiError
from .callbacks import steady_clock
from .messages import message_class
from .parameters import declare_bag_parameters, scenario_of
from .readiness import ReadyReporter
from . import status
from .runtime import run_nodes

NODE = 'recorder'
DISCOVERY_PERIOD = 0.05       # s between looks at the graph for the topics' publishers
#: realtime, topics without a time: the n-th message belongs to step n while that lies in
#: [latest /clock step - RESYNC_WINDOW, latest + 1]; outside (a message was lost) the count
#: restarts at the latest /clock.  The queues are deeper than the window: the publishers
#: keep messages.DATA_DEPTH = 10000 samples (the classical graph's messages.RECORD_DEPTH
#: as many), the recorder's subscriptions ``queue_depth`` (default 10000).
RESYNC_WINDOW = 100
QUIET = 0.2                   # s without a message that ends the drain after a stop
DRAIN_LIMIT = 3.0             # s at most for the drain (esdi run sends SIGTERM 5 s after SIGINT)


def default_topics(topics, sc) -> list:
    """The ``topics`` parameter, or for its default [''] the recorded topics of the
    scenario's graph with its values (:meth:`esdi_ros.core.graphs.GraphSpec.recorded_topics`;
    the default graph's without a scenario)."""
    wanted = [t for t in topics if t]
    if wanted:
        return wanted
    if sc is None:
        return list(graphs.graph(graphs.DEFAULT_GRAPH).recorded_topics())
    if hasattr(sc, 'robots'):                   # a fleet: every robot's topics in its namespace, one /clock
        return list(dict.fromkeys(recording.resolve_topic(t, ns or '/') for ns, r in sc.robots.items()
                                  for t in r.spec.recorded_topics(r.values)))
    return list(sc.spec.recorded_topics(sc.values))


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
    """See the module docstring.  It runs on :func:`esdi_ros.nodes.runtime.run_nodes` like
    every node, alone or composed: it never ends by itself (``exit_code`` is 1 once a
    write failed), it is stopped last (``STOP_LAST``), it takes what is still queued
    (:meth:`drain`) and finishes the bag (:meth:`close`)."""

    KEY = NODE
    STOP_LAST = True

    @classmethod
    def create(cls, argv, namespace=None):
        return cls(argv) if namespace is None else cls(argv, namespace=namespace)

    @property
    def exit_code(self):
        return None if self.failed is None else 1

    @property
    def error(self):
        return None if self.failed is None else str(self.failed)

    def __init__(self, argv=None, **kw):
        super().__init__(NODE, **kw)
        p = declare_bag_parameters(self, NODE, argv, 'the directory of the bag to write')
        self.h = 1.0 / p['sample_rate']
        self.mode = p['mode']
        attachments = {}
        sc = scenario_of(p['scenario_file'], argv)
        if sc is not None:
            first = sc.first if hasattr(sc, 'robots') else sc
            self.h, self.mode = first.h, first.node(first.plant_node)['mode']
            attachments = recording.scenario_attachment(sc)
        self.scenario = sc
        self.depth = p['queue_depth']
        self.topics = list(dict.fromkeys(self.resolve_topic_name(t) for t in default_topics(p['topics'], sc)))
        self.writer = bag.BagWriter(p['bag'], chunk_size=p['chunk_size'], compression=p['compression'],
                                    attachments=attachments, fsync=p['fsync'], max_bag_size=p['max_bag_size'],
                                    max_bag_duration=p['max_bag_duration'],
                                    custom_data={'esdi_ros.mode': self.mode,
                                                 'esdi_ros.sample_rate_hz': repr(1.0 / self.h)})
        self.flush_interval = p['flush_interval']
        self.last_flush = time.monotonic()
        self.count = {t: 0 for t in self.topics}
        self.next_step: dict = {}            # topics without a time: the step of the next message
        self.resyncs: dict = {}
        self.clock_ns = 0
        self.failed: EsdiError | None = None
        self.last_message = time.monotonic()
        self._subs = {}
        self._pending = set(self.topics)
        self._timer = self.create_timer(DISCOVERY_PERIOD, self.discover, clock=steady_clock())
        self._flush_timer = self.create_timer(min(self.flush_interval, 0.05), self.maybe_flush,
                                              clock=steady_clock())
        self.discover()
        # the plant's readiness handshake: report once every topic is subscribed
        self.reporter = ReadyReporter(self, ready=lambda: not self._pending)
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
        else:
            k = self.next_step.get(topic, 0)
            if self.mode == 'realtime':
                latest = int(round(self.clock_ns / (self.h * 1e9)))
                if not latest - RESYNC_WINDOW <= k <= latest + 1:
                    k = latest                      # a message was lost: count on from the clock
                    self.resyncs[topic] = self.resyncs.get(topic, 0) + 1
            self.next_step[topic] = k + 1
            t = recording.step_stamp_ns(k, self.h)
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

    def drain(self, executor):
        """Take what is still queued: spin until QUIET s pass without a message (at most
        DRAIN_LIMIT s)."""
        start = time.monotonic()
        self.last_message = min(self.last_message, start)
        while self.failed is None and time.monotonic() - start < DRAIN_LIMIT:
            executor.spin_once(timeout_sec=0.02)
            if time.monotonic() - max(self.last_message, start) > QUIET:
                break

    def close(self) -> int:
        """Finish the bag and say what it holds; 1 if a write failed (reported by the
        runner already), else 0."""
        meta = self.finish()
        if self.failed is not None:
            if self.exit_code is not None and not getattr(self, 'reported', False):   # failed in drain/close
                print(f'{NODE}: error: {self.failed}', file=sys.stderr)
                status.emit('error', NODE, message=str(self.failed))
            return 1
        if meta is not None:
            counts = ', '.join(f'{t} {self.count.get(t, 0)}' for t in self.topics)
            resync = ('; count restarted at the latest /clock: ' + ', '.join(
                f'{t} {n}x' for t, n in sorted(self.resyncs.items()))) if self.resyncs else ''
            files = len(meta['relative_file_paths'])
            split = f' in {files} files' if files > 1 else ''
            print(f'{NODE}: wrote {meta["message_count"]} messages to {self.writer.path}{split} ({counts}){resync}',
                  file=sys.stderr)
        return 0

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


def main(args=None) -> int:
    return run_nodes([Recorder], args)


if __name__ == '__main__':
    sys.exit(main())
