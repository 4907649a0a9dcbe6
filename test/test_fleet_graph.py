"""Namespaced graphs and fleets through ROS 2 (issue 9): ``esdi run --namespace NS``, fleet
files (config/fleet_fig4.yaml) with one simulated time (esdi_ros.nodes.fleet_clock), a node
killed mid-run, and bad input before anything starts.

Every robot's nodes call the kernels of the offline loop in its order, and the robots do not
interact, so each robot's recorded topics equal its own single-robot ``esdi simulate`` bit
for bit (np.array_equal; the issue asks for 1e-9)."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from esdi_ros import launch
from esdi_ros.core import fleet, recording, scenario, simulate
from esdi_ros.core.errors import ScenarioError

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[1] / 'config'
ESDI = [sys.executable, '-m', 'esdi_ros.cli']
FIG4 = CONFIG / 'fig4_disk_a1.yaml'
FLEET = CONFIG / 'fleet_fig4.yaml'
#: the trap of Fig. 4 (centre), a = 1/2 (test_graph.py: decided from 30 s on)
TRAP_A05 = np.array([-1.9296, 1.9296])
KEYS = (('position', 'q'), ('velocity', 'v'), ('force', 'f'), ('signal', 'y'), ('eta', 'eta'), ('signal_hp', 'y_hp'))


def esdi(*args, timeout=300, **kw):
    return subprocess.run([*ESDI, *map(str, args)], capture_output=True, text=True, timeout=timeout, **kw)


def values(run) -> dict:
    """{trajectory key: array} of a recorded run (position/velocity/force: x, y)."""
    out = {}
    for topic, key in KEYS:
        v = np.asarray(run[topic].values)
        out[key] = v[:, :2] if v.ndim == 2 else v
    return out


def assert_equals_offline(run, sc):
    ref = simulate.run_digital(sc)
    got = values(run)
    for _, key in KEYS:
        assert np.array_equal(got[key], ref.data[key]), key


def last_period(q, sc):
    n = int(round(sc.dither_period() / sc.h))
    w = q[-n:]
    c = w.mean(axis=0)
    return c, float(np.sqrt(np.mean(np.sum((w - c) ** 2, axis=1))))


# --- --namespace ---------------------------------------------------------------------------------

def test_a_namespaced_run_equals_the_root_run_bit_for_bit(tmp_path):
    """The same scenario under /robot7 and under the root: every recorded value identical;
    the topics are /robot7/position, ... and /clock stays global."""
    bags = {}
    for tag, extra in (('root', []), ('ns', ['--namespace', 'robot7'])):
        bags[tag] = tmp_path / tag
        r = esdi('run', FIG4, '--duration', '2', '--no-progress', '--compose', 'single', '--bag', bags[tag], *extra)
        assert r.returncode == 0, r.stderr
    root, ns = recording.read_run(bags['root']), recording.read_run(bags['ns'])
    assert ns.namespace.strip('/') == 'robot7'
    topics = set(ns.reader.topics)
    assert '/robot7/position' in topics and '/clock' in topics and '/position' not in topics
    a, b = values(root), values(ns)
    for _, key in KEYS:
        assert np.array_equal(a[key], b[key]), key
    assert_equals_offline(ns, scenario.load(FIG4, ['plant.duration=2.0']))


def test_two_namespaced_graphs_on_one_domain_do_not_cross_talk(tmp_path):
    """Two esdi run --namespace at once on one ROS_DOMAIN_ID, different scenarios: each
    completes (a foreign force would stop a plant: its stamp or count is wrong) and each
    equals its own offline run."""
    domain = os.environ['ROS_DOMAIN_ID']
    runs = {}
    for ns, cfg in (('r1', FIG4), ('r2', CONFIG / 'fig4_disk_a05.yaml')):
        runs[ns] = subprocess.Popen([*ESDI, 'run', str(cfg), '--namespace', ns, '--duration', '4', '--no-progress',
                                     '--compose', 'single', '--domain-id', domain, '--bag', str(tmp_path / ns)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for ns, p in runs.items():
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        assert f'ROS_DOMAIN_ID={domain}' in err
    for ns, cfg in (('r1', FIG4), ('r2', CONFIG / 'fig4_disk_a05.yaml')):
        run = recording.read_run(tmp_path / ns)
        assert {t for t in run.reader.topics if t != '/clock'} <= {f'/{ns}/{t}' for t in
                                                                  ('position', 'velocity', 'signal', 'eta',
                                                                   'signal_hp', 'force')}
        assert_equals_offline(run, scenario.load(cfg, ['plant.duration=4.0']))


# --- fleets ------------------------------------------------------------------------------------------

def test_fleet_fig4_through_ros(tmp_path):
    """config/fleet_fig4.yaml over 40 s (decides both outcomes, test_graph.py): a05 trapped
    at (-1.93, 1.93), a1 circling the source; each robot equal to its own single-robot
    offline run bit for bit; one bag for the fleet, read by rosbags too."""
    bag = tmp_path / 'fleet'
    r = esdi('run', FLEET, '--duration', '40', '--no-progress', '--compose', 'single', '--bag', bag, '--json')
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out['robots']) == {'a05', 'a1'}
    fl = fleet.load(FLEET, ['/**/plant.duration=40.0'])
    for ns, sc in fl.robots.items():
        run = recording.read_run(bag, ns)
        assert_equals_offline(run, sc)
        assert out['robots'][ns]['final_position'] == [float(x) for x in simulate.run_digital(sc).final['q']]
    q05 = values(recording.read_run(bag, 'a05'))['q']
    centre, radius = last_period(q05, fl.robots['a05'])
    assert np.linalg.norm(centre - TRAP_A05) < 0.05 and abs(radius - 0.5) < 0.05
    q1 = values(recording.read_run(bag, 'a1'))['q']
    centre, radius = last_period(q1, fl.robots['a1'])
    assert np.linalg.norm(centre) < 0.05 and abs(radius - 1.0) < 0.05
    # the offline fleet bag (esdi simulate) equals it message for message, robot by robot
    r = esdi('simulate', FLEET, '--duration', '40', '--bag', tmp_path / 'offline')
    assert r.returncode == 0, r.stderr
    r = esdi('bag', 'compare', tmp_path / 'offline', bag)
    assert r.returncode == 0 and r.stdout.count('PASSED') == 2 and '(robot a05)' in r.stdout, r.stdout + r.stderr
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    n = fl.steps
    for ns in ('a05', 'a1'):
        for t in ('position', 'velocity', 'signal', 'eta', 'signal_hp', 'force'):
            assert counts[f'/{ns}/{t}'] == n, (ns, t)
    assert counts['/clock'] >= n


def test_a_killed_robot_node_stops_the_fleet_naming_robot_and_node(tmp_path):
    """SIGKILL to robot a1's sensor mid-run: esdi run stops every process and names the
    robot and the node; nothing is left running."""
    run_dir = tmp_path / 'run'
    p = subprocess.Popen([*ESDI, 'run', str(FLEET), '--duration', '200', '--no-progress', '--run-dir', str(run_dir)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        pid = None
        while time.monotonic() < deadline and pid is None:
            time.sleep(0.2)
            try:
                info = json.loads((run_dir / 'run.json').read_text())
                status = (run_dir / 'status.jsonl').read_text()
            except (OSError, ValueError):
                continue
            if '"progress"' in status:
                pid = info['pids'].get('a1/sensor')
        assert pid, 'the fleet did not start'
        os.kill(pid, signal.SIGKILL)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            launch.kill_and_clean(p)
    assert p.returncode == 1, err
    assert "esdi run: error: node 'sensor' of robot 'a1' was killed by SIGKILL" in err, err
    assert 'Traceback' not in err
    info = json.loads((run_dir / 'run.json').read_text())
    assert all(not launch.process_running(pid) for pid in info['pids'].values())


@pytest.mark.parametrize('doc, message', [
    ({'esdi': {'ros__parameters': {'robots': ['a', 'b']}},
      '/a/plant': {'ros__parameters': {'mass': 1.0}}},
     "robot 'b' is listed in esdi.robots but no section /b/<node> names it"),
    ({'esdi': {'ros__parameters': {'robots': ['a']}}, '/a/plant': {'ros__parameters': {}},
      '/c/plant': {'ros__parameters': {}}},
     "section '/c/plant': robot 'c' is not listed in esdi.robots"),
    ({'esdi': {'ros__parameters': {'robots': ['a', '/a']}}, '/a/plant': {'ros__parameters': {}}},
     "two robots with the namespace 'a'"),
    ({'esdi': {'ros__parameters': {'robots': ['7up']}}, '/7up/plant': {'ros__parameters': {}}},
     "esdi.robots[0] = '7up': not a valid ROS namespace"),
])
def test_bad_fleets_fail_in_one_line_before_anything_starts(tmp_path, doc, message):
    import yaml
    path = tmp_path / 'fleet.yaml'
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(ScenarioError, match=None) as err:
        fleet.load(path)
    assert message in str(err.value) and '\n' not in str(err.value)
    r = esdi('run', path, '--no-progress', '--run-dir', tmp_path / 'run', timeout=60)
    assert r.returncode == 2 and message in r.stderr and 'Traceback' not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / 'run').exists()                  # nothing started


def test_namespace_errors_in_one_line(tmp_path):
    r = esdi('run', FIG4, '--namespace', 'bad name', '--no-progress', timeout=60)
    assert r.returncode == 2 and "--namespace = 'bad name': not a valid ROS namespace" in r.stderr, r.stderr
    r = esdi('run', FLEET, '--namespace', 'x', '--no-progress', timeout=60)
    assert r.returncode == 2 and 'is a fleet file' in r.stderr, r.stderr
