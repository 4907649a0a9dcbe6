"""Composed runs (``esdi run --compose``): several of the package's nodes in one process on
one executor (the ``container``), for both graphs.

Every composition calls the same kernels (esdi_ros.core.kernels) in the same order as the
separate graph and ``esdi simulate``'s compiled loop, so the recorded topics are equal bit
for bit (np.array_equal, no tolerance) to both.  Failures inside a composed
process name the node; Ctrl-C finishes the bag; bad --compose values fail before any
process starts.
"""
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
from esdi_ros.core import graphs, recording, scenario, simulate
from esdi_ros.core.errors import ParameterError

CONFIG = Path(__file__).resolve().parents[1] / 'config'
ESDI = [sys.executable, '-m', 'esdi_ros.cli']
FIG4 = CONFIG / 'fig4_disk_a1.yaml'
FIG2 = CONFIG / 'fig2_a04.yaml'


def _sc(path, *sets):
    return scenario.load(path, list(sets))


# --- the groups, before anything starts --------------------------------------------------------

def test_parse_compose_groups():
    sc = _sc(FIG4)
    rec = launch.NodeSpec('recorder', params={'bag': 'x'}, stop_last=True)
    assert launch.parse_compose(None, sc) == [('sensor',), ('highpass',), ('controller',), ('plant',)]
    assert launch.parse_compose('separate', sc, [rec]) == [('sensor',), ('highpass',), ('controller',),
                                                          ('recorder',), ('plant',)]
    assert launch.parse_compose('single', sc, [rec]) == [('sensor', 'highpass', 'controller', 'recorder', 'plant')]
    assert launch.parse_compose('plant+sensor,highpass+controller', sc, [rec]) == [
        ('plant', 'sensor'), ('highpass', 'controller'), ('recorder',)]
    assert launch.parse_compose('plant+recorder', sc, [rec]) == [
        ('plant', 'recorder'), ('sensor',), ('highpass',), ('controller',)]
    # a node with a command of its own (a test probe) runs alone in 'single'
    probe = launch.NodeSpec('probe', argv=('/bin/true',))
    assert launch.parse_compose('single', sc, [probe]) == [('sensor', 'highpass', 'controller', 'plant'),
                                                          ('probe',)]
    es = _sc(FIG2)
    assert launch.parse_compose('single', es) == [('highpass', 'es_controller', 'siso_plant')]


@pytest.mark.parametrize('compose, message', [
    ('plant+lidar', "node 'lidar': no such node in this run"),
    ('plant+sensor,sensor+highpass', "node 'sensor' is named twice"),
    ('plant+plant', "node 'plant' is named twice"),
    ('siso_plant+es_controller', "node 'siso_plant': it belongs to the classical_es graph"),
    ('plant+,sensor', 'empty group'),
    ('', 'empty group'),
])
def test_parse_compose_refuses(compose, message):
    with pytest.raises(ParameterError, match=message):
        launch.parse_compose(compose, _sc(FIG4))


def test_parse_compose_refuses_a_node_with_its_own_command():
    probe = launch.NodeSpec('probe', argv=('/bin/true',))
    with pytest.raises(ParameterError, match="node 'probe' has a command of its own"):
        launch.parse_compose('plant+probe', _sc(FIG4), [probe])


def test_container_command(tmp_path):
    sc = _sc(FIG4)
    g = launch.Graph(sc, run_dir=tmp_path, domain_id=1, compose='plant+sensor')
    files = g.write_files()
    proc = g.processes[0]
    assert proc.name == 'plant+sensor' and proc.composed
    assert proc.command(files) == [sys.executable, '-m', launch.CONTAINER, '--nodes', 'plant', 'sensor',
                                   '--ros-args', '--params-file', str(tmp_path / 'params.yaml')]
    assert [p.name for p in g.processes] == ['plant+sensor', 'highpass', 'controller']


@pytest.mark.parametrize('compose, message', [
    ('plant+lidar', "node 'lidar': no such node in this run"),
    ('plant+sensor,plant', "node 'plant' is named twice"),
    ('highpass+es_controller', "node 'es_controller': it belongs to the classical_es graph"),
])
def test_esdi_run_refuses_bad_compose_before_starting(tmp_path, compose, message):
    run_dir = tmp_path / 'never'
    p = subprocess.run(ESDI + ['run', str(FIG4), '--compose', compose, '--run-dir', str(run_dir)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('esdi run: error: --compose') and message in lines[0], lines
    assert not run_dir.exists()


# --- composed runs equal the separate graph and the offline loop ---------------------------------

def _run_bag(tmp_path, sc, compose, tag):
    bag = tmp_path / tag
    from esdi_ros.commands.bag import recorder_node
    res = launch.run_graph(sc, [recorder_node(bag)], run_dir=tmp_path / f'{tag}-run', progress=False,
                           compose=compose)
    assert res.ok, f'{res.message}\n{res.log_tail}'
    assert all(c == 0 for c in res.exit_codes.values()), res.exit_codes
    return res, recording.read_run(bag)


def _values(run) -> dict:
    return {rel: (np.asarray(s.log_time), np.asarray(s.values)) for rel, s in run.series.items()}


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize('path, sets', [
    (FIG4, ('plant.duration=3.0',)),
    (FIG2, ('/**.sample_rate=2.5', 'siso_plant.duration=400.0')),
])
def test_compositions_are_bit_identical(tmp_path, path, sets):
    """separate == single == groups == esdi simulate's compiled loop, bit for bit, both graphs."""
    sc = _sc(path, *sets)
    spec = sc.spec
    pair = spec.node_names
    groups = f'{pair[-1]}+{pair[0]},' + '+'.join(pair[1:-1])       # plant+first, the rest together
    runs = {c: _run_bag(tmp_path, sc, c, c.replace('+', '_').replace(',', '-'))
            for c in ('separate', 'single', groups)}
    ref = simulate.run_digital(sc)
    base = _values(runs['separate'][1])
    assert set(base) == {t.name for t in spec.step_topics}
    for compose, (res, run) in runs.items():
        vals = _values(run)
        assert vals.keys() == base.keys(), compose
        for rel in base:
            assert np.array_equal(vals[rel][0], base[rel][0]), (compose, rel)          # log times
            assert np.array_equal(vals[rel][1], base[rel][1]), (compose, rel)          # values
        for t in spec.step_topics:
            if t.key is None:
                continue
            rec = vals[t.name][1]
            rec = rec[:, :ref.data[t.key].shape[1]] if rec.ndim == 2 else rec
            assert np.array_equal(rec, ref.data[t.key]), (compose, t.name)
        procs = json.loads((res.run_dir / 'run.json').read_text())['processes']
        assert sorted(n for ns in procs.values() for n in ns) == sorted([*spec.node_names, 'recorder'])
        if compose == 'single':
            assert len(procs) == 1


# --- failures and stops --------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    return launch.process_running(pid)


def _start(tmp_path, *args, duration='200.0'):
    run_dir = tmp_path / 'run'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(launch.choose_domain_id(env={}))}
    p = subprocess.Popen(ESDI + ['run', str(FIG4), '--set', f'plant.duration={duration}', '--no-progress',
                                 '--run-dir', str(run_dir), *args], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    return p, run_dir


def _wait_running(run_dir, timeout=60.0) -> dict:
    """run.json once the plant reports progress (the graph is stepping)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = run_dir / launch.STATUS_FILE
        if status.exists() and b'"progress"' in status.read_bytes():
            return json.loads((run_dir / 'run.json').read_text())
        time.sleep(0.2)
    raise AssertionError('the graph did not start stepping')


@pytest.mark.ros
def test_killed_composed_process_is_named_and_nothing_is_left(tmp_path):
    p, run_dir = _start(tmp_path, '--compose', 'plant+sensor,highpass+controller')
    try:
        info = _wait_running(run_dir)
        os.kill(info['pids']['highpass+controller'], signal.SIGKILL)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            launch.kill_and_clean(p)
    assert p.returncode == 1, err
    assert "process 'highpass+controller' (nodes highpass, controller) was killed by SIGKILL at step" in err, err
    assert not any(_alive(pid) for pid in info['pids'].values())


@pytest.mark.ros
def test_failing_node_inside_a_composed_process_is_named(tmp_path):
    """The plant fails (step_timeout) while it shares a process with the sensor: the error
    names the plant, its process and what it waited for."""
    p, run_dir = _start(tmp_path, '--compose', 'plant+sensor', '--set', 'plant.step_timeout=1.0')
    try:
        info = _wait_running(run_dir)
        os.kill(info['pids']['controller'], signal.SIGSTOP)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            launch.kill_and_clean(p)
        for pid in info['pids'].values():
            if _alive(pid):
                launch.kill_and_clean(pid)
    assert p.returncode == 1, err
    assert "node 'plant' (in process 'plant+sensor' with sensor) failed at step" in err, err
    assert "no force for step" in err and "waiting for node 'controller'" in err, err


@pytest.mark.ros
def test_sigint_finishes_the_bag_of_a_single_process_run(tmp_path):
    bag = tmp_path / 'bag'
    p, run_dir = _start(tmp_path, '--compose', 'single', '--bag', str(bag))
    try:
        info = _wait_running(run_dir)
        time.sleep(1.0)
        os.kill(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            launch.kill_and_clean(p)
    assert p.returncode == 130, err
    assert list(info['processes']) == ['sensor+highpass+controller+recorder+plant']
    run = recording.read_run(bag)
    assert run.reader.complete
    n = len(run['position'])
    assert n > 100
    # every topic of the step stops at the same sample, give or take the step in flight
    assert all(abs(len(s) - n) <= 1 for s in run.series.values()), {r: len(s) for r, s in run.series.items()}
    assert not any(_alive(pid) for pid in info['pids'].values())


# --- the container executable on its own -------------------------------------------------------

def test_container_refuses_unknown_nodes():
    p = subprocess.run([sys.executable, '-m', launch.CONTAINER, '--nodes', 'plant', 'lidar', '--ros-args'],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "lidar" in lines[0] and 'container: error:' in lines[0], lines
    composable_nodes = graphs.composable_nodes
    assert set(composable_nodes()) == {n.name for g in graphs.GRAPHS.values() for n in g.nodes} | {
        'recorder', 'field_map', 'fleet_clock'}
    assert all(n in lines[0] for n in composable_nodes())


def test_a_callback_error_is_named_by_its_node():
    """An exception out of a composed process's executor is attributed to the node whose
    method raised it (the innermost frame of the traceback), not to the container."""
    from esdi_ros.nodes.runtime import _node_of

    class Fake:
        def __init__(self, name):
            self.name = name

        def get_name(self):
            return self.name

        def on_message(self, other):
            other.fail_inside()

        def fail_inside(self):
            raise RuntimeError('boom')

    a, b = Fake('sensor'), Fake('highpass')
    with pytest.raises(RuntimeError) as err:
        a.on_message(b)
    assert _node_of(err.value, [a, b], 'container') == 'highpass'
    assert _node_of(RuntimeError('no traceback'), [a, b], 'container') == 'container'
    assert _node_of(RuntimeError('no traceback'), [a], 'container') == 'sensor'
