"""The node graphs' bags: what a run of a graph records, and reading it back.

Above the storage (:mod:`esdi_ros.core.bag`, which knows no graph and no scenario) and
above the scenario loader (:mod:`esdi_ros.core.scenario`): this module knows which
topics a graph's bag holds and what each carries, and that a bag stores its scenario.
The topics come from the graph description (:mod:`esdi_ros.core.graphs`: a
:class:`~esdi_ros.core.graphs.GraphSpec`'s ``step_topics``, in the order a step
publishes them, and its ``state_topic``); there is no other topic table.

* :func:`graph_topics`: {relative name: (type, Trajectory key)} of a graph's per-step
  topics (:data:`TOPICS` is the same for every graph, derived);
* the scenario of a bag: stored as the attachment :data:`SCENARIO_ATTACHMENT`
  (``scenario.yaml``, media type ``application/yaml``; the storage also writes it as
  ``PATH/scenario.yaml`` and names it in metadata.yaml's ``custom_data``:
  ``esdi_ros.scenario: scenario.yaml``), the validated parameter document as YAML after
  a comment line naming the file it came from (:func:`scenario_yaml`,
  :func:`load_scenario_yaml`, :func:`stored_scenario`).  ``esdi check`` needs nothing
  else;
* :func:`write_trajectory`: the bag a lockstep run of a trajectory's graph records,
  offline; :func:`read_run`: a graph's bag decoded into arrays (:class:`Run`).

Time: a message's log time is the simulated time t_k = k h (ns, :func:`step_stamp_ns`)
of the sample it belongs to; stamped messages carry the same stamp, frame
:data:`FRAME_ID`.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import yaml

from . import cdr, graphs, scenario
from .bag import DATA, LOG, BagError, BagReader, BagWriter, QosProfile

#: the name of the attachment that holds a bag's scenario (module docstring)
SCENARIO_ATTACHMENT = 'scenario.yaml'
FRAME_ID = 'world'


# --- the graphs' topics -----------------------------------------------------------------

def graph_topics(graph: str = graphs.DEFAULT_GRAPH) -> dict:
    """The per-step topics of ``graph`` (``graphs.GRAPHS[graph].step_topics``, in the order
    a step publishes them): {relative name (or /clock): (type, Trajectory key; None for
    /clock)}.  A lockstep run publishes each once per sample k, and /clock once more (t_N).
    An unknown graph is a ParameterError naming it."""
    return {t.name: (t.type, t.key) for t in graphs.graph(graph).step_topics}


class _PerGraph(Mapping):
    """A read-only view {graph: of(spec)} of :data:`esdi_ros.core.graphs.GRAPHS`, derived
    on every access (so it follows the graph table; it holds nothing itself)."""

    def __init__(self, of, what: str):
        self._of = of
        self._what = what

    def __getitem__(self, graph):
        spec = graphs.GRAPHS.get(graph)
        if spec is None:
            raise KeyError(graph)
        return self._of(spec)

    def __iter__(self):
        return iter(graphs.GRAPHS)

    def __len__(self):
        return len(graphs.GRAPHS)

    def __repr__(self):
        return f'<{self._what}: {dict(self)!r}>'


#: {graph: :func:`graph_topics` (graph)} for every graph of :data:`esdi_ros.core.graphs.GRAPHS`:
#: derived from the graph description on each access, not a table of its own
TOPICS = _PerGraph(lambda spec: graph_topics(spec.name), 'the graphs\' per-step topics (derived from graphs.GRAPHS)')


def graph_qos(graph: str = graphs.DEFAULT_GRAPH) -> dict:
    """The QoS profiles the graph's publishers offer, as discovery reports them."""
    return {rel: (QosProfile(),) for rel in graph_topics(graph)}


def resolve_topic(name: str, namespace: str = '/') -> str:
    """The absolute name of a topic name in a node's namespace ('~' is not supported)."""
    if name.startswith('/'):
        return name
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    return f'{ns}/{name}'


def step_stamp_ns(k, h: float) -> int:
    """The stamp t_k = k h of sample k in ns (rounded to the nearest ns)."""
    return int(round(k * h * 1e9))


# --- the stored scenario ----------------------------------------------------------------

_STORED_FROM = '# scenario stored by esdi_ros from '


def scenario_yaml(sc) -> str:
    """The scenario as stored in a bag: its complete validated parameter document, after
    a comment line naming the file it came from."""
    return (f'{_STORED_FROM}{sc.source}\n'
            + yaml.safe_dump(sc.to_document(use_sim_time=True), sort_keys=False, default_flow_style=None))


def scenario_attachment(sc) -> dict:
    """The ``attachments`` entry of :class:`~esdi_ros.core.bag.BagWriter` that stores
    scenario ``sc``: {:data:`SCENARIO_ATTACHMENT`: ('application/yaml', bytes)}."""
    return {SCENARIO_ATTACHMENT: ('application/yaml', scenario_yaml(sc).encode('utf-8'))}


def load_scenario_yaml(text: str, source: str):
    """The Scenario of a bag's stored scenario YAML (``source`` names it in messages,
    with the original file if the YAML says)."""
    first = text.split('\n', 1)[0]
    if first.startswith(_STORED_FROM):
        source = f'{first[len(_STORED_FROM):].strip()} (stored in {source})'
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise BagError(f'{source}: the stored scenario is not valid YAML: {err}') from None
    return scenario.from_document(doc, source)


def stored_scenario(reader: BagReader) -> str | None:
    """The scenario YAML text a bag stores (:data:`SCENARIO_ATTACHMENT`), or None."""
    data = reader.attachment(SCENARIO_ATTACHMENT)
    return None if data is None else data.decode('utf-8')


# --- writing ----------------------------------------------------------------------------

def write_trajectory(path, traj, namespace: str = '/', qos: dict | None = None, **kw) -> dict:
    """Write a :class:`~esdi_ros.core.simulate.Trajectory` (digital model, any graph)
    as the bag a lockstep run of its node graph records: the topics of
    :func:`graph_topics` (graph), one message each per sample k with stamp and log time
    t_k, in the order the graph publishes them within a step, and a last /clock t_N (the
    plant publishes it when the run is complete); the scenario attached.  ``qos`` maps
    relative topic names to offered QoS profile lists (default: :func:`graph_qos`);
    ``kw`` go to :class:`~esdi_ros.core.bag.BagWriter`."""
    sc = traj.scenario
    topics = graph_topics(sc.graph)
    qos = graph_qos(sc.graph) if qos is None else qos
    encoders = []
    for rel, (type_name, key) in topics.items():
        if type_name == cdr.CLOCK:
            def enc(k, t):
                return cdr.encode_clock(t)
        elif type_name == cdr.FLOAT64:
            def enc(k, t, col=traj.data[key].tolist()):
                return cdr.encode_float64(col[k])
        else:
            def enc(k, t, col=traj.data[key].tolist()):
                return cdr.encode_stamped(t, FRAME_ID, col[k][0], col[k][1], 0.0)
        encoders.append((resolve_topic(rel, namespace), type_name, enc, qos.get(rel, (QosProfile(),))))
    with BagWriter(path, attachments=scenario_attachment(sc), **kw) as w:
        for name, type_name, _, offered in encoders:
            w.add_topic(name, type_name, offered)
        n = len(traj.t)
        for k in range(n):
            t = step_stamp_ns(k, sc.h)
            for name, _, enc, _ in encoders:
                w.write(name, t, enc(k, t))
        t = step_stamp_ns(n, sc.h)
        w.write(resolve_topic('/clock', namespace), t, cdr.encode_clock(t))
    return w.metadata()


# --- reading ----------------------------------------------------------------------------

@dataclass
class Series:
    """The messages of one topic: log times (ns), stamps (ns, None for Float64) and
    values (N, 3) for stamped types, (N,) for Float64 and Clock (the clock in ns)."""

    topic: str
    type: str
    log_time: object
    stamp: object
    values: object

    @property
    def t(self):
        """Log times in seconds."""
        import numpy as np
        return np.asarray(self.log_time, dtype=np.int64) / 1e9

    def __len__(self):
        return len(self.log_time)


@dataclass
class Run:
    """A recorded run: the series of each graph topic (keyed by relative name), the
    bag's scenario (or None), the reader (for counts and notes), the namespace and the
    graph (a key of :data:`esdi_ros.core.graphs.GRAPHS`)."""

    path: str
    series: dict
    scenario: object
    reader: BagReader
    namespace: str
    graph: str = graphs.DEFAULT_GRAPH

    def __getitem__(self, rel):
        return self.series[rel]

    @property
    def topics(self) -> dict:
        """The graph's per-step topics (:func:`graph_topics`)."""
        return graph_topics(self.graph)

    @property
    def spec(self):
        """The graph's description (:mod:`esdi_ros.core.graphs`)."""
        return graphs.graph(self.graph)


def _namespace_of(topics, graph, namespace):
    if namespace is not None:
        return namespace
    state = graphs.graph(graph).state_topic
    cands = sorted(n[:-len(state) - 1] or '/' for n in topics if n.endswith('/' + state))
    if len(cands) == 1:
        return cands[0]
    if not cands:
        raise BagError(f'no {state} topic in the bag (topics: ' + ', '.join(sorted(topics)) + ')')
    raise BagError(f'{state} topics in several namespaces ({", ".join(cands)}): choose one with --namespace')


def _graph_of(topics, sc) -> str:
    """The graph of a bag: its scenario's, else the one whose state topic it has (the
    default graph if none or several)."""
    if sc is not None:
        return sc.graph
    return graphs.graph_of_topics(topics) or graphs.DEFAULT_GRAPH


def read_run(path, namespace: str | None = None) -> Run:
    """Decode the graph topics of a bag into arrays (:class:`Series`); the graph is the
    stored scenario's (or, without one, the one whose state topic the bag has)."""
    import numpy as np
    r = BagReader(path)
    text = stored_scenario(r)
    sc = load_scenario_yaml(text, f'{path}:{SCENARIO_ATTACHMENT}') if text is not None else None
    graph = _graph_of(r.topics, sc)
    ns = _namespace_of(r.topics, graph, namespace)
    series = {}
    for rel, (type_name, _) in graph_topics(graph).items():
        name = resolve_topic(rel, ns)
        info = r.topics.get(name)
        if info is None:
            continue
        if info.type != type_name:
            raise BagError(f'{path}: topic {name} has type {info.type}, expected {type_name}')
        msgs = r.topic_messages(name)
        log = np.array([m[LOG] for m in msgs], dtype=np.int64)
        stamp, vals = cdr.decode_arrays(type_name, [m[DATA] for m in msgs])
        series[rel] = Series(name, type_name, log, stamp, vals)
    return Run(str(path), series, sc, r, ns, graph)


__all__ = ['FRAME_ID', 'SCENARIO_ATTACHMENT', 'TOPICS', 'Run', 'Series', 'graph_qos', 'graph_topics',
           'load_scenario_yaml', 'read_run', 'resolve_topic', 'scenario_attachment', 'scenario_yaml',
           'step_stamp_ns', 'stored_scenario', 'write_trajectory']
