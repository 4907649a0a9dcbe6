"""Fleets: several robots, each a complete graph in its own ROS namespace, in one run.

A fleet file is a ROS 2 parameter file whose ``esdi`` section lists the robots (their
namespaces) and whose sections name the robots' nodes by their fully qualified names, as
rcl matches them::

    esdi:
      ros__parameters: {graph: source_seeking, robots: [a05, a1]}
    /**:                          # every node of every robot that declares the key
      ros__parameters: {sample_rate: 10.0}
    /**/plant:                    # the plant of every robot
      ros__parameters: {initial_position: [-9.0, 7.0]}
    /a05/controller:              # robot a05's controller
      ros__parameters: {manifold: {type: disk, radius: 0.5}}
    /a1/controller:
      ros__parameters: {manifold: {type: disk, radius: 1.0}}

Resolution, per node ``/<ns>/<name>``: the ``/**`` values it declares, then the sections
that match it in the order of the file, a later one overriding an earlier one (as rcl
applies several matching sections): ``/**/<name>`` and ``/<ns>/<name>`` -- and, for one
robot started with ``esdi run --namespace NS``, also the plain ``<name>`` (the file
describes the graph, the namespace is where it runs).  One difference from rcl: ``/**``
is always below a node's own sections, wherever it stands in the file (rcl would let a
``/**`` placed after ``/a05/controller`` win); the nodes get the generated files of the
validated values, so a run never sees the difference -- only the same file handed to
``ros2 run`` by hand would.  A later section that sets another
``field.type`` / ``manifold.type`` drops the earlier sections' keys of that field or
manifold.  Every robot's values are then validated as one scenario
(:mod:`esdi_ros.core.scenario`), and the fleet as a whole: every robot has at least one
section of its own, no section names a robot not listed, the namespaces are valid and
distinct, and the robots share one field, one sample rate, one duration and lockstep
mode (one simulated time: :mod:`esdi_ros.nodes.fleet_clock`).

A scenario file without ``esdi.robots`` is a fleet of one robot in the root namespace
(or in ``namespace``).
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass

from . import graphs
from .errors import EsdiError, ParameterError, ScenarioError
from .scenario import SHARED, Scenario, _leaves, _nest, from_document, read_document, write_generated

#: one token of a ROS name (rcl: alphanumerics and underscores, not starting with a digit)
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
WILDCARD = '/**/'
#: parameters whose value must be the same for every robot of a fleet (one simulated time)
SHARED_TIME = ('sample_rate', 'duration', 'mode')


def check_namespace(ns, where: str) -> str:
    """``ns`` as a namespace without slashes at the ends ('a05', 'team/a05'), or a
    ParameterError naming ``where`` and the rule."""
    if not isinstance(ns, str):
        raise ParameterError(f'{where} = {ns!r}: expected a namespace (text such as a05 or team/a05)')
    name = ns.strip('/')
    if not name or not all(_TOKEN.fullmatch(t) for t in name.split('/')) or '__' in name:
        raise ParameterError(f'{where} = {ns!r}: not a valid ROS namespace: tokens of letters, digits and '
                             'underscores separated by /, none starting with a digit, no double underscore')
    return name


@dataclass(frozen=True, eq=False)
class Fleet:
    """The robots of one run: ``robots`` {namespace ('' = root): Scenario}, in the order
    of the file; ``fleet``: the file listed its robots (``esdi.robots``)."""

    graph: str
    robots: dict
    source: str = '<scenario>'
    fleet: bool = False

    @property
    def spec(self) -> graphs.GraphSpec:
        return graphs.GRAPHS[self.graph]

    @property
    def namespaces(self) -> tuple:
        return tuple(self.robots)

    @property
    def first(self) -> Scenario:
        return next(iter(self.robots.values()))

    @property
    def h(self) -> float:
        return self.first.h

    @property
    def steps(self) -> int:
        return self.first.steps

    @property
    def duration(self) -> float:
        return self.first.duration

    def __len__(self):
        return len(self.robots)

    @staticmethod
    def fqn(ns: str, node: str) -> str:
        """The fully qualified name of ``node`` of robot ``ns`` ('/a05/plant', '/plant')."""
        return f'/{ns}/{node}' if ns else f'/{node}'

    @staticmethod
    def key(ns: str, node: str) -> str:
        """The launcher's name of a node instance: 'a05/plant', or 'plant' at the root."""
        return f'{ns}/{node}' if ns else node

    def to_document(self, use_sim_time: bool = False) -> dict:
        """The fleet as one parameter file: every node's complete values under its fully
        qualified name (a single robot at the root: under its plain name)."""
        doc = {'esdi': {'ros__parameters': {'graph': self.graph}}}
        if self.fleet:
            doc['esdi']['ros__parameters']['robots'] = list(self.robots)
        for ns, sc in self.robots.items():
            for node, body in sc.to_document(use_sim_time).items():
                if node != 'esdi':
                    doc[self.fqn(ns, node) if ns else node] = body
        return doc

    def robot_document(self, ns: str, use_sim_time: bool = True) -> dict:
        """Robot ``ns``'s parameter file: its nodes under their fully qualified names."""
        sc = self.robots[ns]
        return {self.fqn(ns, node) if ns else node: body
                for node, body in sc.to_document(use_sim_time).items() if node != 'esdi'}

    def write_robot_params(self, ns: str, path, use_sim_time: bool = True) -> str:
        return write_generated(path, self.robot_document(ns, use_sim_time), self.source,
                               f' (robot {ns})' if ns else '')

    def write_file(self, path) -> str:
        """The whole fleet, complete and validated, as a fleet file (loads to the same fleet)."""
        return write_generated(path, self.to_document(), self.source)


def load(path, overrides=(), namespace: str | None = None) -> Fleet:
    """Read and validate a scenario or fleet file (module docstring); ``overrides``:
    ``node.param=value`` (every robot) or ``/ns/node.param=value`` (robot ns);
    ``namespace``: run a single-robot file under that namespace."""
    path = os.fspath(path)
    return from_fleet_document(read_document(path), path, overrides, namespace)


def _split_section(name: str):
    """A section name -> (kind, robot, node): ('shared', None, None) for /**, ('esdi', ..),
    ('plain', None, node), ('wild', None, node) for /**/node, ('robot', ns, node)."""
    if name == SHARED:
        return 'shared', None, None
    bare = name.lstrip('/')
    if bare == 'esdi':
        return 'esdi', None, None
    if name.startswith(WILDCARD):
        return 'wild', None, name[len(WILDCARD):]
    if '/' in bare:
        ns, node = bare.rsplit('/', 1)
        return 'robot', ns, node
    return 'plain', None, bare


def from_fleet_document(doc, source='<dict>', overrides=(), namespace=None) -> Fleet:
    """Validate a parsed scenario or fleet document (module docstring)."""
    if not isinstance(doc, dict) or not doc:
        return Fleet('', {'': from_document(doc, source, overrides)}, source)     # the loader's own error
    names = [n for n in doc if isinstance(n, str)]
    if len(names) != len(doc):
        return Fleet('', {'': from_document(doc, source, overrides)}, source)
    esdi_key = next((n for n in names if n.lstrip('/') == 'esdi'), None)
    esdi = dict(doc[esdi_key]['ros__parameters']) if esdi_key and isinstance(doc[esdi_key], dict) \
        and isinstance(doc[esdi_key].get('ros__parameters'), dict) else {}
    listed = 'robots' in esdi
    robots_raw = esdi.pop('robots', None)
    kinds = {n: _split_section(n) for n in names}
    if not listed and namespace is None and not any(k[0] in ('wild', 'robot') for k in kinds.values()):
        plain = [o[len(WILDCARD):] if o.startswith(WILDCARD) else o for o in overrides]
        return Fleet(_graph_of(esdi), {'': from_document(doc, source, plain)}, source)
    if not listed and namespace is None:        # sections of one namespace: that robot
        spaces = sorted({ns for k, ns, _ in kinds.values() if k == 'robot'})
        if len(spaces) > 1:
            raise ScenarioError(f'{source}: sections in several namespaces ({", ".join(spaces)}): list the robots '
                                'in esdi.robots')
        namespace = spaces[0] if spaces else None
    if listed and namespace is not None:
        raise ParameterError(f'--namespace {namespace}: {source} is a fleet file (esdi.robots lists its '
                             'namespaces); --namespace is for a single-robot scenario')
    if listed:
        if not isinstance(robots_raw, list) or not robots_raw:
            raise ScenarioError(f'{source}: esdi.robots = {robots_raw!r}: expected a non-empty list of '
                                'namespaces, e.g. [a05, a1]')
        robots = []
        for i, r in enumerate(robots_raw):
            try:
                ns = check_namespace(r, f'esdi.robots[{i}]')
            except ParameterError as err:
                raise ScenarioError(f'{source}: {err}') from None
            if ns in robots:
                raise ScenarioError(f'{source}: esdi.robots: two robots with the namespace {ns!r}; give each '
                                    'robot its own')
            robots.append(ns)
    else:
        robots = [check_namespace(namespace, '--namespace') if namespace is not None else '']
    # sections: which robot and node each names
    graph = _graph_of(esdi)
    for name, (kind, ns, node) in kinds.items():
        if kind == 'robot':
            if ns not in robots:
                what = (f'robot {ns!r} is not listed in esdi.robots ({", ".join(robots)})' if listed else
                        f'namespace {ns!r} is not the run\'s ({robots[0] or "the root"})')
                raise ScenarioError(f'{source}: section {name!r}: {what}')
        elif kind == 'plain' and listed:
            raise ScenarioError(f"{source}: section {name!r}: in a fleet file every node is in a robot's namespace: "
                                f'write /<robot>/{node} for one robot or /**/{node} for every robot')
    if listed:
        own = {ns for k, ns, _ in kinds.values() if k == 'robot'}
        for ns in robots:
            if ns not in own:
                raise ScenarioError(f'{source}: robot {ns!r} is listed in esdi.robots but no section '
                                    f'/{ns}/<node> names it; give it at least one section of its own')
    # one scenario document per robot
    over_all, over_robot = [], {ns: [] for ns in robots}
    for text in overrides:
        key = text.split('=', 1)[0]
        if key.startswith(WILDCARD):
            over_all.append(text[len(WILDCARD):])
        elif key.startswith('/') and not key.startswith(SHARED) and '/' in key.lstrip('/').split('.', 1)[0]:
            target = key.lstrip('/').split('.', 1)[0].rsplit('/', 1)[0]
            if target not in over_robot:
                raise ParameterError(f'--set {text!r}: no robot {target!r} in this run '
                                     f'({", ".join(r or "/" for r in robots)})')
            over_robot[target].append('/' + text.lstrip('/')[len(target) + 1:])
        else:
            over_all.append(text)
    out = {}
    for ns in robots:
        rdoc: dict = {'esdi': {'ros__parameters': esdi}}
        merged: dict = {}
        for name in names:
            kind, rns, node = kinds[name]
            if kind == 'shared':
                rdoc[SHARED] = doc[name]
            elif (kind == 'wild' or (kind == 'robot' and rns == ns) or (kind == 'plain' and not listed)):
                merged.setdefault(node, []).append((name, doc[name]))
        for node, bodies in merged.items():
            flat: dict = {}
            for name, body in bodies:
                if not isinstance(body, dict) or set(body) != {'ros__parameters'} \
                        or not isinstance(body['ros__parameters'], dict):
                    raise ScenarioError(f'{source}: section {name!r} must contain exactly one key, '
                                        'ros__parameters, holding a mapping')
                leaves = dict(_leaves(body['ros__parameters']))
                for tkey in ('field.type', 'manifold.type'):
                    if tkey in leaves and flat.get(tkey, leaves[tkey]) != leaves[tkey]:
                        prefix = tkey.split('.')[0] + '.'
                        flat = {k: v for k, v in flat.items() if not k.startswith(prefix)}
                flat.update(leaves)
            rdoc[node] = {'ros__parameters': _nest(flat)}
        try:
            out[ns] = from_document(rdoc, source, list(over_all) + over_robot[ns])
        except ScenarioError as err:
            if not ns:
                raise
            text = str(err)
            text = text[len(source) + 2:] if text.startswith(source + ': ') else text
            raise ScenarioError(f'{source}: robot {ns!r}: {text}') from None
    fleet = Fleet(graph, out, source, listed)
    _check_fleet(fleet)
    return fleet


def _graph_of(esdi: dict) -> str:
    g = esdi.get('graph', graphs.DEFAULT_GRAPH)
    return g if g in graphs.GRAPHS else graphs.DEFAULT_GRAPH


def _check_fleet(f: Fleet):
    """One simulated time and one field for every robot (module docstring)."""
    if len(f) < 2:
        return
    spec = f.spec
    (ns0, sc0), *rest = f.robots.items()
    field0 = {k: v for k, v in sc0.node(spec.field_node).items() if k.startswith('field.')}
    for ns, sc in rest:
        field = {k: v for k, v in sc.node(spec.field_node).items() if k.startswith('field.')}
        if field != field0:
            key = sorted(k for k in set(field) | set(field0) if field.get(k) != field0.get(k))[0]
            raise ScenarioError(f'{f.source}: robots {ns0!r} and {ns!r} differ in {spec.field_node}.{key} '
                                f'({field0.get(key)!r} and {field.get(key)!r}): a fleet shares one field; '
                                f'set it once, under /**/{spec.field_node}')
        for node in sc.nodes:
            for key in SHARED_TIME:
                a, b = sc0.node(node).get(key), sc.node(node).get(key)
                if a != b:
                    raise ScenarioError(f'{f.source}: robots {ns0!r} and {ns!r} differ in {node}.{key} '
                                        f'({a!r} and {b!r}): a fleet runs on one simulated time; set it once '
                                        'under /**')
    if sc0.node(sc0.plant_node).get('mode') != 'lockstep':
        raise ScenarioError(f'{f.source}: {sc0.plant_node}.mode = {sc0.node(sc0.plant_node)["mode"]!r}: a fleet '
                            'of several robots runs in lockstep only (one simulated time for all)')


def as_fleet(x) -> Fleet:
    """A Fleet from a Fleet or a Scenario (a fleet of one robot at the root)."""
    if isinstance(x, Fleet):
        return x
    if isinstance(x, Scenario):
        return Fleet(x.graph, {'': x}, x.source)
    raise EsdiError(f'expected a Scenario or a Fleet, got {type(x).__name__}')
