"""The safeguards of test/conftest.py, most in a pytest session of its own on a test file
written here, with that conftest: a session that leaves a process running or a Fast DDS
shared-memory segment behind fails, names them and removes them; each test has its own
ROS domain and its leftover processes are its error; a hang is stopped (pytest-timeout,
the hard stop past it, the session's timer and its budget)."""
import os
import shutil
import subprocess
import sys
import textwrap
import time

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))

LEAKY = '''
import os, signal, subprocess, sys, time
import pytest
from esdi_ros import launch, shm
from esdi_ros.core import scenario

def test_sigkill_without_clean_up(tmp_path):
    sc = scenario.load({config!r})
    params = sc.write_params_file(tmp_path / 'params.yaml')
    p = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.highpass', '--ros-args', '--params-file', params])
    deadline = time.monotonic() + 60
    while len(shm.shm_files(p.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    with open({locks!r}, 'w') as fh:
        fh.write('\\n'.join(sorted(shm.owned_shm(shm.shm_files(p.pid)))))
    time.sleep(0.5)                          # the watch has seen it
    p.kill()
    p.wait()

def test_process_left_running():
    p = subprocess.Popen(['sleep', '300'], start_new_session=True)
    with open({pidfile!r}, 'w') as fh:
        fh.write(str(p.pid))
    time.sleep(0.5)

@pytest.fixture(scope='module')
def module_process():
    p = subprocess.Popen(['sleep', '301'], start_new_session=True)
    with open({module_pidfile!r}, 'w') as fh:
        fh.write(str(p.pid))
    time.sleep(0.5)

def test_with_a_module_fixture_left_running(module_process):
    pass
'''


@pytest.mark.ros
def test_a_session_that_leaks_fails_and_is_cleaned_up(tmp_path, config_dir):
    """The SIGKILLed node's segment is found at the session's end; the process a test left
    is an error of that test (conftest.own_domain), and the one a module fixture left, whose
    tests have no claim on it, fails the session."""
    shutil.copy(os.path.join(HERE, 'conftest.py'), tmp_path / 'conftest.py')
    locks, pidfile, module_pidfile = tmp_path / 'locks.txt', tmp_path / 'pid.txt', tmp_path / 'module-pid.txt'
    (tmp_path / 'test_leaky.py').write_text(textwrap.dedent(LEAKY).format(
        config=str(config_dir / 'fig4_disk_a1.yaml'), locks=str(locks), pidfile=str(pidfile),
        module_pidfile=str(module_pidfile)))
    r = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '--rootdir', str(tmp_path),
                        str(tmp_path / 'test_leaky.py')], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       env={**os.environ, 'ESDI_LEAKS_FATAL': '1', 'ESDI_TEST_LEFTOVER_GRACE': '1',
                            'TMPDIR': str(tmp_path)})     # its ROS log dir, kept as it fails, in tmp_path
    assert r.returncode == 1, r.stdout + r.stderr
    # 3 passed: the test that left a process passed, its teardown (conftest.own_domain) is the error
    assert '3 passed, 1 error' in r.stdout and 'left behind by the test session' in r.stdout, r.stdout
    owned = locks.read_text().split()
    segment = [f for f in owned if not os.path.basename(f).startswith(('fastrtps_port', 'sem.'))]
    assert len(segment) == 2, owned                           # the participant's segment and its lock
    for f in segment:
        assert f'Fast DDS shared memory left behind (now removed): {f}' in r.stdout, r.stdout
    assert not [f for f in owned if os.path.exists(f)]
    pid, module_pid = int(pidfile.read_text()), int(module_pidfile.read_text())
    assert 'ERROR at teardown of test_process_left_running' in r.stdout, r.stdout
    assert f'1 process(es) this test started still ran 1 s after it (now killed): {pid} [S ' in r.stdout, r.stdout
    assert f'process {module_pid} left running: sleep 301' in r.stdout, r.stdout
    assert f'process {pid} left running' not in r.stdout, r.stdout
    time.sleep(0.2)
    from esdi_ros import launch
    assert not launch.process_running(pid) and not launch.process_running(module_pid)


def test_a_shared_port_file_nobody_uses_is_removed_and_one_in_use_is_kept():
    """shm.owned_shm + remove_stale_shm (what the launcher runs once its processes have
    ended): a port outside every domain's range (7000 + participant index, shared by the
    domains) that a process owned is removed with its mutex and lock when nobody uses it, and
    kept while a live process has it open.  The files are stand-ins made here with names no
    Fast DDS participant uses."""
    from esdi_ros import shm
    tag = f'{os.getpid() % 1000:03d}'
    stale, used = f'/dev/shm/fastrtps_port69{tag}', f'/dev/shm/fastrtps_port68{tag}'
    made = []
    for base in (stale, used):
        name = os.path.basename(base)
        for f in (base, base + '_el', f'/dev/shm/sem.{name}_mutex'):
            with open(f, 'w') as fh:
                fh.write('x')
            made.append(f)
    holder = subprocess.Popen(['sleep', '60'], stdin=open(used, 'rb'))      # a live user of `used`
    try:
        files = shm.owned_shm({stale + '_el', used + '_el'})
        assert files == set(made)
        removed = shm.remove_stale_shm(files)
        assert sorted(removed) == sorted([stale, stale + '_el', f'/dev/shm/sem.{os.path.basename(stale)}_mutex'])
        assert os.path.exists(used)
    finally:
        holder.kill()
        holder.wait()
        for f in made:
            if os.path.exists(f):
                os.unlink(f)


def test_run_directories_go_under_ros_log_dir(tmp_path, monkeypatch):
    from esdi_ros import launch
    from esdi_ros.core.errors import EsdiError
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'logs'))
    d = launch.new_run_dir()
    assert d.parent == tmp_path / 'logs' and d.name.startswith('esdi-run-') and d.is_dir()
    (tmp_path / 'file').write_text('')
    monkeypatch.setenv('ROS_LOG_DIR', str(tmp_path / 'file' / 'logs'))
    with pytest.raises(EsdiError, match=r"ROS_LOG_DIR = '.*file/logs': cannot create it"):
        launch.new_run_dir()


ISOLATED = '''
import os, time
import pytest

def test_first():
    import conftest
    with open({out!r}, 'a') as fh:
        fh.write(f"{{conftest.SESSION_DOMAIN}}\\n{{os.environ['ROS_DOMAIN_ID']}}\\n")

@pytest.mark.timeout(2)
def test_hangs():
    time.sleep(60)

def test_after_the_hang():
    with open({out!r}, 'a') as fh:
        fh.write(os.environ['ROS_DOMAIN_ID'] + '\\n')
'''


def _nested_session(tmp_path, body: str, **env):
    shutil.copy(os.path.join(HERE, 'conftest.py'), tmp_path / 'conftest.py')
    (tmp_path / 'test_nested.py').write_text(textwrap.dedent(body))
    return subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '--rootdir', str(tmp_path),
                           str(tmp_path / 'test_nested.py')], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path, env={**os.environ, 'TMPDIR': str(tmp_path), **env})


def test_each_test_has_its_own_domain_and_a_hang_fails_only_its_test(tmp_path):
    """conftest.own_domain: two tests see different ROS_DOMAIN_IDs, neither the session's;
    a test that hangs is stopped by pytest-timeout and the session goes on to the next."""
    out = tmp_path / 'domains.txt'
    r = _nested_session(tmp_path, ISOLATED.format(out=str(out)))
    assert r.returncode == 1 and '1 failed, 2 passed' in r.stdout, r.stdout + r.stderr
    assert 'FAILED test_nested.py::test_hangs - Failed: Timeout (>2.0s) from pytest-timeout.' in r.stdout, r.stdout
    session, *domains = [int(d) for d in out.read_text().split()]
    assert len(domains) == 2 and len({session, *domains}) == 3 and all(1 <= d <= 200 for d in domains), \
        (session, domains)


BLOCKED = """
import signal, time
import pytest

@pytest.mark.timeout(1)
def test_blocked_where_sigalrm_cannot_reach():
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})   # as a call blocked in C code
    time.sleep(60)

def test_never_reached():
    pass
"""


def test_a_test_blocked_past_its_timeout_ends_the_session_with_its_tracebacks(tmp_path):
    """conftest._hard_stop: SIGALRM blocked, pytest-timeout cannot stop the test; 1 s
    (ESDI_TEST_HARD_MARGIN) after its 1 s limit the session ends, naming the test and
    showing where its thread waits, instead of running to CI's limit."""
    t0 = time.monotonic()
    r = _nested_session(tmp_path, BLOCKED, ESDI_TEST_HARD_MARGIN='1')
    assert r.returncode == 1 and time.monotonic() - t0 < 40, r.stdout + r.stderr
    assert ('test_nested.py::test_blocked_where_sigalrm_cannot_reach: still running 2 s after its start, past '
            'its timeout') in r.stderr, r.stderr
    assert 'in test_blocked_where_sigalrm_cannot_reach' in r.stderr, r.stderr      # its thread's traceback
    assert 'passed' not in r.stdout, r.stdout


def test_a_session_past_its_hard_limit_ends_whatever_it_does(tmp_path):
    """No pytest-timeout limit (0) and SIGALRM blocked: the session's own timer (1.2 s,
    ESDI_TEST_SESSION_HARD_MIN) ends it."""
    body = BLOCKED.replace('@pytest.mark.timeout(1)', '@pytest.mark.timeout(0)')
    r = _nested_session(tmp_path, body, ESDI_TEST_SESSION_HARD_MIN='0.02')
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'the test session: still running 1.2 s after its start' in r.stderr, r.stderr
    assert 'in test_blocked_where_sigalrm_cannot_reach' in r.stderr, r.stderr


def test_a_session_over_its_budget_stops_before_the_next_test(tmp_path):
    r = _nested_session(tmp_path, 'def test_one():\n    pass\n', ESDI_TEST_BUDGET_MIN='0')
    assert r.returncode == 1, r.stdout + r.stderr
    assert 'more than its budget of 0 (ESDI_TEST_BUDGET_MIN): stopped before the next test' in r.stdout, r.stdout
    assert 'passed' not in r.stdout, r.stdout


def test_a_domain_with_a_port_file_left_in_dev_shm_is_not_handed_out(monkeypatch):
    """conftest.Domains skips a domain of whose ports /dev/shm holds a file (one a killed
    process may have left locked) and one whose discovery port some process has bound."""
    import socket
    from conftest import Domains
    from esdi_ros import shm
    domains = Domains(session_domain=0)
    domains.order = [150, 151, 152]
    port_file = f'/dev/shm/fastrtps_port{7400 + 250 * 150 + 11}'
    assert not os.path.exists(port_file)
    with open(port_file, 'w'), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('0.0.0.0', 7400 + 250 * 151 + 10))
        try:
            assert shm.port_files(shm.domain_ports(150)) == {port_file}
            assert [domains.take(), domains.take()] == [152, 152]
        finally:
            os.unlink(port_file)
    assert domains.take() == 150
