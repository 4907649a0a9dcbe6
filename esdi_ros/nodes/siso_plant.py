"""The ``siso_plant`` node: the plant of eq. (17) in closed loop with u = -x1 - 4 x2 + theta,
the output y = h(x) and the clock (Section 3.3).

Publishes ``/clock`` (rosgraph_msgs/Clock), ``state`` (geometry_msgs/PointStamped: x_k =
(point.x, point.y) = (x1, x2), point.z = 0) and ``signal`` (std_msgs/Float64, y_k =
psi(x1 + 3 x2) with psi the scenario's 1-D field, eq. 18 by default: the output h(x) of
eq. 17), each sample stamped t_k = k h, frame ``world``; subscribes ``theta``
(std_msgs/Float64, the set-point theta_k = theta_hat_k + a_k sin(eps t_k) of eq. 6a).
Each step is one call of :class:`esdi_ros.core.digital.SisoStep` (exact under the held
theta, the kernel ``siso_step``); y_k from the kernels ``siso_output`` and ``psi``, as in
the loop kernel ``es_run`` of ``esdi simulate``.

Everything else -- the start after the readiness handshake, lockstep and realtime, the
watchdog, the progress lines and the summary line that ``esdi run`` reads -- is the
plants' stepping machinery (:class:`esdi_ros.nodes.stepping.SteppingPlant`, shared with
the ``plant`` node); see there.  theta carries no stamp: the k-th theta belongs to
sample k (reliable, ordered, one per sample).  In lockstep a theta that arrives while no step waits for one (a duplicated sample, another
publisher) stops the plant with an error.  ``state`` and ``signal`` keep
:data:`esdi_ros.nodes.messages.RECORD_DEPTH` samples for a lagging recorder.  The summary
has ``final_state`` (x_N), ``final_output`` (y at x_N) and ``final_theta`` (the last theta
applied).
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from ..core.digital import SisoStep
from ..core.kernels import siso_output
from ..core.errors import ParameterError
from ..core.scenario import field_of
from . import runtime
from .callbacks import guarded
from .messages import clock, data_qos, float64, read_float64, record_qos, stamped, step_stamp_ns
from .stepping import SENT_RING, SteppingPlant


class SisoPlant(SteppingPlant):
    """theta -> (/clock, state, signal): one ``SisoStep`` call per step.

    :class:`~esdi_ros.nodes.stepping.SteppingPlant` with the state x, its endpoints, the
    sample, the step, the input and the final report."""

    KEY = 'siso_plant'

    def build(self, p):
        self.field = field_of(p)
        if self.field.dim != 1:
            raise ParameterError(f"field.type = {p['field.type']!r}: the siso_plant's output map psi is "
                                 "1-D; expected 'polynomial'")
        super().build(p)
        self.step = SisoStep(self.h)
        self.x = tuple(float(v) for v in p['initial_state'])
        self.held = (0.0, -1)                 # realtime: the theta applied (zero-order hold), its sample
        self.theta = float('nan')             # the last theta applied
        self.thetas = 0                       # thetas received (the k-th belongs to sample k)
        self.awaiting = False
        out = record_qos()
        self.clock_pub = self.make_clock(Clock, data_qos())
        self.state_pub = self.create_publisher(PointStamped, 'state', out)
        self.signal_pub = self.create_publisher(Float64, 'signal', out)
        self.input_sub = self.create_subscription(Float64, 'theta', self.on_theta, data_qos(), raw=True)
        self.data_pubs = tuple(p for p in (self.clock_pub, self.state_pub, self.signal_pub) if p is not None)

    def output(self, x) -> float:
        """y = h(x) = psi(x1 + 3 x2) (eq. 17): the kernels ``siso_output`` and ``psi``."""
        return self.field.psi_point((siso_output(x[0], x[1]),))

    def publish_sample(self):
        ns = step_stamp_ns(self.k, self.h)
        self.expected_ns = ns
        self.sent_at = time.monotonic()
        self.sent_wall[self.k % SENT_RING] = self.sent_at
        self.awaiting = True
        x = self.x
        self.state_pub.publish(stamped(ns, float(x[0]), float(x[1])))
        if self.clock_pub is not None:
            self.clock_pub.publish(clock(ns))
        self.signal_pub.publish(float64(self.output(x)))

    def apply(self, theta):
        self.x = self.step(self.x, theta)      # (x1, x2): the kernel siso_step
        self.theta = float(theta)

    @guarded
    def on_theta(self, data: bytes):
        theta = read_float64(data)
        j = self.thetas
        self.thetas += 1
        if self.state != 'running':
            if self.state == 'waiting':
                self.fail('a theta arrived before step 0: is another publisher on the theta topic?')
            return
        if self.mode == 'lockstep':
            if not self.awaiting:
                self.fail(f'a theta arrived while step {self.k} had its theta already: a sample was '
                          'duplicated (is another publisher on the theta topic?)')
                return
            self.awaiting = False
            self.lockstep_input(theta)
            return
        self.take_input(j, theta)

    def input_name(self) -> str:
        return 'theta'

    def final_report(self) -> tuple:
        x = self.x
        y = self.output(x)
        return ({'final_state': [float(v) for v in x], 'final_output': y, 'final_theta': self.theta},
                f'x = ({x[0]:.6g}, {x[1]:.6g}), y = {y:.6g}, theta = {self.theta:.6g}')


def main(args=None) -> int:
    return runtime.main(SisoPlant, args)


if __name__ == '__main__':
    sys.exit(main())
