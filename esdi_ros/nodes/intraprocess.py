"""Intra-process delivery between the nodes of one composed process: rclcpp's
intra-process communication, which rclpy lacks, for the package's composed runs
(``esdi run --compose``, the ``container``).

In a process of several nodes (:func:`esdi_ros.nodes.runtime.run_nodes`) each data
publisher's ``publish`` is routed through :class:`LocalDelivery`: while every subscriber
the publisher has matched is a subscription of this process, a message is handed to those
subscriptions' callbacks directly -- the same CDR bytes (raw subscriptions) or the same
message, in publish order -- without Fast DDS (no history, no take, no executor event per
subscription; the composed lockstep graph spent more than half its time there,
bench/graph.py).  As soon as a subscriber outside the process is matched (a recorder in
another process, ``ros2 topic echo``, a node on another host), that publisher publishes
through DDS as usual for the rest of the run (never back: a message still in DDS's queues
could be overtaken), and its local subscriptions get the messages through DDS too.
What is routed: volatile publishers of the nodes (not transient-local ones such as the
readiness reports, whose history late subscribers need, and not /rosout or
/parameter_events); local subscriptions count only where DDS would match them (same
type; a reliable subscription needs a reliable publisher, a transient-local one a
transient-local publisher) and only with message-only callbacks.

Order and re-entrance: ``publish`` only appends the message to one FIFO queue of the
process; the queue is delivered by an executor task (``executor.create_task``), at most
:data:`BATCH` deliveries per task, so callbacks never nest, a step's messages go out in
the order they were published, and timers and other events run between batches.  A
publish from another thread (the realtime plant's stepping thread) appends and schedules
the task in the same way.  A callback that raises stops the delivery; :meth:`LocalDelivery.failure`
gives the exception (its traceback names the node) to the process's runner, which reports
it as if the executor had raised it.  When the run stops, :meth:`LocalDelivery.close`
delivers what is still queued to the nodes that keep running after the others (the
recorder: ``STOP_LAST``), as DDS would have, and from then on ``publish`` goes straight to
DDS.

``ESDI_INTRAPROCESS=0`` turns it off (every message through Fast DDS; bench/graph.py
compares both, and the tests check that both give the same topics bit for bit).
"""
from __future__ import annotations

import collections
import os
import threading

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from .readiness import INFRASTRUCTURE

__all__ = ['LocalDelivery', 'BATCH', 'ENV', 'enabled']

#: deliveries per executor task (a Fig. 4 step is 7 messages, ~11 deliveries with a recorder)
BATCH = 256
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

    __slots__ = ('hub', 'pub', 'dds_publish', 'topic', 'key', 'local', 'dds')

    def __init__(self, hub: 'LocalDelivery', pub):
        self.hub, self.pub = hub, pub
        self.dds_publish = pub.publish                  # the bound rclpy method
        self.topic = pub.topic_name
        self.key = None                                 # (matched count, subscriptions generation)
        self.local = ()                                 # ((callback, raw, msg_type, node), ...)
        self.dds = False                                # an outside subscriber was matched: DDS from now on

    def publish(self, msg):
        """The publisher's ``publish`` while routed: queue ``msg`` (any thread)."""
        hub = self.hub
        if hub.closed or self.dds:
            self.dds_publish(msg)
            return
        hub.queue.append((self, msg))
        if not hub.scheduled:
            hub.schedule()

    def deliver(self, msg, only=None):
        """Hand ``msg`` to the local subscriptions (``only``: those of these nodes), or publish
        it through DDS if a subscriber outside the process is matched."""
        if not self.dds:
            count = self.pub.get_subscription_count()
            if (count, self.hub.generation) != self.key:
                self.refresh(count)
        if self.dds:
            self.dds_publish(msg)
            return
        raw_msg = None
        for callback, raw, msg_type, node in self.local:
            if only is not None and node not in only:
                continue
            if raw:
                if not isinstance(msg, bytes):
                    raw_msg = raw_msg or serialize_message(msg)
                callback(msg if isinstance(msg, bytes) else raw_msg)
            else:
                callback(deserialize_message(msg, msg_type) if isinstance(msg, bytes) else msg)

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
            self.dds = True


class LocalDelivery:
    """The intra-process delivery of one process's ``nodes`` on ``executor`` (module
    docstring); ``wake()`` makes the runner's spin return (a callback failed)."""

    def __init__(self, executor, nodes, wake=lambda: None):
        self.executor, self.nodes, self.wake = executor, list(nodes), wake
        self.queue: collections.deque = collections.deque()
        self.lock = threading.Lock()
        self.scheduled = False
        self.closed = False
        self.generation = 0                             # bumped when a node creates / destroys a subscription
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
    def schedule(self):
        with self.lock:
            if self.scheduled or self.closed:
                return
            self.scheduled = True
        self.executor.create_task(self.deliver)

    def deliver(self):
        """The executor task: deliver at most :data:`BATCH` queued messages, then schedule
        the next task if more are queued."""
        queue = self.queue
        try:
            for _ in range(BATCH):
                if not queue or self.error is not None:
                    break
                route, msg = queue.popleft()
                route.deliver(msg)
        except BaseException as err:            # noqa: BLE001 -- the runner reports it (its traceback names the node)
            self.error = err
            self.wake()
        with self.lock:
            self.scheduled = False
            again = bool(queue) and self.error is None and not self.closed
            if again:
                self.scheduled = True
        if again:
            self.executor.create_task(self.deliver)

    def failure(self) -> BaseException | None:
        """The exception a delivered callback raised (None: none)."""
        return self.error

    def close(self, keep_running=()):
        """The run stops: deliver what is still queued to the nodes in ``keep_running`` only
        (those that go on spinning, the recorder: DDS would still bring them what was
        published), then publish straight through DDS."""
        with self.lock:
            self.closed = True
        only = set(keep_running)
        while self.queue:
            route, msg = self.queue.popleft()
            if not only:
                continue
            try:
                route.deliver(msg, only)
            except BaseException as err:        # noqa: BLE001 -- the runner reports the first one
                if self.error is None:
                    self.error = err
