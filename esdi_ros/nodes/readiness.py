"""The readiness handshake: how the plant knows that the graph is up and matched.

Every node that the plant waits for (plant parameter ``wait_for``) publishes a
:class:`ReadyReporter` report on the topic :data:`READY_TOPIC` (diagnostic_msgs/
DiagnosticStatus, reliable, transient local, depth 1): its fully qualified name and, for
each topic it publishes or subscribes, the number of its endpoints and their smallest
matched count (``get_subscription_count`` / ``get_publisher_count``).  It re-publishes
whenever these change (checked every :data:`REPORT_PERIOD` = 0.1 s on the steady clock,
every :data:`REPORT_REPEAT` once the loop runs: its /clock is past t_0) and repeats an
unchanged report every :data:`REPORT_REPEAT` = 1 s.  The plant
(:class:`ReadinessMonitor`) starts step 0 only when every waited-for node has reported
and, among the plant and those nodes, every publisher is matched with every subscription
of its topic and vice versa (matched counts >= the endpoints of the other side; extra
listeners do not hurt).  Matching on the writer's side is what makes a reliable,
volatile writer deliver its first sample, so no sample is lost at the start.  A node
whose endpoints appear late (a recorder that subscribes on discovery) passes ``ready=``
so that it reports only when its set-up is complete.

A node reports on the topic of its own namespace (``/a05/graph_ready``); a monitor that
waits for nodes of several namespaces (the fleet clock, which waits for every robot's
nodes) listens on each of their topics.
"""
from __future__ import annotations

import os
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from .callbacks import guarded, steady_clock
from .messages import ready_qos

__all__ = ['READY_TOPIC', 'INFRASTRUCTURE', 'REPORT_PERIOD', 'REPORT_REPEAT', 'endpoint_counts', 'ReadyReporter',
           'parse_report', 'first_problems', 'ReadinessMonitor']

#: the readiness handshake's topic (relative: it moves with the graph's namespace)
READY_TOPIC = 'graph_ready'
#: topics that are no part of the graph's data flow (ignored by the handshake)
INFRASTRUCTURE = ('/rosout', '/parameter_events')
#: how often a node looks at its matched counts (s, steady clock)
REPORT_PERIOD = 0.1
#: a node repeats an unchanged report this often (s): a lost transient-local delivery
#: costs at most this much delay at the start
REPORT_REPEAT = 1.0


def endpoint_counts(node, exclude=()) -> dict:
    """{('pub' | 'sub', topic): (endpoints, smallest matched count)} of ``node``'s data
    publishers and subscriptions (not /rosout, /parameter_events and ``exclude``)."""
    out: dict = {}
    skip = set(INFRASTRUCTURE) | set(exclude)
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


class ReadyReporter:
    """Publish this node's endpoints and matched counts on :data:`READY_TOPIC` whenever
    they change (module docstring).  ``ready()`` (optional) gates the reports: a node that
    creates endpoints later reports only once ``ready()`` is true."""

    def __init__(self, node, ready=None, period: float = REPORT_PERIOD, running=None):
        self.node, self.ready = node, ready
        self.running = running if running is not None else self._sim_time_runs
        self._pub = node.create_publisher(DiagnosticStatus, READY_TOPIC, ready_qos())
        self._exclude = (self._pub.topic_name,)
        self._last = None
        self._sent = 0
        self._slow = False
        self._timer = node.create_timer(period, self.report, clock=steady_clock())
        self.report()

    def _sim_time_runs(self) -> bool:
        """The loop runs: this node's /clock is past t_0 (every node is matched by then)."""
        return bool(self.node.get_parameter('use_sim_time').value) and self.node.get_clock().now().nanoseconds > 0

    @guarded
    def report(self):
        if not self._slow and self._timer is not None and self.running():
            # the loop runs: look once a second only (a graph still starting on the same domain,
            # whose /clock this node may see, still gets changes within a second); 65 nodes of a
            # fleet in one process polling their counts 10 times a second cost a third of the
            # lockstep rate (bench/fleet.py)
            self._slow = True
            self.node.destroy_timer(self._timer)
            self._timer = self.node.create_timer(REPORT_REPEAT, self.report, clock=steady_clock())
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


def first_problems(problems: list, n: int = 3) -> str:
    """The first ``n`` of :meth:`ReadinessMonitor.problems`, '; '-joined, and how many more
    (the start-timeout errors of the plant and of the fleet clock)."""
    more = f' (and {len(problems) - n} more)' if len(problems) > n else ''
    return '; '.join(problems[:n]) + more


class ReadinessMonitor:
    """The plant's side of the handshake: collects reports of the ``wait_for`` nodes and
    decides whether the graph is up and matched (module docstring)."""

    def __init__(self, node, wait_for):
        self.node = node
        ns = node.get_namespace().rstrip('/')
        self.wanted = {w if w.startswith('/') else f'{ns}/{w}': w for w in wait_for}
        self.reports: dict = {}
        self.on_change = None
        spaces = sorted({fqn.rsplit('/', 1)[0] for fqn in self.wanted} | {ns})
        self._subs = [node.create_subscription(DiagnosticStatus, f'{s}/{READY_TOPIC}', self._on_report, ready_qos())
                      for s in spaces]
        self._own_topics = tuple(s.topic_name for s in self._subs)

    @guarded
    def _on_report(self, msg):
        if msg.name in self.wanted:
            self.reports[msg.name] = parse_report(msg)
            if self.on_change is not None:
                self.on_change()

    def endpoints(self) -> dict:
        """{node fqn: counts}: the plant's own (live) and the reported ones."""
        own = endpoint_counts(self.node, self._own_topics)
        return {self.node.get_fully_qualified_name(): own, **self.reports}

    def ready(self) -> bool:
        """Every waited-for node has reported and every endpoint is matched (no graph
        queries: cheap enough for every report of a 65-node fleet)."""
        return len(self.reports) == len(self.wanted) and not self.problems(explain=False)

    def problems(self, explain: bool = True) -> list:
        """What is still missing; [] when every endpoint is matched.  ``explain``: say why
        a node's report is missing (graph queries: is it discovered, does it publish
        reports), for error messages only -- with 65 nodes in one process, the queries on
        every report made the handshake take a minute."""
        missing = [(fqn, w) for fqn, w in self.wanted.items() if fqn not in self.reports]
        out = []
        if missing and not explain:
            return [f"no readiness report from node '{w}'" for _, w in missing]
        if missing:
            present = {(ns.rstrip('/') + '/' + n) for n, ns in self.node.get_node_names_and_namespaces()}
            reporters = {i.node_namespace.rstrip('/') + '/' + i.node_name
                         for s in self._subs for i in self.node.get_publishers_info_by_topic(s.topic_name)}
            for fqn, w in missing:
                topic = f'{fqn.rsplit("/", 1)[0]}/{READY_TOPIC}'
                why = ('it publishes on ' + topic + ', but nothing arrived' if fqn in reporters else
                       'it is in the graph but publishes no report' if fqn in present
                       else 'it is not in the graph: not started, or not discovered')
                out.append(f"no readiness report from node '{w}' ({why})")
        eps = self.endpoints()
        sides: dict = {}                    # (kind, topic) -> [(node, endpoints)]: one pass, not one per endpoint
        for name, counts in eps.items():
            for (kind, topic), (n, _) in counts.items():
                sides.setdefault((kind, topic), []).append((name, n))
        for name, counts in eps.items():
            for (kind, topic), (_, low) in sorted(counts.items()):
                other = 'sub' if kind == 'pub' else 'pub'
                peers = [(n, k) for n, k in sides.get((other, topic), ()) if n != name]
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
