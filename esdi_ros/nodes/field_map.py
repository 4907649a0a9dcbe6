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

The trajectory (``path``) comes from the plant and the dither curve (``dither`` marker)
from the controller (:mod:`esdi_ros.nodes.visual`).

The scenario (field, manifold, plant, controller) comes from ``scenario_file``, or else
from the first ``--params-file`` of the command line that is a scenario (has the
``esdi`` section) -- ``esdi run --field-map`` passes its generated file.  The node takes
part in the readiness handshake, so the plant starts only once the map is computed and
published (latched).  It never changes the loop.
"""
from __future__ import annotations

import array
import sys

from geometry_msgs.msg import Point, Pose, Quaternion
from nav_msgs.msg import MapMetaData, OccupancyGrid
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, Header

from ..core import landscape
from ..core.errors import ParameterError
from . import runtime
from .messages import FRAME_ID, stamp_msg
from .parameters import scenario_of


#: the topics this node publishes (``esdi run --field-map --bag`` records them, with the
#: plant's path and the controller's dither marker, :data:`esdi_ros.nodes.visual.TOPICS`)
TOPICS = ('field_map', 'field_map_scale')


def latched_qos():
    """Reliable, transient local, depth 1: the map is published once."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


class FieldMap(runtime.EsdiNode):
    """scenario -> field_map, field_map_scale (once, latched)."""

    KEY = 'field_map'

    def setup(self, argv):
        self.argv = argv
        super().setup(argv)

    def build(self, p):
        sc = scenario_of(p['scenario_file'], self.argv)        # the recorder's rule for finding it
        if sc is None:
            raise ParameterError("scenario_file = '': expected a scenario file (or a --params-file that is "
                                 'one, with the esdi section)')
        if sc.spec.field_dim != 2:
            raise ParameterError(f'{sc.source}: the {sc.graph} graph has no 2-D landscape; field_map '
                                 'shows psi_bar_M of a source_seeking scenario')
        plant = sc.node('plant')
        field, manifold = sc.field(), sc.traced_manifold()                     # (mu/m) u, eq. (24)
        r = p['region']
        region = (landscape.default_region(field, manifold, plant['initial_position'])
                  if len(set(r)) == 1 else landscape.Region(*r))
        gv, w, h = landscape.map_grid(field, manifold, region, p['resolution'])
        cells, lo, hi = landscape.occupancy(gv.psi_bar)
        self.map_pub = self.create_publisher(OccupancyGrid, 'field_map', latched_qos())
        self.scale_pub = self.create_publisher(Float64MultiArray, 'field_map_scale', latched_qos())
        header = Header(stamp=stamp_msg(0), frame_id=FRAME_ID)
        info = MapMetaData(map_load_time=header.stamp, resolution=float(p['resolution']), width=w, height=h,
                           origin=Pose(position=Point(x=float(region.x0), y=float(region.y0), z=0.0),
                                       orientation=Quaternion(w=1.0)))
        self.map_pub.publish(OccupancyGrid(header=header, info=info, data=array.array('b', cells.ravel().tobytes())))
        self.scale_pub.publish(Float64MultiArray(data=[lo, hi]))
        self.get_logger().info(
            f'field_map: psi_bar_M of {sc.source} on [{region.x0:g}, {region.x1:g}] x [{region.y0:g}, '
            f'{region.y1:g}] m, {w} x {h} cells of {p["resolution"]:g} m ({gv.method}); occupancy 0..100 = '
            f'psi_bar {lo:.6g} .. {hi:.6g}')


def main(args=None) -> int:
    return runtime.main(FieldMap, args)


if __name__ == '__main__':
    sys.exit(main())
