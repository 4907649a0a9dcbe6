"""Intra-process delivery between the nodes of one composed process: rclcpp's
intra-process communication, which rclpy lacks, for the package's composed runs
(``esdi run --compose``, the ``container``).

In a process of several nodes (:func:`esdi_ros.nodes.runtime.run_nodes`) each data
publisher's ``publish`` is routed through :class:`LocalDelivery`: while every subscriber
of the process's topics is a subscription of this process, a message is handed to the
subscriptions' callbacks directly -- the CDR bytes (raw subscriptions; a message object
is serialized when it is published) or the message deserialized from them, in publish
order -- without Fast DDS (no history, no take, no executor event per subscription: the
composed lockstep graph spent more than half its time there, bench/graph.py).

As soon as a subscriber outside the process listens to any routed topic -- more matched
subscribers than local ones, or a subscription of another node in the ROS graph, looked
at every :data:`CHECK_PERIOD` and whenever the process's subscriptions change: a
recorder in another process, ``ros2 topic echo``, Foxglove, a node on another host --
the whole process publishes through DDS for the rest of the run (never back: a message
still in DDS's queues could be overtaken), its own subscriptions too: what is still
queued goes out through DDS first, then ``publish`` is rclpy's again, so no topic's
messages are reordered, and /clock and the data keep one path (a recorder labels
Float64 samples by counting them against /clock).  A groups composition whose processes
listen to each other therefore runs through DDS, as before.  What is routed: volatile
publishers of the nodes (not transient-local ones such as the readiness reports, whose
history late subscribers need, and not /rosout or /parameter_events); local
subscriptions count only where DDS would match them (same type; a reliable subscription
needs a reliable publisher, a transient-local one a transient-local publisher) and only
with message-only callbacks.  A local subscription created while a message is queued
gets it (a DDS reader would not): only the recorder subscribes late, before step 0.

Order and re-entrance: ``publish`` appends the message to one FIFO queue of the process
(under a lock, from any thread: the realtime plant's stepping thread too); the queue is
delivered by an executor task (``executor.create_task``), at most :data:`BATCH`
messages per task, so callbacks never nest, a step's messages go out in the order they
were published, and timers and other events run between batches.  The queue holds at
most ``DATA_DEPTH`` messages per routed publisher in all, the oldest dropped first (``dropped``
counts them): the bound of the DDS histories it replaces when every publisher publishes
once a step, as the graphs' do (an executor lagging further in realtime loses the
oldest samples, as with DDS).  A
callback that raises stops the delivery; :meth:`LocalDelivery.failure` gives the
exception (its traceback names the node) to the process's runner, which reports it as if
the executor had raised it.  When the run stops, :meth:`LocalDelivery.close` delivers
what is still queued (at most :data:`CLOSE_LIMIT` s) to the nodes that keep running after
the others (the recorder: ``STOP_LAST``), which DDS would still have brought it, or
through DDS if a subscriber outside listens; from then on ``publish`` is rclpy's.

``ESDI_INTRAPROCESS=0`` turns it off (every message through Fast DDS; bench/graph.py
compares both, and test/test_intraprocess.py checks that both record the same messages:
topics, log times and CDR bytes).
"""
from __future__ import annotations

import collections
import math
import os
import threading
import time

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from .messages import DATA_DEPTH
from .readiness import INFRASTRUCTURE

__all__ = ['LocalDelivery', 'BATCH', 'CHECK_PERIOD', 'CLOSE_LIMIT', 'ENV', 'enabled']

#: messages per executor task (a Fig. 4 step is 7 messages)
BATCH = 256
#: how often (s) a route looks whether its publisher's matched count changed (an outside
#: subscriber that matched meanwhile misses at most this much, as if its discovery had taken
#: that much longer; a look per message was a twelfth of a composed step)
CHECK_PERIOD = 0.005
#: at the stop, how long (s) :meth:`LocalDelivery.close` may deliver what is queued (the
#: recorder's own drain limit; the launcher's stop grace is longer)
CLOSE_LIMIT = 3.0
#: environment variable: '0' turns intra-process delivery off
ENV = 'ESDI_INTRAPROCESS'


def enabled(env=None) -> bool:
    """Whether composed processes deliver between their nodes directly (``ESDI_INTRAPROCESS``
    is not '0')."""
    return (os.environ if env is None else env).get(ENV, '1') != '0'


def _compatible(pub_qos, sub_qos) -> bool:
    """Whether DDS would match a subscription of ``sub_qos`` with a publisher of ``pub_qos``
    (reliability and durability: the subscriber may ask for less, never for more)."""
    if sub_qos.reliability == ReliabilityPolicy.RELIABLE and pub_qos.reliability != ReliabilityPolicy.RELIABLE:
        return False
    return not (sub_qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and pub_qos.durability != DurabilityPolicy.TRANSIENT_LOCAL)


class _Route:
    """One routed publisher: its DDS ``publish``, and the local subscriptions of its topic
    (refreshed when its matched count or the process's subscriptions change)."""

    __slots__ = ('hub', 'pub', 'dds_publish', 'msg_type', 'topic', 'key', 'local', 'checked')

    def __init__(self, hub: 'LocalDelivery', pub):
        self.hub, self.pub = hub, pub
        self.dds_publish = pub.publish                  # the bound rclpy method
        self.msg_type = pub.msg_type
        self.topic = pub.topic_name
        self.key = (-1, -1)                             # (matched count, subscriptions generation)
        self.local = ()                                 # ((callback, raw, msg_type, node), ...)
        self.checked = -1                               # the hub's epoch of the last look at the matched count

    def publish(self, msg):
        """The publisher's ``publish`` while routed (any thread): a message object is
        serialized now (what is delivered is what was published, whatever the publisher
        does with the object afterwards), then queued -- or published through DDS once the
        hub is direct."""
        if not isinstance(msg, bytes):
            if not isinstance(msg, self.msg_type):
                raise TypeError(f'Expected {self.msg_type}, got {type(msg)}')   # as rclpy's publish
            msg = serialize_message(msg)
        if not self.hub.put(self, msg):
            self.dds_publish(msg)

    def deliver(self, msg: bytes, only=None):
        """Hand ``msg`` to the local subscriptions (``only``: those of these nodes), or
        publish it through DDS once a subscriber outside the process listens."""
        hub = self.hub
        if not hub.outside and (self.checked != hub.epoch or self.key[1] != hub.generation):
            self.checked = hub.epoch
            count = self.pub.get_subscription_count()
            if (count, hub.generation) != self.key:
                self.refresh(count)
        if hub.outside:
            self.dds_publish(msg)
            return
        for callback, raw, msg_type, node in self.local:
            if only is not None and node not in only:
                continue
            callback(msg if raw else deserialize_message(msg, msg_type))

    def refresh(self, count: int):
        """The local subscriptions of the topic, and whether one outside the process listens:
        more matched subscribers than local ones, or one of another node in the ROS graph
        (either may be seen first while discovery goes on)."""
        hub, pub = self.hub, self.pub
        local = [(sub.callback, sub.raw, sub.msg_type, node) for sub, node in hub.subscriptions().get(self.topic, ())
                 if sub.msg_type is pub.msg_type and sub._callback_type == sub.CallbackType.MessageOnly
                 and _compatible(pub.qos_profile, sub.qos_profile)]
        self.local = tuple(local)
        self.key = (count, hub.generation)
        if count > len(local) or any((info.node_name, info.node_namespace) not in hub.names
                                     for info in hub.nodes[0].get_subscriptions_info_by_topic(self.topic)):
            hub.outside = True


class LocalDelivery:
    """The intra-process delivery of one process's ``nodes`` on ``executor`` (module
    docstring); ``wake()`` makes the runner's spin return (a callback failed)."""

    def __init__(self, executor, nodes, wake=lambda: None):
        self.executor, self.nodes, self.wake = executor, list(nodes), wake
        self.lock = threading.Lock()
        self.scheduled = False
        self.outside = False                            # a subscriber outside the process listens: DDS
        self.direct = False                             # outside (or closed) and the queue empty: publish directly
        self.dropped = 0                                # oldest messages dropped from a full queue
        self.generation = 0                             # bumped when a node creates / destroys a subscription
        self.epoch, self._epoch_at = 0, -math.inf       # bumped at most every CHECK_PERIOD (deliver)
        self._subscriptions = (None, {})                # (generation, {topic: [(subscription, node)]})
        self.names = {(n.get_name(), n.get_namespace()) for n in self.nodes}
        self.error: BaseException | None = None
        self.routes = []
        for node in self.nodes:
            self._watch(node)
            for pub in list(node.publishers):
                if self._routable(pub):
                    route = _Route(self, pub)
                    pub.publish = route.publish         # the instance attribute shadows the method
                    self.routes.append(route)
        #: at most DATA_DEPTH queued messages per routed publisher in all (module docstring)
        self.limit = DATA_DEPTH * max(len(self.routes), 1)
        self.queue: collections.deque = collections.deque()

    @staticmethod
    def _routable(pub) -> bool:
        return (pub.qos_profile.durability == DurabilityPolicy.VOLATILE
                and pub.topic_name not in INFRASTRUCTURE)

    def _watch(self, node):
        """Count the node's subscription changes (a recorder subscribes as topics appear)."""
        create, destroy = node.create_subscription, node.destroy_subscription

        def create_subscription(*args, **kw):
            sub = create(*args, **kw)
            self.generation += 1
            return sub

        def destroy_subscription(sub):
            done = destroy(sub)
            self.generation += 1
            return done
        node.create_subscription, node.destroy_subscription = create_subscription, destroy_subscription

    def subscriptions(self) -> dict:
        """{topic: [(subscription, node)]} of the process's nodes (rebuilt when the
        generation changed)."""
        generation, table = self._subscriptions
        if generation != self.generation:
            table = {}
            for node in self.nodes:
                for sub in list(node.subscriptions):
                    table.setdefault(sub.topic_name, []).append((sub, node))
            self._subscriptions = (self.generation, table)
        return table

    # -- delivery --------------------------------------------------------------------------
    def put(self, route: _Route, msg: bytes) -> bool:
        """Queue ``msg`` of ``route`` and make sure a delivery task is coming; False when the
        hub is direct (the caller publishes through DDS itself).  Under the lock: a message
        published directly never overtakes a queued one."""
        with self.lock:
            if self.direct:
                return False
            if len(self.queue) >= self.limit:       # the executor lags by DATA_DEPTH steps: keep last
                self.queue.popleft()
                self.dropped += 1
            self.queue.append((route, msg))
            if self.scheduled:
                return True
            self.scheduled = True
        self._task()
        return True

    def _task(self):
        try:
            self.executor.create_task(self.deliver)
        except Exception as err:                    # noqa: BLE001 -- the executor is shut down: report it
            with self.lock:
                self.scheduled = False
            if self.error is None:
                self.error = err
            self.wake()

    def deliver(self):
        """The executor task: deliver at most :data:`BATCH` queued messages, then schedule
        the next task if more are queued."""
        queue = self.queue
        now = time.monotonic()
        if now - self._epoch_at >= CHECK_PERIOD:        # the routes look at their matched counts again
            self.epoch, self._epoch_at = self.epoch + 1, now
        try:
            for _ in range(BATCH):
                if self.error is not None:
                    break
                try:
                    route, msg = queue.popleft()
                except IndexError:
                    break
                route.deliver(msg)
        except BaseException as err:            # noqa: BLE001 -- the runner reports it (its traceback names the node)
            self.error = err
            self.wake()
        with self.lock:
            if self.outside and not queue:          # everything before is out: publish directly from now on
                self.direct = True
            again = bool(queue) and self.error is None
            self.scheduled = again
        if again:
            self._task()

    def failure(self) -> BaseException | None:
        """The exception a delivered callback raised (None: none)."""
        return self.error

    def close(self, keep_running=(), limit: float = CLOSE_LIMIT) -> int:
        """The run stops (nothing of this process publishes any more): deliver what is still
        queued, in order, for at most ``limit`` s, to the nodes in ``keep_running`` only --
        those that go on spinning (the recorder), which DDS would still have brought it --
        or through DDS if a subscriber outside listens; then publish directly.  Returns the
        number of messages dropped (a full queue, or the limit)."""
        only = set(keep_running)
        deadline = time.monotonic() + limit
        while self.queue and time.monotonic() < deadline:
            route, msg = self.queue.popleft()
            try:
                route.deliver(msg, only)
            except BaseException as err:        # noqa: BLE001 -- the runner reports the first one
                if self.error is None:
                    self.error = err
        with self.lock:
            self.dropped += len(self.queue)
            self.queue.clear()
            self.direct = True
        return self.dropped
