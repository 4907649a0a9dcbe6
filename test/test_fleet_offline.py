"""Fleets offline (issue 9): the fleet files and the loader's one-line errors; ``esdi simulate
FLEETFILE --bag`` writes ONE bag (every robot's topics under its namespace, one /clock, the
fleet document stored), each robot's trajectory in it is its own single-robot run bit for
bit; the bag read by rosbags; ``esdi check`` gives a verdict per robot (text and --json) and
``esdi plot`` draws every robot on one map.  No ROS process.

Horizon 40 s (the paper runs 200 s), as test_check.py: it decides the outcome -- a05 (disk
1/2) sits on psi_bar_(1/2)'s local maximum near (-1.93, 1.93) from t = 19 s on (centre
(-1.9296, 1.9289), 0.0005 m from it; at 200 s (-1.9296, 1.9296)); a1 (disk 1) is within
0.5 m of its final centre from t = 30.6 s, the centre 0.0135 m from the source, the orbit
radius 0.996 m (at 200 s: 0.0003 m, 0.995 m)."""
import json
import pathlib

import numpy as np
import pytest
import yaml

from esdi_ros import cli, figures
from esdi_ros.core import bag, checks, fleet, recording, scenario, simulate
from esdi_ros.core.errors import ScenarioError

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
FIG4 = CONFIG / 'fleet_fig4.yaml'
HORIZON = ['--set', '/**/plant.duration=40']
N = 8000                                  # 40 s at 200 Hz
ROBOTS = ('a05', 'a1')
#: Trajectory array -> the topic that carries it
KEYS = {'q': 'position', 'v': 'velocity', 'y': 'signal', 'eta': 'eta', 'y_hp': 'signal_hp', 'f': 'force'}


def _esdi(capsys, *args):
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope='module')
def fleet_bag(tmp_path_factory):
    """``esdi simulate config/fleet_fig4.yaml --bag`` (40 s) and its --json report."""
    import contextlib
    import io
    path = tmp_path_factory.mktemp('fleet') / 'fig4'
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert cli.main(['simulate', str(FIG4), *HORIZON, '--bag', str(path), '--json']) == 0
    return path, json.loads(out.getvalue())


@pytest.fixture(scope='module')
def short_bag(tmp_path_factory):
    """The same fleet, 1 s: for what needs a fleet bag but no decided outcome."""
    path = tmp_path_factory.mktemp('short') / 'fig4'
    fl = fleet.load(FIG4, ['/**/plant.duration=1'])
    recording.write_fleet(path, {f'/{ns}': tr for ns, tr in simulate.run_fleet(fl).items()}, fl)
    return path


# --- the fleet files and the loader -------------------------------------------------------------

def test_fleet_files_load():
    f = fleet.load(FIG4)
    assert f.fleet and f.namespaces == ROBOTS and f.graph == 'source_seeking'
    assert {ns: sc.node('controller')['manifold.radius'] for ns, sc in f.robots.items()} == {'a05': 0.5, 'a1': 1.0}
    # each robot is exactly Fig. 4's single scenario
    for ns, name in (('a05', 'fig4_disk_a05.yaml'), ('a1', 'fig4_disk_a1.yaml')):
        assert f.robots[ns].values == scenario.load(CONFIG / name).values
    g = fleet.load(CONFIG / 'fleet_grid.yaml')
    assert len(g) == 16 and g.namespaces[0] == 'r00' and g.namespaces[-1] == 'r33'
    starts = {tuple(sc.node('plant')['initial_position']) for sc in g.robots.values()}
    xs = (-7.5, -2.5, 2.5, 7.5)
    assert starts == {(x, y) for x in xs for y in xs}
    assert g.robots['r12'].node('plant')['initial_position'] == (-2.5, 2.5)
    assert {sc.node('controller')['manifold.radius'] for sc in g.robots.values()} == {1.0}
    # a single-robot file is a fleet of one at the root
    one = fleet.load(CONFIG / 'fig4_disk_a1.yaml')
    assert not one.fleet and one.namespaces == ('',)


def _base() -> dict:
    with open(FIG4, encoding='utf-8') as fh:
        return yaml.safe_load(fh)


def _robots(doc, robots):
    doc['esdi']['ros__parameters']['robots'] = robots
    return doc


def _without(doc, *names):
    for n in names:
        del doc[n]
    return doc


def _with(doc, **sections):
    for name, params in sections.items():
        doc[name.replace('__', '/')] = {'ros__parameters': params}
    return doc


BAD = {
    'robot without sections': (lambda d: _robots(d, ['a05', 'a1', 'b']),
                               "robot 'b' is listed in esdi.robots but no section /b/<node> names it"),
    'section of a robot not listed': (lambda d: _robots(d, ['a05']),
                                      "section '/a1/controller': robot 'a1' is not listed in esdi.robots (a05)"),
    'two robots one namespace': (lambda d: _robots(d, ['a05', 'a1', 'a1']),
                                 "two robots with the namespace 'a1'"),
    'invalid namespace': (lambda d: _robots(d, ['a05', 'a1', '7up']), "'7up': not a valid ROS namespace"),
    'double underscore': (lambda d: _robots(d, ['a05', 'a__1']), "'a__1': not a valid ROS namespace"),
    'plain section': (lambda d: _with(d, plant={'mass': 2.0}),
                      "section 'plant': in a fleet file every node is in a robot's namespace"),
    'different fields': (lambda d: _with(d, __a1__sensor={'field': {'type': 'paper_eq36', 'ripple': 2.0}}),
                         "robots 'a05' and 'a1' differ in sensor.field.ripple (1.0 and 2.0): a fleet shares one field"),
    'different sample rates': (lambda d: _with(d, __a1__plant={'sample_rate': 100.0},
                                               __a1__highpass={'sample_rate': 100.0},
                                               __a1__controller={'sample_rate': 100.0}),
                               "robots 'a05' and 'a1' differ in highpass.sample_rate (200.0 and 100.0): a fleet runs "
                               'on one simulated time'),
    "one robot's nodes at different sample rates": (lambda d: _with(d, __a1__plant={'sample_rate': 100.0}),
                                                    "robot 'a1': sample_rate differs between nodes"),
    'empty robot list': (lambda d: _robots(d, []), 'esdi.robots = []: expected a non-empty list'),
}


@pytest.mark.parametrize('case', list(BAD))
def test_bad_fleet_files_are_one_line_errors(case, tmp_path, capsys):
    edit, message = BAD[case]
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(edit(_base()), sort_keys=False))
    with pytest.raises(ScenarioError) as err:
        fleet.load(path)
    assert message in str(err.value) and '\n' not in str(err.value)
    assert str(err.value).startswith(f'{path}: ')
    # the command line: exit 2, the message on one line, no trace
    code, out, err_text = _esdi(capsys, 'simulate', path)
    assert code == 2 and out == '' and err_text == f'esdi simulate: error: {err.value}\n'


def test_fleet_command_line_errors(tmp_path, capsys):
    code, _, err = _esdi(capsys, 'simulate', FIG4, '--namespace', 'x')
    assert code == 2 and 'is a fleet file' in err and err.count('\n') == 1
    code, _, err = _esdi(capsys, 'simulate', FIG4, '--grid', 0, 1, 0, 1, 2)
    assert code == 2 and f'{FIG4} is a fleet of 2 robots (a05, a1)' in err
    code, _, err = _esdi(capsys, 'simulate', CONFIG / 'fig4_disk_a1.yaml', '--namespace', '9lives', '--bag',
                         tmp_path / 'b')
    assert code == 2 and 'not a valid ROS namespace' in err and not (tmp_path / 'b').exists()
    code, _, err = _esdi(capsys, 'simulate', FIG4, '--averaged', '--bag', tmp_path / 'c')
    assert code == 2 and '--bag records the digital model' in err and not (tmp_path / 'c').exists()


# --- esdi simulate FLEETFILE --bag ----------------------------------------------------------------

def test_simulate_fleet_outcome(fleet_bag):
    path, reports = fleet_bag
    assert list(reports) == list(ROBOTS)
    a05, a1 = reports['a05'], reports['a1']
    for ns, r in reports.items():
        assert r['namespace'] == ns and r['bag'] == str(path) and r['steps'] == N and r['duration_s'] == 40.0
    # a05 trapped at psi_bar_(1/2)'s local maximum near (-1.93, 1.93), orbiting on its disk of radius 1/2
    assert np.allclose(a05['centre'], [-1.93, 1.93], atol=0.01)
    assert a05['distance_to_source'] == pytest.approx(2.73, abs=0.01)
    assert a05['radius'] == pytest.approx(0.5, abs=0.01)
    assert np.linalg.norm(np.subtract(a05['final_position'], a05['centre'])) < 0.6
    # a1 orbits the source at the origin on its disk of radius 1
    assert a1['distance_to_source'] < 0.02
    assert a1['radius'] == pytest.approx(1.0, abs=0.01)
    assert 0.8 < np.linalg.norm(a1['final_position']) < 1.2


def test_simulate_fleet_text(capsys):
    code, out, _ = _esdi(capsys, 'simulate', FIG4, '--set', '/**/plant.duration=5')
    lines = out.splitlines()
    assert code == 0 and lines[0].startswith(f'{FIG4}: fleet of 2 robots (a05, a1), digital model, 1000 steps each, '
                                             '5 s')
    assert all(line.split(': ', 1)[0] in ROBOTS for line in lines[1:])
    assert sum(line.startswith('a05: orbit centre') for line in lines) == 1
    assert sum(line.startswith('a1: distance to the global maximum') for line in lines) == 1


def test_fleet_bag_holds_every_robot_under_its_namespace(fleet_bag):
    path, _ = fleet_bag
    r = bag.BagReader(path)
    want = {'/clock'} | {f'/{ns}/{rel}' for ns in ROBOTS for rel in recording.graph_topics() if rel != '/clock'}
    assert set(r.topics) == want
    assert {name: t.message_count for name, t in r.topics.items()} == {n: N + (n == '/clock') for n in want}
    assert r.complete and not r.notes
    # the stored scenario is the fleet document: it loads to the same fleet
    stored = recording.stored_fleet(r)
    assert stored.fleet and stored.namespaces == ROBOTS
    assert stored.to_document() == fleet.load(FIG4, ['/**/plant.duration=40']).to_document()
    assert yaml.safe_load(recording.stored_scenario(r))['esdi']['ros__parameters']['robots'] == list(ROBOTS)
    assert '/a05/plant' in yaml.safe_load((path / recording.SCENARIO_ATTACHMENT).read_text())


def test_each_robot_equals_its_own_offline_run(fleet_bag, short_bag):
    path, _ = fleet_bag
    runs = recording.read_fleet(path)
    assert list(runs) == list(ROBOTS)
    fl = fleet.load(FIG4, ['/**/plant.duration=40'])
    for ns, run in runs.items():
        assert run.namespace == f'/{ns}' and run.scenario.values == fl.robots[ns].values
        tr = simulate.run_digital(fl.robots[ns])
        assert len(tr.t) == N
        for key, rel in KEYS.items():
            rec = np.asarray(run[rel].values, dtype=float)
            rec = rec[:, :2] if rec.ndim == 2 else rec
            assert np.max(np.abs(rec - tr.data[key])) <= 1e-9, (ns, rel)
            assert np.array_equal(rec, tr.data[key]), (ns, rel)              # in fact bit for bit
        assert np.array_equal(run['position'].log_time, [recording.step_stamp_ns(k, 0.005) for k in range(N)])
        assert np.array_equal(run['/clock'].log_time, [recording.step_stamp_ns(k, 0.005) for k in range(N + 1)])
    # read_run: one robot of the fleet bag (with its own scenario); without a namespace it names the robots
    one = recording.read_run(path, 'a05')
    assert one.scenario.node('controller')['manifold.radius'] == 0.5
    assert np.array_equal(one['position'].values, runs['a05']['position'].values)
    assert recording.read_run(short_bag, '/a1').scenario.node('controller')['manifold.radius'] == 1.0
    with pytest.raises(bag.BagError, match=r'a fleet bag of 2 robots \(a05, a1\): choose one with --namespace'):
        recording.read_run(short_bag)
    with pytest.raises(bag.BagError, match=r"no robot 'b7' in the bag's fleet \(a05, a1\)"):
        recording.read_run(short_bag, 'b7')


def test_fleet_bag_read_by_rosbags(fleet_bag):
    from rosbags.highlevel import AnyReader
    path, _ = fleet_bag
    runs = recording.read_fleet(path)
    with AnyReader([path]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        assert counts == {'/clock': N + 1, **{f'/{ns}/{rel}': N for ns in ROBOTS for rel in KEYS.values()}}
        assert {c.msgtype for c in r.connections if c.topic.endswith('/position')} == {'geometry_msgs/msg/PointStamped'}
        for ns in ROBOTS:
            conns = [c for c in r.connections if c.topic in (f'/{ns}/position', f'/{ns}/signal')]
            got = {c.topic: [] for c in conns}
            for conn, t, raw in r.messages(connections=conns):
                got[conn.topic].append((t, r.deserialize(raw, conn.msgtype)))
            pos, sig = got[f'/{ns}/position'], got[f'/{ns}/signal']
            q = np.array([[m.point.x, m.point.y] for _, m in pos])
            assert np.array_equal(q, runs[ns]['position'].values[:, :2])
            assert np.array_equal([m.data for _, m in sig], runs[ns]['signal'].values)
            assert [t for t, _ in pos] == runs[ns]['position'].log_time.tolist()
            assert pos[-1][1].header.stamp.sec * 10**9 + pos[-1][1].header.stamp.nanosec == (N - 1) * 5_000_000
            assert pos[0][1].header.frame_id == recording.FRAME_ID


def test_fleet_bag_without_stored_scenario(tmp_path, monkeypatch):
    """Without a stored scenario the robots are the namespaces whose state topic the bag holds."""
    fl = fleet.load(FIG4, ['/**/plant.duration=1'])
    trajs = {f'/{ns}': tr for ns, tr in simulate.run_fleet(fl).items()}
    monkeypatch.setattr(recording, 'scenario_attachment', lambda sc: {})
    recording.write_fleet(tmp_path / 'bare', trajs, fl)
    runs = recording.read_fleet(tmp_path / 'bare')
    assert list(runs) == list(ROBOTS) and all(r.scenario is None and r.fleet is None for r in runs.values())
    assert recording.is_fleet(runs)
    assert np.array_equal(runs['a1']['position'].values[:, :2], trajs['/a1'].q)
    with pytest.raises(bag.BagError, match=r'position topics in several namespaces \(/a05, /a1\)'):
        recording.read_run(tmp_path / 'bare')


def test_single_robot_under_a_namespace(tmp_path, capsys):
    """``esdi simulate SCENARIO --namespace NS --bag``: a single robot's bag under /NS, the same
    messages as the root bag; check and read_run find it without being told the namespace."""
    a1 = CONFIG / 'fig4_disk_a1.yaml'
    assert _esdi(capsys, 'simulate', a1, '--duration', 2, '--bag', tmp_path / 'root')[0] == 0
    code, out, _ = _esdi(capsys, 'simulate', a1, '--duration', 2, '--namespace', 'robot7', '--bag', tmp_path / 'ns',
                         '--json')
    assert code == 0 and json.loads(out)['namespace'] == 'robot7'
    r = bag.BagReader(tmp_path / 'ns')
    assert set(r.topics) == {'/clock'} | {f'/robot7/{rel}' for rel in KEYS.values()}
    assert not recording.stored_fleet(r).fleet and recording.stored_fleet(r).namespaces == ('robot7',)
    run = recording.read_run(tmp_path / 'ns')
    assert run.namespace == '/robot7' and run.scenario.values == scenario.load(a1, ['plant.duration=2.0']).values
    assert checks.compare_runs(recording.read_run(tmp_path / 'root'), run, 0.0)['passed']
    assert not recording.is_fleet(recording.read_fleet(tmp_path / 'ns'))
    code, out, _ = _esdi(capsys, 'check', tmp_path / 'ns', '--resimulate', '--expect', 'any', '--json')
    rep = json.loads(out)
    assert code == 0 and rep['passed'] and rep['resimulation']['max_deviation_m'] == 0.0 and 'namespace' not in rep


# --- esdi check / esdi plot on the fleet bag --------------------------------------------------------

def test_check_fleet_verdicts(fleet_bag, capsys):
    path, _ = fleet_bag
    # --json: {namespace: verdict}; the default outcome (converged) fails for the trapped a05: exit 1
    code, out, _ = _esdi(capsys, 'check', path, '--json')
    reps = json.loads(out)
    assert code == 1 and list(reps) == list(ROBOTS)
    assert reps['a05']['namespace'] == 'a05' and not reps['a05']['passed']
    assert reps['a05']['checks'] == {'messages': True, 'outcome': False}
    assert np.allclose(reps['a05']['local_maximum_psi_bar'], [-1.929, 1.929], atol=2e-3)
    assert reps['a05']['distance_to_local_maximum'] < 0.01 and not reps['a05']['local_maximum_is_global']
    assert reps['a1']['passed'] and reps['a1']['converged'] and reps['a1']['distance_to_source'] < 0.02
    assert reps['a1']['messages']['position']['topic'] == '/a1/position'
    assert reps['a1']['messages']['position']['count'] == N and reps['a1']['messages']['/clock']['count'] == N + 1
    # text, each robot with its own expected outcome, re-simulated: every line names its robot; exit 0
    code, out, _ = _esdi(capsys, 'check', path, '--expect', 'a05=trapped', '--resimulate')
    lines = out.splitlines()
    assert code == 0 and lines[-1] == 'FLEET PASSED: all 2 robots (a05, a1)'
    assert all(line.split(': ', 1)[0] in ROBOTS for line in lines[:-1])
    assert 'a05: PASSED: messages, outcome, resimulation' in lines
    assert 'a1: PASSED: messages, outcome, resimulation' in lines
    assert any(line.startswith('a1:   re-simulation of ') and 'max |q_bag - q_sim| = 0 m' in line for line in lines)
    # one robot alone (--namespace): today's single report
    code, out, _ = _esdi(capsys, 'check', path, '--namespace', 'a05', '--expect', 'trapped', '--json')
    rep = json.loads(out)
    assert code == 0 and rep['passed'] and 'namespace' not in rep and rep['messages']['eta']['topic'] == '/a05/eta'


def test_check_fleet_text_failure_and_bad_input(short_bag, capsys):
    path = short_bag
    runs = recording.read_fleet(path)
    reps = checks.check_fleet(runs, expect={'a1': 'trapped'})
    assert not reps['a05']['passed'] and not reps['a1']['passed']        # 1 s: neither arrived anywhere
    text = checks.fleet_summary(reps)
    assert text.splitlines()[-1] == 'FLEET FAILED: 2 of 2 robots failed (a05, a1)'
    assert 'a05: FAILED: outcome (expected converged)' in text and 'a1: FAILED: outcome (expected trapped)' in text
    # a robot whose run cannot be checked fails with its error; the others are still checked
    runs['a05'].series.pop('position')
    reps = checks.check_fleet(runs, expect='any')
    assert reps['a05'] == {'namespace': 'a05', 'bag': str(path), 'error': f'{path}: no position messages',
                           'checks': {}, 'passed': False}
    assert reps['a1']['passed'] and not checks.fleet_passed(reps)
    assert checks.fleet_summary(reps).splitlines()[0] == f'a05: error: {path}: no position messages'
    # bad input: one line, exit 2
    for args, message in ((['--expect', 'b9=trapped'], "no robot 'b9' in the bag (robots: a05, a1)"),
                          (['--expect', 'sometimes'], 'OUTCOME one of converged, trapped, any'),
                          (['--scenario', CONFIG / 'fig4_disk_a1.yaml'], "one robot's scenario, but the bag holds "
                                                                          'the robots a05, a1'),
                          (['--namespace', 'b9'], "no robot 'b9' in the bag's fleet (a05, a1)")):
        code, out, err = _esdi(capsys, 'check', path, *args)
        assert code == 2 and out == '' and message in err and err.count('\n') == 1, (args, err)


def test_plot_fleet(fleet_bag, tmp_path, capsys, monkeypatch):
    path, _ = fleet_bag
    drawn = []
    original = figures.fleet_figure

    def spy(*a, **kw):
        drawn.append(original(*a, **kw))
        return drawn[-1]
    monkeypatch.setattr(figures, 'fleet_figure', spy)
    png = tmp_path / 'fleet.png'
    code, out, _ = _esdi(capsys, 'plot', path, '--png', png, '--grid', 40, '--dpi', 40)
    assert code == 0 and out == f'wrote {png}\n' and png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    (fig, ax, lines), = drawn
    assert len(fig.axes) == 2                                   # ONE map (and its colour bar)
    assert list(lines) == list(ROBOTS)
    robot_lines = [ln for ln in ax.get_lines() if ln.get_label() in ROBOTS]
    assert [ln.get_label() for ln in robot_lines] == list(ROBOTS)         # one line per robot
    assert len({ln.get_color() for ln in robot_lines}) == 2                # one colour per robot
    assert len(lines['a1'].get_xdata()) == N
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:2] == list(ROBOTS)
    # Fig. 4's robots trace different regions (disks 1/2 and 1): the map is psi, and the title says so
    title = ax.get_title()
    assert 'map: $\\psi$' in title and 'different regions M (a05: disk 0.5 m, a1: disk 1 m)' in title


def test_plot_fleet_of_one_region_draws_psi_bar(tmp_path):
    """Robots that trace the same region: the map is that psi_bar_M."""
    fl = fleet.load(FIG4, ['/**/plant.duration=1', '/a05/controller.manifold.radius=1.0',
                           '/a05/plant.initial_position=[2.5, -2.5]'])
    recording.write_fleet(tmp_path / 'same', {f'/{ns}': tr for ns, tr in simulate.run_fleet(fl).items()}, fl)
    runs = recording.read_fleet(tmp_path / 'same')
    fig, ax, lines = figures.fleet_figure(runs, grid=16)
    assert list(lines) == list(ROBOTS) and lines['a05'].get_xydata()[0].tolist() == [2.5, -2.5]
    assert 'map: $\\bar\\psi_M$' in ax.get_title() and 'disk of extent 1 m, the same for every robot' in ax.get_title()
    assert [t.get_text() for t in ax.get_legend().get_texts()][:2] == list(ROBOTS)
