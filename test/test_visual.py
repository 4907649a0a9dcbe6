"""What Foxglove / RViz show: the field_map node's psi_bar_M as nav_msgs/OccupancyGrid, the
plant's trajectory as nav_msgs/Path and the controller's dither curve as a
visualization_msgs/Marker, alone and recorded through ``esdi run --field-map --bag``."""
import subprocess
import sys
import time

import numpy as np
import pytest

from esdi_ros import cli, launch
from esdi_ros.core import averaging, bag, cdr, manifolds, scenario
from esdi_ros.core.dynamics import transformed
from esdi_ros.core.fields import PaperField2D

from conftest import CONFIG

pytestmark = pytest.mark.ros


def field_map_messages(params_file, *params, timeout=30):
    """Run the field_map node on ``params_file`` (ros args ``-p`` ``params``) until it has
    published the map and its scale; returns ({'map': OccupancyGrid, 'scale': ...}, exit
    code, log)."""
    import rclpy
    from nav_msgs.msg import OccupancyGrid
    from std_msgs.msg import Float64MultiArray

    from esdi_ros.nodes.field_map import latched_qos
    extra = [a for p in ('use_sim_time:=true', *params) for a in ('-p', p)]
    proc = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.field_map', '--ros-args', '--params-file',
                             str(params_file), *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    got = {}
    rclpy.init()
    try:
        node = rclpy.create_node('map_listener')
        node.create_subscription(OccupancyGrid, 'field_map', lambda m: got.setdefault('map', m), latched_qos())
        node.create_subscription(Float64MultiArray, 'field_map_scale', lambda m: got.setdefault('scale', m),
                                 latched_qos())
        deadline = time.monotonic() + timeout
        while len(got) < 2 and time.monotonic() < deadline and proc.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.2)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        proc.send_signal(2)
        log = proc.communicate(timeout=20)[0]
    return got, proc.returncode, log


def test_field_map_publishes_the_scaled_landscape_once():
    # the scenario comes from the --params-file (it has the esdi section)
    got, code, log = field_map_messages(CONFIG / 'fig4_disk_a05.yaml')
    assert code == 0 and len(got) == 2, log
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


def test_field_map_of_a_grid_field_is_the_landscape_of_its_map():
    # the node on a map-based field (config/grid_fig4.yaml: eq. (36) sampled at 0.05 m), in
    # 0.5 m cells: the published cells and scale are those of psi_bar of the grid field
    # computed in-process (esdi_ros.core.landscape.map_grid, quadrature: no FFT on a map)
    from esdi_ros.core import landscape, scenario
    sc = scenario.load(CONFIG / 'grid_fig4.yaml')
    got, code, log = field_map_messages(CONFIG / 'grid_fig4.yaml', 'resolution:=0.5', timeout=120)
    assert code == 0 and len(got) == 2, log
    m, (lo, hi) = got['map'], got['scale'].data
    cells = np.array(m.data, dtype=int).reshape(m.info.height, m.info.width)
    region = landscape.default_region(sc.field(), sc.traced_manifold(), sc.node('plant')['initial_position'])
    gv, w, hgt = landscape.map_grid(sc.field(), sc.traced_manifold(), region, 0.5)
    assert (w, hgt) == (m.info.width, m.info.height) and gv.method == 'quadrature'
    assert (m.info.origin.position.x, m.info.origin.position.y) == (region.x0, region.y0)
    ref, vlo, vhi = landscape.occupancy(gv.psi_bar)
    assert (lo, hi) == (vlo, vhi)
    assert np.array_equal(cells, ref)


def test_run_with_field_map_records_map_plant_path_and_controller_dither(tmp_path, capsys):
    from rclpy.serialization import deserialize_message
    from nav_msgs.msg import OccupancyGrid, Path
    from visualization_msgs.msg import Marker
    path = tmp_path / 'fig4'
    # composed into one process, field_map and recorder included (test_path_and_marker_... below
    # runs them separate, the field map recorded there too): 20 s of Fig. 4 are 4000 steps
    code = cli.main(['run', str(CONFIG / 'fig4_disk_a1.yaml'), '--duration', '20', '--field-map', '--bag',
                     str(path), '--no-progress', '--compose', 'single',
                     '--domain-id', str(launch.choose_domain_id(env={}))])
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
    law, plant = sc.force_law(), sc.node('plant')
    eps_kappa_U = law.epsilon * plant['damping'] / plant['mass'] * 1.0     # eps (kappa/m) |U|, disk a = 1
    for m in msgs['dither'][::10]:
        mk = deserialize_message(bytes(m[bag.DATA]), Marker)
        assert mk.type == Marker.LINE_STRIP and mk.header.frame_id == 'world' and len(mk.points) == 97
        pts = np.array([(p.x, p.y) for p in mk.points])
        centre = pts[:-1].mean(axis=0)                                  # closed strip: last = first
        assert np.allclose(np.linalg.norm(pts - centre, axis=1), 1.0, atol=1e-9)   # dM: the unit circle u
        t = mk.header.stamp.sec * 10**9 + mk.header.stamp.nanosec
        qk = at[t]
        # the controller's centre q_k - u(tau_k) (m = mu, no damping term) puts the mass on the
        # unit circle, at most half a step of the 96 points (the chord 2 sin(pi/192)) from one
        assert np.linalg.norm(qk - centre) == pytest.approx(1.0, abs=1e-9)
        assert np.min(np.linalg.norm(pts - qk, axis=1)) <= 2 * np.sin(np.pi / 192) + 1e-9
        # and it misses the true centre of eq. (26) by exactly eps (kappa/m) |U| = 0.1 m (mu = m)
        true_centre, _ = transformed(law, plant['mass'], plant['damping'], t * 1e-9, qk, np.zeros(2))
        assert np.linalg.norm(centre - true_centre) == pytest.approx(eps_kappa_U, abs=1e-9)


def test_path_and_marker_can_be_switched_off(tmp_path, capsys):
    """plant.path_period = controller.marker_period = 0: no path, no dither marker; in a run
    of one process per node, whose recorder still gets the field map (latched: published
    once, before the recorder may have matched it)."""
    path = tmp_path / 'off'
    code = cli.main(['run', str(CONFIG / 'fig4_disk_a1.yaml'), '--duration', '2', '--field-map', '--bag', str(path),
                     '--set', 'plant.path_period=0.0', '--set', 'controller.marker_period=0.0', '--no-progress',
                     '--domain-id', str(launch.choose_domain_id(env={}))])
    assert code == 0, capsys.readouterr().out
    r = bag.BagReader(path)
    assert len(r.topic_messages('/position')) == 400
    assert r.topic_messages('/path') == [] and r.topic_messages('/dither') == []
    assert len(r.topic_messages('/field_map')) == 1 and len(r.topic_messages('/field_map_scale')) == 1


def test_field_map_refuses_a_classical_scenario():
    p = subprocess.run([sys.executable, '-m', 'esdi_ros.nodes.field_map', '--ros-args', '--params-file',
                        str(CONFIG / 'fig2_a04.yaml')], capture_output=True, text=True, timeout=60,
                       env={**__import__('os').environ, 'ROS_DOMAIN_ID': str(launch.choose_domain_id(env={}))})
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and 'has no 2-D landscape' in lines[0], p.stderr
