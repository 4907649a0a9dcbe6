"""The ``replay`` node (also ``esdi replay BAG``): ``ros2 bag play`` for these bags.

Republishes the recorded serialized bytes (rclpy publishes ``bytes`` as they are) in
log-time order (ties in the order they were recorded), message k at wall-clock time
``start + (t_k - t_first) / rate`` where t_k is its log time (the simulated time) and
t_first that of the first message played (after ``start_offset``).  A message that
cannot be sent on time (the machine is busy) is sent at once; the end report gives the
largest lateness.  Options: ``rate``, ``loop`` (start again after the last message),
``start_offset`` (skip that much simulated time), ``topics`` (play only these), and
``clock_rate`` (publish /clock from the playback time at that rate, instead of the
bag's own /clock messages).

Publishers use the QoS the bag recorded (``offered_qos_profiles``): reliability and
durability of the recorded publishers if they all agree (rosbag2's rule; otherwise
reliable, volatile), keep-last history of ``queue_depth``.  ``wait_for_subscribers``
> 0 waits before playing until every played topic (and /clock when ``clock_rate`` makes
it) has that many matched subscriptions (e.g. a recorder), at most ``start_timeout`` s.

Replaying a bag into a fresh recorder gives a bag with the same payloads in the same
order per topic (test_replay.py).
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import bag, cdr
from ..core.errors import EsdiError, ParameterError
from .messages import message_class
from .parameters import declare_bag_parameters
from .runtime import stoppable

NODE = 'replay'
#: sleep until this close to a message's time, then wait actively (time.sleep overshoots
#: by ~0.1 ms on an idle Linux machine, by ms under load)
SPIN_WAIT = 0.0015


def publisher_qos(profiles, depth: int) -> QoSProfile:
    """The QoS to offer when playing a topic recorded with ``profiles`` (bag.QosProfile)."""
    rel = {p.reliability for p in profiles}
    dur = {p.durability for p in profiles}
    reliability = ReliabilityPolicy.BEST_EFFORT if rel == {'best_effort'} else ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.TRANSIENT_LOCAL if dur == {'transient_local'} else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


@dataclass
class PlayReport:
    messages: int = 0
    rounds: int = 0
    late: int = 0
    max_late_s: float = 0.0
    wall_s: float = 0.0
    stopped: bool = False

    def __str__(self):
        return (f'played {self.messages} messages ({self.rounds} round{"s" if self.rounds != 1 else ""}) in '
                f'{self.wall_s:.3f} s; {self.late} sent late, at most {self.max_late_s * 1e3:.2f} ms'
                + ('; stopped' if self.stopped else ''))


class Replay(Node):
    """See the module docstring."""

    def __init__(self, argv=None, **kw):
        super().__init__(NODE, **kw)
        p = declare_bag_parameters(self, NODE, argv, 'the bag to play')
        self.p = p
        self.reader = bag.BagReader(p['bag'])
        for note in self.reader.notes:
            self.get_logger().warning(note)
        wanted = [t for t in p['topics'] if t]
        unknown = [t for t in wanted if t not in self.reader.topics]
        if unknown:
            raise ParameterError(f'topics: {", ".join(unknown)} not in {p["bag"]} (it has '
                                 f'{", ".join(self.reader.topics)})')
        topics = wanted or list(self.reader.topics)
        if p['clock_rate'] > 0:
            topics = [t for t in topics if t != '/clock']
        self.topics = topics
        self.pubs = {}
        for t in topics:
            info = self.reader.topics[t]
            self.pubs[t] = self.create_publisher(message_class(info.type), t,
                                                 publisher_qos(info.offered_qos, p['queue_depth']))
        self.clock_pub = None
        if p['clock_rate'] > 0:
            from rosgraph_msgs.msg import Clock
            self.clock_pub = self.create_publisher(Clock, '/clock', 10)
        start = self.reader.start_time + int(round(p['start_offset'] * 1e9))
        self.messages = [m for m in self.reader.messages(topics) if m.log_time >= start]
        if not self.messages:
            raise ParameterError(f'start_offset = {p["start_offset"]!r}: no message of '
                                 f'{", ".join(topics)} after it in {p["bag"]}')

    def wait_for_subscribers(self, stop: threading.Event):
        n = self.p['wait_for_subscribers']
        if n <= 0:
            return
        deadline = time.monotonic() + self.p['start_timeout']
        while not stop.is_set():
            pubs = list(self.pubs.items()) + ([('/clock', self.clock_pub)] if self.clock_pub is not None else [])
            short = [t for t, pub in pubs if pub.get_subscription_count() < n]
            if not short:
                return
            if time.monotonic() > deadline:
                raise EsdiError(f'replay: no {n} matched subscription(s) after {self.p["start_timeout"]:g} s on '
                                + ', '.join(short))
            time.sleep(0.01)

    def _publish_clock(self, t_ns: int):
        from rosgraph_msgs.msg import Clock
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = cdr.split_ns(t_ns)
        self.clock_pub.publish(msg)

    def play(self, stop: threading.Event) -> PlayReport:
        """Publish the messages with their recorded timing (module docstring)."""
        rate = self.p['rate']
        clock_period = 1.0 / self.p['clock_rate'] if self.clock_pub is not None else None
        rep = PlayReport()
        t_begin = time.monotonic()
        first = self.messages[0].log_time
        while not stop.is_set():
            wall0 = time.monotonic()
            next_clock = wall0
            for m in self.messages:
                target = wall0 + (m.log_time - first) / 1e9 / rate
                while True:
                    now = time.monotonic()
                    if clock_period is not None and next_clock <= min(now, target):
                        self._publish_clock(first + int((next_clock - wall0) * rate * 1e9))
                        next_clock += clock_period
                        continue
                    wait = min(target, next_clock if clock_period is not None else target) - now
                    if wait <= 0 or stop.is_set():
                        break
                    if wait > SPIN_WAIT:
                        time.sleep(min(wait - SPIN_WAIT, 0.05))
                if stop.is_set():
                    rep.stopped = True
                    break
                late = time.monotonic() - target
                if late > 1e-3:
                    rep.late += 1
                rep.max_late_s = max(rep.max_late_s, late)
                self.pubs[m.topic].publish(m.data)
                rep.messages += 1
            else:
                rep.rounds += 1
                if self.p['loop']:
                    self.get_logger().info(f'round {rep.rounds} played')
            if not self.p['loop']:
                break
        rep.stopped = rep.stopped or stop.is_set()      # also a stop that came between two rounds
        rep.wall_s = time.monotonic() - t_begin
        return rep

    def wait_acked(self, timeout: float = 5.0) -> list:
        """Wait until reliable subscribers acknowledged everything; topics that did not."""
        from rclpy.duration import Duration
        pubs = list(self.pubs.items()) + ([('/clock', self.clock_pub)] if self.clock_pub else [])
        return [t for t, pub in pubs if not pub.wait_for_all_acked(Duration(seconds=timeout))]


def run(parameter_overrides=None, args=None) -> int:
    """Start rclpy, play, stop; SIGINT / SIGTERM stop the playback cleanly."""
    argv = sys.argv if args is None else args
    node = None
    code = 0
    with stoppable(argv) as stop:
        try:
            node = Replay(argv, parameter_overrides=parameter_overrides or [])
            node.wait_for_subscribers(stop)
            rep = node.play(stop)
            unacked = node.wait_acked()
            print(f'{NODE}: {rep}', file=sys.stderr)
            if unacked:
                print(f'{NODE}: warning: not every subscriber acknowledged the last messages of '
                      f'{", ".join(unacked)}', file=sys.stderr)
        except EsdiError as err:
            print(f'{NODE}: error: {err}', file=sys.stderr)
            code = 2
        finally:
            if node is not None:
                node.destroy_node()
    return code


def main(args=None) -> int:
    return run(args=args)


if __name__ == '__main__':
    sys.exit(main())
