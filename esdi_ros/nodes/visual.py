"""What Foxglove or RViz shows of the loop (issue 5): the trajectory as nav_msgs/Path (the
plant) and the dither curve as a visualization_msgs/Marker (the controller).

Both are throttled in simulated time (:class:`Throttle`) and built as rclpy message
objects only when they are due and something subscribes to them (a lazy publisher, as
image_transport's: a viewer that subscribes gets the next one; the path keeps its due
poses meanwhile, so a late viewer sees the whole path), so the lockstep chain,
which sends CDR bytes (:mod:`esdi_ros.core.cdr`), pays for them at most once per period
(building and converting them cost a sixth of a composed graph's time when every due
one was published).
"""
from __future__ import annotations

from collections import deque

import numpy as np
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker

from .messages import FRAME_ID, stamp_msg

#: the topics of this module: the plant's ``path`` and the controller's ``dither``
#: (not one message per sample, so no part of :data:`esdi_ros.core.recording.TOPICS`;
#: ``esdi run --field-map --bag`` records them)
TOPICS = ('path', 'dither')


def topics_of(sc) -> list:
    """The topics of :data:`TOPICS` that the nodes of scenario ``sc`` publish: ``path``
    unless plant.path_period = 0, ``dither`` unless controller.marker_period = 0 (a
    recorder asked for a topic nobody publishes would wait for it forever)."""
    on = {'path': sc.values.get('plant', {}).get('path_period', 0.0) > 0,
          'dither': sc.values.get('controller', {}).get('marker_period', 0.0) > 0}
    return [t for t in TOPICS if on[t]]


class Throttle:
    """Due at the first stamp and then whenever ``period`` s of simulated time have passed
    since the last due stamp; ``period`` = 0: never due (disabled)."""

    def __init__(self, period: float):
        self.period_ns = int(round(period * 1e9))
        self.enabled = period > 0
        self.last_ns = None

    def due(self, t_ns: int) -> bool:
        if not self.enabled or (self.last_ns is not None and t_ns - self.last_ns < self.period_ns):
            return False
        self.last_ns = t_ns
        return True


class PathBuffer:
    """The positions q_k (m), one per ``period`` s of simulated time, at most ``length`` of
    them (the oldest are dropped), as nav_msgs/Path every ``publish_period`` s: each
    message holds every pose kept (200 s of Fig. 4 give 200 messages of at most 1000
    poses, ~8 MB), stamped with the newest pose's t_k, frame ``world``."""

    def __init__(self, period: float, publish_period: float, length: int):
        self.pose_due, self.publish_due = Throttle(period), Throttle(publish_period)
        self.poses: deque = deque(maxlen=length)

    @property
    def enabled(self) -> bool:
        return self.pose_due.enabled

    def add(self, t_ns: int, x: float, y: float, wanted=lambda: True):
        """Keep q_k = (x, y) at t_ns if a pose is due; return the Path to publish, or None
        (also when it is due but ``wanted()`` is false: nobody subscribes)."""
        if not self.pose_due.due(t_ns):
            return None
        header = Header(stamp=stamp_msg(t_ns), frame_id=FRAME_ID)
        self.poses.append(PoseStamped(header=header, pose=Pose(position=Point(x=float(x), y=float(y), z=0.0),
                                                               orientation=Quaternion(w=1.0))))
        if not self.publish_due.due(t_ns) or not wanted():
            return None
        return Path(header=header, poses=list(self.poses))


def dither_marker(t_ns: int, points) -> Marker:
    """The closed curve ``points`` ((n, 2), m) as a LINE_STRIP Marker (namespace ``dither``,
    id 0, frame ``world``, stamp t_ns)."""
    return Marker(
        header=Header(stamp=stamp_msg(t_ns), frame_id=FRAME_ID), ns='dither', id=0,
        type=Marker.LINE_STRIP, action=Marker.ADD, pose=Pose(orientation=Quaternion(w=1.0)),
        scale=Vector3(x=0.04, y=0.0, z=0.0), color=ColorRGBA(r=1.0, g=0.5, b=0.05, a=1.0), frame_locked=False,
        points=[Point(x=float(a), y=float(b), z=0.0) for a, b in np.asarray(points)])
