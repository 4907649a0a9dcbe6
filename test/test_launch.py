"""esdi_ros.launch and ``esdi run``: DDS environment, generated files, validation before
any process starts, and the stop sequence when a node dies, stalls or on Ctrl-C (no
process left behind, checked by PID)."""
import json
import os
import random
import signal
import subprocess
import sys
import time
import types

import pytest
import yaml

from esdi_ros import launch, shm
from esdi_ros.core import scenario
from esdi_ros.core.errors import EsdiError, ParameterError

ESDI = [sys.executable, '-m', 'esdi_ros.cli']


# --- without ROS processes ------------------------------------------------------------------

def test_domain_id_choice():
    assert launch.choose_domain_id(7, env={'ROS_DOMAIN_ID': '9'}) == 7
    assert launch.choose_domain_id(None, env={'ROS_DOMAIN_ID': '9'}) == 9
    d = launch.choose_domain_id(None, env={}, rng=random.Random(3))
    assert 1 <= d <= 200 and launch.ports_free(d)
    with pytest.raises(ParameterError, match=r'--domain-id = 300: expected an integer in 0\.\.232'):
        launch.choose_domain_id(300, env={})
    with pytest.raises(ParameterError, match=r"ROS_DOMAIN_ID = 'x': expected an integer"):
        launch.choose_domain_id(None, env={'ROS_DOMAIN_ID': 'x'})
    assert launch.discovery_range(None, env={}) == 'LOCALHOST'
    assert launch.discovery_range(None, env={'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}) == 'SUBNET'
    with pytest.raises(ParameterError, match='expected one of'):
        launch.discovery_range('LAN', env={})


def test_a_used_domain_is_not_free():
    import socket
    for _ in range(20):
        d = random.randint(1, 200)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(('0.0.0.0', 7400 + 250 * d + 10))       # what participant 0 of domain d binds
        except OSError:
            s.close()
            continue
        try:
            assert not launch.ports_free(d)
        finally:
            s.close()
        return
    pytest.skip('no bindable test port found')


def test_generated_files_and_commands(config_dir, tmp_path):
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml')
    extra = launch.NodeSpec('listener', argv=('/bin/true',), params={'depth': 3}, ros_args=('--log-level', 'warn'))
    quiet = launch.NodeSpec('observer', module='some.module', wait=False)
    g = launch.Graph(sc, [extra, quiet], run_dir=tmp_path, domain_id=42)
    files = g.write_files()
    doc = yaml.safe_load((tmp_path / 'params.yaml').read_text())
    # the plant waits for the graph's other nodes and for the extra node that asked for it
    assert doc['plant']['ros__parameters']['wait_for'] == ['sensor', 'highpass', 'controller', 'listener']
    assert 'use_sim_time' not in doc['plant']['ros__parameters']
    assert all(doc[n]['ros__parameters']['use_sim_time'] is True for n in ('sensor', 'highpass', 'controller'))
    assert yaml.safe_load((tmp_path / 'listener.params.yaml').read_text()) == \
        {'listener': {'ros__parameters': {'use_sim_time': True, 'depth': 3}}}
    assert scenario.load(tmp_path / 'params.yaml').values['plant']['wait_for'] == \
        ('sensor', 'highpass', 'controller', 'listener')          # the file is a valid scenario
    specs = {s.name: s for s in g.specs}
    assert [s.name for s in g.specs] == ['sensor', 'highpass', 'controller', 'listener', 'observer', 'plant']
    assert specs['plant'].command(files['plant']) == [
        sys.executable, '-m', 'esdi_ros.nodes.plant', '--ros-args', '-r', '__node:=plant',
        '--params-file', str(tmp_path / 'params.yaml')]
    assert specs['listener'].command(files['listener']) == [
        '/bin/true', '--ros-args', '-r', '__node:=listener', '--params-file', str(tmp_path / 'params.yaml'),
        '--params-file', str(tmp_path / 'listener.params.yaml'), '--log-level', 'warn']
    assert specs['observer'].command(files['observer'])[:3] == [sys.executable, '-m', 'some.module']
    env = g.env()
    assert env['ROS_DOMAIN_ID'] == '42' and env['ROS_AUTOMATIC_DISCOVERY_RANGE'] in launch.DISCOVERY_RANGES
    with pytest.raises(ParameterError, match="node name 'sensor' given twice"):
        launch.Graph(sc, [launch.NodeSpec('sensor')], run_dir=tmp_path, domain_id=1)


def test_bad_scenario_fails_before_any_process(config_dir, tmp_path):
    run_dir = tmp_path / 'never'
    p = subprocess.run(ESDI + ['run', str(config_dir / 'fig4_disk_a1.yaml'), '--set', 'controller.radius=1.0',
                               '--run-dir', str(run_dir)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('esdi run: error: ') and 'controller.radius' in lines[0]
    assert 'unknown parameter' in lines[0]
    assert not run_dir.exists()


def test_bag_whose_directory_cannot_be_created_fails_before_any_process(config_dir, tmp_path):
    """--bag under a file, or in a directory nobody may write (chmod, and chattr +i for
    root): one line, exit 2, no run directory, no process -- as for an existing path."""
    (tmp_path / 'file').write_text('x')
    locked = tmp_path / 'locked'
    locked.mkdir(mode=0o555)
    immutable = os.geteuid() == 0 and subprocess.run(['chattr', '+i', str(locked)], capture_output=True).returncode == 0
    try:
        cases = [(tmp_path / 'file' / 'runs' / 'bag', f'{tmp_path / "file"} is not a directory')]
        if os.geteuid() != 0 or immutable:
            cases.append((locked / 'runs' / 'bag', f'no permission to write in {locked}'))
        for bag, why in cases:
            run_dir = tmp_path / 'never'
            p = subprocess.run(ESDI + ['run', str(config_dir / 'fig4_disk_a1.yaml'), '--bag', str(bag),
                                       '--run-dir', str(run_dir)], capture_output=True, text=True, timeout=120)
            assert p.returncode == 2, p.stderr
            assert p.stderr.splitlines() == [f'esdi run: error: --bag {bag}: cannot create the bag: {why}; '
                                             'choose a path in a writable directory'], p.stderr
            assert not run_dir.exists()
    finally:
        if immutable:
            subprocess.run(['chattr', '-i', str(locked)])
        locked.chmod(0o755)
    assert len(cases) == 2, 'no way to make a directory unwritable here'


def test_failure_report_names_the_node(tmp_path):
    log = tmp_path / 'x.log'
    log.write_text('[INFO] starting\nsensor: error: noise_std = -1.0: expected a floating-point number >= 0\n')
    res = launch.RunResult(1, tmp_path, 5, 'sensor', "node 'sensor' exited with code 2", logs={'sensor': log},
                           log_tail=log.read_text())
    with pytest.raises(EsdiError, match=r"node 'sensor' exited with code 2\n--- last lines of .*x\.log:\n"):
        res.check()


def test_status_channel_is_read_as_it_grows(tmp_path, monkeypatch):
    """The nodes' status events (one JSON object a line, appended) are what the launcher
    reads: progress, summary, errors, finished codes; a half-written last line waits."""
    from esdi_ros.nodes import status
    path = tmp_path / launch.STATUS_FILE
    monkeypatch.setenv(status.ENV, str(path))
    reader = launch.StatusReader(path)
    reader.poll()                                           # no file yet: nothing, no error
    assert status.emit('progress', 'plant', k=5, n=10)
    status.emit('error', 'sensor', message='noise_std = -1.0: expected a floating-point number >= 0')
    status.emit('finished', 'sensor', code=2)
    with open(path, 'a') as fh:
        fh.write('{"event": "summary", "node": "plant", "summ')           # torn: not read yet
    reader.poll()
    assert reader.progress['k'] == 5 and reader.summary is None
    assert reader.errors == {'sensor': 'noise_std = -1.0: expected a floating-point number >= 0'}
    assert reader.finished == {'sensor': 2}
    with open(path, 'a') as fh:
        fh.write('ary": {"steps": 10}}\n')
    reader.poll()
    assert reader.summary == {'steps': 10}
    monkeypatch.delenv(status.ENV)
    assert not status.emit('progress', 'plant', k=6)        # started by hand: no status file


# --- with the graph ----------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    """True if ``pid`` is a live (non-zombie) process running one of our nodes."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as fh:
            cmd = fh.read()
        with open(f'/proc/{pid}/stat') as fh:
            state = fh.read().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return b'esdi_ros' in cmd and state != 'Z'


def _start_run(config, run_dir, *args, preexec_fn=None):
    p = subprocess.Popen(ESDI + ['run', str(config), '--run-dir', str(run_dir), '--no-progress', *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=preexec_fn)
    deadline = time.monotonic() + 90
    log = run_dir / 'plant.log'
    while time.monotonic() < deadline:      # wait until the plant is stepping
        assert p.poll() is None, p.communicate()
        if log.exists() and ': step ' in log.read_text(errors='replace'):
            break
        time.sleep(0.2)
    else:
        launch.kill_and_clean(p)
        pytest.fail(f'the graph did not start: {p.communicate()}')
    pids = json.loads((run_dir / 'run.json').read_text())['pids']
    return p, pids


def _finish(p, pids, timeout=60):
    out, err = p.communicate(timeout=timeout)
    assert not [n for n, pid in pids.items() if _alive(pid)], f'left behind: {pids}'
    return out, err


@pytest.mark.ros
def test_killed_node_stops_the_run_and_is_named(config_dir, tmp_path):
    p, pids = _start_run(config_dir / 'fig4_disk_a1.yaml', tmp_path)
    locks = shm.shm_files(pids['sensor'])
    every = set().union(*(shm.shm_files(pid) for pid in pids.values()))
    os.kill(pids['sensor'], signal.SIGKILL)
    out, err = _finish(p, pids)
    assert p.returncode == 1, err
    assert "esdi run: error: node 'sensor' was killed by SIGKILL" in err
    assert 'Traceback' not in err
    info = json.loads((tmp_path / 'run.json').read_text())
    assert info['failed'] == 'sensor' and info['exit_codes']['sensor'] == -9
    assert all(info['exit_codes'][n] == 0 for n in ('plant', 'highpass', 'controller'))   # stopped cleanly
    # the killed node's Fast DDS shared-memory files are gone: its segment (0.5 MB), the
    # lock files, its ports of the run's domain and their mutexes
    owned = shm.owned_shm(locks)
    segments = [f for f in owned if not os.path.basename(f).startswith(('fastrtps_port', 'sem.'))]
    assert len(segments) == 2 and any(f.endswith('_el') for f in segments), locks
    assert info['removed_shm'] and set(segments) <= set(info['removed_shm'])
    assert not [f for f in owned | set(info['removed_shm']) if os.path.exists(f)]
    # nor any port file of the nodes that stopped cleanly (the killed one still had them open)
    assert not [f for f in shm.owned_shm(every) if os.path.exists(f)]
    assert 'removed' in err and 'Fast DDS shared-memory files its nodes left' in err


def _dds_event(status, node, until, alive=lambda: True):
    """The ``dds`` status event of ``node`` once it is in the file ``status`` (complete lines
    only), or None at the monotonic time ``until`` or when ``alive()`` turns false."""
    while time.monotonic() < until and alive():
        text = status.read_text() if status.exists() else ''
        for line in text[:text.rfind('\n') + 1].splitlines():
            event = json.loads(line)
            if event['event'] == 'dds' and event['node'] == node:
                return event
        time.sleep(0.005)
    return None


@pytest.mark.ros
def test_a_node_killed_as_soon_as_it_is_up_leaves_no_shared_memory(config_dir, tmp_path):
    """A node SIGKILLed the moment its participant exists: the ``dds`` status event it
    sent names its files, and the launcher removes them.  (The launcher's own look, every
    0.25 s, often sees them too; the test below takes that look away.)"""
    p = subprocess.Popen(ESDI + ['run', str(config_dir / 'fig4_disk_a1.yaml'), '--run-dir', str(tmp_path),
                                 '--no-progress'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    event = _dds_event(tmp_path / 'status.jsonl', 'sensor', time.monotonic() + 90, lambda: p.poll() is None)
    if event is None:
        launch.kill_and_clean(p)
        pytest.fail(f'no dds event from the sensor: {p.communicate()}')
    os.kill(event['pid'], signal.SIGKILL)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and "node 'sensor' was killed by SIGKILL" in err, err
    segment = [f for f in event['files'] if not os.path.basename(f).startswith('fastrtps_port')]
    assert len(segment) == 1 and len(event['files']) >= 2, event      # its segment's lock and its ports'
    removed = json.loads((tmp_path / 'run.json').read_text())['removed_shm']
    assert set(shm.owned_shm(set(segment))) <= set(removed), (segment, removed)
    assert not [f for f in shm.owned_shm(set(event['files'])) if os.path.exists(f)]


@pytest.mark.ros
def test_the_launcher_removes_what_only_the_dds_event_names(config_dir, tmp_path):
    """Graph._clean_shm with no look of its own at the process (``shm`` empty): the files
    of a SIGKILLed node come from its ``dds`` event alone -- its segment with its lock, and
    the ports of its domain."""
    params = scenario.load(config_dir / 'fig4_disk_a1.yaml').write_params_file(tmp_path / 'params.yaml')
    status = tmp_path / 'status.jsonl'
    p = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.highpass', '--ros-args', '--params-file', params],
                         env={**os.environ, launch.STATUS_ENV: str(status)}, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    event = _dds_event(status, 'highpass', time.monotonic() + 60, lambda: p.poll() is None)
    p.kill()
    p.wait()
    assert event is not None and event['pid'] == p.pid
    files = shm.owned_shm(set(event['files']))
    mine = {f for f in files if not os.path.basename(f).startswith(('fastrtps_port', 'sem.'))} | \
        (files & shm.port_files(shm.domain_ports(int(os.environ['ROS_DOMAIN_ID']))))
    assert len(mine) >= 4 and all(os.path.exists(f) for f in mine), files   # a plain SIGKILL leaves them
    graph = types.SimpleNamespace(status=launch.StatusReader(status), procs={}, shm={})
    removed = launch.Graph._clean_shm(graph)
    assert mine <= set(removed) and not [f for f in mine if os.path.exists(f)], (mine, removed)


@pytest.mark.ros
def test_stalled_node_times_out_naming_what_the_plant_waits_for(config_dir, tmp_path):
    p, pids = _start_run(config_dir / 'fig4_disk_a1.yaml', tmp_path, '--set', 'plant.step_timeout=1.0')
    os.kill(pids['controller'], signal.SIGSTOP)          # alive, but answers no more
    out, err = _finish(p, pids)
    assert p.returncode == 1, err
    line = [x for x in err.splitlines() if x.startswith('esdi run: error: ')][0]
    assert "node 'plant' exited with code 1" in line
    assert "within 1 s; waiting for node 'controller' on topic 'force'" in line
    assert "which waits for node 'highpass' on 'signal_hp', which waits for node 'sensor' on 'signal'" in line


@pytest.mark.ros
def test_ctrl_c_stops_every_node(config_dir, tmp_path):
    p, pids = _start_run(config_dir / 'fig4_disk_a1.yaml', tmp_path)
    p.send_signal(signal.SIGINT)
    out, err = _finish(p, pids)
    assert p.returncode == 130, err
    assert 'interrupted; all nodes stopped' in err and 'Traceback' not in err
    codes = json.loads((tmp_path / 'run.json').read_text())['exit_codes']
    assert codes == {n: 0 for n in pids}                   # every node stopped on SIGINT, no kill needed


@pytest.mark.ros
def test_killed_launcher_takes_its_nodes_along(config_dir, tmp_path):
    p, pids = _start_run(config_dir / 'fig4_disk_a1.yaml', tmp_path)
    p.kill()                                               # SIGKILL: no clean-up code runs in esdi run
    p.communicate(timeout=30)
    deadline = time.monotonic() + 30
    while [n for n, pid in pids.items() if _alive(pid)] and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [n for n, pid in pids.items() if _alive(pid)]


def _ignore_sigint():
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # as a shell without job control does for '&'


@pytest.mark.ros
def test_sigint_stops_a_run_started_with_sigint_ignored(config_dir, tmp_path):
    """Started in the background from a script (SIGINT inherited as "ignore"), esdi run still
    stops on SIGINT, its nodes with it (SIGINT alone, no SIGTERM needed), and the bag is
    finished."""
    bag = tmp_path / 'bag'
    p, pids = _start_run(config_dir / 'fig4_disk_a1.yaml', tmp_path / 'run', '--bag', str(bag),
                         preexec_fn=_ignore_sigint)
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    try:
        out, err = _finish(p, pids, timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        pytest.fail('esdi run ignored SIGINT')
    assert p.returncode == 130, err
    info = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert info['exit_codes'] == {n: 0 for n in pids}
    assert all(set(t) == {'SIGINT', 'exited'} for t in info['stop'].values()), info['stop']
    from esdi_ros.core import recording
    run = recording.read_run(bag)
    assert run.reader.complete and len(run['position']) > 50


@pytest.mark.ros
def test_node_started_with_sigint_ignored_stops_on_sigint(config_dir, tmp_path):
    """A node process that inherited SIGINT as "ignore" installs its handler regardless
    (init_stoppable) and stops on SIGINT with code 0."""
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml')
    params = sc.write_params_file(tmp_path / 'params.yaml')
    p = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.sensor', '--ros-args', '--params-file', params],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_ignore_sigint)
    try:
        deadline = time.monotonic() + 60
        while not shm.shm_files(p.pid):           # its DDS participant exists: rclpy is up
            assert p.poll() is None and time.monotonic() < deadline, p.communicate()
            time.sleep(0.1)
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=15)
    finally:
        if p.poll() is None:
            launch.kill_and_clean(p)
    assert p.returncode == 0, err


@pytest.mark.ros
def test_kill_and_clean_removes_what_a_killed_process_owned(config_dir, tmp_path):
    """launch.kill_and_clean (the tests' SIGKILL): the process's segment, its lock files,
    its ports of the domain and their mutexes are gone; a plain SIGKILL leaves them."""
    sc = scenario.load(config_dir / 'fig4_disk_a1.yaml')
    params = sc.write_params_file(tmp_path / 'params.yaml')

    def start():
        p = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.highpass', '--ros-args', '--params-file',
                              params], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 60
        while len(shm.shm_files(p.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        return p, shm.owned_shm(shm.shm_files(p.pid))
    p, owned = start()
    assert any(os.path.basename(f).startswith('fastrtps_port') for f in owned), owned
    p.kill()
    p.wait()
    left = {f for f in owned if os.path.exists(f)}
    assert any(not os.path.basename(f).startswith(('fastrtps_port', 'sem.')) for f in left), left
    assert set(shm.remove_stale_shm(left)) == left          # (the test cleans up after itself)
    p, owned = start()
    removed = launch.kill_and_clean(p)
    assert p.returncode == -signal.SIGKILL
    assert not [f for f in owned if os.path.exists(f)] and set(removed) <= owned
    assert [f for f in removed if f.endswith('_el') and 'port' not in f]


RELEASE = '''
import os, signal, sys, threading, time
from esdi_ros import launch, shm
from esdi_ros.nodes import runtime
from esdi_ros.nodes.highpass import Highpass
from esdi_ros.nodes.sensor import Sensor
classes = [Sensor, Highpass][:int(sys.argv[2])]
held = []

def look_then_stop():                       # once the participant exists: SIGINT to this process
    deadline = time.monotonic() + 60
    while len(shm.shm_files(os.getpid())) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    held.append(len(shm.shm_files(os.getpid())))
    os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=look_then_stop, daemon=True).start()
code = runtime.run_nodes(classes, ['node', '--ros-args', '--params-file', sys.argv[1]])
print(code, held[0], len(shm.shm_files(os.getpid())))
'''


@pytest.mark.ros
@pytest.mark.parametrize('nodes', [1, 2])
def test_a_node_process_releases_its_dds_participant_before_it_exits(config_dir, tmp_path, nodes):
    """run_nodes destroys rclpy's context (and the Fast DDS participant with its shared
    memory) before it returns, not Fast DDS's static destructor at the process's exit,
    which deadlocked in 1 of 4 stops of 16 robot processes (runtime.release_ros)."""
    params = scenario.load(config_dir / 'fig4_disk_a1.yaml').write_params_file(tmp_path / 'params.yaml')
    r = subprocess.run([sys.executable, '-c', RELEASE, str(params), str(nodes)], capture_output=True, text=True,
                       timeout=120)
    code, held, left = map(int, r.stdout.split())
    assert (code, r.returncode) == (0, 0), r.stderr
    assert held >= 2 and left == 0, (held, left)    # the segment and its lock, then none


@pytest.mark.ros
def test_a_process_stuck_in_its_dds_teardown_is_killed_and_the_run_is_complete(config_dir, tmp_path):
    """A process whose nodes have stopped (messages acknowledged) but that does not get
    out of Fast DDS's teardown (its deadlock, simulated: the controller's process blocks
    after its ``teardown`` event, deaf to SIGINT and SIGTERM) is SIGKILLed after
    launch.TEARDOWN_LIMIT s, its shared memory removed, and the run -- the bag recorded
    last -- is complete, with one warning line."""
    from esdi_ros.core import recording
    from esdi_ros.nodes import runtime
    bag = tmp_path / 'bag'
    r = subprocess.run(ESDI + ['run', str(config_dir / 'fig4_disk_a1.yaml'), '--duration', '1', '--bag', str(bag),
                               '--run-dir', str(tmp_path / 'run'), '--no-progress'],
                       capture_output=True, text=True, timeout=180, env={**os.environ, runtime.TEARDOWN_HANG_ENV: 'controller'})
    assert r.returncode == 0, r.stderr
    warning = [x for x in r.stderr.splitlines() if 'warning' in x and 'teardown' in x]
    assert len(warning) == 1 and "process 'controller'" in warning[0] and 'the run is complete' in warning[0], r.stderr
    info = json.loads((tmp_path / 'run' / 'run.json').read_text())
    assert info['exit_codes']['controller'] == -9 and info['failed'] is None
    assert all(code == 0 for n, code in info['exit_codes'].items() if n != 'controller'), info['exit_codes']
    stop = info['stop']['controller']
    assert 'SIGKILL (teardown)' in stop and 'SIGKILL' not in stop, stop   # before the stop sequence's own SIGKILL
    assert info['removed_shm'] and not [f for f in info['removed_shm'] if os.path.exists(f)]
    assert not [pid for pid in info['pids'].values() if _alive(pid)]
    run = recording.read_run(bag)
    assert {rel: len(run[rel]) for rel in ('position', 'force')} == {'position': 200, 'force': 200}   # every step
