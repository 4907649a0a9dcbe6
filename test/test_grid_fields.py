"""Signal fields from data (issue 12): the ``grid`` field's bicubic B-spline (against
scipy.ndimage, its convergence order, its derivatives), the file formats, every bad file,
what happens outside the grid (offline and in the sensor node), and the shipped examples
config/grid_fig4.yaml and config/grid_two_sources.yaml through esdi simulate, esdi
landscape and a lockstep run of the graph."""
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from esdi_ros import cli
from esdi_ros.core import fields, landscape, scenario, simulate
from esdi_ros.core.errors import FieldDomainError, ParameterError

from conftest import CONFIG

RNG = np.random.default_rng(20261216)
#: two Gaussian sources, the smooth field sampled for the convergence test (decays to
#: 1e-9 at the edge of [-4, 4]^2, so the mirror boundary does not enter the interior)
SMOOTH = fields.Gaussians((1.0, 0.7), ((0.3, -0.2), (-0.8, 0.9)), (0.6, 0.8))


def sampled(tmp_path, f, half, h, name='f.npy'):
    """f sampled on the nodes -half .. half every h, saved as .npy; (GridField, axis)."""
    x = -half + h * np.arange(int(round(2 * half / h)) + 1)
    X, Y = np.meshgrid(x, x)
    np.save(tmp_path / name, f.psi(np.stack([X, Y], -1)))
    return fields.GridField(file=str(tmp_path / name), origin=(-half, -half), resolution=h), x


# --- the spline ------------------------------------------------------------------------

def test_spline_is_scipys_and_interpolates_the_data(tmp_path):
    """psi = map_coordinates(order=3, mode='mirror') of the data (the same spline, to
    rounding: 1e-12 of values of order 1), the data at the nodes, and grad = central
    differences of psi (step 1e-6 cells: error ~ psi''' step^2 + eps/step ~ 1e-9)."""
    data = RNG.standard_normal((15, 23))
    np.save(tmp_path / 'r.npy', data)
    h, x0, y0 = 0.37, -1.3, 2.1
    g = fields.GridField(file=str(tmp_path / 'r.npy'), origin=(x0, y0), resolution=h)
    q = np.c_[RNG.uniform(x0, x0 + 22 * h, 3000), RNG.uniform(y0, y0 + 14 * h, 3000)]
    ref = ndimage.map_coordinates(data, [(q[:, 1] - y0) / h, (q[:, 0] - x0) / h], order=3, mode='mirror')
    np.testing.assert_allclose(g.psi(q), ref, rtol=0, atol=1e-12)
    J, I = np.mgrid[0:15, 0:23]
    np.testing.assert_allclose(g.psi(np.stack([x0 + I * h, y0 + J * h], -1)), data, rtol=0, atol=1e-12)
    step = 1e-6 * h
    for i in range(2):
        e = np.zeros(2)
        e[i] = step
        inner = q[(q[:, i] > [x0, y0][i] + step) & (q[:, i] < [x0 + 22 * h, y0 + 14 * h][i] - step)]
        fd = (g.psi(inner + e) - g.psi(inner - e)) / (2 * step)
        np.testing.assert_allclose(g.grad(inner)[:, i], fd, rtol=0, atol=1e-7)
    # psi_point (the sensor's interpreted call) is psi (compiled or not) bit for bit
    assert [g.psi_point(p) for p in q[:50]] == g.psi(q[:50]).tolist()


def test_interpolation_converges_at_the_splines_order(tmp_path):
    """Sampled at h = 0.2, 0.1, 0.05, 0.025 m, the max error on [-2, 2]^2 against the
    analytic field falls like h^4 for psi and h^3 for grad psi (cubic spline): the
    least-squares slopes of log error over log h lie within 0.3 of 4 and 3."""
    q = RNG.uniform(-2, 2, (4000, 2))
    hs = [0.2, 0.1, 0.05, 0.025]
    ev, eg = [], []
    for h in hs:
        g, _ = sampled(tmp_path, SMOOTH, 4.0, h)
        ev.append(np.max(np.abs(g.psi(q) - SMOOTH.psi(q))))
        eg.append(np.max(np.abs(g.grad(q) - SMOOTH.grad(q))))
    sv = np.polyfit(np.log(hs), np.log(ev), 1)[0]
    sg = np.polyfit(np.log(hs), np.log(eg), 1)[0]
    assert abs(sv - 4) < 0.3 and abs(sg - 3) < 0.3, (sv, sg, ev, eg)


def test_outside_the_grid(tmp_path):
    """outside: error -> NaN (psi and grad), clamp -> the nearest grid point's value with
    no gradient across the edge, value -> outside_value and no gradient."""
    data = np.arange(30.0).reshape(5, 6) ** 1.5
    np.save(tmp_path / 'd.npy', data)
    kw = dict(file=str(tmp_path / 'd.npy'), resolution=0.5)
    err, clamp, val = (fields.GridField(**kw, outside=o, outside_value=-2.0) for o in ('error', 'clamp', 'value'))
    out = np.array([[3.5, 1.0], [-0.2, 1.0], [1.0, 2.01]])
    assert np.isnan(err.psi(out)).all() and np.isnan(err.grad(out)).all()
    edge = np.array([[2.5, 1.0], [0.0, 1.0], [1.0, 2.0]])
    np.testing.assert_array_equal(clamp.psi(out), clamp.psi(edge))
    g = clamp.grad(out)
    assert g[0, 0] == g[1, 0] == g[2, 1] == 0.0 and g[0, 1] == clamp.grad(edge)[0, 1]
    np.testing.assert_array_equal(val.psi(out), -2.0)
    np.testing.assert_array_equal(val.grad(out), 0.0)
    assert err.domain() == (0.0, 2.5, 0.0, 2.0) and clamp.domain() is None


# --- file formats ------------------------------------------------------------------------

def test_every_format_gives_the_same_field(tmp_path):
    """One array as .npy, .npz (named), .csv (rows along y) and a map-server map (16-bit
    PGM, 8-bit PNG; image row 0 is the top, origin the lower-left pixel's corner): the
    same values at the same positions; the images to their rounding to grey levels, half a
    step (0.5/65535, 0.5/255) times 2.4, the bicubic spline's Lebesgue constant (1.55 per
    axis) that bounds how much the interpolant amplifies an error of the data."""
    from PIL import Image
    v = 0.2 + 0.6 * RNG.random((9, 12))                     # [j, i], row 0 at y0
    h, x0, y0 = 0.25, 1.0, -2.0
    np.save(tmp_path / 'm.npy', v)
    np.savez(tmp_path / 'm.npz', other=np.zeros((4, 4)), psi=v)
    np.savetxt(tmp_path / 'm.csv', v, delimiter=',')
    g16 = np.rint(v * 65535).astype(np.uint16)[::-1]
    Image.fromarray(g16).save(tmp_path / 'm.pgm')
    Image.fromarray(np.rint(v * 255).astype(np.uint8)[::-1]).save(tmp_path / 'm.png')
    for img in ('pgm', 'png'):
        (tmp_path / f'm_{img}.yaml').write_text(f'image: m.{img}\nresolution: {h}\n'
                                                f'origin: [{x0 - h / 2}, {y0 - h / 2}, 0.0]\nnegate: 0\n')
    q = np.c_[RNG.uniform(x0, x0 + 11 * h, 500), RNG.uniform(y0, y0 + 8 * h, 500)]
    ref = fields.GridField(file=str(tmp_path / 'm.npy'), origin=(x0, y0), resolution=h)
    for name, tol, extra in (('m.npz', 0, {'array': 'psi', 'origin': (x0, y0), 'resolution': h}),
                             ('m.csv', 1e-15, {'origin': (x0, y0), 'resolution': h}),
                             ('m_pgm.yaml', 2.4 * 0.5 / 65535, {}), ('m_png.yaml', 2.4 * 0.5 / 255, {})):
        f = fields.GridField(file=str(tmp_path / name), **extra)
        assert f.data.extent == pytest.approx(ref.data.extent, abs=1e-12), name
        np.testing.assert_allclose(f.psi(q), ref.psi(q), rtol=0, atol=tol, err_msg=name)


def _scenario(tmp_path, field: str):
    """A source-seeking scenario in tmp_path whose sensor has the field lines ``field``."""
    body = (CONFIG / 'grid_fig4.yaml').read_text().split('sensor:')[0]
    rest = (CONFIG / 'grid_fig4.yaml').read_text().split('highpass:')[1]
    path = tmp_path / 'scenario.yaml'
    path.write_text(body + 'sensor:\n  ros__parameters:\n    field:\n      type: grid\n'
                    + ''.join(f'      {line}\n' for line in field.strip().splitlines()) + 'highpass:' + rest)
    return path


def _bad_files(d):
    """(name, field lines, expected message fragment) for every bad-data case."""
    np.save(d / 'line.npy', np.zeros(10))
    np.save(d / 'small.npy', np.zeros((3, 8)))
    a = np.ones((6, 6))
    a[2, 4] = np.nan
    np.save(d / 'nan.npy', a)
    a[2, 4] = np.inf
    np.savez(d / 'inf.npz', psi=a)
    np.savez(d / 'two.npz', a=np.ones((5, 5)), b=np.ones((5, 5)))
    (d / 'garbage.npy').write_bytes(b'not an array')
    (d / 'ragged.csv').write_text('1,2,3,4\n1,2,3\n')
    (d / 'words.csv').write_text('1,2,x,4\n')
    (d / 'noimage.yaml').write_text('image: gone.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\n')
    (d / 'zero.yaml').write_text('image: gone.pgm\nresolution: 0.0\norigin: [0.0, 0.0, 0.0]\n')
    return [
        ('missing', 'file: maps/none.npy', 'maps/none.npy: no such file'),
        ('garbage', 'file: maps/garbage.npy', 'maps/garbage.npy: cannot read it as npy'),
        ('1-D', 'file: maps/line.npy', 'maps/line.npy: the array is not a 2-D array of numbers (got 1-D'),
        ('3x8', 'file: maps/small.npy', 'maps/small.npy: the array has 3 x 8 cells (rows x columns); the '
                                        'bicubic spline needs at least 4 x 4'),
        ('NaN', 'file: maps/nan.npy', 'maps/nan.npy: the array has 1 NaN or infinite cell(s), the first at row 2, '
                                      'column 4 (nan)'),
        ('inf', 'file: maps/inf.npz\narray: psi', 'maps/inf.npz: the array has 1 NaN or infinite cell(s)'),
        ('npz name', 'file: maps/two.npz', "maps/two.npz: holds the arrays ['a', 'b']; set field.array"),
        ('npz wrong name', 'file: maps/two.npz\narray: c', "maps/two.npz: has no array 'c' (field.array)"),
        ('ragged csv', 'file: maps/ragged.csv', 'maps/ragged.csv: rows of different lengths ([3, 4])'),
        ('words csv', 'file: maps/words.csv', "maps/words.csv: line 1: expected numbers separated by commas"),
        ('resolution 0', 'file: maps/nan.npy\nresolution: 0.0', 'sensor.field.resolution = 0.0: expected a '
                                                                'floating-point number > 0 [m]'),
        ('yaml resolution 0', 'file: maps/zero.yaml', 'maps/zero.yaml: resolution = 0.0: expected a number of '
                                                      'metres > 0'),
        ('yaml image missing', 'file: maps/noimage.yaml', "maps/noimage.yaml: image 'gone.pgm': no such file"),
        ('yaml with origin', 'file: maps/noimage.yaml\norigin: [1.0, 0.0]', 'field.origin = (1.0, 0.0) does not '
                                                                            'apply to a map-server YAML'),
        ('suffix', 'file: maps/x.tif', "maps/x.tif: unknown suffix '.tif'"),
        ('outside', 'file: maps/nan.npy\noutside: wrap', "sensor.field.outside = 'wrap': expected one of 'error', "
                                                         "'clamp', 'value'"),
    ]


def test_bad_data_is_one_line_naming_the_file(tmp_path):
    """Every bad file fails the scenario load (before anything runs) with one line that
    names the scenario, the data file (resolved against the scenario's directory) and
    what is wrong."""
    (tmp_path / 'maps').mkdir()
    for name, lines, fragment in _bad_files(tmp_path / 'maps'):
        path = _scenario(tmp_path, lines)
        with pytest.raises(ParameterError) as info:
            scenario.load(path)
        msg = str(info.value)
        assert '\n' not in msg and msg.startswith(f'{path}: '), (name, msg)
        assert fragment in msg, (name, msg)
        if 'maps/' in fragment and 'field.' not in fragment.split(':')[0]:
            assert str(tmp_path / fragment.split(':')[0]) in msg, (name, msg)


# --- outside the grid: the run stops naming the position and the extent --------------------

def _small_map(tmp_path):
    """eq. (36) on [-3, 3]^2 only: the Fig. 4 start (-9, 7) is outside, a start at (2, 2)
    leaves it on the dither's first transient."""
    g, _ = sampled(tmp_path / 'maps', fields.PaperField2D(), 3.0, 0.05, 'eq36_small.npy')
    return _scenario(tmp_path, 'file: maps/eq36_small.npy\norigin: [-3.0, -3.0]\nresolution: 0.05'), g


def test_leaving_the_grid_stops_esdi_simulate_and_the_batch(tmp_path, capsys):
    (tmp_path / 'maps').mkdir()
    path, _ = _small_map(tmp_path)
    extent = 'is outside the grid, x in [-3, 3] m, y in [-3, 3] m (field.outside = error'
    sc = scenario.load(path)
    with pytest.raises(FieldDomainError, match=r'the position q = \(-9, 7\) m ' + extent.replace('(', r'\(')
                       .replace('[', r'\[') + r'.* at t = 0 s'):
        simulate.run_digital(sc, 1.0)
    code = cli.main(['simulate', str(path), '--set', 'plant.initial_position=[2.0, 2.0]', '--set', 'plant.duration=5.0'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and extent in err[0] and 'eq36_small.npy' in err[0], err
    # on the dither's orbit from the start (v(0) = u'(0)/epsilon): (0, 0) stays inside, the
    # orbit of radius 1 around (2.5, 0) does not
    on_orbit = 'plant.initial_velocity=[0.0, 10.0]'
    starts = np.array([[0.0, 0.0], [2.5, 0.0]])
    with pytest.raises(FieldDomainError, match=r'batch trajectory 1: q\(0\) = \(2.5, 0\) m') as info:
        simulate.run_batch(scenario.load(path, [on_orbit]), starts, duration=5.0, threads=1)
    # the position named is the first sample where psi was NaN, found again step by step
    k = float(str(info.value).split(' at t = ')[1].split(' s')[0])
    one = scenario.load(path, ['plant.initial_position=[2.5, 0.0]', 'sensor.field.outside=value', on_orbit])
    tr = simulate.run_digital(one, 5.0)
    first = int(np.argmax(np.abs(tr.q).max(axis=1) > 3 + 1e-9 * 0.05))
    assert k == pytest.approx(tr.t[first], abs=1e-9)
    # clamp / value continue the field: the same run completes
    assert np.isfinite(simulate.run_digital(scenario.load(path, ['plant.initial_position=[2.5, 0.0]', on_orbit,
                                                                 'sensor.field.outside=clamp']), 5.0).q).all()


@pytest.mark.ros
def test_sensor_node_stops_naming_the_position(tmp_path):
    """The sensor node resolves field.file against the params file's directory (started from
    another directory) and, for a position outside the grid, publishes nothing and exits
    with one line naming it; here the first position arrives from a one-shot publisher."""
    (tmp_path / 'maps').mkdir()
    path, _ = _small_map(tmp_path)
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    sensor = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.sensor', '--ros-args', '--params-file',
                               str(path)], cwd=elsewhere, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pub = subprocess.run([sys.executable, '-c', PUBLISH_ONE], timeout=60, capture_output=True, text=True)
    try:
        out, err = sensor.communicate(timeout=60)
    finally:
        if sensor.poll() is None:
            sensor.kill()
    assert pub.returncode == 0, pub.stderr
    lines = [ln for ln in err.splitlines() if 'error' in ln]
    assert sensor.returncode == 1 and len(lines) == 1, err
    assert lines[0].startswith(f'sensor: error: {tmp_path}/maps/eq36_small.npy: the position q = (-9, 7) m is '
                               'outside the grid, x in [-3, 3] m, y in [-3, 3] m'), lines


#: a process that publishes one position (-9, 7) on /position once the sensor subscribes
PUBLISH_ONE = '''
import time, rclpy
from geometry_msgs.msg import PointStamped
from esdi_ros.nodes.messages import data_qos
rclpy.init()
n = rclpy.create_node('one_position')
p = n.create_publisher(PointStamped, 'position', data_qos())
deadline = time.monotonic() + 50
while p.get_subscription_count() == 0 and time.monotonic() < deadline:
    rclpy.spin_once(n, timeout_sec=0.05)
m = PointStamped()
m.point.x, m.point.y = -9.0, 7.0
p.publish(m)
p.wait_for_all_acked()
time.sleep(0.5)
rclpy.shutdown()
'''


# --- the shipped examples --------------------------------------------------------------------

def test_make_maps_writes_the_shipped_data(tmp_path):
    """config/maps/make_maps.py reproduces the committed files bit for bit (the data are
    the script's), and the map is eq. (36) to float32 rounding."""
    sys.path.insert(0, str(CONFIG / 'maps'))
    try:
        import make_maps
    finally:
        sys.path.pop(0)
    make_maps.write_eq36(tmp_path)
    make_maps.write_two_sources(tmp_path)
    with np.load(tmp_path / 'fig4_eq36.npz') as new, np.load(CONFIG / 'maps' / 'fig4_eq36.npz') as old:
        assert np.array_equal(new['psi'], old['psi']) and new['psi'].shape == (601, 601)
    for name in ('two_sources.pgm', 'two_sources.yaml'):
        assert (tmp_path / name).read_bytes() == (CONFIG / 'maps' / name).read_bytes(), name


@pytest.mark.parametrize('radius,outcome', [(1.0, 'converges'), (0.5, 'trapped')])
def test_grid_fig4_has_the_formulas_outcomes(radius, outcome):
    """The sampled eq. (36) (float32, 0.05 m) gives Fig. 4's outcomes with orbit centres
    within 1e-3 m of the analytic field's (measured: 8e-10 m at a = 1, 1.0e-7 m at a = 1/2:
    the centre moves by the spline's gradient error, <= 8e-5 on [-12, 12]^2, over the
    curvature ~ 10 of psi_bar; 1e-3 m is the issue's bound)."""
    sets = [f'controller.manifold.radius={radius}']
    grid = simulate.run_digital(scenario.load(CONFIG / 'grid_fig4.yaml', sets)).orbit()
    exact = simulate.run_digital(scenario.load(CONFIG / 'fig4_disk_a1.yaml', sets)).orbit()
    assert np.linalg.norm(grid.centre - exact.centre) < 1e-3
    if outcome == 'converges':
        assert grid.distance < 0.01
    else:
        assert np.linalg.norm(grid.centre - [-1.93, 1.93]) < 5e-3


@pytest.mark.parametrize('radius,maxima', [(1.0, 1), (0.5, 25)])
def test_grid_fig4_landscape_counts(capsys, radius, maxima):
    """esdi landscape on the map finds the formula's 25 (a = 1/2) / 1 (a = 1) local maxima of
    psi_bar_M on [-12, 12]^2 (test_landscape_cli.py: the same counts from eq. 36 itself),
    by quadrature (no FFT for a map).  61 points per axis: the counts of 121 (measured)."""
    code = cli.main(['landscape', str(CONFIG / 'grid_fig4.yaml'), '--set', f'controller.manifold.radius={radius}',
                     '--grid', '61', '--json'])
    import json
    r = json.loads(capsys.readouterr().out)
    assert code == 0 and r['method'] == 'quadrature' and r['region'] == [-12.0, 12.0, -12.0, 12.0]
    assert r['counts']['maximum'] == maxima and r['holds'] is (maxima == 1)


def test_fft_is_refused_for_a_map():
    sc = scenario.load(CONFIG / 'grid_fig4.yaml')
    with pytest.raises(Exception, match='a grid field has no data there'):
        landscape.psi_bar_grid(sc.field(), sc.traced_manifold(), landscape.Region(-2, 2, -2, 2), 9, method='fft')
    with pytest.raises(Exception, match=r'outside the grid x in \[-15, 15\] m'):
        landscape.psi_bar_grid(sc.field(), sc.traced_manifold(), landscape.Region(-14.5, 0, -2, 2), 9)


@pytest.mark.parametrize('radius,end', [(0.5, (-2.966, -2.966)), (1.0, (1.086, 3.414)), (1.5, (3.983, 2.988))])
def test_two_sources_which_radius_finds_the_strong_source(radius, end):
    """config/grid_two_sources.yaml from (0, 2) (README): a = 0.5 ends at the weak source,
    a = 1 on the ridge's end, a = 1.5 at the strong source (centres within 0.02 m of the
    measured ones; the sources are 9.2 m apart, the ridge's end 3 m from the strong one)."""
    sc = scenario.load(CONFIG / 'grid_two_sources.yaml',
                       [f'controller.manifold.radius={radius}', f'plant.initial_velocity=[0.0, {radius / 0.1}]'])
    assert np.linalg.norm(simulate.run_digital(sc).orbit().centre - end) < 0.02


def test_bag_check_and_plot_of_a_run_on_a_map(tmp_path, capsys):
    """esdi simulate --bag, esdi check --resimulate (the re-simulation of the stored scenario,
    whose field.file is absolute, equals the bag: 0 m) and esdi plot (psi_bar_M by quadrature)
    take a grid field like any other."""
    bag, png = tmp_path / 'run', tmp_path / 'run.png'
    assert cli.main(['simulate', str(CONFIG / 'grid_fig4.yaml'), '--set', 'plant.duration=2.0', '--bag', str(bag)]) == 0
    assert cli.main(['check', str(bag), '--resimulate', '--expect', 'any', '--json']) == 0
    import json
    out = capsys.readouterr().out
    report = json.loads(out[out.index('{\n'):])
    assert report['passed'] and report['resimulation']['max_deviation_m'] == 0.0
    assert cli.main(['plot', str(bag), '--out', str(png), '--grid', '16']) == 0
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_two_sources_landscape(capsys):
    """esdi landscape at a = 1.5 (README): psi_bar_M keeps three maxima -- the strong source,
    the weak one and the ridge, in this order of psi_bar -- so Assumption 4 fails and the
    start decides; no degenerate points (the background keeps the map off flat grey levels)."""
    import json
    code = cli.main(['landscape', str(CONFIG / 'grid_two_sources.yaml'), '--region', '-8', '8', '-8', '8',
                     '--grid', '41', '--json'])
    r = json.loads(capsys.readouterr().out)
    assert code == 0 and r['holds'] is False
    assert r['counts'] == {'maximum': 3, 'minimum': 1, 'saddle': 3, 'degenerate': 0}
    q = np.array([m['q'] for m in r['local_maxima']])
    np.testing.assert_allclose(q, [[3.983, 2.988], [-2.96, -2.96], [-2.015, 3.128]], atol=2e-3)


@pytest.mark.ros
def test_lockstep_graph_on_a_map_equals_esdi_simulate(tmp_path):
    """The graph (the sensor's interpreted spline) records bit for bit what esdi simulate
    (the compiled spline) computes, 2 s of config/grid_fig4.yaml."""
    from test_graph import assert_complete, assert_equals_simulate, run_probed
    sc = scenario.load(CONFIG / 'grid_fig4.yaml', ['plant.duration=2.0'])
    res, d = run_probed(sc, tmp_path)
    assert_complete(d, sc)
    assert_equals_simulate(res, d, sc)
