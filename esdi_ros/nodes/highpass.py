"""The ``highpass`` node: the filter eta' = -omega_h eta + omega_h y of eq. (22).

Subscribes ``signal`` (std_msgs/Float64, y_k); for each sample publishes ``signal_hp``
(y_k - eta_k) and ``eta`` (eta_k), then advances eta_{k+1} =
:func:`esdi_ros.core.kernels.highpass_step` (exact for y held over h = 1/sample_rate).
Parameters ``omega_h`` (rad/s), ``eta0`` (eta(0)) and the shared ``sample_rate``.
"""
from __future__ import annotations

import sys

from std_msgs.msg import Float64

from ..core.digital import highpass_decay
from ..core.kernels import highpass_step
from . import runtime
from .callbacks import guarded
from .messages import data_qos, float64, read_float64


class Highpass(runtime.EsdiNode):
    """signal -> eta, signal_hp: one ``highpass_step`` per message."""

    KEY = 'highpass'

    def build(self, p):
        self.h = 1.0 / p['sample_rate']
        self.decay = highpass_decay(p['omega_h'], self.h)
        self.eta = float(p['eta0'])
        self.samples = 0
        self.eta_pub = self.create_publisher(Float64, 'eta', data_qos())
        self.hp_pub = self.create_publisher(Float64, 'signal_hp', data_qos())
        self.sub = self.create_subscription(Float64, 'signal', self.on_signal, data_qos(), raw=True)

    @guarded
    def on_signal(self, data: bytes):
        y, eta = read_float64(data), self.eta
        # signal_hp first: it continues the step's chain (the controller); eta, which no
        # node reads, goes out while the controller works (a publish is 20-150 us here)
        self.hp_pub.publish(float64(y - eta))
        self.eta_pub.publish(float64(eta))
        self.eta = highpass_step(eta, y, self.decay)
        self.samples += 1


def main(args=None) -> int:
    return runtime.main(Highpass, args)


if __name__ == '__main__':
    sys.exit(main())
