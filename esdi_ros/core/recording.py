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

Fleets (:mod:`esdi_ros.core.fleet`): several robots, each a whole graph in its own
namespace, on one simulated time.  A fleet's bag is ONE bag: every robot's per-step
topics under its namespace (``/a05/position``, ``/a05/velocity``, ..., exactly a single
robot's topics resolved in the robot's namespace) and ONE ``/clock``; the stored scenario
is the fleet document (:meth:`Fleet.to_document <esdi_ros.core.fleet.Fleet.to_document>`:
``esdi.robots`` and every node under its fully qualified name ``/a05/plant``).  A single
robot run under a namespace stores the same kind of document (sections ``/ns/<node>``,
no ``esdi.robots``).  :func:`write_fleet` writes one offline (what ``esdi simulate
FLEETFILE --bag`` writes), :func:`read_fleet` reads every robot's :class:`Run`
({namespace: Run}, the namespaces from the stored fleet or, without one, from the state
topics found), :func:`read_run` one robot's (``namespace``) of it, and
:func:`stored_fleet` / :func:`load_fleet_yaml` the stored fleet.

Time: a message's log time is the simulated time t_k = k h (ns, :func:`step_stamp_ns`)
of the sample it belongs to; stamped messages carry the same stamp, frame
:data:`FRAME_ID`.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import yaml

from . import cdr, fleet as fleets, graphs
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


def step_stamps_ns(k, h: float):
    """:func:`step_stamp_ns` of every sample index in ``k`` (int64 array): the same float64
    products k h 1e9 rounded half to even, as Python's ``round`` does."""
    import numpy as np
    return np.rint(np.asarray(k, dtype=np.int64) * h * 1e9).astype(np.int64)


# --- the stored scenario ----------------------------------------------------------------

_STORED_FROM = '# scenario stored by esdi_ros from '


def scenario_yaml(sc) -> str:
    """The scenario as stored in a bag: its complete validated parameter document, after
    a comment line naming the file it came from.  ``sc`` is a Scenario or a
    :class:`~esdi_ros.core.fleet.Fleet` (its fleet document: every node under its fully
    qualified name; a fleet of one robot at the root stores the robot's scenario as is)."""
    return (f'{_STORED_FROM}{sc.source}\n'
            + yaml.safe_dump(sc.to_document(use_sim_time=True), sort_keys=False, default_flow_style=None))


def scenario_attachment(sc) -> dict:
    """The ``attachments`` entry of :class:`~esdi_ros.core.bag.BagWriter` that stores
    scenario (or fleet) ``sc``: {:data:`SCENARIO_ATTACHMENT`: ('application/yaml', bytes)}."""
    return {SCENARIO_ATTACHMENT: ('application/yaml', scenario_yaml(sc).encode('utf-8'))}


def _stored_source(text: str, source: str) -> str:
    first = text.split('\n', 1)[0]
    if first.startswith(_STORED_FROM):
        return f'{first[len(_STORED_FROM):].strip()} (stored in {source})'
    return source


def _single_namespace(doc) -> str | None:
    """The namespace of a stored single-robot document whose sections are ``/ns/<node>``
    (a robot run under a namespace; no ``esdi.robots``), or None."""
    if not isinstance(doc, dict):
        return None
    esdi = next((v for k, v in doc.items() if isinstance(k, str) and k.lstrip('/') == 'esdi'), None)
    if isinstance(esdi, dict) and isinstance(esdi.get('ros__parameters'), dict) \
            and 'robots' in esdi['ros__parameters']:
        return None
    found = {k.lstrip('/').rsplit('/', 1)[0] for k in doc
             if isinstance(k, str) and k.startswith('/') and not k.startswith('/**') and '/' in k.lstrip('/')}
    return found.pop() if len(found) == 1 else None


def load_fleet_yaml(text: str, source: str):
    """The :class:`~esdi_ros.core.fleet.Fleet` of a bag's stored scenario YAML: a fleet
    document (several robots), a namespaced robot's document, or a plain scenario (a
    fleet of one robot at the root).  ``source`` names it in messages, with the original
    file if the YAML says."""
    source = _stored_source(text, source)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise BagError(f'{source}: the stored scenario is not valid YAML: {err}') from None
    return fleets.from_fleet_document(doc, source, namespace=_single_namespace(doc))


def load_scenario_yaml(text: str, source: str):
    """The Scenario of a bag's stored scenario YAML (``source`` names it in messages,
    with the original file if the YAML says); a stored fleet of several robots is a
    BagError (:func:`load_fleet_yaml` reads it)."""
    fl = load_fleet_yaml(text, source)
    if len(fl) > 1:
        raise BagError(f'{_stored_source(text, source)}: stores a fleet of {len(fl)} robots '
                       f'({", ".join(fl.robots)}); read one robot with read_run(path, namespace), all with '
                       'read_fleet')
    return fl.first


def stored_scenario(reader: BagReader) -> str | None:
    """The scenario YAML text a bag stores (:data:`SCENARIO_ATTACHMENT`), or None."""
    data = reader.attachment(SCENARIO_ATTACHMENT)
    return None if data is None else data.decode('utf-8')


def stored_fleet(reader: BagReader, path=None):
    """The :class:`~esdi_ros.core.fleet.Fleet` a bag stores (:func:`load_fleet_yaml`), or None."""
    text = stored_scenario(reader)
    return None if text is None else load_fleet_yaml(text, f'{path or reader.path}:{SCENARIO_ATTACHMENT}')


# --- writing ----------------------------------------------------------------------------

def write_trajectory(path, traj, namespace: str = '/', qos: dict | None = None, stored=None, **kw) -> dict:
    """Write a :class:`~esdi_ros.core.simulate.Trajectory` (digital model, any graph)
    as the bag a lockstep run of its node graph records: the topics of
    :func:`graph_topics` (graph), one message each per sample k with stamp and log time
    t_k, in the order the graph publishes them within a step, and a last /clock t_N (the
    plant publishes it when the run is complete); the scenario attached (``stored``, a
    Scenario or Fleet; default the trajectory's scenario).  ``qos`` maps relative topic
    names to offered QoS profile lists (default: :func:`graph_qos`); ``kw`` go to
    :class:`~esdi_ros.core.bag.BagWriter`."""
    return write_fleet(path, {namespace: traj}, traj.scenario if stored is None else stored, qos, **kw)


def write_fleet(path, trajs, stored, qos: dict | None = None, **kw) -> dict:
    """Write the trajectories of a fleet ({namespace: Trajectory}, one simulated time: the
    same graph, h and number of samples) as ONE bag (module docstring): per sample k
    every robot's topics in its namespace, robot after robot, each in the order the
    graph publishes them within a step, the global ones (/clock) once (with the first
    robot's); a last /clock t_N; ``stored`` (a
    :class:`~esdi_ros.core.fleet.Fleet` or Scenario) attached as the bag's scenario."""
    if not trajs:
        raise BagError(f'{path}: no trajectories to write')
    first = next(iter(trajs.values()))
    sc0 = first.scenario
    for ns, tr in trajs.items():
        if tr.scenario.graph != sc0.graph or tr.scenario.h != sc0.h or len(tr.t) != len(first.t):
            raise BagError(f'{path}: robot {ns!r} runs {len(tr.t)} samples of the {tr.scenario.graph} graph at '
                           f'h = {tr.scenario.h:g} s, the first {len(first.t)} of the {sc0.graph} graph at '
                           f'h = {sc0.h:g} s: a fleet bag holds one simulated time')
    topics = graph_topics(sc0.graph)
    qos = graph_qos(sc0.graph) if qos is None else qos
    encoders, names = [], set()
    for ns, traj in trajs.items():
        for rel, (type_name, key) in topics.items():
            name = resolve_topic(rel, ns)
            if name in names:                       # a global topic (/clock): once for the fleet
                continue
            names.add(name)
            if type_name == cdr.CLOCK:
                def enc(k, t):
                    return cdr.encode_clock(t)
            elif type_name == cdr.FLOAT64:
                def enc(k, t, col=traj.data[key].tolist()):
                    return cdr.encode_float64(col[k])
            else:
                def enc(k, t, col=traj.data[key].tolist()):
                    return cdr.encode_stamped(t, FRAME_ID, col[k][0], col[k][1], 0.0)
            encoders.append((name, type_name, enc, qos.get(rel, (QosProfile(),))))
    with BagWriter(path, attachments=scenario_attachment(stored), **kw) as w:
        for name, type_name, _, offered in encoders:
            w.add_topic(name, type_name, offered)
        n = len(first.t)
        for k in range(n):
            t = step_stamp_ns(k, sc0.h)
            for name, _, enc, _ in encoders:
                w.write(name, t, enc(k, t))
        t = step_stamp_ns(n, sc0.h)
        w.write('/clock', t, cdr.encode_clock(t))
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
    graph (a key of :data:`esdi_ros.core.graphs.GRAPHS`); ``fleet``: the bag's stored
    :class:`~esdi_ros.core.fleet.Fleet` (None without a stored scenario), of which
    ``scenario`` is this robot's."""

    path: str
    series: dict
    scenario: object
    reader: BagReader
    namespace: str
    graph: str = graphs.DEFAULT_GRAPH
    fleet: object = None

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


def state_namespaces(topics, graph) -> list:
    """The namespaces ('/' for the root, '/a05', ...) in which ``topics`` (absolute names)
    hold the graph's state topic, sorted."""
    state = graphs.graph(graph).state_topic
    return sorted(n[:-len(state) - 1] or '/' for n in topics if n.endswith('/' + state))


def _namespace_of(topics, graph, namespace):
    if namespace is not None:
        return namespace
    state = graphs.graph(graph).state_topic
    cands = state_namespaces(topics, graph)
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


def _bare(ns: str) -> str:
    """A namespace as the fleet names it: 'a05', 'team/a05'; '' for the root."""
    return ns.strip('/')


def _open(path):
    r = BagReader(path)
    return r, stored_fleet(r, path)


def _robot_scenario(path, fl, ns: str):
    """Robot ``ns``'s scenario of the stored fleet ``fl``: by namespace; a stored single
    robot whatever the namespace the bag's topics are in (a root scenario recorded
    under a namespace); None without a stored fleet."""
    if fl is None:
        return None
    sc = fl.robots.get(_bare(ns))
    if sc is not None:
        return sc
    if len(fl) == 1:
        return fl.first
    raise BagError(f'{path}: no robot {_bare(ns) or "/"!r} in the bag\'s fleet ({", ".join(fl.robots)})')


def _read(path, r: BagReader, fl, ns: str) -> Run:
    import numpy as np
    sc = _robot_scenario(path, fl, ns)
    graph = fl.first.graph if fl is not None else _graph_of(r.topics, None)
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
    return Run(str(path), series, sc, r, ns, graph, fl)


def _default_namespace(path, r: BagReader, fl) -> str:
    """The namespace of a bag read without ``namespace``: the only one (a fleet of
    several robots is a BagError naming them)."""
    if fl is not None and len(fl) > 1:
        raise BagError(f'{path}: a fleet bag of {len(fl)} robots ({", ".join(fl.robots)}): choose one with '
                       '--namespace')
    graph = fl.first.graph if fl is not None else _graph_of(r.topics, None)
    if fl is not None:
        own = resolve_topic(graphs.graph(graph).state_topic, fl.namespaces[0])
        if own in r.topics:
            return '/' + fl.namespaces[0] if fl.namespaces[0] else '/'
    return _namespace_of(r.topics, graph, None)


def read_run(path, namespace: str | None = None) -> Run:
    """Decode the graph topics of a bag into arrays (:class:`Series`); the graph is the
    stored scenario's (or, without one, the one whose state topic the bag has).
    ``namespace``: the robot's (a fleet bag: one robot of the fleet, its scenario the
    stored fleet's robot of that namespace); default: the bag's only one."""
    r, fl = _open(path)
    ns = namespace if namespace is not None else _default_namespace(path, r, fl)
    return _read(path, r, fl, ns)


def read_fleet(path) -> dict:
    """Every robot's :class:`Run` of a bag, {namespace: Run} (namespaces as the fleet
    names them: 'a05', '' for the root), in the order of the stored fleet; without a
    stored scenario the namespaces whose state topic the bag holds, sorted.  A bag of
    one robot gives {its namespace: Run}.  The runs share one reader."""
    r, fl = _open(path)
    if fl is None or len(fl) == 1:
        ns = _default_namespace(path, r, fl) if fl is not None else None
        if ns is None:
            found = state_namespaces(r.topics, _graph_of(r.topics, None))
            if not found:
                _namespace_of(r.topics, _graph_of(r.topics, None), None)     # its error
            return {_bare(n): _read(path, r, None, n) for n in found}
        return {_bare(ns): _read(path, r, fl, ns)}
    return {ns: _read(path, r, fl, '/' + ns) for ns in fl.robots}


def is_fleet(runs: dict) -> bool:
    """Whether :func:`read_fleet`'s runs are a fleet's: several robots, or a stored fleet
    file (``esdi.robots``)."""
    first = next(iter(runs.values()), None)
    return len(runs) > 1 or bool(first is not None and first.fleet is not None and first.fleet.fleet)


__all__ = ['FRAME_ID', 'SCENARIO_ATTACHMENT', 'TOPICS', 'Run', 'Series', 'graph_qos', 'graph_topics', 'is_fleet',
           'load_fleet_yaml', 'load_scenario_yaml', 'read_fleet', 'read_run', 'resolve_topic', 'scenario_attachment',
           'scenario_yaml', 'state_namespaces', 'step_stamp_ns', 'step_stamps_ns', 'stored_fleet', 'stored_scenario', 'write_fleet',
           'write_trajectory']
