"""The parameter table of every node: one :class:`Spec` per parameter.

The same table drives the scenario loader (:mod:`esdi_ros.core.scenario`) and the
nodes, which turn each Spec into an rclpy ParameterDescriptor (type, description
with unit, range, read-only).  Parameter values are validated here, in one place,
with messages that name the parameter, the value and what is allowed.

Field and manifold parameters depend on the selected type (``field.type``,
``manifold.type``): :data:`FIELD_SPECS` and :data:`MANIFOLD_SPECS` list them per type.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import ParameterError

_TYPES = {float: 'double', int: 'integer', bool: 'bool', str: 'string'}


@dataclass(frozen=True)
class Spec:
    """One parameter: its default (which fixes the type), description, unit and bounds.

    ``low``/``high`` bound numbers (and every element of number arrays);
    ``low_open``/``high_open`` make a bound strict.  ``length`` fixes an array's length,
    ``min_length`` bounds it from below.  ``choices`` restricts strings.
    ``read_only`` parameters cannot change while a node runs.  ``path``: a file path that
    a relative value gives relative to the directory of the parameter file that sets it
    (the scenario loader and the nodes resolve it, :mod:`esdi_ros.core.scenario`).
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple | None = None
    length: int | None = None
    min_length: int = 0
    read_only: bool = True
    path: bool = False

    @property
    def type(self) -> str:
        """'double', 'integer', 'bool', 'string', 'double_array' or 'string_array'."""
        d = self.default
        if isinstance(d, (list, tuple)):
            return 'string_array' if d and isinstance(d[0], str) else 'double_array'
        return _TYPES[type(d)]

    def allowed(self) -> str:
        """Human-readable description of the allowed values."""
        t = self.type
        if self.choices:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        what = {'double': 'a floating-point number', 'integer': 'an integer', 'bool': 'true or false',
                'string': 'a string', 'double_array': 'a list of floating-point numbers',
                'string_array': 'a list of strings'}[t]
        if self.length is not None:
            what += f' of length {self.length}'
        elif self.min_length:
            what += f' of length >= {self.min_length}'
        rng = self.range_text()
        if rng:
            what += (' each' if t == 'double_array' else '') + ' ' + rng
        if self.unit:
            what += f' [{self.unit}]'
        return what

    def range_text(self) -> str:
        parts = []
        if self.low is not None:
            parts.append(('> ' if self.low_open else '>= ') + f'{self.low:g}')
        if self.high is not None:
            parts.append(('< ' if self.high_open else '<= ') + f'{self.high:g}')
        return ' and '.join(parts)

    def validate(self, value, where: str = '', strict: bool = True):
        """Return the value, normalized (tuples for arrays), or raise ParameterError.

        ``strict`` (parameter files): an integer where a double is expected is an
        error, as it is for rclpy.  Non-strict (``--set`` overrides) converts it.
        """
        label = f'{where}{self.name}'
        t = self.type

        def fail(reason=''):
            raise ParameterError(f'{label} = {value!r}: expected {self.allowed()}{reason}')

        def number(x):
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                fail()
            if isinstance(x, int) and t in ('double', 'double_array'):
                if strict:
                    fail(f' (write {float(x)!r}: an integer here makes an integer parameter)')
                x = float(x)
            if not math.isfinite(x):
                fail(' (not finite)')
            if self.low is not None and (x < self.low or (self.low_open and x == self.low)):
                fail()
            if self.high is not None and (x > self.high or (self.high_open and x == self.high)):
                fail()
            return x

        if t in ('double', 'integer'):
            if t == 'integer' and isinstance(value, float):
                fail()
            return number(value)
        if t == 'bool':
            if not isinstance(value, bool):
                fail()
            return value
        if t == 'string':
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                fail()
            return value
        if not isinstance(value, (list, tuple)):
            fail()
        if (self.length is not None and len(value) != self.length) or len(value) < self.min_length:
            fail()
        if t == 'string_array':
            if not all(isinstance(x, str) for x in value):
                fail()
            return tuple(value)
        return tuple(number(x) for x in value)

    def ros_description(self) -> str:
        """The description shown by ``ros2 param describe``: text, unit and range."""
        text = self.description
        if self.unit:
            text += f' [{self.unit}]'
        return text


def _s(*args, **kw):
    return Spec(*args, **kw)


#: ``/**`` keys: shared by every node that declares them.
SAMPLE_RATE = _s('sample_rate', 200.0, 'sample rate of the digital loop, 1/h', 'Hz', low=0.0, low_open=True)
MODE = _s('mode', 'lockstep', 'lockstep: step k+1 only after the force of step k arrived; '
          'realtime: fixed-rate timer, latest inputs', choices=('lockstep', 'realtime'))
REALTIME_COMMON = [
    _s('duration', 200.0, 'simulated time to run', 's', low=0.0, low_open=True),
    MODE,
    _s('real_time_factor', 1.0, 'realtime mode: simulated seconds per wall-clock second', '',
       low=0.0, low_open=True),
    _s('start_timeout', 30.0, 'wait at most this long for every node to be up and matched', 's',
       low=0.0, low_open=True),
    _s('step_timeout', 5.0, 'lockstep: stop with an error if a step gets no answer for this long', 's',
       low=0.0, low_open=True),
    _s('rt_priority', 0, 'realtime mode: SCHED_FIFO priority (1-99) of the stepping thread, and once granted one '
       "less (at least 1) for the thread that runs the process's callbacks (composed: the whole chain and the "
       'recorder) until the run stops; 0: normal scheduling (where the process may not, one warning and normal '
       'scheduling)', '', low=0, high=99),
    _s('clock_source', 'own', "'own': the plant publishes /clock and starts when wait_for is matched; 'fleet': "
       'one robot of a fleet: the fleet_clock publishes /clock, the plant reports its readiness, starts at '
       '/clock t_0 and steps k -> k+1 once its input of step k and /clock t_(k+1) are both in '
       '(esdi_ros.nodes.fleet_clock)', choices=('own', 'fleet')),
]

NODE_SPECS: dict[str, list[Spec]] = {
    'plant': [
        _s('mass', 1.0, 'mass m of the point (eq. 20)', 'kg', low=0.0, low_open=True),
        _s('damping', 1.0, 'linear damping kappa (eq. 20)', 'kg/s', low=0.0, low_open=True),
        _s('initial_position', [0.0, 0.0], 'q(0)', 'm', length=2),
        _s('initial_velocity', [0.0, 0.0], "q'(0)", 'm/s', length=2),
        SAMPLE_RATE,
        *REALTIME_COMMON,
        _s('wait_for', ['sensor', 'highpass', 'controller'], 'nodes (names relative to the plant\'s '
           'namespace) whose readiness reports on graph_ready the plant waits for before step 0 '
           '(see esdi_ros.nodes.readiness.ReadyReporter)', min_length=1),
        # visualisation (issue 5): see esdi_ros/nodes/plant.py
        _s('path_period', 0.2, 'one pose of the path topic every this much simulated time (0: no path)',
           's', low=0.0),
        _s('path_publish_period', 1.0, 'publish path (all poses kept) every this much simulated time',
           's', low=0.0, low_open=True),
        _s('path_length', 2000, 'poses kept in path (the oldest are dropped)', 'poses', low=1),
    ],
    'sensor': [
        _s('noise_std', 0.0, 'standard deviation of additive Gaussian measurement noise (0: off)',
           'signal units', low=0.0),
        _s('noise_seed', 0, 'seed of the measurement noise generator', low=0),
    ],
    'highpass': [
        _s('omega_h', 1.0, 'cut-off of the high-pass filter eta\' = -omega_h eta + omega_h y (eq. 22)',
           'rad/s', low=0.0, low_open=True),
        _s('eta0', 0.0, 'initial filter state eta(0)', 'signal units'),
        SAMPLE_RATE,
    ],
    'controller': [
        _s('epsilon', 0.1, 'time-scale parameter: the dither is u(t/epsilon) (eq. 21)', 's',
           low=0.0, low_open=True),
        _s('c', 1.0, 'gain c of the gradient term (eq. 21)', '', low=0.0, low_open=True),
        _s('mu', 1.0, 'controller mass estimate mu (eq. 23; mu = m gives eq. 21)', 'kg',
           low=0.0, low_open=True),
        _s('phase', 0.0, 'dither phase: u(t/epsilon + phase)', 'rad'),
        _s('hold_average', True, 'hold the mean of the known dither terms over each sample '
           '(true) instead of their value at t_k (false); see ForceLaw'),
        SAMPLE_RATE,
        # visualisation (issue 5): see esdi_ros/nodes/controller.py
        _s('marker_period', 0.2, 'publish the dither marker every this much simulated time (0: no marker)',
           's', low=0.0),
        _s('marker_points', 96, 'points of the dither curve marker', low=8),
    ],
    'siso_plant': [
        _s('initial_state', [0.0, 0.0], 'x(0) of eq. (17)', '', length=2),
        SAMPLE_RATE,
        *REALTIME_COMMON,
        _s('wait_for', ['highpass', 'es_controller'], 'nodes (names relative to the plant\'s namespace) '
           'whose readiness reports on graph_ready the plant waits for before step 0', min_length=1),
    ],
    'es_controller': [
        _s('epsilon', 0.01, 'dither frequency epsilon: theta = theta_hat + a sin(epsilon t) (eq. 6a)',
           'rad/s', low=0.0, low_open=True),
        _s('omega_l', 0.01, 'low-pass cut-off omega_l = epsilon delta omega_L\' (eqs. 6c, 7)', 'rad/s',
           low=0.0, low_open=True),
        _s('k', 0.01, 'integrator gain k = epsilon delta K\' (eqs. 6b, 7)', '1/s', low=0.0, low_open=True),
        _s('amplitude', 0.4, 'dither amplitude a (initial value a(0) if shrinking)', '',
           low=0.0, low_open=True),
        _s('amplitude_decay', False, "shrink the amplitude as a' = -epsilon^2 a (Section 3.3, Fig. 3)"),
        _s('theta_hat0', 0.0, 'initial estimate theta_hat(0)', ''),
        _s('xi0', 0.0, 'initial low-pass state xi(0)', ''),
        SAMPLE_RATE,
    ],
    # visualisation (issue 5): see esdi_ros/nodes/field_map.py
    'field_map': [
        _s('scenario_file', '', 'scenario file whose field, dither manifold and plant the map shows '
           '(esdi run passes its generated parameter file)'),
        _s('region', [0.0, 0.0, 0.0, 0.0], 'x0, x1, y0, y1 of the map; all equal: the square around '
           "psi's maximizer that esdi landscape uses", 'm', length=4),
        _s('resolution', 0.1, 'side of a map cell', 'm', low=0.0, low_open=True),
    ],
    # fleets (issue 9): see esdi_ros/nodes/fleet_clock.py
    'fleet_clock': [
        _s('graph', 'source_seeking', "the robots' graph (esdi_ros.core.graphs)", choices=('source_seeking', 'classical_es')),
        _s('robots', ['robot'], 'namespaces of the robots, one graph each', min_length=1),
        _s('wait_for', ['/robot/plant'], 'fully qualified names of the nodes whose readiness reports the '
           'clock waits for before /clock t_0 (every robot\'s nodes, the recorder)', min_length=1),
        SAMPLE_RATE,
        _s('duration', 200.0, 'simulated time to run', 's', low=0.0, low_open=True),
        _s('start_timeout', 30.0, 'wait at most this long for every node to be up and matched', 's',
           low=0.0, low_open=True),
        _s('step_timeout', 5.0, 'stop with an error if a step gets no input from every robot for this long', 's',
           low=0.0, low_open=True),
    ],
    # recorder and replay (issue 4): see esdi_ros/nodes/recorder.py and replay.py
    'recorder': [
        _s('bag', '', 'directory of the rosbag2 bag to write (MCAP); an existing path is refused'),
        _s('topics', [''], "topics to record; relative names resolve in the recorder's namespace; [''] = the "
           "topics of the stored scenario's graph (its recorded topics, esdi_ros.core.graphs; source_seeking without a "
           'scenario)', min_length=1),
        _s('scenario_file', '', 'scenario file to store in the bag (default: the --params-file that is '
           'a scenario, if any); its sample rate and plant mode replace sample_rate and mode here'),
        _s('chunk_size', 262144, 'uncompressed bytes per MCAP chunk; a crash loses at most one chunk',
           'bytes', low=1024),
        _s('flush_interval', 1.0, 'finish the current chunk at least this often (wall clock)', 's',
           low=0.0, low_open=True),
        _s('compression', 'zstd', 'chunk compression', choices=('zstd', 'lz4', 'none')),
        _s('queue_depth', 10000, 'depth of each subscription queue (keep last; the publishers keep as many: a '
           'recorder may lag this far behind before a sample is lost)', 'messages', low=1),
        _s('fsync', False, 'fsync the bag after every chunk (survives power loss; slower)'),
        _s('max_bag_size', 0, 'split the bag (as ros2 bag record --max-bag-size): start the next file '
           '<name>_<i>.mcap once the current one holds this many bytes and a chunk; 0 = no split, else >= 1024',
           'bytes', low=0),
        _s('max_bag_duration', 0.0, 'split the bag (as ros2 bag record --max-bag-duration): start the next '
           "file before a message more than this much log time after the file's first; 0 = no split", 's',
           low=0.0),
        SAMPLE_RATE,
        MODE,
    ],
    'replay': [
        _s('bag', '', 'bag directory (or .mcap file) to play'),
        _s('rate', 1.0, 'playback speed: simulated seconds of the bag per wall-clock second', '',
           low=0.0, low_open=True),
        _s('loop', False, 'play the bag again and again until stopped'),
        _s('start_offset', 0.0, 'skip this much of the bag (log time after its first message)', 's', low=0.0),
        _s('topics', [''], 'topics to play (absolute names; [""] = all)', min_length=1),
        _s('clock_rate', 0.0, 'publish /clock from the playback time at this rate instead of the '
           "bag's /clock messages (0: off)", 'Hz', low=0.0),
        _s('queue_depth', 1000, 'depth of each publisher queue (keep last)', 'messages', low=1),
        _s('wait_for_subscribers', 0, 'before playing, wait until every played topic (and /clock with '
           'clock_rate > 0) has this many matched subscriptions', low=0),
        _s('start_timeout', 30.0, 'wait at most this long for the subscribers', 's', low=0.0, low_open=True),
    ],
}

#: nodes that carry the field / the manifold parameters
FIELD_OWNERS = ('sensor', 'siso_plant')
MANIFOLD_OWNERS = ('controller',)

FIELD_SPECS: dict[str, list[Spec]] = {
    'paper_eq36': [
        _s('field.base', 6.0, 'eq. (36): psi = (base + ripple (cos k q1 + cos k q2)) exp(-(|q|/length)^2)'),
        _s('field.ripple', 1.0, 'eq. (36) ripple amplitude'),
        _s('field.wavenumber', 3.0, 'eq. (36) wavenumber k', 'rad/m', low=0.0, low_open=True),
        _s('field.length', 5.0, 'eq. (36) decay length', 'm', low=0.0, low_open=True),
    ],
    'polynomial': [
        _s('field.coefficients', [10.0, 0.0, 1.2, 8.0 / 15.0, -1.0],
           'ascending coefficients of psi(theta) = sum c_j theta^j (default: eq. 18)', min_length=3),
    ],
    'gaussians': [
        _s('field.amplitudes', [1.0], 'source amplitudes', 'signal units', min_length=1),
        _s('field.centres_x', [0.0], 'source centres, first coordinate', 'm', min_length=1),
        _s('field.centres_y', [0.0], 'source centres, second coordinate', 'm', min_length=1),
        _s('field.widths', [1.0], 'standard deviations of the sources', 'm', low=0.0, low_open=True,
           min_length=1),
    ],
    # gridded maps (issue 12): see esdi_ros/core/gridmaps.py
    'grid': [
        _s('field.file', '', 'the map: .npy, .npz, .csv (rows along y, the first at the origin) or a ROS '
           "map-server .yaml (PGM/PNG image); relative to the parameter file's directory", path=True),
        _s('field.array', '', 'the array of a .npz file (empty: its only one)'),
        _s('field.origin', [0.0, 0.0], 'position of the centre of cell [0, 0] of an array (a map-server '
           'YAML has its own)', 'm', length=2),
        _s('field.resolution', 1.0, 'spacing of the cells of an array (a map-server YAML has its own)', 'm',
           low=0.0, low_open=True),
        _s('field.value_min', 0.0, 'map image: the signal of grey level 0', 'signal units'),
        _s('field.value_max', 1.0, 'map image: the signal of the brightest grey level', 'signal units'),
        _s('field.outside', 'error', 'outside the grid: error (the run stops naming the position), clamp '
           '(the value at the nearest grid point) or value (outside_value)', choices=('error', 'clamp', 'value')),
        _s('field.outside_value', 0.0, 'psi outside the grid when outside = value', 'signal units'),
    ],
}
FIELD_TYPE = _s('field.type', 'paper_eq36', 'signal field psi', choices=tuple(FIELD_SPECS))

MANIFOLD_SPECS: dict[str, list[Spec]] = {
    'disk': [_s('manifold.radius', 1.0, 'disk radius a (Example 1)', 'm', low=0.0, low_open=True)],
    'ellipse': [
        _s('manifold.semi_axes', [1.0, 0.5], 'semi-axes (a, b)', 'm', low=0.0, low_open=True, length=2),
        _s('manifold.rotation', 0.0, 'rotation of the ellipse', 'rad'),
    ],
    'star': [
        _s('manifold.radius', 1.0, 'mean radius r0 of r(phi)', 'm', low=0.0, low_open=True),
        _s('manifold.fourier_cos', [0.0], 'cosine coefficients a_n of r(phi), n = 1, 2, ...', 'm',
           min_length=1),
        _s('manifold.fourier_sin', [0.0], 'sine coefficients b_n of r(phi), n = 1, 2, ...', 'm',
           min_length=1),
    ],
}
MANIFOLD_TYPE = _s('manifold.type', 'disk', 'dither manifold M', choices=tuple(MANIFOLD_SPECS))

#: parameters every node accepts (rclpy declares it; sim time for all but the plants)
USE_SIM_TIME = _s('use_sim_time', False, 'use /clock (simulated time)', read_only=False)


def specs_for(node: str, values: dict | None = None) -> list[Spec]:
    """All Specs of ``node``, with the field/manifold Specs of the types in ``values``
    (defaults when ``values`` does not choose one)."""
    if node not in NODE_SPECS:
        raise ParameterError(f'unknown node {node!r}; known: {sorted(NODE_SPECS)}')
    values = values or {}
    out = list(NODE_SPECS[node])
    if node in FIELD_OWNERS:
        ftype = values.get('field.type', 'polynomial' if node == 'siso_plant' else FIELD_TYPE.default)
        out += [FIELD_TYPE] + FIELD_SPECS.get(ftype, [])
    if node in MANIFOLD_OWNERS:
        out += [MANIFOLD_TYPE] + MANIFOLD_SPECS.get(values.get('manifold.type', MANIFOLD_TYPE.default), [])
    return out


def field_kwargs(values: dict) -> tuple[str, dict]:
    """(field type, constructor kwargs for :func:`esdi_ros.core.fields.make_field`)."""
    ftype = values['field.type']
    p = {k.split('.', 1)[1]: v for k, v in values.items() if k.startswith('field.') and k != 'field.type'}
    if ftype == 'gaussians':
        xs, ys = p.pop('centres_x'), p.pop('centres_y')
        if len(xs) != len(ys):
            raise ParameterError(f'field.centres_x has {len(xs)} entries but field.centres_y has {len(ys)}')
        p['centres'] = tuple(zip(xs, ys))
    return ftype, p


def manifold_kwargs(values: dict) -> tuple[str, dict]:
    """(manifold type, kwargs for :func:`esdi_ros.core.manifolds.make_manifold`)."""
    return values['manifold.type'], {k.split('.', 1)[1]: v for k, v in values.items()
                                     if k.startswith('manifold.') and k != 'manifold.type'}


def _default_text(spec: Spec) -> str:
    def one(x):
        if isinstance(x, bool):
            return str(x).lower()
        if isinstance(x, float):                # 1.0, not 1: an integer would be refused
            return repr(x) if x == int(x) else f'{x:.6g}'
        return str(x)
    d = spec.default
    if isinstance(d, (list, tuple)):            # strings quoted: [''] is not []
        return '[' + ', '.join(repr(x) if isinstance(x, str) else one(x) for x in d) + ']'
    return one(d)


def markdown_tables() -> str:
    """The parameter tables of every node as Markdown (the README's "Parameters" section;
    ``python -m esdi_ros.core.params`` prints it, a test keeps the README in step)."""
    def rows(specs):
        out = ['| parameter | type | default | allowed | description |', '|---|---|---|---|---|']
        for s in specs:
            desc = s.description.replace('|', '\\|') + ('' if s.read_only else ' (changeable at run time)')
            out.append(f'| `{s.name}` | {s.type} | `{_default_text(s)}` | {s.allowed()} | {desc} |')
        return out
    lines = []
    for node, specs in NODE_SPECS.items():
        lines += [f'**`{node}`**', ''] + rows(specs) + ['']
    for title, table in (('field (sensor, siso_plant)', FIELD_SPECS), ('manifold (controller)', MANIFOLD_SPECS)):
        for kind, specs in table.items():
            lines += [f'**{title}: `{kind}`**', ''] + rows(specs) + ['']
    return '\n'.join(lines).rstrip() + '\n'


if __name__ == '__main__':
    print(markdown_tables(), end='')
