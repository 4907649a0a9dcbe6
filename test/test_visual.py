"""The field_map node: psi_bar_M as nav_msgs/OccupancyGrid, the trajectory as nav_msgs/Path
and the dither curve as a visualization_msgs/Marker (what Foxglove / RViz show), alone and
recorded through ``esdi run --field-map --bag``."""
import subprocess
import sys
import time

import numpy as np
import pytest

from esdi_ros import cli, launch
from esdi_ros.core import averaging, bag, cdr, manifolds, scenario
from esdi_ros.core.fields import PaperField2D

from conftest import CONFIG

pytestmark = pytest.mark.ros


def test_field_map_publishes_the_scaled_landscape_once():
    import rclpy
    from nav_msgs.msg import OccupancyGrid
    from std_msgs.msg import Float64MultiArray

    from esdi_ros.nodes.field_map import latched_qos
    # the scenario comes from the --params-file (it has the esdi section)
    proc = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.field_map', '--ros-args', '--params-file',
                             str(CONFIG / 'fig4_disk_a05.yaml'), '-p', 'use_sim_time:=true'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got = {}
    rclpy.init()
    try:
        node = rclpy.create_node('map_listener')
        node.create_subscription(OccupancyGrid, 'field_map', lambda m: got.setdefault('map', m), latched_qos())
        node.create_subscription(Float64MultiArray, 'field_map_scale', lambda m: got.setdefault('scale', m),
                                 latched_qos())
        deadline = time.monotonic() + 30
        while len(got) < 2 and time.monotonic() < deadline and proc.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.2)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        proc.send_signal(2)
        log = proc.communicate(timeout=20)[0]
    assert proc.returncode == 0, log
    m, (lo, hi) = got['map'], got['scale'].data
    # the default region [-12, 12]^2 (as esdi landscape) in 0.1 m cells, frame world
    assert (m.info.width, m.info.height) == (240, 240) and m.header.frame_id == 'world'
    assert m.info.resolution == pytest.approx(0.1) and (m.info.origin.position.x, m.info.origin.position.y) == (-12, -12)
    cells = np.array(m.data, dtype=int).reshape(240, 240)             # rows along y
    assert cells.min() == 0 and cells.max() == 100
    # the documented inverse recovers psi_bar at the cell centres to half a step
    rng = np.random.default_rng(3)
    iy, ix = rng.integers(0, 240, 30), rng.integers(0, 240, 30)
    centres = np.c_[-12 + (ix + 0.5) * 0.1, -12 + (iy + 0.5) * 0.1]
    ref = averaging.psi_bar(PaperField2D(), manifolds.disk(0.5), centres)
    assert np.max(np.abs(lo + cells[iy, ix] * (hi - lo) / 100 - ref)) <= (hi - lo) / 200 + 1e-9
    # the top cells are those around the global maximum at the origin
    top = np.argwhere(cells == 100)
    assert np.all(np.abs(-12 + (top + 0.5) * 0.1) < 0.2)


def test_run_with_field_map_records_map_path_and_dither(tmp_path, capsys):
    from rclpy.serialization import deserialize_message
    from nav_msgs.msg import OccupancyGrid, Path
    from visualization_msgs.msg import Marker
    path = tmp_path / 'fig4'
    code = cli.main(['run', str(CONFIG / 'fig4_disk_a1.yaml'), '--duration', '20', '--field-map', '--bag',
                     str(path), '--no-progress', '--domain-id', str(launch.choose_domain_id(env={}))])
    out = capsys.readouterr().out
    assert code == 0, out
    r = bag.BagReader(path)
    msgs = {t: r.topic_messages('/' + t) for t in ('field_map', 'field_map_scale', 'path', 'dither', 'position')}
    assert len(msgs['field_map']) == 1 and len(msgs['field_map_scale']) == 1
    # one pose and one marker per 0.2 s of the 20 s, the path published every 1 s
    assert len(msgs['dither']) == 100 and len(msgs['path']) == 20
    grid = deserialize_message(bytes(msgs['field_map'][0][bag.DATA]), OccupancyGrid)
    assert (grid.info.width, grid.info.height) == (240, 240)
    stamps, q = cdr.decode_arrays(cdr.POINT_STAMPED, [m[bag.DATA] for m in msgs['position']])
    at = {int(s): q[i, :2] for i, s in enumerate(stamps)}
    last = deserialize_message(bytes(msgs['path'][-1][bag.DATA]), Path)
    assert len(last.poses) == 96                                        # t = 0, 0.2, ..., 19.0
    for p in last.poses:                                                # the recorded positions
        t = p.header.stamp.sec * 10**9 + p.header.stamp.nanosec
        assert (p.pose.position.x, p.pose.position.y) == tuple(at[t])
    sc = scenario.load(CONFIG / 'fig4_disk_a1.yaml')
    eps_kappa_U = sc.node('controller')['epsilon'] * 1.0 * 1.0          # eps (kappa/m) |U|, disk a = 1
    for m in msgs['dither'][::10]:
        mk = deserialize_message(bytes(m[bag.DATA]), Marker)
        assert mk.type == Marker.LINE_STRIP and mk.header.frame_id == 'world'
        pts = np.array([(p.x, p.y) for p in mk.points])
        centre = pts[:-1].mean(axis=0)                                  # closed strip: last = first
        assert np.allclose(np.linalg.norm(pts - centre, axis=1), 1.0, atol=1e-9)   # dM: the unit circle
        # the mass is on the drawn curve up to the eq. (26) term eps (kappa/m) U, 0.1 m
        qk = at[mk.header.stamp.sec * 10**9 + mk.header.stamp.nanosec]
        gap = np.min(np.linalg.norm(pts - qk, axis=1))
        assert gap < eps_kappa_U + 2 * np.pi / 96


def test_field_map_refuses_a_classical_scenario():
    p = subprocess.run([sys.executable, '-m', 'esdi_ros.nodes.field_map', '--ros-args', '--params-file',
                        str(CONFIG / 'fig2_a04.yaml')], capture_output=True, text=True, timeout=60,
                       env={**__import__('os').environ, 'ROS_DOMAIN_ID': str(launch.choose_domain_id(env={}))})
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and 'has no 2-D landscape' in lines[0], p.stderr
