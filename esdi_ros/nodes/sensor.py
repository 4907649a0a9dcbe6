"""The ``sensor`` node: y_k = psi(q_k) (+ optional Gaussian noise) for each position.

Subscribes ``position`` (geometry_msgs/PointStamped, q_k at t_k), publishes ``signal``
(std_msgs/Float64, y_k).  psi is the scenario's field (``field.type``, ``field.*``:
eq. 36 ``paper_eq36``, ``gaussians``, a gridded map ``grid``); ``noise_std`` > 0 adds N(0, noise_std^2) noise from
``numpy.random.default_rng(noise_seed)``, one draw per sample
(:class:`esdi_ros.core.sensor.SensorNoise`): the same seed gives the same sequence as
``esdi simulate``.  A ``grid`` field with ``outside: error`` gives NaN outside the map: the
node then publishes nothing and stops the run with one line naming the position and the
grid's extent (as ``esdi simulate`` does offline).
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PointStamped
from std_msgs.msg import Float64

from ..core.errors import ParameterError
from ..core.scenario import field_of
from ..core.sensor import SensorNoise
from . import runtime
from .callbacks import guarded
from .messages import data_qos, float64, read_stamped


class Sensor(runtime.EsdiNode):
    """position -> signal: one call of the kernel ``psi`` (``Field.psi_point``) and one noise
    draw per message."""

    KEY = 'sensor'

    def build(self, p):
        self.field = field_of(p)
        if self.field.dim != 2:
            raise ParameterError(f"field.type = {p['field.type']!r}: the sensor measures a 2-D field; "
                                 "expected 'paper_eq36', 'gaussians' or 'grid'")
        self.noise = SensorNoise.from_params(p)
        self.samples = 0
        self.pub = self.create_publisher(Float64, 'signal', data_qos())
        self.sub = self.create_subscription(PointStamped, 'position', self.on_position, data_qos(), raw=True)

    @guarded
    def on_position(self, data: bytes):
        _, x1, x2, _ = read_stamped(data)
        y = self.field.psi_point((x1, x2)) + self.noise.sample()
        if y != y:                                  # NaN: outside a grid field's extent
            self.fail(self.field.outside_message((x1, x2)) + f' (sample {self.samples})')
            return
        self.pub.publish(float64(y))
        self.samples += 1


def main(args=None) -> int:
    return runtime.main(Sensor, args)


if __name__ == '__main__':
    sys.exit(main())
