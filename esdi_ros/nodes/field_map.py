"""The ``field_map`` node: what Foxglove or RViz needs to show the landscape under the
moving mass (source seeking, Section 4).

Publishes

``field_map`` (nav_msgs/OccupancyGrid, reliable, transient local: published once, a late
    subscriber still gets it)
    psi_bar_M (eq. 31; eq. 35 for the disk) at the cell centres of a grid of square cells
    of side ``resolution`` over ``region`` (:func:`esdi_ros.core.landscape.map_grid`: FFT
    with the exact multiplier for a disk or an ellipse, else quadrature), scaled to the
    occupancy range by :func:`esdi_ros.core.landscape.occupancy`:

        cell = round(100 (psi_bar - v_min) / (v_max - v_min)),  v_min, v_max over the grid,

    so 100 marks the highest averaged signal.  M is the curve the mass actually traces,
    (mu/m) M (eq. 24).  Frame ``world``, origin at the region's lower-left corner, rows
    along y (``info.origin``, ``info.resolution``, ``info.width``, ``info.height``).
``field_map_scale`` (std_msgs/Float64MultiArray, transient local)
    [v_min, v_max]: psi_bar = v_min + cell (v_max - v_min) / 100 (to half a step).
``path`` (nav_msgs/Path)
    the positions q_k received on ``position`` (geometry_msgs/PointStamped), one pose per
    ``path_period`` s of simulated time, at most ``path_length`` poses (the oldest are
    dropped), published every ``path_publish_period`` s (each message holds every pose
    kept, so this bounds a recording: 200 s of Fig. 4 give 200 messages of at most 1000
    poses, ~8 MB); stamped with the newest pose's t_k.
``dither`` (visualization_msgs/Marker, LINE_STRIP, namespace ``dither``, id 0)
    the curve dM around the current orbit centre q~_k = q_k - (mu/m) u(tau_k) +
    eps (kappa/m) (mu/m) U(tau_k) (eq. 26, :func:`esdi_ros.core.dynamics.transformed`),
    i.e. q~_k + (mu/m) u(tau) for ``marker_points`` values of tau; one per pose of path.

The scenario (field, manifold, plant, controller) comes from ``scenario_file``, or else
from the first ``--params-file`` of the command line that is a scenario (has the
``esdi`` section) -- ``esdi run --field-map`` passes its generated file.  The node takes
part in the readiness handshake, so the plant waits until the map is computed and the
position subscription is matched: the path is complete from sample 0.  It only listens
to the loop and never changes it.
"""
from __future__ import annotations

import array
import sys
from collections import deque

import numpy as np
from geometry_msgs.msg import Point, PointStamped, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import MapMetaData, OccupancyGrid, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA, Float64MultiArray, Header
from visualization_msgs.msg import Marker

from ..core import landscape
from ..core.dynamics import transformed
from ..core.errors import ParameterError
from . import common


#: the topics this node publishes (``esdi run --field-map --bag`` records them)
TOPICS = ('field_map', 'field_map_scale', 'path', 'dither')


def latched_qos():
    """Reliable, transient local, depth 1: the map is published once."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class FieldMap(common.EsdiNode):
    """scenario -> field_map (once); position -> path, dither (throttled)."""

    KEY = 'field_map'

    def setup(self, argv):
        self.argv = argv
        super().setup(argv)

    def build(self, p):
        from .recorder import Recorder             # the same rule for finding the scenario
        sc = Recorder.scenario_of(p['scenario_file'], self.argv)
        if sc is None:
            raise ParameterError("scenario_file = '': expected a scenario file (or a --params-file that is "
                                 'one, with the esdi section)')
        if sc.graph != 'source_seeking':
            raise ParameterError(f'{sc.source}: the {sc.graph} graph has no 2-D landscape; field_map '
                                 'shows psi_bar_M of a source_seeking scenario')
        plant = sc.node('plant')
        self.law = sc.force_law()
        self.mass, self.damping = plant['mass'], plant['damping']
        self.scale = self.law.mu / self.mass                    # the traced curve (mu/m) u, eq. (24)
        field, manifold = sc.field(), self.law.manifold.scaled(self.scale)
        r = p['region']
        region = (landscape.default_region(field, manifold, plant['initial_position'])
                  if len(set(r)) == 1 else landscape.Region(*r))
        gv, w, h = landscape.map_grid(field, manifold, region, p['resolution'])
        cells, lo, hi = landscape.occupancy(gv.psi_bar)
        self.period_ns = int(round(p['path_period'] * 1e9))
        self.publish_ns = int(round(p['path_publish_period'] * 1e9))
        self.poses: deque = deque(maxlen=p['path_length'])
        self.last_ns = self.published_ns = None
        tau = np.linspace(0.0, 2 * np.pi, p['marker_points'] + 1)
        self.curve = self.scale * self.law.manifold.u(tau)      # closed LINE_STRIP
        self.map_pub = self.create_publisher(OccupancyGrid, 'field_map', latched_qos())
        self.scale_pub = self.create_publisher(Float64MultiArray, 'field_map_scale', latched_qos())
        self.path_pub = self.create_publisher(Path, 'path', common.data_qos())
        self.marker_pub = self.create_publisher(Marker, 'dither', common.data_qos())
        self.sub = self.create_subscription(PointStamped, 'position', self.on_position, common.data_qos())
        header = Header(stamp=common.stamp_msg(0), frame_id=common.FRAME_ID)
        info = MapMetaData(map_load_time=header.stamp, resolution=float(p['resolution']), width=w, height=h,
                           origin=Pose(position=Point(x=float(region.x0), y=float(region.y0), z=0.0),
                                       orientation=Quaternion(w=1.0)))
        self.map_pub.publish(OccupancyGrid(header=header, info=info, data=array.array('b', cells.ravel().tobytes())))
        self.scale_pub.publish(Float64MultiArray(data=[lo, hi]))
        self.get_logger().info(
            f'field_map: psi_bar_M of {sc.source} on [{region.x0:g}, {region.x1:g}] x [{region.y0:g}, '
            f'{region.y1:g}] m, {w} x {h} cells of {p["resolution"]:g} m ({gv.method}); occupancy 0..100 = '
            f'psi_bar {lo:.6g} .. {hi:.6g}')

    def on_position(self, msg: PointStamped):
        ns = common.stamp_ns(msg.header.stamp)
        if self.last_ns is not None and ns - self.last_ns < self.period_ns:
            return
        self.last_ns = ns
        header = Header(stamp=msg.header.stamp, frame_id=common.FRAME_ID)
        q = np.array((msg.point.x, msg.point.y))
        self.poses.append(PoseStamped(header=header, pose=Pose(position=Point(x=q[0], y=q[1], z=0.0),
                                                                orientation=Quaternion(w=1.0))))
        if self.published_ns is None or ns - self.published_ns >= self.publish_ns:
            self.published_ns = ns
            self.path_pub.publish(Path(header=header, poses=list(self.poses)))
        centre, _ = transformed(self.law, self.mass, self.damping, ns * 1e-9, q, np.zeros(2))
        pts = self.curve + centre
        self.marker_pub.publish(Marker(
            header=header, ns='dither', id=0, type=Marker.LINE_STRIP, action=Marker.ADD,
            pose=Pose(orientation=Quaternion(w=1.0)), scale=Vector3(x=0.04, y=0.0, z=0.0),
            color=ColorRGBA(r=1.0, g=0.5, b=0.05, a=1.0), frame_locked=False,
            points=[Point(x=float(a), y=float(b), z=0.0) for a, b in pts]))


def main(args=None) -> int:
    return common.main(FieldMap, args)


if __name__ == '__main__':
    sys.exit(main())
