"""The session-end check of test/conftest.py: a test session that leaves a process running
or a Fast DDS shared-memory segment behind fails, names them and removes them (a pytest
session of its own on a test file written here, with this conftest)."""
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
from esdi_ros import launch
from esdi_ros.core import scenario

def test_sigkill_without_clean_up(tmp_path):
    sc = scenario.load({config!r})
    params = sc.write_params_file(tmp_path / 'params.yaml')
    p = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.highpass', '--ros-args', '--params-file', params])
    deadline = time.monotonic() + 60
    while len(launch.shm_files(p.pid)) < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    with open({locks!r}, 'w') as fh:
        fh.write('\\n'.join(sorted(launch.owned_shm(launch.shm_files(p.pid)))))
    time.sleep(0.5)                          # the watch has seen it
    p.kill()
    p.wait()

def test_process_left_running():
    p = subprocess.Popen(['sleep', '300'], start_new_session=True)
    with open({pidfile!r}, 'w') as fh:
        fh.write(str(p.pid))
    time.sleep(0.5)
'''


@pytest.mark.ros
def test_a_session_that_leaks_fails_and_is_cleaned_up(tmp_path, config_dir):
    shutil.copy(os.path.join(HERE, 'conftest.py'), tmp_path / 'conftest.py')
    locks, pidfile = tmp_path / 'locks.txt', tmp_path / 'pid.txt'
    (tmp_path / 'test_leaky.py').write_text(textwrap.dedent(LEAKY).format(
        config=str(config_dir / 'fig4_disk_a1.yaml'), locks=str(locks), pidfile=str(pidfile)))
    r = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', '--rootdir', str(tmp_path),
                        str(tmp_path / 'test_leaky.py')], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       env={**os.environ, 'ESDI_LEAKS_FATAL': '1',
                            'TMPDIR': str(tmp_path)})     # its ROS log dir, kept as it fails, in tmp_path
    assert r.returncode == 1, r.stdout + r.stderr
    assert '2 passed' in r.stdout and 'left behind by the test session' in r.stdout, r.stdout
    owned = locks.read_text().split()
    segment = [f for f in owned if not os.path.basename(f).startswith(('fastrtps_port', 'sem.'))]
    assert len(segment) == 2, owned                           # the participant's segment and its lock
    for f in segment:
        assert f'Fast DDS shared memory left behind (now removed): {f}' in r.stdout, r.stdout
    assert not [f for f in owned if os.path.exists(f)]
    pid = int(pidfile.read_text())
    assert f'process {pid} left running: sleep 300' in r.stdout, r.stdout
    time.sleep(0.2)
    from esdi_ros import launch
    assert not launch.process_running(pid)


def test_a_shared_port_file_nobody_uses_is_removed_and_one_in_use_is_kept():
    """launch.owned_shm + remove_stale_shm (what the launcher runs once its processes have
    ended): a port outside every domain's range (7000 + participant index, shared by the
    domains) that a process owned is removed with its mutex and lock when nobody uses it, and
    kept while a live process has it open.  The files are stand-ins made here with names no
    Fast DDS participant uses."""
    from esdi_ros import launch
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
        files = launch.owned_shm({stale + '_el', used + '_el'})
        assert files == set(made)
        removed = launch.remove_stale_shm(files)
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
