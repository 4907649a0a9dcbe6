"""One graph split across two hosts (issue 9): ``esdi run --only`` on two Linux network
namespaces joined by a veth pair (test/netns.py: addresses from 198.18.0.0/15 on that pair
only; created and deleted here), plant+sensor (and the recorder) on one, highpass+controller
on the other, one ROS_DOMAIN_ID.  The halves form one lockstep graph over DDS: the bag
equals the offline run bit for bit (the issue asks for 1e-9).  Discovery by multicast
(SUBNET) and by static peers (LOCALHOST + --peers, no multicast); the other half missing:
one error line that names its nodes and what to check."""
import os
import pathlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import netns
from esdi_ros.core import recording, scenario, simulate

pytestmark = pytest.mark.ros

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIG4 = CONFIG / 'fig4_disk_a1.yaml'
ESDI = [sys.executable, '-m', 'esdi_ros.cli']
KEYS = (('position', 'q'), ('velocity', 'v'), ('force', 'f'), ('signal', 'y'), ('eta', 'eta'), ('signal_hp', 'y_hp'))


@pytest.fixture
def hosts():
    why = netns.unavailable()
    if why:
        pytest.skip(f'network namespaces not available here: {why}')
    with netns.two_hosts() as h:
        yield h


def _split_run(hosts, tmp_path, discovery, peers=False, duration=5):
    domain = os.environ['ROS_DOMAIN_ID']
    common = ['run', str(FIG4), '--duration', str(duration), '--no-progress', '--domain-id', domain,
              '--discovery-range', discovery, '--compose', 'single']
    a_extra = ['--peers', hosts.addr(hosts.b)] if peers else []
    b_extra = ['--peers', hosts.addr(hosts.a)] if peers else []
    bag = tmp_path / 'bag'
    b = subprocess.Popen(hosts.cmd(hosts.b, [*ESDI, *common, '--only', 'highpass,controller', *b_extra,
                                             '--run-dir', str(tmp_path / 'b')]),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        a = subprocess.run(hosts.cmd(hosts.a, [*ESDI, *common, '--only', 'plant,sensor', *a_extra,
                                               '--bag', str(bag), '--run-dir', str(tmp_path / 'a')]),
                           capture_output=True, text=True, timeout=300)
        b_out, b_err = b.communicate(timeout=120)
    finally:
        if b.poll() is None:
            b.terminate()
            b.wait(30)
    return a, (b.returncode, b_out, b_err), bag


def _assert_equals_offline(bag, duration):
    run = recording.read_run(bag)
    ref = simulate.run_digital(scenario.load(FIG4, [f'plant.duration={float(duration)}']))
    for topic, key in KEYS:
        v = np.asarray(run[topic].values)
        v = v[:, :2] if v.ndim == 2 else v
        assert np.array_equal(v, ref.data[key]), topic


def _over_the_veth(hosts, before, after, steps):
    """Packets the veth carried during the run: at least one per step and topic crossing it."""
    return after[hosts.a]['tx_packets'] - before[hosts.a]['tx_packets'] >= steps


def test_two_hosts_over_multicast_discovery(hosts, tmp_path):
    before = {ns: hosts.counters(ns) for ns in (hosts.a, hosts.b)}
    a, (b_rc, b_out, b_err), bag = _split_run(hosts, tmp_path, 'SUBNET')
    after = {ns: hosts.counters(ns) for ns in (hosts.a, hosts.b)}
    assert a.returncode == 0, a.stderr + a.stdout
    assert b_rc == 0, b_err
    assert 'ran to t = 5 s with the plant elsewhere' in b_out
    _assert_equals_offline(bag, 5)
    steps = 1000
    assert _over_the_veth(hosts, before, after, steps), (before, after)   # it really went over the network


def test_two_hosts_with_static_peers_and_no_multicast(hosts, tmp_path):
    """LOCALHOST discovery does not leave a host; --peers names the other one
    (ROS_STATIC_PEERS): the graph forms all the same."""
    a, (b_rc, _, b_err), bag = _split_run(hosts, tmp_path, 'LOCALHOST', peers=True, duration=3)
    assert a.returncode == 0, a.stderr + a.stdout
    assert b_rc == 0, b_err
    _assert_equals_offline(bag, 3)


def test_the_other_half_missing_is_named_with_what_to_check(hosts, tmp_path):
    domain = os.environ['ROS_DOMAIN_ID']
    r = subprocess.run(hosts.cmd(hosts.a, [*ESDI, 'run', str(FIG4), '--no-progress', '--domain-id', domain,
                                           '--discovery-range', 'SUBNET', '--only', 'plant,sensor',
                                           '--set', 'plant.start_timeout=3.0']),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1
    line = [ln for ln in r.stderr.splitlines() if ln.startswith('esdi run: error:')]
    assert line, r.stderr
    assert "no readiness report from node 'highpass'" in line[0] and 'not in the graph' in line[0]
    assert 'the nodes not started here (highpass, controller) must run with --domain-id ' + domain in line[0]
    assert '--peers' in line[0] and 'Traceback' not in r.stderr


def test_only_names_unknown_nodes_in_one_line():
    r = subprocess.run([*ESDI, 'run', str(FIG4), '--only', 'plant,lidar'], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--only 'plant,lidar': no node 'lidar' in this run" in r.stderr, r.stderr
    r = subprocess.run([*ESDI, 'run', str(FIG4), '--only', 'highpass', '--bag', '/tmp/never-written'],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "record on the plant's host" in r.stderr, r.stderr
    r = subprocess.run([*ESDI, 'run', str(FIG4), '--peers', 'no such host!'], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "--peers 'no such host!': expected an IP address or a host name" in r.stderr
    r = subprocess.run([*ESDI, 'run', str(CONFIG / 'fleet_fig4.yaml'), '--only', 'fleet_clock'], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "--only 'fleet_clock': no node of the graph to start here" in r.stderr, r.stderr


def test_the_half_without_the_plant_fails_when_the_plant_stops(tmp_path):
    """Both halves on this host; the plant's half is killed mid-run (its nodes die with its
    launcher): the other half's /clock stops, and it fails within step_timeout + 5 s naming
    the cause, instead of waiting for t_N forever."""
    import signal
    import time
    domain = os.environ['ROS_DOMAIN_ID']
    common = [*ESDI, 'run', str(FIG4), '--no-progress', '--domain-id', domain, '--compose', 'single',
              '--set', 'plant.step_timeout=2.0']
    b = subprocess.Popen([*common, '--only', 'highpass,controller'], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    a = subprocess.Popen([*common, '--only', 'plant,sensor', '--run-dir', str(tmp_path / 'a')],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and '"progress"' not in _read(tmp_path / 'a' / 'status.jsonl'):
            time.sleep(0.2)
        a.send_signal(signal.SIGKILL)
        a.wait(30)
        t0 = time.monotonic()
        out, err = b.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
                p.wait(30)
    assert b.returncode == 1, err
    assert '/clock stopped at t = ' in err and "the plant's host stopped or is no longer reached" in err, err
    assert waited < 30, waited


def _read(path) -> str:
    try:
        return path.read_text()
    except OSError:
        return ''


def test_the_half_without_the_plant_kills_a_process_stuck_in_its_teardown(tmp_path):
    """Both halves on this host; the controller's process of the half without the plant
    blocks after its ``teardown`` event as if Fast DDS had deadlocked (test hook
    ESDI_TEST_TEARDOWN_HANG): that half's launcher SIGKILLs it launch.TEARDOWN_LIMIT s
    later (not its 30 s faulthandler exit) and exits 0 with one warning line."""
    import json
    import time
    from esdi_ros import launch
    from esdi_ros.nodes import runtime
    domain = os.environ['ROS_DOMAIN_ID']
    common = [*ESDI, 'run', str(FIG4), '--duration', '1', '--no-progress', '--domain-id', domain]
    b = subprocess.Popen([*common, '--only', 'highpass,controller', '--run-dir', str(tmp_path / 'b')],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, runtime.TEARDOWN_HANG_ENV: 'controller'})
    try:
        a = subprocess.run([*common, '--only', 'plant,sensor', '--compose', 'single'], capture_output=True,
                           text=True, timeout=120)
        t0 = time.monotonic()
        out, err = b.communicate(timeout=60)
        waited = time.monotonic() - t0
    finally:
        if b.poll() is None:            # its nodes too: the stuck one is deaf to the SIGTERM of PDEATHSIG
            launch.kill_and_clean([b.pid, *_children(b.pid)])
            b.wait(30)
    assert a.returncode == 0, a.stderr
    assert b.returncode == 0, err
    warning = [x for x in err.splitlines() if 'warning' in x and 'teardown' in x]
    assert len(warning) == 1 and "process 'controller'" in warning[0], err
    info = json.loads((tmp_path / 'b' / 'run.json').read_text())
    assert info['exit_codes'] == {'highpass': 0, 'controller': -9} and info['failed'] is None, info
    assert 'SIGKILL (teardown)' in info['stop']['controller'], info['stop']
    assert info['removed_shm'] and not [f for f in info['removed_shm'] if os.path.exists(f)]
    # killed TEARDOWN_LIMIT s after its teardown event, not by its own faulthandler exit 30 s after it
    assert waited < runtime.TEARDOWN_EXIT - 10, waited


def _children(pid: int) -> list:
    try:
        return [int(c) for c in pathlib.Path(f'/proc/{pid}/task/{pid}/children').read_text().split()]
    except OSError:
        return []
