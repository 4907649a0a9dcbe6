"""The benchmarks (bench/*.py) run at a tiny size and print their whole tables: exit code
0, every row label, finite positive numbers in every row, the session's ROS_DOMAIN_ID
kept, and no process of theirs left behind.  Behaviour only: no timing is checked."""
import math
import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
NUMBER = re.compile(r'[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?')


def run_bench(script, *args) -> str:
    before = leftovers()
    out = subprocess.run([sys.executable, f'bench/{script}', *map(str, args)], cwd=ROOT, capture_output=True,
                         text=True, timeout=180)
    assert out.returncode == 0, f'{script} exited with {out.returncode}:\n{out.stdout}\n{out.stderr[-4000:]}'
    left = sorted(set(leftovers()) - set(before))
    assert not left, f'{script} left processes behind: {left}'
    return out.stdout


def leftovers() -> list:
    """Processes of this session's ROS domain that a bench starts (bench helpers, ROS
    nodes, busy loops), by command line."""
    domain = f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}'.encode()
    found = []
    for d in pathlib.Path('/proc').iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            env = (d / 'environ').read_bytes().split(b'\0')
            cmd = (d / 'cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace')
        except OSError:
            continue
        if domain in env and any(k in cmd for k in ('bench/', '--ros-args', 'while True')):
            found.append(f'{d.name} {cmd}')
    return sorted(found)


def row(stdout: str, label: str, columns: int) -> list:
    """The numbers of the table row ``label`` (the text after the label); at least
    ``columns`` of them, all finite."""
    m = re.search(rf'^\s*{re.escape(label)}\s+(?=[-+=(\d])(.*)$', stdout, re.M)
    assert m, f'no row {label!r} in:\n{stdout}'
    assert not re.search(r'\b(nan|inf)\b', m[1], re.I), m[0]
    values = [float(x) for x in NUMBER.findall(m[1])]
    assert len(values) >= columns and all(math.isfinite(v) for v in values), m[0]
    return values


def test_offline_bench():
    out = run_bench('offline.py', '--steps', 200, '--repeat', 1, '--batch', 16, '--batch-duration', 1,
                    '--sweep', 16, '--sweep-duration', 1)
    assert '200 steps of h = 0.005 s' in out and 'x digital' in out
    rows = {k: row(out, k, 5) for k in ('digital (compiled loop)', 'digital (interpreted)',
                                         'RK45 anchor (plain floats)', 'solve_ivp RK45 (project rhs)')}
    assert all(v[0] > 0 and v[1] > 0 and v[2] > 0 for v in rows.values())
    assert rows['digital (compiled loop)'][2] == 1.0                  # the reference of the ratios
    assert row(out, 'batch:', 3)[:2] == [16, 200]
    for label in ('run_batch', 'bare kernel', 'run_batch / bare kernel', 'dask 1 worker / dask 2 workers'):
        assert row(out, label, 1)[0] > 0, label
    assert row(out, 'local batch', 3)[1] > 0                          # (threads), seconds, rate
    for label in ('dask 1 worker', 'dask 2 workers'):
        assert row(out, label, 2)[0] > 0, label                       # seconds, rate
    assert row(out, 'goals: digital / RK45 anchor', 1)[0] > 0
    assert row(out, 'goal: 2 Dask workers / 1 =', 1)[0] > 0


@pytest.mark.ros
def test_recorder_bench():
    out = run_bench('recorder.py', '--steps', 200, '--repeat', 1, '--size-seconds', 2)
    assert f'ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}' in out
    assert row(out, 'mcap_only', 2)[0] > 0
    for label in ('bare_subscriber', 'recorder'):
        v = row(out, label, 4)
        assert v[0] > 0 and v[2] == 0, f'{label}: {v}'             # msgs/s, ..., 0 lost
    assert row(out, 'recorder / mcap only', 1)[0] > 0
    assert row(out, 'recorder / bare subscriber', 1)[0] > 0
    assert row(out, 'bag size:', 2)[0] > 0


@pytest.mark.ros
@pytest.mark.slow
def test_graph_bench():
    out = run_bench('graph.py', '--steps', 200, '--repeat', 1, '--realtime', 0.3)
    assert f'ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}' in out
    assert 'ratio to ring' in out and 'ratio to 1-process' in out
    lock = {k: row(out, k, 3) for k in ('bare 4-process ring', 'bare 4-process graph', 'bare 4-process graph + node work',
                                        'bare 1-process graph',
                                        'graph separate',
                                        'graph composed (groups)', 'graph composed (single, DDS)',
                                        'graph composed (single)')}
    assert all(v[0] > 0 and v[1] > 0 and v[2] > 0 for v in lock.values())   # steps/s and both ratios
    assert lock['bare 4-process ring'][1] == 1.0 and lock['bare 1-process graph'][2] == 1.0
    goal = row(out, 'goal: graph separate / bare 4-process ring =', 4)   # median, 0.70, runs, range
    assert goal[0] > 0 and goal[0] == pytest.approx(lock['graph separate'][1], abs=0.006)   # one run: the table's
    floor = row(out, 'floor: bare 4-process graph / bare 4-process ring =', 6)   # ratio, range, with work, range
    assert floor[0] == pytest.approx(lock['bare 4-process graph'][1], abs=0.006)   # one run: the table's ratio
    assert floor[3] == pytest.approx(lock['bare 4-process graph + node work'][1], abs=0.006)

    assert 'late_fraction' in out and 'force_age_mean' in out
    for label, rate in (('bare timer 200 Hz', 200), ('bare timer 200 Hz, 2 busy', 200),
                        ('bare deadline 1 kHz rt 50', 1000), ('bare deadline 1 kHz rt 50, 2 busy', 1000)):
        v = row(out, label, 5)                        # target, achieved, ratio, late_fraction, max lag
        assert v[0] == rate and v[1] > 0 and v[2] > 0 and 0 <= v[3] <= 1
    for label, rate in (('graph 200 Hz', 200), ('graph 200 Hz, 2 busy', 200), ('graph 1 kHz', 1000),
                        ('graph 1 kHz, 2 busy', 1000), ('graph 200 Hz rt 50', 200), ('graph 200 Hz rt 50, 2 busy', 200),
                        ('composed 1 kHz rt 50, 2 busy', 1000)):
        v = row(out, label, 7)                        # ... and force_age mean, max (samples)
        assert v[0] == rate and v[1] > 0 and v[2] > 0 and 0 <= v[3] <= 1 and v[5] >= 0 and v[6] >= 0
    goals = [line for line in out.splitlines() if line.strip().startswith('goal: ')]
    assert any('separate 200 Hz, 2 busy' in g and 'with plant.rt_priority 50' in g for g in goals), goals
    assert any('composed 1 kHz rt 50, 2 busy' in g and 'force_age_mean' in g for g in goals), goals


@pytest.mark.ros
def test_soak_bench():
    out = run_bench('soak.py', '--steps', 2000, '--minutes', 0.1, '--sample', 1, '--warmup', 2)
    assert f'ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}' in out
    assert '2000 steps of h = 0.005 s' in out
    v = row(out, 'run_digital', 5)                     # load s, wall s, compute s, steps/s, peak RSS MB
    assert v[2] > 0 and v[3] > 0 and v[4] > 0
    assert 'finite: yes' in out
    # every process of the graph (the recorder's included) and the launcher, each sampled
    for name in ('plant', 'sensor', 'highpass', 'controller', 'recorder', 'launcher'):
        base, last, peak, _growth, samples = row(out, name, 5)[:5]
        assert 0 < base <= peak and 0 < last <= peak and samples >= 2, name
    assert row(out, 'goal: largest growth =', 1)
    steps = 1200                                        # 0.1 min at 200 Hz
    for topic in ('/position', '/velocity', '/signal', '/eta', '/signal_hp', '/force'):
        assert row(out, topic, 5)[:5] == [steps, 0, 0, 0, 0], topic     # count, - steps, missing, dup., off grid
    assert row(out, '/clock', 5)[0] in (steps, steps + 1)
    assert 'complete: yes' in out


def test_soak_complete_counts():
    """The soak's completeness rule: one message per step on every topic, /clock may
    have the plant's final t_N too; a lost or an extra message fails."""
    sys.path.insert(0, str(ROOT / 'bench'))
    try:
        import soak
    finally:
        sys.path.remove(str(ROOT / 'bench'))
    assert soak.complete({'/clock': 11, '/position': 10}, 10)
    assert soak.complete({'/clock': 10, '/position': 10}, 10)
    assert not soak.complete({'/clock': 11, '/position': 9}, 10)
    assert not soak.complete({'/clock': 10, '/position': 11}, 10)
    assert not soak.complete({}, 10)
    assert soak.growth_rows({'p': [(0.0, 1000), (5.0, 2000), (10.0, 2100)]}, 5.0) == \
        [('p', 2000 / 1024, 2100 / 1024, 2100 / 1024, 0.05, 3)]


@pytest.mark.ros
def test_fleet_bench():
    out = run_bench('fleet.py', '--robots', '2', '--steps', 100, '--repeat', 1)
    for n in (2,):
        for mode in ('separate', 'robot', 'single'):
            m = re.search(rf'^\s+{n}\s+{mode}\s+(.*)$', out, re.M)
            assert m, f'no row {n} {mode} in:\n{out}'
            values = [float(x) for x in NUMBER.findall(m[1])]
            assert len(values) == 3 and all(v > 0 and math.isfinite(v) for v in values), m[0]
    if 'skipped: network namespaces' not in out:
        assert row(out, 'one host (both halves here)', 1)[0] > 0
        assert row(out, 'two hosts (netns + veth)', 1)[0] > 0
        assert row(out, 'two hosts / one host', 1)[0] > 0
