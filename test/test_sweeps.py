"""Sweeps on Dask (esdi_ros.sweeps): a LocalCluster on 127.0.0.1 gives the local batch's
numbers bit for bit and in order; a worker killed mid-sweep loses nothing; a scheduler that
is not there fails in one line within the timeout; bad flags fail in one line; and a
plain batch never imports Dask."""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from esdi_ros import cli, sweeps
from esdi_ros.core import scenario, simulate as sim

from conftest import CONFIG

FIG4 = CONFIG / 'fig4_disk_a1.yaml'
FIELDS = ('centre', 'radius', 'distance', 'final_q', 'initial_position', 'scale')


@pytest.fixture(scope='module')
def cluster():
    with sweeps.Cluster(workers=2) as cl:
        yield cl


def _assert_same(a, b):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.steps == b.steps


def test_a_two_worker_sweep_equals_the_local_batch(cluster):
    sc = scenario.load(FIG4)
    q0 = np.random.default_rng(5).uniform(-8, 8, (23, 2))
    local = sim.run_batch(sc, initial_positions=q0, duration=10.0)
    for chunk in (None, 1, 7):
        res = sweeps.run_batch_dask(sc, initial_positions=q0, duration=10.0, chunk=chunk, cluster=cluster)
        _assert_same(res, local)
        assert res.compute_s > 0
    scales = np.linspace(0.6, 1.6, 9)
    _assert_same(sweeps.run_batch_dask(sc, scales=scales, duration=10.0, cluster=cluster),
                 sim.run_batch(sc, scales=scales, duration=10.0))


def _kill_a_busy_worker(client, killed: list, stop: threading.Event):
    """Wait until a worker is processing a task, then SIGKILL its process."""
    pids = client.run(os.getpid)
    while not stop.is_set():
        busy = [w for w, tasks in client.processing().items() if tasks]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append((busy[0], time.monotonic()))
            return
        time.sleep(0.005)


def test_a_worker_killed_mid_sweep_loses_nothing():
    # 12 chunks of 3 trajectories over 1000 s (200 000 samples): each task takes long enough
    # that the kill lands while the worker computes; its nanny starts a new worker and the
    # scheduler recomputes the lost task.  Every number equals the local batch.
    sc = scenario.load(FIG4)
    q0 = np.random.default_rng(9).uniform(-8, 8, (36, 2))
    local = sim.run_batch(sc, initial_positions=q0, duration=1000.0)
    with sweeps.Cluster(workers=2) as cl:
        killed, stop = [], threading.Event()
        killer = threading.Thread(target=_kill_a_busy_worker, args=(cl.client, killed, stop), daemon=True)
        killer.start()
        res = sweeps.run_batch_dask(sc, initial_positions=q0, duration=1000.0, chunk=3, cluster=cl)
        done = time.monotonic()
        stop.set()
        killer.join(5)
    assert killed and killed[0][1] < done, 'no worker was killed during the sweep'
    _assert_same(res, local)


def test_a_scheduler_that_is_not_there_fails_in_one_line(tmp_path):
    import socket
    with socket.socket() as s:                     # a port that nothing listens on
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, '-m', 'esdi_ros.cli', 'simulate', str(FIG4), '--set', 'plant.duration=10.0',
                          '--grid', '-8', '8', '-8', '8', '3', '--scheduler', f'127.0.0.1:{port}'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f'--scheduler tcp://127.0.0.1:{port}: no Dask scheduler answered' in lines[0], out.stderr
    assert time.monotonic() - t0 < sweeps.CONNECT_TIMEOUT + 30


@pytest.mark.parametrize('argv, message', [
    (['--grid', '-8', '8', '-8', '8', '3', '--workers', '0'], '--workers 0: expected a whole number of worker'),
    (['--workers', '2'], '--workers belongs to a sweep: give --grid or --scales'),
    (['--grid', '-8', '8', '-8', '8', '3', '--scheduler', 'not an address'],
     "--scheduler 'not an address': expected a Dask scheduler address"),
    (['--grid', '-8', '8', '-8', '8', '3', '--scheduler', 'tcp://host:99999'], 'expected a Dask scheduler address'),
    (['--grid', '-8', '8', '-8', '8', '3', '--chunk', '4'], '--chunk sets the tasks of a Dask sweep'),
    (['--grid', '-8', '8', '-8', '8', '3', '--workers', '2', '--chunk', '0'], '--chunk 0: expected a whole number'),
    (['--grid', '-8', '8', '-8', '8', '3', '--threads', '0'], '--threads 0: expected a whole number >= 1'),
])
def test_bad_sweep_flags_fail_in_one_line(argv, message, capsys):
    assert cli.main(['simulate', str(FIG4), '--set', 'plant.duration=1.0', *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_a_plain_batch_never_imports_dask():
    code = ('import sys; from esdi_ros import cli; '
            f'cli.main(["simulate", {str(FIG4)!r}, "--set", "plant.duration=1.0", "--grid", "-8", "8", "-8", "8", "2"]); '
            'print(sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed")))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == '[]'


def test_a_sweep_draws_its_figure_and_saves_one_file(tmp_path, capsys):
    # --png through the command (the figure itself: test_sweep_figures.py); --save one .npz
    png, npz = tmp_path / 'basin.png', tmp_path / 'basin.npz'
    assert cli.main(['simulate', str(FIG4), '--set', 'plant.duration=2.0', '--grid', '-8', '8', '-8', '8', '3',
                     '--png', str(png), '--save', str(npz), '--json']) == 0
    import json
    out = json.loads(capsys.readouterr().out)
    assert out['png'] == str(png) and png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    saved = np.load(npz)
    assert saved['final_q'].shape == (9, 2) and int(saved['steps']) == out['steps'] == 400
    assert out['compute_s'] > 0 and out['trajectory_steps_per_s'] > 0 and out['threads'] >= 1
