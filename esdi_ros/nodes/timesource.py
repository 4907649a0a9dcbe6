"""How the nodes on /clock (``use_sim_time``) follow the plant's simulated time, cheaply.

rclpy gives every node a ``TimeSource`` that subscribes /clock (rosgraph_msgs/Clock) and
sets the node's clock from each message: a message object deserialized per step and per
node, then ``Time.from_msg``.  :func:`share` lets the nodes of one process share one time
source (one /clock subscription per process), and makes that subscription raw: the
stamp is read from the CDR bytes (:func:`esdi_ros.nodes.messages.read_clock`) and set on
every attached clock exactly as rclpy's ``TimeSource.clock_callback`` does (the same
``Time``, the same ``set_ros_time_override``; deserializing the Clock was a tenth of a
composed step, bench/graph.py).  The subscription keeps rclpy's QoS and topic, and it is
the time source's own (``_clock_sub``), so rclpy still removes it when ``use_sim_time``
is turned off.  This uses three private attributes of rclpy's TimeSource (``_clock_sub``,
``_associated_clocks``, ``_last_time_set``; rclpy 7, Jazzy), which
``test/test_nodes_params.py`` checks.
"""
from __future__ import annotations

from rclpy.clock import ClockType
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from .messages import read_clock

__all__ = ['share', 'raw_clock']


def share(nodes):
    """Nodes in one process that run on /clock share the first one's time source, whose
    /clock subscription becomes raw (:func:`raw_clock`).  Each node keeps its own clock,
    which the shared source sets."""
    sim = [n for n in nodes if n.get_parameter('use_sim_time').value]
    if not sim:
        return
    source = sim[0]._time_source          # rclpy's TimeSource of the node (no public accessor)
    for node in sim[1:]:
        node._time_source.detach_node()
        source.attach_clock(node.get_clock())
    raw_clock(sim[0], source)


def raw_clock(node, source):
    """Replace ``source``'s /clock subscription (on ``node``) by a raw one that sets the
    attached clocks from the bytes (module docstring)."""
    old = source._clock_sub
    if old is None:
        return

    def on_clock(data, source=source):
        t = Time(nanoseconds=read_clock(data), clock_type=ClockType.ROS_TIME)
        source._last_time_set = t
        for clock in source._associated_clocks:
            clock.set_ros_time_override(t)
    sub = node.create_subscription(Clock, old.topic, on_clock, old.qos_profile, raw=True)
    node.destroy_subscription(old)
    source._clock_sub = sub
