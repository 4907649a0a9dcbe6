"""Each node starts from a scenario file, declares its parameters from the core's table
(type, description with unit, range, read-only), rejects bad values at start-up with one
line and exit code 2, and refuses invalid run-time changes with a reason."""
import math
import subprocess
import sys
import time

import pytest

from esdi_ros.core import scenario
from esdi_ros.core.params import specs_for

pytestmark = pytest.mark.ros

NODES = ('plant', 'sensor', 'highpass', 'controller')


def start(node, *ros_args, **kw):
    return subprocess.Popen([sys.executable, '-m', f'esdi_ros.nodes.{node}', '--ros-args', *ros_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def run_node(node, *ros_args, timeout=60):
    p = start(node, *ros_args)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def bad_file(tmp_path, node, body: str):
    path = tmp_path / f'{node}.yaml'
    path.write_text(f'{node}:\n  ros__parameters:\n' + ''.join(f'    {line}\n' for line in body.splitlines()))
    return str(path)


# (node, params-file body, the error line the node must print)
BAD = [
    ('plant', 'mass: 1', 'plant: error: mass = 1: expected a floating-point number > 0 [kg] (write 1.0: '
     'an integer here makes an integer parameter)'),
    ('plant', 'initial_position: [1.0, 2.0, 3.0]', 'plant: error: initial_position = [1.0, 2.0, 3.0]: expected '
     'a list of floating-point numbers of length 2 [m]'),
    ('plant', 'mode: fast', "plant: error: mode = 'fast': expected one of 'lockstep', 'realtime'"),
    ('sensor', 'noise_std: -0.5', 'sensor: error: noise_std = -0.5: expected a floating-point number >= 0 '
     '[signal units]'),
    ('sensor', 'field: {type: paper_eq36, radius: 2.0}', 'sensor: error: field.radius: unknown parameter; '
     'sensor declares: field.base, field.length, field.ripple, field.type, field.wavenumber, noise_seed, '
     'noise_std, use_sim_time'),
    # 0 is inside rclpy's closed FloatingPointRange [0, max]; the open bound is Spec.validate's
    ('highpass', 'omega_h: 0.0', 'highpass: error: omega_h = 0.0: expected a floating-point number > 0 [rad/s]'),
    ('highpass', 'eta0: nan', 'highpass: error: eta0 = nan: expected a floating-point number [signal units] '
     '(not finite)'),
    ('controller', "epsilon: 'small'", "controller: error: epsilon = 'small': expected a floating-point number > 0 [s]"),
    ('controller', 'manifold: {type: ellipse, radius: 1.0}', 'controller: error: manifold.radius: unknown '
     'parameter; controller declares: c, epsilon, hold_average, manifold.rotation, manifold.semi_axes, '
     'manifold.type, marker_period, marker_points, mu, phase, sample_rate, use_sim_time'),
]


@pytest.mark.parametrize('node,body,line', BAD, ids=[f'{n}-{b.split(":")[0]}' for n, b, _ in BAD])
def test_bad_parameter_is_one_line_and_exit_2(tmp_path, node, body, line):
    rc, out, err = run_node(node, '--params-file', bad_file(tmp_path, node, body))
    assert rc == 2, (out, err)
    assert 'Traceback' not in err + out
    assert err.strip().splitlines() == [line]


def test_missing_params_file_is_one_line(tmp_path):
    rc, out, err = run_node('sensor', '--params-file', str(tmp_path / 'nope.yaml'))
    assert rc == 2 and 'Traceback' not in err
    assert err.strip().splitlines() == [f'sensor: error: --params-file {tmp_path / "nope.yaml"}: no such file']


def _spin(executor, future, timeout=30.0):
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    assert future.done(), 'no answer from the node'
    return future.result()


def test_nodes_declare_their_table_and_refuse_runtime_changes(config_dir):
    """Start the four nodes by hand from config/fig4_disk_a1.yaml (its /** sample_rate reaches
    nodes that do not declare it: no error), read every parameter's descriptor and value
    over the parameter services, and try changes that must be refused."""
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter, parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    cfg = config_dir / 'fig4_disk_a1.yaml'
    sc = scenario.load(cfg)
    # the plant must stay idle (it waits for a node that never comes) and up (a long start_timeout)
    idle = ['-p', 'start_timeout:=120.0', '-p', 'wait_for:=[nobody]']
    procs = {n: start(n, '--params-file', str(cfg), *(idle if n == 'plant' else [])) for n in NODES}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('param_probe', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        for name in NODES:
            cl = AsyncParameterClient(node, name)
            deadline = time.monotonic() + 60
            while not cl.services_are_ready() and time.monotonic() < deadline:
                assert procs[name].poll() is None, procs[name].communicate()
                ex.spin_once(timeout_sec=0.1)
            assert cl.services_are_ready(), f'{name}: no parameter services'
            values = dict(sc.values[name], **({'start_timeout': 120.0, 'wait_for': ('nobody',)} if name == 'plant'
                                              else {}))
            specs = {s.name: s for s in specs_for(name, values)}
            listed = _spin(ex, cl.list_parameters()).result.names
            # what the table lists, plus rclpy's own two
            assert set(listed) == set(specs) | {'use_sim_time', 'start_type_description_service'}
            descs = {d.name: d for d in _spin(ex, cl.describe_parameters(list(specs))).descriptors}
            got = {n: v for n, v in zip(specs, _spin(ex, cl.get_parameters(list(specs))).values)}
            types = {'double': ParameterType.PARAMETER_DOUBLE, 'integer': ParameterType.PARAMETER_INTEGER,
                     'bool': ParameterType.PARAMETER_BOOL, 'string': ParameterType.PARAMETER_STRING,
                     'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
                     'string_array': ParameterType.PARAMETER_STRING_ARRAY}
            for pname, spec in specs.items():
                d = descs[pname]
                assert d.type == types[spec.type], pname
                assert d.description == spec.ros_description() and (not spec.unit or f'[{spec.unit}]' in d.description)
                assert d.read_only == spec.read_only
                assert d.additional_constraints == spec.allowed()
                if spec.type == 'double' and spec.low is not None:
                    r = d.floating_point_range[0]
                    assert r.from_value == spec.low and r.step == 0.0
                    assert r.to_value == (spec.high if spec.high is not None else sys.float_info.max)
                if spec.type == 'integer' and spec.low is not None:
                    assert d.integer_range[0].from_value == math.ceil(spec.low)
                value = parameter_value_to_python(got[pname])
                want = values[pname]
                assert (list(value) if isinstance(want, tuple) else value) == (list(want) if isinstance(want, tuple)
                                                                                else want), pname
            # run-time changes: read-only parameters and wrong types are refused with a reason
            first = next(iter(specs))
            res = _spin(ex, cl.set_parameters([Parameter(first, value=specs[first].default)])).results[0]
            assert not res.successful and 'read-only' in res.reason, res.reason
            res = _spin(ex, cl.set_parameters([Parameter('use_sim_time', value='yes')])).results[0]
            assert not res.successful and res.reason, res.reason
            res = _spin(ex, cl.set_parameters([Parameter('no_such_parameter', value=1.0)])).results[0]
            assert not res.successful
            # the one writable parameter: sim time may be switched on, except for the plant (/clock's owner)
            res = _spin(ex, cl.set_parameters([Parameter('use_sim_time', value=True)])).results[0]
            assert res.successful == (name != 'plant'), res.reason
        for name, p in procs.items():
            assert p.poll() is None, (name, p.communicate())
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(2)
        for name, p in procs.items():
            try:
                out, err = p.communicate(timeout=15)
            except subprocess.TimeoutExpired:
                from esdi_ros import launch
                launch.kill_and_clean(p)
                out, err = p.communicate()
            assert 'Traceback' not in err, (name, err)
    assert all(p.returncode == 0 for p in procs.values()), {n: p.returncode for n, p in procs.items()}


def test_section_that_misses_a_namespaced_node_is_reported(config_dir, tmp_path):
    """In a namespace, rcl applies a section 'sensor' to /sensor only: the node warns that
    its parameters keep their defaults (and keeps running)."""
    err = tmp_path / 'err.txt'
    with open(err, 'w') as fh:
        p = subprocess.Popen([sys.executable, '-m', 'esdi_ros.nodes.sensor', '--ros-args', '-r', '__ns:=/robot1',
                              '--params-file', str(config_dir / 'fig4_disk_a1.yaml')], stderr=fh)
    try:
        deadline = time.monotonic() + 60
        while 'does not apply' not in err.read_text() and time.monotonic() < deadline:
            assert p.poll() is None, err.read_text()
            time.sleep(0.1)
    finally:
        p.send_signal(2)
        p.wait(timeout=15)
    assert p.returncode == 0
    assert (f"section 'sensor' of {config_dir / 'fig4_disk_a1.yaml'} does not apply to /robot1/sensor (rcl reads "
            "it as '/sensor'): its parameters keep their defaults") in err.read_text()


def test_plant_alone_stops_after_start_timeout_naming_the_missing_nodes():
    rc, out, err = run_node('plant', '-p', 'start_timeout:=2.0', '-p', 'wait_for:=[sensor, controller]')
    assert rc == 1 and 'Traceback' not in err
    line = [x for x in err.splitlines() if ': error: ' in x]
    assert line == ["plant: error: the graph is not up and matched after start_timeout = 2 s: no readiness report "
                    "from node 'sensor' (it is not in the graph: not started, or not discovered); no readiness "
                    "report from node 'controller' (it is not in the graph: not started, or not discovered)"]
