"""The ``es_controller`` node: the classical extremum-seeking controller of eqs. (6a-c)
(Section 3), with a constant or a shrinking amplitude.

Subscribes ``signal_hp`` (std_msgs/Float64, y_k - eta_k from the unchanged ``highpass``
node, eq. 6d) and ``state`` (geometry_msgs/PointStamped, only for its stamp t_k);
publishes, for each sample k,

* ``theta``      (std_msgs/Float64) theta_k = theta_hat_k + a_k sin(eps t_k)   (eq. 6a)
* ``theta_hat``  (std_msgs/Float64) theta_hat_k                                 (eq. 6b)
* ``amplitude``  (std_msgs/Float64) a_k  (constant, or a' = -eps^2 a with amplitude_decay)

then advances (theta_hat, xi, a) by one call of
:class:`esdi_ros.core.digital.EsControllerStep` (the kernels ``es_theta``, ``es_step``) with y_k - eta_k (xi' = -omega_l xi +
omega_l (y - eta) a sin(eps t), theta_hat' = k xi, exact under the held product).  These
are the calls and the order of the loop kernel ``es_run`` (``esdi simulate``).  The k-th
signal_hp is paired with the k-th state stamp, first in first out, as the source-seeking
``controller`` pairs signal_hp with position stamps: both topics are reliable and ordered
with one message per sample, so the pairs are exact in lockstep (and in realtime while
neither queue overflows).
Publishers keep :data:`esdi_ros.nodes.messages.RECORD_DEPTH` samples (see there).
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PointStamped
from std_msgs.msg import Float64

from ..core.digital import EsControllerStep
from . import runtime
from .callbacks import guarded
from .messages import data_qos, float64, read_float64, read_stamped, record_qos, sample_index
from .pairing import StampPairing


class EsController(runtime.EsdiNode):
    """(state stamp, signal_hp) -> theta, theta_hat, amplitude: one ``EsControllerStep`` per pair."""

    KEY = 'es_controller'

    def build(self, p):
        self.h = 1.0 / p['sample_rate']
        self.es = EsControllerStep.from_params(p, self.h)
        self.theta_hat, self.xi, self.a = float(p['theta_hat0']), float(p['xi0']), float(p['amplitude'])
        self.pairs = StampPairing(self, self.on_pair, 'state')
        qos, out = data_qos(), record_qos()
        self.theta_pub = self.create_publisher(Float64, 'theta', out)
        self.theta_hat_pub = self.create_publisher(Float64, 'theta_hat', out)
        self.amplitude_pub = self.create_publisher(Float64, 'amplitude', out)
        self.state_sub = self.create_subscription(PointStamped, 'state', self.on_state, qos, raw=True)
        self.hp_sub = self.create_subscription(Float64, 'signal_hp', self.on_signal_hp, qos, raw=True)

    @guarded
    def on_state(self, data: bytes):
        self.pairs.stamp(read_stamped(data)[0])

    @guarded
    def on_signal_hp(self, data: bytes):
        self.pairs.signal(read_float64(data))

    def on_pair(self, t_ns: int, y_hp: float):
        t = sample_index(t_ns, self.h) * self.h
        th, a = self.theta_hat, self.a
        self.theta_pub.publish(float64(self.es.theta(t, th, a)))
        self.theta_hat_pub.publish(float64(th))
        self.amplitude_pub.publish(float64(a))
        self.theta_hat, self.xi, self.a = self.es(t, th, self.xi, a, y_hp)


def main(args=None) -> int:
    return runtime.main(EsController, args)


if __name__ == '__main__':
    sys.exit(main())
