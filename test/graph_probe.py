"""A listener node for the graph tests (not collected by pytest): subscribes to every data
topic of the source-seeking graph, runs the readiness handshake (so the plant waits for
it) and, once it has ``steps`` messages of each topic, writes them to ``out`` (.npz) and
exits by itself.

    python test/graph_probe.py --ros-args -r __node:=probe -p steps:=1000 -p out:=/tmp/p.npz
"""
import sys

import numpy as np
import rclpy
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from std_msgs.msg import Float64

from esdi_ros.nodes.messages import data_qos, stamp_ns
from esdi_ros.nodes.readiness import ReadyReporter
from esdi_ros.nodes.runtime import spin

STAMPED = {'position': PointStamped, 'velocity': Vector3Stamped, 'force': Vector3Stamped}
PLAIN = ('signal', 'eta', 'signal_hp')


class Probe(Node):
    def __init__(self):
        super().__init__('probe')
        self.steps = self.declare_parameter('steps', 0).value
        self.out = self.declare_parameter('out', '').value
        self.data = {t: [] for t in (*STAMPED, *PLAIN)}
        self.stamps = {t: [] for t in STAMPED}
        for topic, cls in STAMPED.items():
            self.create_subscription(cls, topic, lambda m, t=topic: self.on_stamped(t, m), data_qos())
        for topic in PLAIN:
            self.create_subscription(Float64, topic, lambda m, t=topic: self.on_plain(t, m), data_qos())
        self.reporter = ReadyReporter(self)

    def on_stamped(self, topic, msg):
        self.stamps[topic].append(stamp_ns(msg.header.stamp))
        x = msg.point if topic == 'position' else msg.vector
        self.data[topic].append((x.x, x.y))

    def on_plain(self, topic, msg):
        self.data[topic].append(msg.data)

    @property
    def done(self):
        return all(len(v) >= self.steps for v in self.data.values())

    def save(self):
        arrays = {t: np.array(v, dtype=float) for t, v in self.data.items()}
        arrays.update({f'{t}_stamp': np.array(v, dtype=np.int64) for t, v in self.stamps.items()})
        np.savez(self.out, **arrays)


def main():
    rclpy.init(args=sys.argv)
    node = Probe()
    try:
        spin(node, lambda: node.done)
    finally:
        node.save()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
