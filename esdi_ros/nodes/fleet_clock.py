"""The ``fleet_clock`` node: one simulated time for a fleet of robots (``esdi run`` of a
fleet file, :mod:`esdi_ros.core.fleet`).

Every robot of a fleet is a complete graph in its own namespace whose plant runs with
``clock_source: fleet`` (:mod:`esdi_ros.nodes.stepping`): it publishes no /clock.  This node
is the only publisher of ``/clock`` (rosgraph_msgs/Clock) and the fleet's lockstep barrier:

* start: it waits until every node in ``wait_for`` (fully qualified names: every robot's
  nodes and the recorder) has reported its readiness and all their endpoints are matched
  (:class:`~esdi_ros.nodes.readiness.ReadinessMonitor`, on each robot's ``graph_ready``),
  and until it has a publisher on each robot's input topic; then it publishes /clock t_0,
  at which every plant publishes its sample 0;
* step: it subscribes each robot's plant input (``/<robot>/force`` for source seeking, the
  topic of the graph whose subscriber is the plant, :mod:`esdi_ros.core.graphs`); when the
  input of sample k has arrived from every robot it publishes /clock t_(k+1) = (k+1) h, and
  each plant, which has its own input of sample k, steps.  No robot starts step k+1 before
  every robot has finished step k.  A second input of one robot within one step stops the
  run with an error naming the robot; so does a step that waits longer than
  ``step_timeout`` s, naming the robots whose input is missing;
* end: after t_N (N = round(duration / h)) it waits until /clock is acknowledged and ends.

Parameters: ``graph``, ``robots`` (namespaces), ``wait_for``, the fleet's ``sample_rate`` and
``duration``, ``start_timeout``, ``step_timeout``.
"""
from __future__ import annotations

import sys
import time

from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock

from ..core import graphs
from ..core.errors import ParameterError
from . import runtime
from .callbacks import guarded, steady_clock
from .messages import clock, data_qos, message_class, step_stamp_ns
from .readiness import ReadinessMonitor, first_problems


class FleetClock(runtime.EsdiNode):
    """/clock for the fleet and its lockstep barrier (module docstring)."""

    KEY = 'fleet_clock'
    REPORT = False          # it waits for the others
    SIM_TIME = False        # it publishes /clock

    def build(self, p):
        if self.get_parameter('use_sim_time').value:
            raise ParameterError('use_sim_time = True: expected false: the fleet clock publishes /clock')
        spec = graphs.graph(p['graph'])
        self.robots = tuple(r.strip('/') for r in p['robots'])
        if len(set(self.robots)) != len(self.robots):
            raise ParameterError(f"robots = {list(p['robots'])!r}: a namespace is given twice")
        inputs = [t for t in spec.topics if spec.plant in t.subscribers]
        self.input = inputs[0]
        self.h = 1.0 / p['sample_rate']
        self.n = int(round(p['duration'] / self.h))
        self.start_timeout, self.step_timeout = p['start_timeout'], p['step_timeout']
        self.k = 0
        self.got: set = set()
        self.state = 'waiting'
        qos = data_qos()
        self.clock_pub = self.create_publisher(Clock, '/clock', qos)
        cls = message_class(self.input.type)
        self.input_subs = [self.create_subscription(cls, f'/{r}/{self.input.name}' if r else f'/{self.input.name}',
                                                    guarded(lambda data, i=i: self.arrived(i)), qos, raw=True)
                           for i, r in enumerate(self.robots)]
        self.monitor = ReadinessMonitor(self, p['wait_for'])
        self.monitor.on_change = self.check_ready
        self.created = self.last_step = time.monotonic()
        self.watchdog = self.create_timer(0.1, self.on_watchdog, clock=steady_clock())

    def _robot(self, i: int) -> str:
        return self.robots[i] or '/'

    # -- start ---------------------------------------------------------------------------------
    def problems(self, explain: bool = True) -> list:
        out = self.monitor.problems(explain)
        out += [f"no publisher on {s.topic_name} (robot '{self._robot(i)}')"
                for i, s in enumerate(self.input_subs) if s.get_publisher_count() < 1]
        return out

    def ready(self) -> bool:
        return self.monitor.ready() and all(s.get_publisher_count() >= 1 for s in self.input_subs)

    def check_ready(self):
        if self.state == 'waiting' and self.ready():
            self.state = 'running'
            self.get_logger().info(f'fleet of {len(self.robots)} robots matched after '
                                   f'{time.monotonic() - self.created:.2f} s; {self.n} steps of h = {self.h:g} s')
            self.last_step = time.monotonic()
            self.clock_pub.publish(clock(0))

    # -- the barrier ----------------------------------------------------------------------------
    def arrived(self, i: int):
        if self.state != 'running':
            if self.state == 'waiting':
                self.fail(f"robot '{self._robot(i)}': {self.input.name} arrived before /clock t_0")
            return
        if i in self.got:
            self.fail(f"robot '{self._robot(i)}': a second {self.input.name} for step {self.k} "
                      f'(t = {self.k * self.h:.6g} s): a sample was duplicated')
            return
        self.got.add(i)
        if len(self.got) == len(self.robots):
            self.got.clear()
            self.k += 1
            self.last_step = time.monotonic()
            self.clock_pub.publish(clock(step_stamp_ns(self.k, self.h)))
            if self.k == self.n:
                self.complete()

    def complete(self):
        self.state = 'done'
        try:
            self.clock_pub.wait_for_all_acked(Duration(seconds=5.0))
        except runtime._rclpy.RCLError:              # stopped meanwhile
            pass
        self.finish(0)

    @guarded
    def on_watchdog(self):
        now = time.monotonic()
        if self.state == 'waiting':
            self.check_ready()
            if self.state == 'waiting' and now - self.created > self.start_timeout:
                self.fail(f'the fleet is not up and matched after start_timeout = {self.start_timeout:g} s: '
                          + first_problems(self.problems()))
        elif self.state == 'running' and now - self.last_step > self.step_timeout:
            late = [self._robot(i) for i in range(len(self.robots)) if i not in self.got]
            self.fail(f'no {self.input.name} for step {self.k} (t = {self.k * self.h:.6g} s) within '
                      f'{self.step_timeout:g} s from robot(s) {", ".join(late)}')


def main(args=None) -> int:
    return runtime.main(FleetClock, args)


if __name__ == '__main__':
    sys.exit(main())
