"""Scenario files: one ROS 2 parameter file per scenario, validated in full.

A scenario file is a ROS 2 parameter file (``node: ros__parameters: {...}``, with
``/**`` for values shared by every node that declares them).  The same file is
passed to the nodes with ``--ros-args --params-file`` and read by the offline
tools through :func:`load`.  An extra section ``esdi:`` (no node has that name, so
ROS ignores it) chooses the node graph::

    esdi:
      ros__parameters:
        graph: source_seeking        # or classical_es

Loading checks every key and value against :mod:`esdi_ros.core.params`:
unknown sections or keys, wrong types (an integer where a double is expected, as
rclpy would refuse it), non-finite or out-of-range numbers, invalid fields or
manifolds, and a sample period that does not resolve the dither are errors that
name the file, the key, the value and what is allowed.
"""
from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field as dc_field
from typing import Any, Iterable

import numpy as np
import yaml

from . import fields, graphs, manifolds
from .digital import ForceLaw, PlantStep, SISO_A
from .errors import EsdiError, ParameterError, ScenarioError
from .params import (FIELD_OWNERS, FIELD_TYPE, MANIFOLD_OWNERS, MANIFOLD_TYPE, USE_SIM_TIME,
                     Spec, field_kwargs, manifold_kwargs, specs_for)

#: nodes that may run with any graph (their sections are validated when present)
OPTIONAL_NODES = tuple(n.name for n in graphs.TOOL_NODES)
ESDI_SPECS = [Spec('graph', graphs.DEFAULT_GRAPH, 'which node graph the scenario runs (esdi_ros.core.graphs)',
                   choices=tuple(graphs.GRAPHS))]
SHARED = '/**'
#: minimum samples per period of the dither's highest harmonic
MIN_SAMPLES_PER_DITHER_PERIOD = 20


# -- reading parameter files ---------------------------------------------------------------

class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A key given twice in one mapping of a parameter file (``line`` is the second one, 1-based)."""

    def __init__(self, key, first: int, second: int, mark):
        super().__init__(problem=f'key {key!r} given twice in one mapping (lines {first} and {second}); '
                         'each key may appear once', problem_mark=mark)
        self.key, self.lines = key, (first, second)


class ParamFileLoader(yaml.SafeLoader):
    """PyYAML's safe loader, as strict as a ROS 2 parameter file needs: a key given twice in
    one mapping is an error (PyYAML and rcl silently keep one value), and so is an alias
    ``*name`` (rcl's parser refuses them: "Will not support aliasing")."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f'alias *{event.anchor} is not allowed: ROS 2 parameter files do not support '
                'YAML aliases; write the value out', event.start_mark)
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = {}
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    continue                    # '<<': merged keys may be overridden
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    if key in seen:
                        raise DuplicateKeyError(key, seen[key], line, key_node.start_mark)
                    seen[key] = line
                except TypeError:               # unhashable: the safe loader's own error follows
                    continue
        return super().construct_mapping(node, deep)


def yaml_error_text(err: yaml.YAMLError) -> str:
    """One line from a PyYAML error: 'line L, column C: problem (context at line L0)'."""
    mark = getattr(err, 'problem_mark', None)
    problem = getattr(err, 'problem', None)
    if problem is None:                         # a ReaderError (a character YAML does not allow)
        return ' '.join(str(err).split())
    text = f'line {mark.line + 1}, column {mark.column + 1}: {problem}' if mark is not None else problem
    ctx, cmark = getattr(err, 'context', None), getattr(err, 'context_mark', None)
    if ctx:
        text += f' ({ctx}' + (f' at line {cmark.line + 1}, column {cmark.column + 1})' if cmark else ')')
    return ' '.join(text.split())


def read_yaml(text: str, source: str):
    """Parse ``text`` (one YAML document) with :class:`ParamFileLoader`; errors name
    ``source`` and the line (:class:`ScenarioError`)."""
    try:
        return yaml.load(text, Loader=ParamFileLoader)
    except DuplicateKeyError as err:
        raise ScenarioError(f'{source}: line {err.lines[1]}: {err.problem}') from None
    except yaml.YAMLError as err:
        raise ScenarioError(f'{source}: not valid YAML: {yaml_error_text(err)}') from None
    except RecursionError:
        raise ScenarioError(f'{source}: not a parameter file: nested too deeply') from None


def flatten(d: dict, prefix: str = '') -> dict:
    """Nested parameter mappings -> dotted names, as rcl reads a parameter file."""
    return dict(_leaves(d, prefix))


def _leaves(d: dict, prefix: str = '') -> list:
    """(dotted name, value) of every leaf of the nested mappings ``d``, repeats kept."""
    out = []
    for k, v in d.items():
        key = f'{prefix}{k}'
        out += _leaves(v, key + '.') if isinstance(v, dict) else [(key, v)]
    return out


def _nest(flat: dict) -> dict:
    out: dict = {}
    for k, v in flat.items():
        parts = k.split('.')
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = list(v) if isinstance(v, tuple) else v
    return out


# -- the core objects of one node, from its validated values (the nodes call these too) --

def field_of(values: dict) -> fields.Field:
    """psi from a field owner's values (``field.type``, ``field.*``)."""
    ftype, kw = field_kwargs(values)
    return fields.make_field(ftype, **kw)


def manifold_of(values: dict) -> manifolds.Manifold:
    """The dither manifold M from the controller's values (``manifold.type``, ``manifold.*``)."""
    kind, kw = manifold_kwargs(values)
    return manifolds.make_manifold(kind, **kw)


def force_law_of(values: dict, h: float) -> ForceLaw:
    """The force law eq. (21)/(23) from the controller's values; held over h if hold_average."""
    return ForceLaw(manifold_of(values), values['epsilon'], values['c'], values['mu'], values['phase'],
                    h if values['hold_average'] else 0.0)


def plant_step_of(values: dict, h: float) -> PlantStep:
    """The exact plant step eq. (20) from the plant's values (mass, damping)."""
    return PlantStep(values['mass'], values['damping'], h)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario: every node's complete parameter values.

    ``values[node][name]`` holds each parameter of each node of the graph (defaults
    filled in); ``source`` names the file (for messages).
    """

    graph: str
    values: dict
    source: str = '<scenario>'
    extra: dict = dc_field(default_factory=dict)    # validated sections of optional nodes

    # -- accessors ------------------------------------------------------------------
    @property
    def spec(self) -> graphs.GraphSpec:
        """The description of the scenario's node graph (:mod:`esdi_ros.core.graphs`)."""
        return graphs.GRAPHS[self.graph]

    @property
    def nodes(self) -> tuple:
        return self.spec.node_names

    @property
    def plant_node(self) -> str:
        return self.spec.plant

    def node(self, name: str) -> dict:
        if name in self.values:
            return self.values[name]
        if name in self.extra:
            return self.extra[name]
        raise ParameterError(f'{self.source}: the {self.graph} graph has no node {name!r}')

    @property
    def h(self) -> float:
        """Sample period h = 1/sample_rate (s)."""
        return 1.0 / self.node(self.plant_node)['sample_rate']

    @property
    def duration(self) -> float:
        return self.node(self.plant_node)['duration']

    @property
    def steps(self) -> int:
        """Number of plant steps: round(duration / h)."""
        return int(round(self.duration / self.h))

    def field(self) -> fields.Field:
        return field_of(self.node(self.spec.field_node))

    def manifold(self) -> manifolds.Manifold:
        return manifold_of(self.node('controller'))

    def mass_ratio(self) -> float:
        """mu / m: the controller's mass estimate over the plant's mass (eq. 23)."""
        return self.node('controller')['mu'] / self.node('plant')['mass']

    def traced_manifold(self) -> manifolds.Manifold:
        """The region the mass's dither actually traces, (mu/m) M (eq. 24): the M of the
        averaged system eq. (33) and of psi_bar_M for this scenario."""
        return self.manifold().scaled(self.mass_ratio())

    def force_law(self) -> ForceLaw:
        return force_law_of(self.node('controller'), self.h)

    def plant_step(self) -> PlantStep:
        return plant_step_of(self.node('plant'), self.h)

    def dither_period(self) -> float:
        """Period of the dither in seconds: 2 pi epsilon (Section 4) or 2 pi / epsilon (Section 3)
        (:attr:`GraphSpec.dither_period <esdi_ros.core.graphs.GraphSpec>`)."""
        return self.spec.dither_period(self.values)

    # -- derived scenarios and files ---------------------------------------------------
    def with_overrides(self, sets: Iterable[str]) -> 'Scenario':
        """A new scenario with ``node.param=value`` overrides applied (values parsed as YAML)."""
        doc = self.to_document()
        return _build(doc, self.source, sets)

    def with_values(self, node: str, **values) -> 'Scenario':
        """A new scenario with some of ``node``'s parameters replaced (Python values)."""
        doc = self.to_document()
        sec = flatten(doc[node]['ros__parameters'])
        sec.update(values)
        doc[node]['ros__parameters'] = _nest(sec)
        return _build(doc, self.source, (), strict=False)

    def to_document(self, use_sim_time: bool = False) -> dict:
        """The scenario as a parameter-file document (nested mappings, complete values).
        With ``use_sim_time``, every node but the plant gets ``use_sim_time: true``."""
        doc = {'esdi': {'ros__parameters': {'graph': self.graph}}}
        for node, vals in {**self.values, **self.extra}.items():
            v = dict(vals)
            if use_sim_time and node != self.plant_node:
                v['use_sim_time'] = True
            doc[node] = {'ros__parameters': _nest(v)}
        return copy.deepcopy(doc)

    def write_params_file(self, path, use_sim_time: bool = True) -> str:
        """Write the complete, validated parameters as a ROS 2 parameter file."""
        return write_generated(path, self.to_document(use_sim_time), self.source)


def write_generated(path, doc: dict, source: str, note: str = '') -> str:
    """Write the parameter document ``doc`` to ``path`` after the comment line that names
    the file it came from (what the recorder and the field map read back)."""
    with open(path, 'w', encoding='utf-8') as fh:
        fh.write(f'# generated by esdi_ros from {source}{note}\n')
        yaml.safe_dump(doc, fh, sort_keys=False, default_flow_style=None)
    return str(path)


def load(path, overrides: Iterable[str] = ()) -> Scenario:
    """Read and validate a scenario file; ``overrides`` are ``node.param=value`` strings."""
    path = os.fspath(path)
    return _build(read_document(path), path, overrides)


def read_document(path: str):
    """The parsed YAML document of the parameter file ``path`` (:func:`read_yaml`);
    ScenarioError for a file that is missing, a directory, unreadable or not text."""
    try:
        with open(path, 'rb') as fh:
            data = fh.read()
    except FileNotFoundError:
        raise ScenarioError(f'{path}: no such scenario file') from None
    except IsADirectoryError:
        raise ScenarioError(f'{path}: is a directory, not a scenario file') from None
    except OSError as err:
        raise ScenarioError(f'{path}: cannot read: {err.strerror}') from err
    return read_yaml(decode_text(data, path), path)


def decode_text(data: bytes, source: str) -> str:
    """``data`` as UTF-8 text (a BOM allowed), or a :class:`ScenarioError` naming the line
    of the first byte that is not: a parameter file is a YAML text file."""
    try:
        text = data.decode('utf-8-sig')
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b'\n') + 1
        raise ScenarioError(f'{source}: not a text file: line {line} (byte {err.start}) is not UTF-8 '
                            f'({data[err.start:err.start + 1]!r}); a scenario file is YAML text in UTF-8') from None
    if '\0' in text:
        line = text[:text.index('\0')].count('\n') + 1
        raise ScenarioError(f'{source}: not a text file: line {line} holds a NUL byte; a scenario file is YAML '
                            'text in UTF-8')
    return text


def from_document(doc: dict, source: str = '<dict>', overrides: Iterable[str] = ()) -> Scenario:
    """Validate a parameter-file document that is already parsed."""
    return _build(copy.deepcopy(doc), source, overrides)


def parse_override(text: str) -> tuple[str, str, Any]:
    """'node.param=value' -> (node, param, value parsed as YAML)."""
    if '=' not in text or '.' not in text.split('=', 1)[0]:
        raise ParameterError(f'--set {text!r}: expected node.param=value, e.g. plant.mass=2.0')
    key, raw = text.split('=', 1)
    if key.startswith(SHARED + '.'):
        node, param = SHARED, key[len(SHARED) + 1:]
    else:
        node, param = key.split('.', 1)
        node = node.strip().lstrip('/')
    try:
        value = yaml.load(raw, Loader=ParamFileLoader)
    except yaml.YAMLError as err:
        raise ParameterError(f'--set {text!r}: the value is not valid YAML ({yaml_error_text(err)}); expected a '
                             'YAML value such as 2.0, true, text or [1.0, 2.0]') from None
    except RecursionError:
        raise ParameterError(f'--set {text!r}: the value is nested too deeply') from None
    return node, param.strip(), value


def _sections(doc, source):
    if not isinstance(doc, dict) or not doc:
        raise ScenarioError(f'{source}: expected a mapping of node names to '
                            '{ros__parameters: {...}}, got ' + type(doc).__name__)
    out = {}
    for name, body in doc.items():
        if not isinstance(name, str):
            raise ScenarioError(f'{source}: section name {name!r} is not a string')
        key = name if name == SHARED else name.lstrip('/')
        if not isinstance(body, dict) or set(body) != {'ros__parameters'} \
                or not isinstance(body['ros__parameters'], dict):
            raise ScenarioError(f'{source}: section {name!r} must contain exactly one key, '
                                'ros__parameters, holding a mapping')
        if key in out:
            raise ScenarioError(f'{source}: section {name!r}: node {key!r} given twice (as {key!r} and '
                                f'{"/" + key!r}); give each node one section')
        out[key] = flatten(body['ros__parameters'])
        nested = [k for k, _ in _leaves(body['ros__parameters'])]
        if len(out[key]) != len(nested):
            twice = sorted({k for k in nested if nested.count(k) > 1})[0]
            raise ScenarioError(f'{source}: {key}.{twice}: parameter given twice (as a dotted key and nested); '
                                'give each parameter once')
    return out


def resolve_path(value: str, source: str | None) -> str:
    """A file-path parameter (``Spec.path``): a relative path is relative to the directory of
    the scenario file ``source`` (made absolute, so that the generated parameter files and
    the bags name the same file); ``source`` None (a ``--set`` override) or no file: as
    given, relative to the working directory."""
    if value and source and not os.path.isabs(value) and os.path.isfile(source):
        return os.path.join(os.path.dirname(os.path.abspath(source)), value)
    return value


def _build(doc, source, overrides=(), strict=True) -> Scenario:
    secs = _sections(doc, source)
    esdi = secs.pop('esdi', {})
    for k in esdi:
        if k == 'robots':
            raise ScenarioError(f'{source}: esdi.robots: a fleet file; this takes the scenario of one robot '
                                '(esdi run, esdi simulate, esdi check and esdi plot take fleets)')
        if k not in {s.name for s in ESDI_SPECS}:
            raise ScenarioError(f'{source}: esdi.{k}: unknown key; allowed: graph')
    graph = ESDI_SPECS[0].validate(esdi.get('graph', graphs.DEFAULT_GRAPH), f'{source}: esdi.', strict)
    shared = secs.pop(SHARED, {})
    graph_nodes = graphs.GRAPHS[graph].node_names
    for name in secs:
        if name not in graph_nodes and name not in OPTIONAL_NODES:
            other = [g.name for g in graphs.GRAPHS.values() if name in g.node_names]
            why = f'it belongs to the {other[0]} graph' if other else 'unknown section'
            raise ScenarioError(f'{source}: section {name!r}: {why}; the {graph} graph has the nodes '
                                f'{", ".join(graph_nodes)} (optional: {", ".join(OPTIONAL_NODES)}; '
                                'and /** for shared values)')
    # overrides (non-strict: integers become doubles where a double is expected)
    over: dict = {}
    shared_over: set = set()
    for text in overrides:
        node, param, value = parse_override(text)
        if node == SHARED:
            shared[param] = value
            shared_over.add(param)
            continue
        if node not in graph_nodes and node not in OPTIONAL_NODES:
            raise ParameterError(f'--set {text!r}: no node {node!r} in the {graph} graph '
                                 f'({", ".join(graph_nodes)})')
        over.setdefault(node, {})[param] = value
    for name in set(over) | set(graph_nodes):
        secs.setdefault(name, {})

    values, extra = {}, {}
    shared_used = set()
    for name, sec in secs.items():
        mine = over.get(name, {})
        for tkey in ('field.type', 'manifold.type'):
            if tkey in mine and mine[tkey] != sec.get(tkey):
                # --set switched the type: the file's keys of the old type no longer apply
                prefix = tkey.split('.')[0] + '.'
                sec = {k: v for k, v in sec.items() if not k.startswith(prefix)}
        raw = {**shared, **sec, **mine}
        explicit = set(sec) | set(mine)
        where = f'{source}: {name}.'
        # the type keys first: they decide which other keys exist
        if name in FIELD_OWNERS and 'field.type' in raw:
            raw['field.type'] = FIELD_TYPE.validate(raw['field.type'], where, strict)
        if name in MANIFOLD_OWNERS and 'manifold.type' in raw:
            raw['manifold.type'] = MANIFOLD_TYPE.validate(raw['manifold.type'], where, strict)
        table = {s.name: s for s in specs_for(name, raw)}
        table['use_sim_time'] = USE_SIM_TIME
        for key in shared_over & set(table):      # --set /**.key=value: every node that declares key
            raw[key] = shared[key]
        vals = {}
        for key, value in raw.items():
            if key not in table:
                if key not in explicit:
                    continue                                     # a /** key this node does not declare
                raise ScenarioError(f'{where}{key}: unknown parameter; {name} declares: '
                                    + ', '.join(sorted(table)))
            if key in shared:
                shared_used.add(key)
            is_override = key in mine or key in shared_over
            vals[key] = table[key].validate(value, where, strict and not is_override)
            if table[key].path:
                vals[key] = resolve_path(vals[key], None if is_override else source)
        for spec in table.values():
            if spec.name not in vals and spec.name != 'use_sim_time':
                vals[spec.name] = tuple(spec.default) if isinstance(spec.default, list) else spec.default
        if vals.pop('use_sim_time', False) and name == graphs.GRAPHS[graph].plant:
            raise ScenarioError(f'{where}use_sim_time = True: the {name} publishes /clock and must run '
                                'on wall-clock time (remove the key)')
        (values if name in graph_nodes else extra)[name] = vals
    unused = set(shared) - shared_used
    if unused:
        raise ScenarioError(f'{source}: /**.{sorted(unused)[0]}: no node of the {graph} graph '
                            'declares this parameter')
    sc = Scenario(graph, values, source, extra)
    _check_consistency(sc)
    return sc


def check_source_seeking(sc: Scenario) -> tuple:
    """The source-seeking graph's consistency (a 2-D field, a valid manifold and force law);
    returns (the shortest period the sample rate must resolve, its description)."""
    m = sc.manifold()
    sc.force_law()
    if sc.field().dim != 2:
        raise ParameterError('sensor.field.type: source seeking needs a 2-D field')
    per = 2 * np.pi * sc.values['controller']['epsilon'] / m.max_harmonic
    return per, f'the dither period of the highest harmonic, 2 pi epsilon / {m.max_harmonic}'


def check_classical_es(sc: Scenario) -> tuple:
    """The classical graph's consistency (a 1-D field); returns (the shortest period the
    sample rate must resolve, its description)."""
    if sc.field().dim != 1:
        raise ParameterError('siso_plant.field.type: the classical loop needs a 1-D field')
    per = 2 * np.pi / sc.values['es_controller']['epsilon']
    tr, det = float(np.trace(SISO_A)), float(np.linalg.det(SISO_A))
    disc = tr * tr / 4 - det            # closed form: eigvals of the double root are inexact
    fastest = abs(tr) / 2 + np.sqrt(disc) if disc >= 0 else np.sqrt(det)
    return min(per, MIN_SAMPLES_PER_DITHER_PERIOD / fastest), \
        'the dither period 2 pi / epsilon and 20 / (fastest plant rate)'


def _check_consistency(sc: Scenario):
    src = sc.source
    try:
        sc.field()
        per, what = sc.spec.function('consistency')(sc)
    except EsdiError as err:
        raise ScenarioError(f'{src}: {err}') from err
    plant = sc.plant_node
    rates = {n: sc.values[n]['sample_rate'] for n in sc.nodes if 'sample_rate' in sc.values[n]}
    if len(set(rates.values())) > 1:
        raise ScenarioError(f'{src}: sample_rate differs between nodes {rates}; set it once under /**')
    h = sc.h
    n = per / h
    if n < MIN_SAMPLES_PER_DITHER_PERIOD * (1 - 1e-9):          # rounding of eigvals / periods
        raise ScenarioError(
            f'{src}: {plant}.sample_rate = {1 / h:g} Hz does not resolve the dither: {n:.3g} samples per '
            f'{what} = {per:.4g} s; need >= {MIN_SAMPLES_PER_DITHER_PERIOD}, i.e. sample_rate >= '
            f'{MIN_SAMPLES_PER_DITHER_PERIOD / per:.4g} Hz')
    if sc.duration < h:
        raise ScenarioError(f'{src}: {plant}.duration = {sc.duration:g} s is shorter than one sample')
