"""The classical extremum-seeking loop of Section 3 through the ROS 2 node graph:
siso_plant -> highpass (the source-seeking filter, unchanged) -> es_controller -> siso_plant,
started by the launcher (``esdi run``) with a probe node (at the end of this file) that
receives every sample of every topic.

Sample period: the scenarios (config/fig2_*.yaml, fig3_decay.yaml) use h = 0.1 s; these
graph tests run at h = 0.4 s (``/**.sample_rate=2.5``), the coarsest period the loader
allows (20 samples per 20 / (plant rate 2 1/s) = 10 s), to keep the runs short.  At
h = 0.4 s the digital loop still follows eq. (6) to 0.019 in theta_hat (measured in
test_paper_section3.py), and the outcomes are those at h = 0.1 s (checked offline below).
The horizons are shortened to where the outcome is decided (theta_hat offline, h = 0.4 s):
a = 0.4 is at the local maximum -0.505 from 2000 s on (2500 s run); a = 0.7 passes 0.6 on
its way to 0.78 at about 5600 s (6000 s run); the shrinking amplitude passes 0.5 at about
2700 s (3000 s run), in the basin of psi's maximizer 1.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from esdi_ros import launch
from esdi_ros.core import landscape, recording, scenario, simulate as sim
from esdi_ros.core.fields import Polynomial1D

# not `from conftest import CONFIG`: conftest sets ROS_DOMAIN_ID, and this file also runs as
# the probe process, which must stay in the domain the launcher gave it
CONFIG = Path(__file__).resolve().parents[1] / 'config'

pytestmark = pytest.mark.ros

RATE = ['/**.sample_rate=2.5']
FLOATS = ('signal', 'eta', 'signal_hp', 'theta', 'theta_hat', 'amplitude')


def run_graph(tmp_path, name, duration, mode=None, sets=(), compose=None):
    """Run the classical graph with the probe below (which the plant waits for and which
    ends itself once it has every sample, so no publisher is stopped before delivering).
    ``compose``: the launcher's (the probe always runs alone); the three long outcome runs
    below compose the graph into one process, which test_compose.py shows gives the
    separate graph's bits."""
    sc = scenario.load(CONFIG / name, RATE + [f'siso_plant.duration={duration}', *sets])
    if mode:
        sc = sc.with_values('siso_plant', mode=mode)
    out = tmp_path / 'probe.npz'
    probe = launch.NodeSpec('probe', argv=(sys.executable, str(Path(__file__).resolve())),
                            params={'steps': sc.steps, 'out': str(out)}, wait=True, ends_itself=True)
    # a domain of its own (free ports), not the session's: no other run can be heard
    domain = launch.choose_domain_id(env={})
    res = launch.Graph(sc, [probe], run_dir=tmp_path / 'run', domain_id=domain, progress=False, compose=compose).run()
    res.check()
    with np.load(out) as z:
        return sc, res, dict(z)


def last_period_mean(x, sc):
    return float(np.mean(x[-int(round(sc.dither_period() / sc.h)):]))


def assert_equals_simulate(sc, res, got):
    """Every recorded sample equals esdi simulate's (the offline digital loop) bit for bit:
    the nodes call the kernels of its compiled loop es_run in its order."""
    ref = sim.run_digital(sc)
    n = sc.steps
    for t, name in (('theta_hat', 'theta_hat'), ('theta', 'theta'), ('amplitude', 'a'), ('signal', 'y'),
                    ('eta', 'eta'), ('signal_hp', 'y_hp')):
        m = min(len(got[t]), n)
        bad = np.nonzero(got[t][:m] != ref.data[name][:m])[0]
        assert len(got[t]) == n and not bad.size, \
            f'{t}: {len(got[t])} of {n} samples received, first difference at {bad[:1]}'
    assert np.array_equal(got['state'][:, :2], ref.x) and np.all(got['state'][:, 2] == 0.0)
    assert np.array_equal(got['state_stamp'], [recording.step_stamp_ns(k, sc.h) for k in range(n)])
    assert res.summary['final_state'] == ref.final['x'].tolist()
    return ref


def test_outcomes_at_h04_are_those_at_h01():
    # offline: the shortened graph runs below decide the same outcomes at both periods
    for name, duration in (('fig2_a04.yaml', 2500.0), ('fig2_a07.yaml', 6000.0), ('fig3_decay.yaml', 3000.0)):
        fine_sc, sc = scenario.load(CONFIG / name), scenario.load(CONFIG / name, RATE)
        fine = sim.run_digital(fine_sc, duration=duration)
        coarse = sim.run_digital(sc, duration=duration)
        # measured differences 0.001 .. 0.003 (a first-order hold error); 0.02 is 1/25 of
        # the distance between psi_bar's maxima
        assert abs(last_period_mean(fine.theta_hat, fine_sc) - last_period_mean(coarse.theta_hat, sc)) < 0.02


def test_a04_stays_at_the_local_maximum_of_psi_bar(tmp_path):
    sc, res, got = run_graph(tmp_path, 'fig2_a04.yaml', 2500.0, compose='single')
    assert_equals_simulate(sc, res, got)
    local = min(p.q[0] for p in landscape.analyze_1d(Polynomial1D(), 0.4).maxima)    # -0.4985
    assert abs(last_period_mean(got['theta_hat'], sc) - local) < 0.03
    assert np.all(got['amplitude'] == 0.4)


def test_a07_leaves_the_local_maximum(tmp_path):
    sc, res, got = run_graph(tmp_path, 'fig2_a07.yaml', 6000.0, compose='single')
    assert_equals_simulate(sc, res, got)
    # Assumption 3 holds for a = 0.7 (one critical point, 0.779): past 0.6 theta_hat is on
    # its way there, 1.1 m from the local maximum of psi at -0.6
    only = landscape.analyze_1d(Polynomial1D(), 0.7)
    assert only.holds
    th = got['theta_hat']
    assert th[-1] > 0.6 and last_period_mean(th, sc) < only.maximizer[0] + 0.05


def test_shrinking_amplitude_heads_for_the_global_maximizer(tmp_path):
    sc, res, got = run_graph(tmp_path, 'fig3_decay.yaml', 3000.0, compose='single')
    assert_equals_simulate(sc, res, got)
    t = np.arange(sc.steps) * sc.h
    # a_k = a(0) exp(-eps^2 h)^k = a(0) exp(-eps^2 t_k) up to rounding (k <= 7500 products)
    assert np.max(np.abs(got['amplitude'] - np.exp(-1e-4 * t))) < 1e-12
    assert last_period_mean(got['theta_hat'], sc) > 0.5


def test_realtime_mode_runs_the_classical_graph(tmp_path):
    # 300 steps at 2.5 Hz x 100 real-time factor: 250 steps/s, 1.2 s of wall time
    sc, res, got = run_graph(tmp_path, 'fig2_a04.yaml', 120.0, mode='realtime',
                             sets=['siso_plant.real_time_factor=100.0'])
    s = res.summary
    assert s['mode'] == 'realtime' and s['steps'] == 300 and 'late_steps' in s
    assert len(got['theta']) == 300 and len(got['state']) == 300
    assert np.isfinite(s['final_theta'])


def test_esdi_run_reports_the_classical_final_state(capsys):
    from esdi_ros import cli
    argv = ['run', str(CONFIG / 'fig2_a07.yaml'), '--duration', '200', '--set', RATE[0], '--no-progress',
            '--domain-id', str(launch.choose_domain_id(env={}))]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    ref = sim.run_digital(scenario.load(CONFIG / 'fig2_a07.yaml', RATE), duration=200.0)
    x = ref.final['x']
    # the report prints x with 6 significant digits
    assert f'final state      x = ({x[0]:.6g}, {x[1]:.6g})' in out


@pytest.mark.parametrize('node, args, message', [
    ('es_controller', ['-p', 'epsilon:=-1.0'], 'epsilon = -1.0: expected a floating-point number > 0'),
    ('es_controller', ['-p', 'amplitude:=1'], 'amplitude'),
    ('siso_plant', ['-p', 'field.type:=paper_eq36'], "the siso_plant's output map psi is 1-D"),
    ('siso_plant', ['-p', 'initial_state:=[1.0]'], 'initial_state'),
])
def test_nodes_reject_bad_parameters(node, args, message):
    import subprocess
    env = {**__import__('os').environ, 'ROS_DOMAIN_ID': str(launch.choose_domain_id(env={}))}
    p = subprocess.run([sys.executable, '-m', f'esdi_ros.nodes.{node}', '--ros-args', *args],
                       capture_output=True, text=True, timeout=60, env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and message in lines[0], p.stderr
    assert lines[0].startswith(f'{node}: error: ')


# --- the probe: run as a script by run_graph (not collected by pytest) -------------------------

def probe_main():
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from std_msgs.msg import Float64

    from esdi_ros.nodes.messages import data_qos, stamp_ns
    from esdi_ros.nodes.readiness import ReadyReporter
    from esdi_ros.nodes.runtime import make_executor

    class Probe(Node):
        """Subscribes every topic of the classical graph (queues as deep as the run) and
        takes part in the readiness handshake; saves and exits once it has every sample."""

        def __init__(self):
            super().__init__('probe')
            self.steps = self.declare_parameter('steps', 0).value
            self.out = self.declare_parameter('out', '').value
            qos = data_qos()
            qos.depth = self.steps + 10
            self.data = {t: [] for t in (*FLOATS, 'state')}
            self.data['state_stamp'] = []
            for t in FLOATS:
                self.create_subscription(Float64, t, lambda m, t=t: self.data[t].append(m.data), qos)
            self.create_subscription(PointStamped, 'state', self.on_state, qos)
            self.reporter = ReadyReporter(self)

        def on_state(self, m):
            self.data['state'].append((m.point.x, m.point.y, m.point.z))
            self.data['state_stamp'].append(stamp_ns(m.header.stamp))

        @property
        def done(self):
            return all(len(v) >= self.steps for v in self.data.values())

    rclpy.init(args=sys.argv)
    node = Probe()
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        arrays = {t: np.array(v) for t, v in node.data.items()}
        np.savez(node.out, **arrays)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(probe_main())
