"""The node graphs as data: one :class:`GraphSpec` per graph, in :data:`GRAPHS`.

A scenario's ``esdi.graph`` names one entry.  Everything that needs to know "which graph
is this?" reads the entry instead of branching on the name:

* the scenario loader (:mod:`esdi_ros.core.scenario`): which sections are nodes, which
  node owns the clock (the plant), which node holds the field, the dither period;
* the launcher (:mod:`esdi_ros.launch`): which nodes to start, in which order, which
  module and class each runs (for composed processes), which the plant waits for;
* the recording (:mod:`esdi_ros.core.recording`): the recorder's default topics, the
  offline bag of a trajectory, :func:`~esdi_ros.core.recording.read_run`;
* the offline tools: the simulator functions, the checks, the report text and the plot
  of each graph (:attr:`GraphSpec.impl`, resolved lazily: ``'module:function'``).

Adding a third graph is one new entry here plus its nodes (and the functions it names).

The two graphs of the paper:

``source_seeking`` (Section 4, eqs. 20-23)
    plant (m q'' = -kappa q' + f, publishes /clock, position, velocity) -> sensor
    (y = psi(q), signal) -> highpass (eq. 22: eta, signal_hp) -> controller (eq. 21/23:
    force) -> plant.  Dither period 2 pi epsilon.
``classical_es`` (Section 3, eqs. 6 and 17)
    siso_plant (eq. 17: /clock, state, signal) -> highpass -> es_controller (eqs. 6b-c:
    theta, theta_hat, amplitude) -> siso_plant.  Dither period 2 pi / epsilon.

This module imports nothing but the CDR type names: it is the bottom of the core.
"""
from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Callable

from . import cdr
from .errors import ParameterError

#: what a node is in its graph
ROLES = ('plant', 'sensor', 'filter', 'controller', 'tool', 'clock')


@dataclass(frozen=True)
class GraphNode:
    """One node of a graph: its default ``name`` (= its params-file section), its
    ``role`` (:data:`ROLES`), and where its code is: ``module`` (run with ``python -m``)
    and ``cls`` (the rclpy Node class, for composed processes); ``composable``: whether
    it can share a process (the replay, a player with its own loop, cannot)."""

    name: str
    role: str
    module: str
    cls: str
    composable: bool = True      # a container (one process, several nodes) can run it


@dataclass(frozen=True)
class Topic:
    """One topic of a graph.

    ``name`` relative (it moves with the graph's namespace) or absolute (/clock);
    ``type`` ROS type name; ``publisher`` the node that publishes it, ``subscribers``
    the graph nodes that take it; ``key`` the :class:`~esdi_ros.core.simulate.Trajectory`
    array it carries (None: /clock, which carries t_k); ``per_step``: one message per
    sample k (the lockstep data flow, and so the recorded run); ``enabled_by``: the
    ``node.parameter`` whose value 0 disables the topic (None: always published);
    ``recorded``: among the recorder's default topics."""

    name: str
    type: str
    publisher: str
    subscribers: tuple = ()
    key: str | None = None
    per_step: bool = True
    enabled_by: str | None = None
    recorded: bool = True


@dataclass(frozen=True)
class GraphSpec:
    """One node graph (module docstring).

    ``nodes`` in start order, the plant last; ``plant`` owns /clock and steps the loop;
    ``field_node`` holds the field parameters (``field.*``); ``state_topic`` is the
    stamped topic of the plant's state (it names the graph's namespace in a bag);
    ``topics`` in the order a step publishes them; ``dither_period(values)`` the dither
    period (s) from the nodes' values ``{node: {param: value}}``; ``field_dim`` the
    dimension of its field; ``tolerance`` (in ``tolerance_unit``) the checks' default
    for "converged"; ``impl`` {what: 'module:function'} (see :meth:`function`)."""

    name: str
    title: str
    nodes: tuple
    plant: str
    field_node: str
    state_topic: str
    topics: tuple
    dither_period: Callable[[dict], float]
    field_dim: int
    tolerance: float
    tolerance_unit: str
    impl: dict

    # -- nodes ---------------------------------------------------------------------------
    @property
    def node_names(self) -> tuple:
        return tuple(n.name for n in self.nodes)

    def node(self, name: str) -> GraphNode:
        for n in self.nodes:
            if n.name == name:
                return n
        raise ParameterError(f'the {self.name} graph has no node {name!r} (nodes: {", ".join(self.node_names)})')

    @property
    def waits_for(self) -> tuple:
        """The nodes the plant waits for before step 0 (readiness handshake)."""
        return tuple(n for n in self.node_names if n != self.plant)

    # -- topics --------------------------------------------------------------------------
    def topic(self, name: str) -> Topic:
        for t in self.topics:
            if t.name == name:
                return t
        raise ParameterError(f'the {self.name} graph has no topic {name!r}')

    @property
    def step_topics(self) -> tuple:
        """The per-step topics (the lockstep data flow; what a run's bag holds)."""
        return tuple(t for t in self.topics if t.per_step)

    def enabled_topics(self, values: dict) -> tuple:
        """The topics the nodes publish with ``values`` ({node: {param: value}}): those
        without ``enabled_by``, and those whose parameter is not 0."""
        out = []
        for t in self.topics:
            if t.enabled_by is not None:
                node, param = t.enabled_by.split('.', 1)
                if not values.get(node, {}).get(param, 0):
                    continue
            out.append(t)
        return tuple(out)

    def recorded_topics(self, values: dict | None = None) -> tuple:
        """The recorder's default topic names: the ``recorded`` ones (of those enabled,
        when ``values`` are given)."""
        topics = self.topics if values is None else self.enabled_topics(values)
        return tuple(t.name for t in topics if t.recorded)

    # -- implementations --------------------------------------------------------------------
    def function(self, what: str):
        """The function that does ``what`` for this graph (``impl[what]``, imported on
        first use); a ParameterError if the graph has none."""
        ref = self.impl.get(what)
        if ref is None:
            raise ParameterError(f'the {self.name} graph has no {what.replace("_", " ")}')
        module, name = ref.split(':')
        return getattr(importlib.import_module(module), name)

    def has(self, what: str) -> bool:
        return self.impl.get(what) is not None


def _n(name, role, module=None, cls=None, composable=True) -> GraphNode:
    module = module or name
    return GraphNode(name, role, f'esdi_ros.nodes.{module}', cls or ''.join(p.title() for p in module.split('_')),
                     composable)


#: the topics of tool nodes that run beside a graph (not per step, not recorded by default)
FIELD_MAP_TOPICS = (
    Topic('field_map', 'nav_msgs/msg/OccupancyGrid', 'field_map', per_step=False, recorded=False),
    Topic('field_map_scale', 'std_msgs/msg/Float64MultiArray', 'field_map', per_step=False, recorded=False),
)

_SIM = 'esdi_ros.core.simulate'
_CHECKS = 'esdi_ros.core.checks'

#: THE table of the graphs (module docstring)
GRAPHS = {
    'source_seeking': GraphSpec(
        name='source_seeking', title='source seeking (Section 4)',
        nodes=(_n('sensor', 'sensor'), _n('highpass', 'filter'), _n('controller', 'controller'),
               _n('plant', 'plant')),
        plant='plant', field_node='sensor', state_topic='position',
        topics=(
            Topic('/clock', cdr.CLOCK, 'plant', ('sensor', 'highpass', 'controller')),
            Topic('position', cdr.POINT_STAMPED, 'plant', ('sensor', 'controller'), 'q'),
            Topic('velocity', cdr.VECTOR3_STAMPED, 'plant', (), 'v'),
            Topic('signal', cdr.FLOAT64, 'sensor', ('highpass',), 'y'),
            Topic('eta', cdr.FLOAT64, 'highpass', (), 'eta'),
            Topic('signal_hp', cdr.FLOAT64, 'highpass', ('controller',), 'y_hp'),
            Topic('force', cdr.VECTOR3_STAMPED, 'controller', ('plant',), 'f'),
            Topic('path', 'nav_msgs/msg/Path', 'plant', per_step=False, enabled_by='plant.path_period',
                  recorded=False),
            Topic('dither', 'visualization_msgs/msg/Marker', 'controller', per_step=False,
                  enabled_by='controller.marker_period', recorded=False),
        ),
        dither_period=lambda v: 2 * math.pi * v['controller']['epsilon'],
        field_dim=2, tolerance=0.5, tolerance_unit='m',
        impl={'digital': f'{_SIM}:run_ss_digital', 'continuous': f'{_SIM}:run_ss_continuous',
              'averaged': f'{_SIM}:run_ss_averaged', 'batch': f'{_SIM}:run_batch',
              'sim_report': f'{_SIM}:ss_report', 'consistency': 'esdi_ros.core.scenario:check_source_seeking',
              'check': f'{_CHECKS}:check_ss_run', 'resimulate': f'{_CHECKS}:resimulate_ss',
              'summary': f'{_CHECKS}:ss_summary', 'plot': 'esdi_ros.figures:plot_ss_run'},
    ),
    'classical_es': GraphSpec(
        name='classical_es', title='classical extremum seeking (Section 3)',
        nodes=(_n('highpass', 'filter'), _n('es_controller', 'controller'), _n('siso_plant', 'plant')),
        plant='siso_plant', field_node='siso_plant', state_topic='state',
        topics=(
            Topic('/clock', cdr.CLOCK, 'siso_plant', ('highpass', 'es_controller')),
            Topic('state', cdr.POINT_STAMPED, 'siso_plant', ('es_controller',), 'x'),
            Topic('signal', cdr.FLOAT64, 'siso_plant', ('highpass',), 'y'),
            Topic('eta', cdr.FLOAT64, 'highpass', (), 'eta'),
            Topic('signal_hp', cdr.FLOAT64, 'highpass', ('es_controller',), 'y_hp'),
            Topic('theta', cdr.FLOAT64, 'es_controller', ('siso_plant',), 'theta'),
            Topic('theta_hat', cdr.FLOAT64, 'es_controller', (), 'theta_hat'),
            Topic('amplitude', cdr.FLOAT64, 'es_controller', (), 'a'),
        ),
        dither_period=lambda v: 2 * math.pi / v['es_controller']['epsilon'],
        field_dim=1, tolerance=0.1, tolerance_unit='theta',
        impl={'digital': f'{_SIM}:run_es_digital', 'continuous': f'{_SIM}:run_es_continuous',
              'averaged': f'{_SIM}:run_es_averaged', 'batch': None,
              'sim_report': f'{_SIM}:es_report', 'consistency': 'esdi_ros.core.scenario:check_classical_es',
              'check': f'{_CHECKS}:check_es_run', 'resimulate': f'{_CHECKS}:resimulate_es',
              'summary': f'{_CHECKS}:es_summary', 'plot': 'esdi_ros.figures:plot_es_run'},
    ),
}

#: nodes that may run beside any graph (their params-file sections are validated when present)
TOOL_NODES = (_n('recorder', 'tool'), _n('replay', 'tool', composable=False), _n('field_map', 'tool'),
              _n('fleet_clock', 'clock'))

DEFAULT_GRAPH = 'source_seeking'


def graph(name: str) -> GraphSpec:
    """The :class:`GraphSpec` called ``name``."""
    try:
        return GRAPHS[name]
    except KeyError:
        raise ParameterError(f'graph {name!r}: expected one of {", ".join(GRAPHS)}') from None


def tool_node(name: str) -> GraphNode:
    for n in TOOL_NODES:
        if n.name == name:
            return n
    raise ParameterError(f'no tool node {name!r} (tool nodes: {", ".join(n.name for n in TOOL_NODES)})')


def composable_nodes() -> dict:
    """{node name: GraphNode} of every node of the package that a container can run."""
    out = {n.name: n for g in GRAPHS.values() for n in g.nodes if n.composable}
    out.update({n.name: n for n in TOOL_NODES if n.composable})
    return out


def graph_of_topics(topic_names) -> str | None:
    """The graph whose state topic is among ``topic_names`` (absolute names), if exactly
    one is (a bag without a stored scenario)."""
    found = [g.name for g in GRAPHS.values() if any(n.endswith('/' + g.state_topic) for n in topic_names)]
    return found[0] if len(found) == 1 else None
