"""The plant's realtime loop (nodes/stepping.py): a thread that sleeps to absolute deadlines,
optionally under SCHED_FIFO (``plant.rt_priority``).

Timing quality (late steps, force age) is machine-dependent and measured by bench/graph.py;
these tests check behaviour: deadlines are absolute (no drift), the run completes and
reports its priority, a refused priority is one warning line, and a bad priority is
refused before anything starts.
"""
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from esdi_ros import launch
from esdi_ros.nodes import stepping

CONFIG = Path(__file__).resolve().parents[1] / 'config'
ESDI = [sys.executable, '-m', 'esdi_ros.cli']
FIG4 = str(CONFIG / 'fig4_disk_a1.yaml')


def test_sleep_until_is_absolute():
    """100 deadlines 2 ms apart from one start: the wake-ups do not drift (a relative sleep
    accumulates its overshoot; an absolute one does not).  The last wake-up must be within
    20 ms of its deadline (scheduling noise on a loaded 2-core machine), never before it."""
    t0 = time.monotonic()
    late = []
    for k in range(1, 101):
        deadline = t0 + k * 0.002
        stepping.sleep_until(deadline)
        now = time.monotonic()
        assert now >= deadline - 1e-6
        late.append(now - deadline)
    assert late[-1] < 0.020, late[-1]


def test_request_realtime_without_permission(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    assert stepping.request_realtime(0) is None                 # not asked: nothing to refuse
    assert stepping.request_realtime(50) == 'Operation not permitted'


def _may_sched_fifo(priority: int) -> bool:
    """Whether this process may ask for SCHED_FIFO: CAP_SYS_NICE (bit 23 of CapEff) or an
    RLIMIT_RTPRIO of at least ``priority`` (the kernel's rule; checked without changing
    this process's scheduling)."""
    import resource
    caps = next(int(line.split()[1], 16) for line in open('/proc/self/status') if line.startswith('CapEff:'))
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    return bool(caps & (1 << 23)) or soft == resource.RLIM_INFINITY or soft >= priority


def _run(args, tmp_path, prefix=()):
    env = {**os.environ, 'ROS_DOMAIN_ID': str(launch.choose_domain_id(env={}))}
    run_dir = tmp_path / 'run'
    p = subprocess.run([*prefix, *ESDI, 'run', FIG4, '--mode', 'realtime', '--set', 'plant.duration=1.0',
                        '--no-progress', '--json', '--run-dir', str(run_dir), *args],
                       capture_output=True, text=True, timeout=120, env=env)
    return p, run_dir


@pytest.mark.ros
@pytest.mark.parametrize('compose', ['separate', 'single'])
def test_realtime_with_rt_priority_completes(tmp_path, compose):
    p, _ = _run(['--set', 'plant.rt_priority=20', '--compose', compose], tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s['mode'] == 'realtime' and s['steps'] == 200 and s['rt_priority'] == 20
    assert s['rt_priority_applied'] is _may_sched_fifo(20)
    # the thread of the callbacks (composed: the whole chain) just below the stepping thread
    assert s['rt_callbacks_priority'] == (19 if _may_sched_fifo(20) else 0)
    assert s['achieved_rate_hz'] == pytest.approx(200.0, rel=0.05)
    assert 0.0 <= s['late_fraction'] <= 1.0 and s['force_age_mean_samples'] >= 0.0


@pytest.mark.ros
@pytest.mark.skipif(shutil.which('setpriv') is None, reason='setpriv (util-linux) is not installed')
def test_rt_priority_without_permission_warns_and_runs(tmp_path):
    """Without CAP_SYS_NICE (setpriv drops it; RLIMIT_RTPRIO is 0) SCHED_FIFO is refused:
    one warning line in the plant's log, normal scheduling, the run completes."""
    probe = subprocess.run(['setpriv', '--bounding-set=-sys_nice', 'true'], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f'setpriv cannot drop CAP_SYS_NICE here: {probe.stderr.decode().strip()}')
    p, run_dir = _run(['--set', 'plant.rt_priority=50'], tmp_path,
                      prefix=['setpriv', '--bounding-set=-sys_nice', '--'])
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s['rt_priority'] == 50 and s['rt_priority_applied'] is False and s['steps'] == 200
    assert s['rt_callbacks_priority'] == 0
    warnings = [line for line in (run_dir / 'plant.log').read_text().splitlines() if 'SCHED_FIFO' in line]
    assert len(warnings) == 1 and 'rt_priority = 50: SCHED_FIFO refused' in warnings[0] and 'normal scheduling' in warnings[0]


@pytest.mark.parametrize('value', ['100', '-1', '1.5'])
def test_rt_priority_out_of_range_is_refused_before_starting(tmp_path, value):
    run_dir = tmp_path / 'never'
    p = subprocess.run(ESDI + ['run', FIG4, '--set', f'plant.rt_priority={value}', '--run-dir', str(run_dir)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and f'plant.rt_priority = {value}: expected an integer >= 0 and <= 99' in lines[0], lines
    assert not run_dir.exists()
