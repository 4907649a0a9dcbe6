"""The ``controller`` node: the source-seeking force of eq. (21) / (23).

Subscribes ``signal_hp`` (std_msgs/Float64, y_k - eta_k) and ``position``
(geometry_msgs/PointStamped, only for its stamp t_k: a Float64 carries no time);
publishes ``force`` (geometry_msgs/Vector3Stamped, f_k in N, stamp t_k, frame ``world``).

The k-th signal_hp is paired with the k-th position stamp, first in first out: both
topics are reliable and ordered, and each carries one message per sample, so the pairs
are exact in lockstep, and in realtime as long as the controller lags by fewer than
:data:`~esdi_ros.nodes.messages.DATA_DEPTH` samples (beyond that the oldest stamps are
dropped with a warning).  The force law is
:func:`esdi_ros.core.scenario.force_law_of` (the object ``esdi simulate`` uses),
evaluated at t_k = k h with k recovered from the stamp; with ``hold_average`` it holds
the mean of the dither terms over [t_k, t_{k+1}).  The force is two kernel calls
(:mod:`esdi_ros.core.kernels`): the known functions of time, ``dither_terms``
(``ForceLaw.sample_terms(k, h)``), when position k arrives, while the sensor and the
filter work on sample k, and ``force`` (``ForceLaw.combine``) when y_k - eta_k arrives:
the calls and the arithmetic of the loop kernel ``ss_run`` that ``esdi simulate`` runs.

For Foxglove / RViz the controller also publishes ``dither`` (visualization_msgs/Marker,
LINE_STRIP, namespace ``dither``, id 0, frame ``world``, stamp t_k) every
``marker_period`` s of simulated time (0: no marker topic): its dither curve dM, the
closed curve u(tau) at ``marker_points`` + 1 values of tau in [0, 2 pi], drawn around
its estimate of the current orbit centre.  The controller knows mu but neither the mass
m nor the damping kappa (they are the plant's); its best estimate is m = mu (its own
mass estimate, eq. 23) and no damping term, so it draws what it commands -- the curve u,
which the force mu/eps^2 u''(t/eps) makes the mass trace as (mu/m) u (eq. 24), i.e. u
itself when mu = m -- around

    q^_k = q_k - u(tau_k)     (eq. 26 with m = mu and kappa = 0:
                               :func:`esdi_ros.core.dynamics.transformed`),

so the mass q_k lies on the drawn curve.  The true centre of eq. (26) differs from q^_k by
eps (kappa/m) (mu/m) U(tau_k) (0.1 m in Fig. 4) and, when mu != m, by (1 - mu/m) u(tau_k).
The marker is built after the force of sample k is out (off the lockstep chain).
"""
from __future__ import annotations

import sys
from collections import deque

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from std_msgs.msg import Float64
from visualization_msgs.msg import Marker

from ..core.dynamics import transformed
from ..core.scenario import force_law_of
from . import runtime, visual
from .callbacks import guarded
from .messages import data_qos, read_float64, read_stamped, sample_index, stamped
from .pairing import StampPairing


class Controller(runtime.EsdiNode):
    """(position stamp, signal_hp) -> force: one ``ForceLaw.force`` (terms, then combine) per pair."""

    KEY = 'controller'

    def build(self, p):
        self.h = 1.0 / p['sample_rate']
        self.law = force_law_of(p, self.h)
        self.pairs = StampPairing(self, self.on_pair, 'position')
        self.pub = self.create_publisher(Vector3Stamped, 'force', data_qos())
        self.pos_sub = self.create_subscription(PointStamped, 'position', self.on_position, data_qos(),
                                                raw=True)
        self.hp_sub = self.create_subscription(Float64, 'signal_hp', self.on_signal_hp, data_qos(), raw=True)
        self.marker_due = visual.Throttle(p['marker_period'])
        self.markers: deque = deque()                   # (t_k, q_k) whose marker is due
        if self.marker_due.enabled:
            self.curve = self.law.manifold.u(np.linspace(0.0, 2 * np.pi, p['marker_points'] + 1))  # closed
            self.marker_pub = self.create_publisher(Marker, 'dither', data_qos())

    @guarded
    def on_position(self, data: bytes):
        t_ns, x, y, _ = read_stamped(data)
        if self.marker_due.due(t_ns) and self.marker_pub.get_subscription_count() > 0:   # lazy (nodes/visual.py)
            self.markers.append((t_ns, np.array((x, y))))
        self.pairs.stamp((t_ns, self.law.sample_terms(sample_index(t_ns, self.h), self.h)))

    @guarded
    def on_signal_hp(self, data: bytes):
        self.pairs.signal(read_float64(data))

    def on_pair(self, item, y_hp: float):
        t_ns, terms = item                                  # (t_k, law.sample_terms(k, h)) of on_position
        f1, f2 = self.law.combine(terms, y_hp)
        self.pub.publish(stamped(t_ns, f1, f2))
        while self.markers and self.markers[0][0] < t_ns:         # its stamp was dropped (realtime lag)
            self.markers.popleft()
        if self.markers and self.markers[0][0] == t_ns:
            self.publish_marker(*self.markers.popleft())

    def publish_marker(self, t_ns: int, q):
        """The dither marker of sample k: u around q^_k = q_k - u(tau_k) (module docstring)."""
        centre, _ = transformed(self.law, self.law.mu, 0.0, sample_index(t_ns, self.h) * self.h, q,
                                np.zeros(2))
        self.marker_pub.publish(visual.dither_marker(t_ns, self.curve + centre))


def main(args=None) -> int:
    return runtime.main(Controller, args)


if __name__ == '__main__':
    sys.exit(main())
