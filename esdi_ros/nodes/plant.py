"""The ``plant`` node: the point mass m q'' = -kappa q' + f of eq. (20), and the clock.

Publishes ``/clock`` (rosgraph_msgs/Clock), ``position`` (geometry_msgs/PointStamped,
q_k in m) and ``velocity`` (geometry_msgs/Vector3Stamped, q'_k in m/s), stamped t_k = k h
with frame ``world``; subscribes ``force`` (geometry_msgs/Vector3Stamped, f_k in N).
Each step is one call of the kernel :func:`esdi_ros.core.kernels.plant_step` (exact under
the zero-order-held force, coefficients of :class:`esdi_ros.core.digital.PlantStep`).  The plant runs on wall-clock time; it is the only publisher
of /clock, which the other nodes follow (``use_sim_time``).

For Foxglove / RViz the plant also publishes ``path`` (nav_msgs/Path): the positions q_k, one
pose per ``path_period`` s of simulated time (0: no path topic), at most ``path_length``
poses (the oldest are dropped), published every ``path_publish_period`` s, stamped with
the newest pose's t_k (:class:`esdi_ros.nodes.visual.PathBuffer`).  The message is
built only when it is due, after the step's samples are out, so the lockstep rate does
not notice it (README: 10 s of Fig. 4 with and without the path).

The start after the readiness handshake, ``mode: lockstep`` (step k -> k+1 when the force
stamped t_k arrives; a force with any other stamp -- a lost, duplicated or reordered
sample -- stops the plant with an error) and ``mode: realtime``, the watchdog, the
progress lines and the summary line (final position and velocity) are the plants'
stepping machinery, :class:`esdi_ros.nodes.stepping.SteppingPlant`; see there.
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Path
from rosgraph_msgs.msg import Clock

from ..core.kernels import plant_step
from ..core.scenario import plant_step_of
from . import runtime, visual
from .callbacks import guarded
from .messages import clock, data_qos, read_stamped, sample_index, stamped, step_stamp_ns
from .stepping import SENT_RING, SteppingPlant


class Plant(SteppingPlant):
    """force -> (/clock, position, velocity): one ``plant_step`` kernel call per step."""

    KEY = 'plant'

    def build(self, p):
        super().build(p)
        self.step = plant_step_of(p, self.h)
        self.q = tuple(float(x) for x in p['initial_position'])
        self.v = tuple(float(x) for x in p['initial_velocity'])
        self.coefficients = self.step.coefficients
        qos = data_qos()
        self.clock_pub = self.make_clock(Clock, qos)
        self.pos_pub = self.create_publisher(PointStamped, 'position', qos)
        self.vel_pub = self.create_publisher(Vector3Stamped, 'velocity', qos)
        self.input_sub = self.create_subscription(Vector3Stamped, 'force', self.on_force, qos, raw=True)
        self.data_pubs = tuple(p for p in (self.clock_pub, self.pos_pub, self.vel_pub) if p is not None)
        self.path = visual.PathBuffer(p['path_period'], p['path_publish_period'], p['path_length'])
        if self.path.enabled:
            self.path_pub = self.create_publisher(Path, 'path', qos)
            self.data_pubs += (self.path_pub,)

    def publish_sample(self):
        ns = step_stamp_ns(self.k, self.h)
        q, v = self.q, self.v
        self.expected_ns = ns
        self.sent_at = time.monotonic()
        self.sent_wall[self.k % SENT_RING] = self.sent_at
        # position first: it starts the step's chain (sensor, controller); /clock and velocity
        # go out while the sensor works (~10 % faster lockstep, bench/graph.py), so a node's
        # sim-time clock may still read t_(k-1) while it handles sample k
        self.pos_pub.publish(stamped(ns, q[0], q[1]))
        if self.clock_pub is not None:
            self.clock_pub.publish(clock(ns))
        self.vel_pub.publish(stamped(ns, v[0], v[1]))
        if self.path.enabled:
            msg = self.path.add(ns, q[0], q[1], self.path_pub.get_subscription_count)
            if msg is not None:
                self.path_pub.publish(msg)

    def apply(self, f):
        """One step of (q, v) under the held force f = (f1, f2): the kernel ``plant_step``."""
        (q1, q2), (v1, v2) = self.q, self.v
        q1, q2, v1, v2 = plant_step(q1, q2, v1, v2, f[0], f[1], self.coefficients)
        self.q, self.v = (q1, q2), (v1, v2)

    @guarded
    def on_force(self, data: bytes):
        ns, f1, f2, _ = read_stamped(data)
        if self.state != 'running':
            if self.state == 'waiting':
                self.fail(f'a force stamped t = {ns * 1e-9:.9g} s arrived before step 0: is another publisher '
                          'on the force topic?')
            return
        f = (f1, f2)
        if self.mode == 'lockstep':
            if ns != self.expected_ns:
                self.fail(f'force stamped t = {ns * 1e-9:.9g} s while waiting for the force of step {self.k} '
                          f'(t = {self.expected_ns * 1e-9:.9g} s): a sample was lost, duplicated or reordered')
                return
            self.lockstep_input(f)
            return
        self.take_input(sample_index(ns, self.h), f)

    def input_name(self) -> str:
        return 'force'

    def final_report(self) -> tuple:
        q, v = self.q, self.v
        return ({'final_position': [float(x) for x in q], 'final_velocity': [float(x) for x in v]},
                f'q = ({q[0]:.6g}, {q[1]:.6g}) m')


def main(args=None) -> int:
    return runtime.main(Plant, args)


if __name__ == '__main__':
    sys.exit(main())
