"""The controllers' pairing of each stamped input with its ``signal_hp`` value.

A std_msgs/Float64 carries no time: the ``controller`` takes t_k from the position stamps
and the ``es_controller`` from the state stamps, and pairs the k-th stamp with the k-th
signal_hp (:class:`StampPairing`)."""
from __future__ import annotations

from collections import deque

from .messages import DATA_DEPTH

__all__ = ['StampPairing']


class StampPairing:
    """Pairs the k-th stamped input (its t_k and whatever the node derived from it) with the
    k-th ``signal_hp`` value, first in first out, and calls ``on_pair(stamped, y_hp)``.

    Both topics are reliable and ordered with one message per sample, so the pairs are exact
    in lockstep, and in realtime while the signal lags the stamps by fewer than
    :data:`~esdi_ros.nodes.messages.DATA_DEPTH` samples; beyond that the oldest stamps are
    dropped with one warning.  Used by the ``controller`` (position stamps) and the
    ``es_controller`` (state stamps).
    """

    def __init__(self, node, on_pair, stamp_topic: str):
        self.node, self.on_pair, self.stamp_topic = node, on_pair, stamp_topic
        self.stamps: deque = deque()
        self.signals: deque = deque()
        self.samples = 0
        self.dropped = 0

    def stamp(self, item):
        self.stamps.append(item)
        if len(self.stamps) > DATA_DEPTH:
            self.stamps.popleft()
            self.dropped += 1
            if self.dropped == 1:
                self.node.get_logger().warning(f'signal_hp lags {self.stamp_topic} by more than {DATA_DEPTH} '
                                               'samples: dropping the oldest stamps')
        self._drain()

    def signal(self, y_hp: float):
        self.signals.append(y_hp)
        self._drain()

    def _drain(self):
        while self.stamps and self.signals:
            self.on_pair(self.stamps.popleft(), self.signals.popleft())
            self.samples += 1
