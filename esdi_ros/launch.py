"""Start a scenario's node graph as OS processes (``esdi run``; there is no ``ros2 launch``
here): one per node, or several nodes composed into one process (``compose``).

Usage::

    from esdi_ros import launch
    from esdi_ros.core import scenario
    sc = scenario.load('config/fig4_disk_a1.yaml')
    result = launch.run_graph(sc)                       # blocks; progress on stderr
    result.check()                                      # raises NodeFailure unless ok
    result.summary['final_position']                    # the plant's summary

    # one more node, which the plant waits for before step 0; all in one process:
    rec = launch.NodeSpec('recorder', params={'bag': 'out/run1'}, stop_last=True)
    launch.run_graph(sc, [rec], compose='single')

Which nodes a graph has, which is the plant, in which order they start: the graph's
description (:mod:`esdi_ros.core.graphs`).  Processes (:func:`parse_compose`): a node alone
runs as ``sys.executable -m esdi_ros.nodes.<name> --ros-args -r __node:=<name>
--params-file <run dir>/params.yaml [--params-file <run dir>/<name>.params.yaml]``;
composed nodes as ``sys.executable -m esdi_ros.nodes.container --nodes A B ... --ros-args
--params-file ...`` (:mod:`esdi_ros.nodes.container`: one executor).  No console scripts
or installed data files are needed.  Each process runs in its own session, with stdout
and stderr in ``<run dir>/<process>.log``.  ``params.yaml`` is the validated scenario
(:meth:`Scenario.write_params_file`: complete values, ``use_sim_time`` for all but the
plant) with ``plant.wait_for`` = the graph's other nodes plus every extra node with
``wait=True``: the plant starts step 0 only when all of them have reported their
endpoints matched (readiness handshake, :mod:`esdi_ros.nodes.readiness`).

Status: the nodes append JSON events to ``<run dir>/status.jsonl``
(:mod:`esdi_ros.nodes.status`: progress, summary, error, finished); the launcher reads
only that (:class:`StatusReader`), never the logs.

DDS isolation: ``ROS_DOMAIN_ID`` is ``domain_id`` if given, else the environment's
``ROS_DOMAIN_ID`` if set, else a random domain in 1..200 whose Fast DDS discovery ports
(participants 0..3) are free on this machine.  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is
``discovery_range`` if given, else the environment's, else ``LOCALHOST``.  Fast DDS gets
the profile :data:`FASTDDS_PROFILE` (<run dir>/fastdds.xml: 50 ms heartbeats).

Robots (:mod:`esdi_ros.core.fleet`): a scenario run under a namespace starts its nodes with
``-r __ns:=/NS`` (and the extra nodes in that namespace too); a fleet starts every robot's
graph in its namespace, each node with its robot's generated ``params.<robot>.yaml``, plus
the ``fleet_clock`` (:mod:`esdi_ros.nodes.fleet_clock`), which then owns /clock and the
readiness handshake; node keys are 'a05/plant'.  ``only``: start just those nodes (the rest
run elsewhere over DDS; without a plant here, the nodes end themselves at t_N, see
:data:`END_ENV`); ``peers``: ``ROS_STATIC_PEERS``.

End: when the plant (every plant of a fleet) reports ``finished`` with 0 the run is complete; the plant's own
process and those of nodes with ``ends_itself=True`` get ``finish_timeout`` s to exit on
their own, then every process still running gets SIGINT, after ``grace`` s (plus
:data:`STOP_PER_NODE` s per node of the largest composed process) SIGTERM, after 2 s more SIGKILL -- first the processes without a ``stop_last`` node (each node
waits until its messages are acknowledged, :func:`esdi_ros.nodes.runtime.wait_acked`),
then, once they have exited, those with one (the recorder), which so receive every
message the others sent (inside one process the container keeps that order); a process
whose nodes have all reported ``teardown`` (stopped, acknowledged) and that is still alive
:data:`TEARDOWN_LIMIT` s later is stuck in Fast DDS's teardown: SIGKILL, and the run stays
complete if their events had code 0 (:attr:`RunResult.teardown_killed`; also for a process
the stop sequence kills after such events, and, while the run goes on, for a process of
``ends_itself`` nodes, such as those of ``--only`` without the plant).  If any
process exits before the plant has finished, or the plant fails, or the launcher gets
Ctrl-C / SIGTERM, the same stop sequence runs at once; if the launcher itself is killed,
each process gets SIGTERM from the kernel (PR_SET_PDEATHSIG).  When every process has
ended, killed or not, the Fast DDS shared-memory files (``/dev/shm/fastrtps_*``) that any
of them owned and left are removed unless another process still uses them (see
:mod:`esdi_ros.shm`; :func:`kill_and_clean` does the same for processes a caller kills).  The SIGINT and
SIGTERM handlers are installed whatever the launcher inherited (SIGINT ignored: a
background job of a shell without job control).  The result names the node that failed
(from its ``error`` event; a composed process that died without one is named with its
nodes), its error and its log.
"""
from __future__ import annotations

import dataclasses
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import yaml

from .core.errors import EsdiError, ParameterError
from .core.fleet import Fleet, as_fleet
from .core.scenario import Scenario
from .shm import domain_ports, owned_shm, remove_stale_shm, shm_files

#: highest ROS_DOMAIN_ID that Fast DDS accepts with its default port parameters
MAX_DOMAIN_ID = 232
#: random domains are drawn from this range
RANDOM_DOMAINS = (1, 200)
#: what ROS_AUTOMATIC_DISCOVERY_RANGE may be
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT')
#: lines of a failed node's log that the error report shows
TAIL_LINES = 15
#: Fast DDS profile of a run (rmw_fastrtps takes the ROS QoS from rclpy and the rest from
#: this default profile): writers send a heartbeat every 50 ms instead of every 3 s, so a
#: sample a slow reader lost in transit is resent within ~50 ms, and the plant's final
#: wait for acknowledgements takes ~0.06 s instead of ~2.5 s (measured).  Used unless
#: FASTRTPS_DEFAULT_PROFILES_FILE is set already.
FASTDDS_PROFILE = '''<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="esdi_ros_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
'''



#: s of grace per node of a composed process after SIGINT, beyond ``grace``: destroying its
#: nodes takes time (a 64-robot fleet in one process, 257 nodes, took 30 s from SIGINT to its
#: exit here, 2026-12-16)
STOP_PER_NODE = 0.15
#: s a process may spend in its DDS teardown (after its nodes' ``teardown`` status events:
#: their messages are acknowledged, the bag is closed) before it is SIGKILLed, plus
#: :data:`STOP_PER_NODE` per node, and its shared memory removed; the run stays complete.
#: Fast DDS 2.14 can deadlock there when many processes leave at once
#: (:func:`esdi_ros.nodes.runtime.release_ros`): a normal teardown takes ~0.5-1.5 s here.
#: A process killed by the stop sequence itself after a clean ``teardown`` event counts
#: the same (its event may come late: the acknowledgements and the recorder's drain first)
TEARDOWN_LIMIT = 3.0
#: the stop log's (run.json ``stop``) entry of a process killed stuck in its teardown
TEARDOWN_KILL = 'SIGKILL (teardown)'
#: a composed process of more nodes than this is named by its first and last node in
#: messages (a 64-robot fleet in one process has 257)
SHOW_NODES = 8

def _some(names: list) -> str:
    """``names`` comma-joined, or the first two and how many more when there are more than
    :data:`SHOW_NODES`."""
    if len(names) <= SHOW_NODES:
        return ', '.join(names)
    return f'{", ".join(names[:2])} and {len(names) - 2} more nodes'


class NodeFailure(EsdiError):
    """A node of the graph failed (the message names it and quotes its error)."""


@dataclass
class NodeSpec:
    """One process of the graph.

    ``module`` (default ``esdi_ros.nodes.<name>``) runs with ``python -m``; ``argv``
    replaces ``[sys.executable, '-m', module]`` (e.g. a script).  ``params`` (nested or
    dotted keys) go into ``<name>.params.yaml`` after the scenario's file (with
    ``use_sim_time: true`` unless given).  ``wait``: the plant waits for this node's
    readiness report (the node must run a :class:`~esdi_ros.nodes.readiness.ReadyReporter`).
    ``ends_itself``: after the plant finished, give the node ``finish_timeout`` s to
    exit on its own before it gets SIGINT.  ``stop_last``: a listener (the recorder)
    that gets SIGINT only once every other node has exited (:meth:`Graph.stop`)."""

    name: str
    module: str | None = None
    argv: tuple | None = None
    params: dict | None = None
    ros_args: tuple = ()
    wait: bool = True
    ends_itself: bool = False
    stop_last: bool = False
    namespace: str = ''             # a robot's ('a05'); '' the root

    @property
    def key(self) -> str:
        """The launcher's name of the node: 'a05/plant', or 'plant' at the root (also its
        name on the status channel)."""
        return f'{self.namespace}/{self.name}' if self.namespace else self.name

    @property
    def fqn(self) -> str:
        return '/' + self.key

    def command(self, params_files) -> list:
        head = list(self.argv) if self.argv else [sys.executable, '-m', self.module or f'esdi_ros.nodes.{self.name}']
        cmd = head + ['--ros-args', '-r', f'__node:={self.name}']
        if self.namespace:
            cmd += ['-r', f'__ns:=/{self.namespace}']
        for f in params_files:
            cmd += ['--params-file', str(f)]
        return cmd + list(self.ros_args)


@dataclass
class RunResult:
    """What a run did.  ``returncode`` 0: complete; 1: a node failed (``failed`` names it,
    ``message`` says how, ``log_tail`` quotes its log); 130: interrupted."""

    returncode: int
    run_dir: Path
    domain_id: int
    failed: str | None = None
    message: str = ''
    summary: dict | None = None
    logs: dict = dc_field(default_factory=dict)
    pids: dict = dc_field(default_factory=dict)
    exit_codes: dict = dc_field(default_factory=dict)
    log_tail: str = ''
    removed_shm: list = dc_field(default_factory=list)
    summaries: dict = dc_field(default_factory=dict)      # {robot namespace: its plant's summary}
    teardown_killed: list = dc_field(default_factory=list)   # processes killed stuck in their DDS teardown

    @property
    def ok(self) -> bool:
        return self.returncode == 0

    def check(self) -> 'RunResult':
        if not self.ok:
            raise NodeFailure(self.message + (f'\n--- last lines of {self.logs.get(self.failed)}:\n{self.log_tail}'
                                              if self.log_tail else ''))
        return self


# --- DDS environment -------------------------------------------------------------------------

def ports_free(domain: int, participants: int = 4) -> bool:
    """True if the unicast discovery and user ports of participants 0..participants-1 of
    ``domain`` (Fast DDS defaults: 7400 + 250 d + 10 + 2 p, + 11 + 2 p) can be bound."""
    base = domain_ports(domain).start
    for port in [base + 10 + 2 * p + i for p in range(participants) for i in (0, 1)]:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(('0.0.0.0', port))
            except OSError:
                return False
    return True


def choose_domain_id(domain_id=None, env=None, rng=None) -> int:
    """The ROS_DOMAIN_ID of a run (module docstring)."""
    env = os.environ if env is None else env
    if domain_id is None and env.get('ROS_DOMAIN_ID', '').strip():
        domain_id = env['ROS_DOMAIN_ID'].strip()
        where = 'ROS_DOMAIN_ID'
    else:
        where = '--domain-id'
    if domain_id is not None:
        try:
            d = int(domain_id)
        except (TypeError, ValueError):
            raise ParameterError(f'{where} = {domain_id!r}: expected an integer in 0..{MAX_DOMAIN_ID}') from None
        if not 0 <= d <= MAX_DOMAIN_ID:
            raise ParameterError(f'{where} = {d}: expected an integer in 0..{MAX_DOMAIN_ID} (Fast DDS port limit)')
        return d
    rng = rng or random.Random()
    candidates = list(range(RANDOM_DOMAINS[0], RANDOM_DOMAINS[1] + 1))
    rng.shuffle(candidates)
    for d in candidates[:50]:
        if ports_free(d):
            return d
    raise EsdiError('no free ROS_DOMAIN_ID found in 1..200 (50 tried); pass --domain-id')


def discovery_range(value=None, env=None) -> str:
    env = os.environ if env is None else env
    value = value or env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'LOCALHOST'
    if value not in DISCOVERY_RANGES:
        raise ParameterError(f'ROS_AUTOMATIC_DISCOVERY_RANGE = {value!r}: expected one of {", ".join(DISCOVERY_RANGES)}')
    return value


def kill_and_clean(proc, timeout: float = 10.0) -> list:
    """SIGKILL ``proc`` (a Popen or a pid, or a list of them), wait for it, and remove the
    Fast DDS shared-memory files it owned that no live process uses (what the launcher does
    for a node it had to kill); returns the files removed.  Processes that talked to each
    other map each other's segments: kill them in one call, so that each one's files are
    looked at only when all are gone."""
    procs = list(proc) if isinstance(proc, (list, tuple)) else [proc]
    locks = set().union(*(shm_files(getattr(p, 'pid', p)) for p in procs))
    for p in procs:
        try:
            os.kill(getattr(p, 'pid', p), signal.SIGKILL)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + timeout
    for p in procs:
        if hasattr(p, 'wait'):
            p.wait(max(deadline - time.monotonic(), 0.1))
        else:
            while time.monotonic() < deadline and process_running(p):
                time.sleep(0.02)
    return remove_stale_shm(owned_shm(locks))


def process_state(pid: int) -> str:
    """The state letter of process ``pid`` (/proc/<pid>/stat: 'R', 'S', 'Z', ...), '' if
    there is no such process."""
    try:
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().rsplit(')', 1)[1].split()[0]
    except OSError:
        return ''


def process_running(pid: int) -> bool:
    """``pid`` exists and is no zombie."""
    return process_state(pid) not in ('', 'Z')


# --- composition ------------------------------------------------------------------------------

#: the module that runs several of the package's nodes in one process (``container``)
CONTAINER = 'esdi_ros.nodes.container'
#: the file (in the run directory) every node appends its status events to, one JSON object
#: a line (:mod:`esdi_ros.nodes.status`); its path reaches the nodes in this variable
STATUS_FILE, STATUS_ENV = 'status.jsonl', 'ESDI_STATUS_FILE'
#: ``--only`` without the plant: the local nodes end themselves once their /clock reaches
#: t_N (:data:`esdi_ros.nodes.status.END_ENV`, whose comment says how they fail; the status
#: module imports no rclpy)
from .nodes.status import END_ENV  # noqa: E402
COMPOSE_MODES = ('separate', 'single', 'robot')


def composable(spec: NodeSpec) -> bool:
    """Whether ``spec`` is one of the package's nodes (a container can run it): no own
    command line, module, or ros-args."""
    from .core import graphs
    return spec.argv is None and spec.module is None and not spec.ros_args and spec.name in graphs.composable_nodes()


def node_specs(fl: Fleet, extra=()) -> list:
    """The NodeSpecs of a run in start order: every robot's nodes but the plants, the
    extra nodes (at the root), the plants last."""
    plant = fl.first.plant_node
    return ([NodeSpec(n, namespace=ns) for ns in fl.robots for n in fl.first.nodes if n != plant] + list(extra)
            + [NodeSpec(plant, namespace=ns) for ns in fl.robots])


def parse_compose(compose, sc, extra=()) -> list:
    """The process groups of a run: a list of tuples of node keys (:attr:`NodeSpec.key`),
    one per process.

    ``compose``: None or ``'separate'`` (one process per node), ``'single'`` (every node
    the package can compose -- every robot's and the extra ones such as the recorder -- in
    one process; nodes with a command of their own run alone), ``'robot'`` (one process per
    robot with its nodes; the extra nodes alone), or groups
    ``'plant+sensor,highpass+controller'`` (per robot; nodes not named run alone).  Errors
    (one line, before anything starts) for an unknown node, a node named twice, a node of
    another graph, a node that cannot be composed.  ``sc``: a Scenario or a Fleet."""
    from .core import graphs
    fl = as_fleet(sc)
    plant = fl.first.plant_node
    all_specs = node_specs(fl, extra)
    specs = {s.key: s for s in all_specs}
    order = [s.key for s in all_specs]
    mode = 'separate' if compose is None else str(compose).strip()
    if mode == 'separate':
        return [(n,) for n in order]
    if mode == 'single':
        together = tuple(n for n in order if composable(specs[n]))
        return [together] + [(n,) for n in order if n not in together]
    if mode == 'robot':
        groups = [tuple(s.key for s in all_specs if s.namespace == ns and s.name in fl.first.nodes)
                  for ns in fl.robots]
        inside = {k for g in groups for k in g}
        return groups + [(n,) for n in order if n not in inside]
    graph_names = list(fl.first.nodes)
    base = {n: NodeSpec(n) for n in graph_names}
    base.update({x.name: x for x in extra})
    base_order = [n for n in graph_names if n != plant] + [x.name for x in extra] + [plant]
    groups, seen = [], set()
    for part in mode.split(','):
        names = tuple(n.strip() for n in part.split('+'))
        if not part.strip() or not all(names):
            raise ParameterError(f'--compose {compose!r}: empty group or node name; expected separate, single '
                                 'or groups like plant+sensor,highpass+controller')
        for n in names:
            if n in seen:
                raise ParameterError(f'--compose {compose!r}: node {n!r} is named twice')
            seen.add(n)
            if n not in base:
                other = [g.name for g in graphs.GRAPHS.values() if n in g.node_names and g.name != fl.graph]
                why = (f'it belongs to the {other[0]} graph, the scenario runs {fl.graph}' if other else
                       'no such node in this run')
                raise ParameterError(f'--compose {compose!r}: node {n!r}: {why} (nodes: {", ".join(base_order)})')
            if not composable(base[n]):
                raise ParameterError(f'--compose {compose!r}: node {n!r} has a command of its own and cannot '
                                     'share a process')
        groups.append(names)
    out = []
    for names in groups:                # a group of graph nodes: one process per robot
        if all(n in graph_names for n in names):
            out += [tuple(NodeSpec(n, namespace=ns).key for n in names) for ns in fl.robots]
        else:
            out.append(tuple(k for n in names for k in ([NodeSpec(n, namespace=ns).key for ns in fl.robots]
                                                         if n in graph_names else [n])))
    inside = {k for g in out for k in g}
    return out + [(n,) for n in order if n not in inside]


@dataclass
class Process:
    """One OS process of a run: one node, or several (``container``)."""

    name: str                 # the node's name, or 'a+b+c'
    specs: list

    @property
    def nodes(self) -> list:
        return [s.key for s in self.specs]

    @property
    def composed(self) -> bool:
        return len(self.specs) > 1

    def command(self, files: dict) -> list:
        if not self.composed:
            return self.specs[0].command(files[self.specs[0].key])
        params = list(dict.fromkeys(f for s in self.specs for f in files[s.key]))
        cmd = [sys.executable, '-m', CONTAINER, '--nodes', *self.nodes, '--ros-args']
        for f in params:
            cmd += ['--params-file', str(f)]
        return cmd


# --- the launcher --------------------------------------------------------------------------------

def new_run_dir() -> Path:
    """A new ``esdi-run-*`` directory for a run's parameter file and logs: under
    ``$ROS_LOG_DIR`` when it is set (where ROS 2 puts logs, rcl's node logs included), else
    in the temporary directory."""
    parent = os.environ.get('ROS_LOG_DIR') or None
    if parent:
        try:
            os.makedirs(parent, exist_ok=True)
        except OSError as e:
            raise EsdiError(f'ROS_LOG_DIR = {parent!r}: cannot create it ({e.strerror}); set it to a writable '
                            'directory or pass --run-dir') from None
    return Path(tempfile.mkdtemp(prefix='esdi-run-', dir=parent))


def parse_only(only, keys, extra_keys=()) -> set | None:
    """``--only NODE[,NODE...]``: the set of node keys to start here (None: all);
    a ParameterError (one line, before anything starts) for an unknown or repeated node."""
    if only is None:
        return None
    names = [n.strip().strip('/') for n in (only.split(',') if isinstance(only, str) else only)]
    seen = set()
    for n in names:
        if not n:
            raise ParameterError(f'--only {only!r}: empty node name; expected NODE[,NODE...] such as plant,sensor')
        if n in seen:
            raise ParameterError(f'--only {only!r}: node {n!r} is named twice')
        if n not in keys:
            hint = ' (the recorder runs where --bag is given)' if n == 'recorder' else ''
            raise ParameterError(f'--only {only!r}: no node {n!r} in this run{hint} (nodes: {", ".join(keys)})')
        seen.add(n)
    return seen | set(extra_keys)


def check_peers(peers) -> tuple:
    """``--peers ADDR...``: Fast DDS initial peers (``ROS_STATIC_PEERS``): IP addresses or
    host names; a ParameterError naming a bad one."""
    import ipaddress
    import re
    out = []
    for p in peers or ():
        p = str(p).strip()
        try:
            ipaddress.ip_address(p)
        except ValueError:
            if not re.fullmatch(r'[A-Za-z0-9]([A-Za-z0-9-]{0,62})(\.[A-Za-z0-9]([A-Za-z0-9-]{0,62}))*', p):
                raise ParameterError(f'--peers {p!r}: expected an IP address or a host name') from None
        out.append(p)
    return tuple(out)


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f'signal {-code}'


def _tail(log: Path, n: int = TAIL_LINES) -> str:
    try:
        return '\n'.join(log.read_text(errors='replace').splitlines()[-n:])
    except OSError:
        return ''


def _die_with_parent():
    """In the child, before exec: SIGTERM when the launcher dies (Linux prctl
    PR_SET_PDEATHSIG), so a killed ``esdi run`` leaves no node behind either."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


class _Terminated(Exception):
    """SIGTERM to the launcher."""


class StatusReader:
    """Reads the run's status file (one JSON object a line, appended by the nodes:
    :mod:`esdi_ros.nodes.status`) as it grows: the plant's latest ``progress``, its
    ``summary``, each node's ``error`` and ``finished`` code, when (launcher's clock)
    its process began its ``teardown``, and the Fast DDS files the processes reported
    (``dds``)."""

    def __init__(self, path: Path):
        self.path = path
        self._pos = 0
        self._partial = b''
        self.progress: dict = {}
        self.summary = None
        self.summaries: dict = {}                  # {node: its summary}
        self.errors: dict = {}
        self.finished: dict = {}
        self.teardown: dict = {}                   # {node: (its process's exit code to be, when seen)}
        self.dds_files: set = set()                # the Fast DDS lock files the processes reported

    def poll(self):
        try:
            with open(self.path, 'rb') as fh:
                fh.seek(self._pos)
                data = fh.read()
        except OSError:
            return
        self._pos += len(data)
        lines = (self._partial + data).split(b'\n')
        self._partial = lines.pop()
        for line in lines:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            kind, node = ev.get('event'), ev.get('node')
            if kind == 'progress':
                self.progress = ev
            elif kind == 'summary':
                self.summary = ev.get('summary')
                self.summaries[node] = self.summary
            elif kind == 'error':
                self.errors.setdefault(node, ev.get('message', ''))
            elif kind == 'finished':
                self.finished[node] = ev.get('code', 0)
            elif kind == 'teardown':
                self.teardown.setdefault(node, (ev.get('code', 0), time.monotonic()))
            elif kind == 'dds':
                self.dds_files.update(f for f in ev.get('files', ()) if isinstance(f, str))


class Graph:
    """The processes of one run (module docstring).  ``run()`` = ``start()`` + ``wait()``
    with the stop sequence guaranteed; use it as a context manager to be safe too.
    ``compose``: which nodes share a process (:func:`parse_compose`)."""

    def __init__(self, scenario, extra=(), *, run_dir=None, domain_id=None, discovery=None,
                 progress=None, grace: float = 5.0, finish_timeout: float = 10.0, stream=None, compose=None,
                 only=None, peers=()):
        fl = as_fleet(scenario)
        self.sc = fl.first
        self.extra = list(extra)
        names = [n for n in fl.first.nodes] + [x.name for x in self.extra]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ParameterError(f'node name {sorted(dup)[0]!r} given twice')
        plant = fl.first.plant_node
        self.fleet_clock = None
        if len(fl) > 1:                 # one simulated time for the robots (esdi_ros.nodes.fleet_clock)
            p = fl.first.node(plant)
            waits = [NodeSpec(n, namespace=ns).fqn for ns in fl.robots for n in fl.first.nodes] + \
                [f'/{x.name}' for x in self.extra if x.wait]
            self.fleet_clock = NodeSpec('fleet_clock', wait=False, ends_itself=True, params={
                'use_sim_time': False, 'graph': fl.graph, 'robots': list(fl.robots), 'wait_for': waits,
                'sample_rate': p['sample_rate'], 'duration': p['duration'],
                'start_timeout': p['start_timeout'], 'step_timeout': p['step_timeout']})
            self.extra.append(self.fleet_clock)
            fl = Fleet(fl.graph, {ns: sc.with_values(plant, clock_source='fleet') for ns, sc in fl.robots.items()},
                       fl.source, fl.fleet)
        else:                           # one robot: the extra nodes in its namespace (two runs on one
            ns = fl.namespaces[0]       # domain then have /r1/recorder and /r2/recorder)
            sc = fl.first
            if sc.node(plant).get('clock_source', 'own') != 'own':      # one robot: its plant is the clock
                sc = sc.with_values(plant, clock_source='own')
                fl = Fleet(fl.graph, {ns: sc}, fl.source, fl.fleet)
            self.extra = [dataclasses.replace(x, namespace=ns) for x in self.extra]
            waits = tuple(n for n in sc.nodes if n != plant) + tuple(x.name for x in self.extra if x.wait)
            if 'wait_for' in sc.node(plant):
                fl = Fleet(fl.graph, {ns: sc.with_values(plant, wait_for=waits)}, fl.source, fl.fleet)
        groups = parse_compose(compose, fl, self.extra)
        self.compose = 'separate' if compose is None else str(compose)
        self.domain_id = choose_domain_id(domain_id)
        self.discovery = discovery_range(discovery)
        self.stream = stream or sys.stderr
        self.progress = self.stream.isatty() if progress is None else progress
        self.grace, self.finish_timeout = grace, finish_timeout
        self.fleet = fl
        self.scenario = fl.first
        self.specs = node_specs(fl, self.extra)
        self.plants = [NodeSpec(plant, namespace=ns).key for ns in fl.robots]
        self.plant = self.plants[0]
        self.robot_of = {s.key: s.namespace for s in self.specs if s.name in fl.first.nodes}
        by_key = {s.key: s for s in self.specs}
        self.only = parse_only(only, [s.key for s in self.specs], [x.key for x in self.extra])
        self.peers = check_peers(peers)
        if self.only is not None and self.fleet_clock is not None and self.plants[0] not in self.only:
            self.only.discard(self.fleet_clock.key)        # the fleet clock runs with the first robot's plant
        if self.only is not None and not self.only - {x.key for x in self.extra}:
            raise ParameterError(f'--only {only!r}: no node of the graph to start here (nodes: '
                                 f'{", ".join(s.key for s in self.specs if s.key not in {x.key for x in self.extra})})')
        if self.only is not None:       # a part of the graph (the rest runs elsewhere, over DDS)
            groups = [g for g in (tuple(n for n in grp if n in self.only) for grp in groups) if g]
            self.specs = [s for s in self.specs if s.key in self.only]
            self.plants = [p for p in self.plants if p in self.only]
            self.plant = self.plants[0] if self.plants else None
            if not self.plants:         # the local nodes end themselves at t_N (runtime.END_ENV)
                self.extra = [dataclasses.replace(x, ends_itself=True) for x in self.extra]
                self.specs = [dataclasses.replace(s, ends_itself=True) for s in self.specs]
                by_key = {s.key: s for s in self.specs}
        self.processes = [Process('+'.join(g), [by_key[n] for n in g]) for g in groups]
        self.process_of = {n: p.name for p in self.processes for n in p.nodes}
        self.plant_processes = {self.process_of[p] for p in self.plants}
        self.run_dir = Path(run_dir) if run_dir else new_run_dir()       # after every check
        self.procs: dict = {}                               # process name -> Popen
        self.logs: dict = {}                                # node name -> its process's log
        self.shm: dict = {}
        self.status = StatusReader(self.run_dir / STATUS_FILE)
        self._stopping = False
        self._self_ending = {x.key for x in self.specs if x.ends_itself}
        self._stop_last = {x.key for x in self.extra if x.stop_last}
        self.stop_log: dict = {}                            # {process: {signal name / 'exited': monotonic s}}

    @property
    def summary(self):
        return self.status.summary

    @property
    def step(self) -> tuple:
        """(k, N, t, steps/s, real-time factor) of the plant's latest progress event."""
        self.status.poll()
        p = self.status.progress
        return (p.get('k', 0), p.get('n', self.scenario.steps), p.get('t', 0.0), p.get('steps_per_s', 0.0),
                p.get('real_time_factor', 0.0))

    def name_of(self, key: str) -> str:
        """A node for messages: "node 'sensor' of robot 'a05'", or "node 'sensor'"."""
        ns = self.robot_of.get(key)
        return f"node '{key.rsplit('/', 1)[-1]}' of robot '{ns}'" if ns else f"node '{key}'"

    # -- start --------------------------------------------------------------------------------------
    def env(self) -> dict:
        env = dict(os.environ)
        pkg_root = str(Path(__file__).resolve().parents[1])
        env['PYTHONPATH'] = pkg_root + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
        env.update(ROS_DOMAIN_ID=str(self.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE=self.discovery,
                   PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
        env[STATUS_ENV] = str(self.run_dir / STATUS_FILE)
        if not env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(self.run_dir / 'fastdds.xml')
        if self.peers:
            env['ROS_STATIC_PEERS'] = ';'.join(self.peers)
        if self.only is not None and not self.plants:
            sc = self.scenario
            from .core.recording import step_stamp_ns
            p = sc.node(sc.plant_node)
            env[END_ENV] = f'{step_stamp_ns(sc.steps, sc.h)}:{p["start_timeout"]!r}:{p["step_timeout"]!r}'
        return env

    def write_files(self) -> dict:
        """params.yaml (the whole validated scenario or fleet), one file per robot of a
        fleet or namespace (``params.<robot>.yaml``: its nodes under their fully qualified
        names) and one params file per extra node with ``params``: {node key: [files]}."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        main = self.run_dir / 'params.yaml'
        fl = self.fleet
        if fl.namespaces == ('',):
            self.scenario.write_params_file(main)
            robot_files = {'': main}
        else:
            fl.write_file(main)
            robot_files = {ns: fl.write_robot_params(ns, self.run_dir / f"params.{ns.replace('/', '.')}.yaml")
                           for ns in fl.robots}
        (self.run_dir / 'fastdds.xml').write_text(FASTDDS_PROFILE)
        (self.run_dir / STATUS_FILE).write_bytes(b'')
        files = {}
        for spec in self.specs:
            files[spec.key] = [robot_files[spec.namespace] if spec.key in self.robot_of else main]
            if spec.params:
                p = self.run_dir / f"{spec.key.replace('/', '.')}.params.yaml"
                body = {'use_sim_time': True, **spec.params}
                with open(p, 'w', encoding='utf-8') as fh:
                    yaml.safe_dump({spec.fqn if spec.namespace else spec.name: {'ros__parameters': body}}, fh,
                                   sort_keys=False)
                files[spec.key].append(p)
        return files

    def start(self):
        files = self.write_files()
        env = self.env()
        commands = {}
        for i, proc in enumerate(self.processes):
            name = proc.name.replace('/', '.')
            if len(name) > 120:         # a composed fleet: 'a.plant+a.sensor+...' exceeds a file name
                name = f'process{i}-{proc.nodes[0].replace("/", ".")}-and-{len(proc.nodes) - 1}-more'
            log = self.run_dir / f'{name}.log'
            for n in proc.nodes:
                self.logs[n] = log
            cmd = proc.command(files)
            commands[proc.name] = cmd
            with open(log, 'w', encoding='utf-8') as fh:
                try:
                    self.procs[proc.name] = subprocess.Popen(  # (no thread runs yet: preexec_fn is safe)
                        cmd, env=env, stdin=subprocess.DEVNULL, start_new_session=True,
                        preexec_fn=_die_with_parent, stdout=fh, stderr=subprocess.STDOUT)
                except OSError as err:
                    self.stop()
                    raise EsdiError(f'cannot start node {proc.name!r} ({" ".join(cmd)}): {err}') from None
        self._write_run_json(commands=commands, compose=self.compose,
                             processes={p.name: p.nodes for p in self.processes})

    def _write_run_json(self, **extra):
        info = {'scenario': self.sc.source, 'domain_id': self.domain_id, 'discovery_range': self.discovery,
                'pids': {n: p.pid for n, p in self.procs.items()}, **extra}
        path = self.run_dir / 'run.json'
        old = json.loads(path.read_text()) if path.exists() else {}
        old.update(info)
        path.write_text(json.dumps(old, indent=1))

    # -- wait -----------------------------------------------------------------------------------------
    def _plants_done(self):
        """(None, None) while a plant runs and none failed; else (its key, exit code): the
        first plant that failed, or (the last plant, 0) once every plant is done."""
        if not self.plants:             # --only without a plant: done when every local process ended well
            done = [p.poll() == 0 or self._torn_down(n) for n, p in self.procs.items()]
            return ('', 0) if all(done) else (None, None)
        rcs = {p: self._plant_done(p) for p in self.plants}
        failed = [(p, rc) for p, rc in rcs.items() if rc not in (None, 0)]
        if failed:
            return failed[0]
        if all(rc == 0 for rc in rcs.values()):
            return self.plants[-1], 0
        return None, None

    def _plant_done(self, plant=None):
        """None while ``plant`` runs; else its exit code (its ``finished`` event, or its
        process's exit when it runs alone)."""
        plant = plant or self.plant
        if plant in self.status.finished:
            return self.status.finished[plant]
        return self.procs[self.process_of[plant]].poll()

    def wait(self) -> RunResult:
        bar = None
        if self.progress:
            from tqdm import tqdm
            bar = tqdm(total=self.scenario.steps, unit='step', desc=f'esdi run ({self.scenario.node(self.scenario.plant_node)["mode"]})',
                       file=self.stream, dynamic_ncols=True, mininterval=0.5)
        failed, message, code = None, '', 0
        last_shm = 0.0
        # processes of nodes that end themselves (--only without the plant: at t_N); one stuck in
        # its DDS teardown while the run goes on is killed in the loop, and is not dead
        self_ending = [n for n in self.procs if n not in self.plant_processes
                       and set(n.split('+')) <= self._self_ending]
        try:
            while True:
                self.status.poll()
                plant, plant_rc = self._plants_done()
                if plant_rc is not None:
                    if plant_rc != 0:
                        # the plant's own failure, or its process died (then named with its nodes)
                        node = plant if plant in self.status.finished else None
                        failed, message, code = self._failure(self.process_of[plant], plant_rc, node=node)
                    break
                if self_ending:
                    self._kill_stuck_in_teardown(self_ending)
                dead = [(n, p.returncode) for n, p in self.procs.items()
                        if n not in self.plant_processes and p.poll() is not None
                        and not (n in self_ending and (p.returncode == 0 or self._torn_down(n)))]
                if dead:
                    failed, message, code = self._failure(*dead[0])
                    break
                now = time.monotonic()
                if now - last_shm > 0.25:           # a node killed from outside: its files are known
                    last_shm = now
                    for n, p in self.procs.items():
                        self.shm[n] = self.shm.get(n, set()) | shm_files(p.pid)
                if bar is not None:
                    k, n, t, rate, rtf = self.step
                    bar.update(k - bar.n)
                    bar.set_postfix_str(f't = {t:.4g} s, {rtf:.3g}x real time', refresh=False)
                time.sleep(0.05)
            if code == 0:
                if bar is not None:
                    bar.update(self.scenario.steps - bar.n)
                self._await_self_ending()
        except (KeyboardInterrupt, _Terminated):
            failed, message, code = None, 'interrupted', 130
        finally:
            if bar is not None:
                bar.close()
            self.stop()
        self.status.poll()
        # a node that exited with an error while the others were stopped
        if code == 0:
            for n, p in self.procs.items():
                if p.returncode not in (0, None) and not self._ended(n) and not self._torn_down(n):
                    failed, message, code = self._failure(n, p.returncode, after_end=True)
                    break
            missing = [p for p in self.plants if p not in self.status.summaries]
            if code == 0 and missing:
                failed, message, code = missing[0], f'{self.name_of(missing[0])} ended without its summary', 1
        removed = self._clean_shm()
        result = RunResult(code, self.run_dir, self.domain_id, failed, message, self.summary, dict(self.logs),
                           {n: p.pid for n, p in self.procs.items()}, {n: p.returncode for n, p in self.procs.items()},
                           _tail(self.logs[failed]) if failed else '', removed,
                           {self.robot_of[p]: self.status.summaries[p] for p in self.plants if p in self.status.summaries},
                           [n for n in self.procs if self._torn_down(n)])
        t0 = min((t for d in self.stop_log.values() for t in d.values()), default=0.0)
        self._write_run_json(exit_codes=result.exit_codes, returncode=code, failed=failed, message=message,
                             summary=self.summary, removed_shm=removed,
                             stop={n: {k: round(t - t0, 4) for k, t in d.items()} for n, d in self.stop_log.items()})
        return result

    def _failure(self, process: str, rc: int, after_end: bool = False, node: str | None = None) -> tuple:
        """(failed node, message, 1) for process ``process`` that ended with ``rc``: the node
        is the one whose ``error`` event the status file has (else ``node``, else the
        process's only node; a composed process that died without a word is named with
        its nodes)."""
        members = next((p.nodes for p in self.processes if p.name == process), [process])
        erred = [n for n in members if n in self.status.errors]
        name = erred[0] if erred else node or (members[0] if len(members) == 1 else None)
        codes = [self.status.teardown[n][0] for n in members if n in self.status.teardown]
        if self._killed_in_teardown(process) and codes:   # its nodes had ended with this code
            how = f"stopped with code {max(codes)} and was then killed in Fast DDS's teardown"
        else:
            how = f'was killed by {_signal_name(rc)}' if rc is not None and rc < 0 else f'exited with code {rc}'
        when = 'while the graph was stopping' if after_end else \
            'on this host (the plant runs elsewhere)' if not self.plants else \
            f'at step {self.step[0]} of {self.scenario.steps}' if self.step[0] else 'before step 0'
        err = self.status.errors.get(name, '') if name else ''
        label = process if len(members) <= SHOW_NODES else f'{members[0]}+...+{members[-1]}'
        where = f" (in process '{label}' with {_some([n for n in members if n != name])})" \
            if name and len(members) > 1 else ''
        if name is None:
            text = f"process '{label}' (nodes {_some(members)}) {how} {when}"
            name = members[0]
        else:
            text = f"{self.name_of(name)}{where} {'failed' if err and len(members) > 1 else how} {when}"
        return name, text + (f': {err}' if err else ''), 1

    def _torn_down(self, process: str) -> bool:
        """``process`` was killed (by :meth:`_kill_stuck_in_teardown` or the stop sequence:
        the launcher signalled it) in its DDS teardown, after its nodes had stopped well
        (every node's ``teardown`` event with code 0)."""
        rc = self.procs[process].returncode
        return rc is not None and rc < 0 and process in self.stop_log and \
            all(self.status.teardown.get(n, (1, 0))[0] == 0 for n in process.split('+'))

    def _ended(self, process: str) -> bool:
        """Every node of ``process`` has reported ``finished`` with code 0 (it is exiting
        by itself: a signal now could only race with the interpreter's exit)."""
        return all(self.status.finished.get(n) == 0 for n in process.split('+'))

    def _await_self_ending(self):
        """Give the processes that end by themselves -- the plant's, when the plant runs
        alone, and those of ``ends_itself`` nodes -- ``finish_timeout`` s to exit before
        :meth:`stop` signals them."""
        waiting = [p.name for p in self.processes
                   if set(p.nodes) <= self._self_ending | set(self.plants) and p.name in self.procs]
        deadline = time.monotonic() + self.finish_timeout
        while waiting and time.monotonic() < deadline:
            self._kill_stuck_in_teardown(waiting)
            waiting = [n for n in waiting if self.procs[n].poll() is None]
            time.sleep(0.05)

    def _kill_stuck_in_teardown(self, names):
        """SIGKILL the processes of ``names`` that have been in their DDS teardown for more
        than :data:`TEARDOWN_LIMIT` s (plus :data:`STOP_PER_NODE` a node): their work is
        done; note their shared-memory files for :meth:`_clean_shm`."""
        self.status.poll()
        now = time.monotonic()
        for n in names:
            p, nodes = self.procs[n], n.split('+')
            seen = [self.status.teardown.get(m) for m in nodes]
            if p.poll() is not None or self._killed_in_teardown(n) or None in seen or \
                    now - max(t for _, t in seen) < TEARDOWN_LIMIT + STOP_PER_NODE * len(nodes):
                continue
            self.shm[n] = self.shm.get(n, set()) | shm_files(p.pid)
            try:
                os.kill(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                continue
            self.stop_log.setdefault(n, {})[TEARDOWN_KILL] = now

    def _killed_in_teardown(self, process: str) -> bool:
        """:meth:`_kill_stuck_in_teardown` killed ``process`` (its stop log says so)."""
        return TEARDOWN_KILL in self.stop_log.get(process, ())

    # -- stop -------------------------------------------------------------------------------------------
    def stop(self):
        """Stop every running process in two rounds: first those without a ``stop_last``
        node, then the others (the recorder's), so that these receive everything the
        others sent (each node waits for its messages to be acknowledged before it exits;
        a container stops its own ``stop_last`` nodes after its others).  Each round:
        SIGINT, SIGTERM after ``grace`` s plus :data:`STOP_PER_NODE` s per node of the
        round's largest process, SIGKILL 2 s later.  The times go into run.json
        (``stop``)."""
        if self._stopping:
            return
        self._stopping = True
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if threading.current_thread() is threading.main_thread() \
            else None
        try:
            last = {p.name for p in self.processes if set(p.nodes) & self._stop_last}
            first = [n for n in self.procs if n not in last]
            for names in (first, [n for n in self.procs if n in last]):
                self._stop_round(names)
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)

    def _stop_round(self, names):
        procs = {n: self.procs[n] for n in names}
        nodes = max((len(n.split('+')) for n in names), default=1)
        for sig, wait in ((signal.SIGINT, self.grace + STOP_PER_NODE * nodes), (signal.SIGTERM, 2.0),
                          (signal.SIGKILL, 5.0)):
            alive = {n: p for n, p in procs.items() if p.poll() is None}
            if not alive:
                break
            for n, p in alive.items():
                if sig == signal.SIGKILL:
                    self.shm[n] = self.shm.get(n, set()) | shm_files(p.pid)
                try:
                    os.kill(p.pid, sig)
                    if sig != signal.SIGKILL:
                        os.kill(p.pid, signal.SIGCONT)         # a stopped process must run to see it
                except ProcessLookupError:
                    pass
                self.stop_log.setdefault(n, {})[signal.Signals(sig).name] = time.monotonic()
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(p.poll() is None for p in alive.values()):
                self._kill_stuck_in_teardown(alive)
                for n, p in alive.items():
                    if p.poll() is not None:
                        self.stop_log[n].setdefault('exited', time.monotonic())
                time.sleep(0.02)
            for n, p in alive.items():
                if p.poll() is not None:
                    self.stop_log[n].setdefault('exited', time.monotonic())

    def _clean_shm(self) -> list:
        """Once every process has ended: remove the shared-memory files any of them owned that
        are still there and unused (:mod:`esdi_ros.shm`): a killed process leaves its own,
        and the port files of the others when it still had them open; a clean exit can leave
        a shared port file.  The files: those each process reported when it was up (its
        ``dds`` status event) and those the launcher saw it hold (every 0.25 s, and before
        it signals a process)."""
        self.status.poll()
        files = owned_shm(self.status.dds_files)
        for n in self.procs:
            files |= owned_shm(self.shm.get(n, set()))
        return remove_stale_shm(files) if files else []

    # -- all in one ---------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        old = {}
        if threading.current_thread() is threading.main_thread():
            def on_term(signum, frame):
                raise _Terminated()
            # installed whatever was inherited (as ros2 launch does): a shell that starts esdi run
            # in the background without job control sets SIGINT to "ignore"; the nodes, started
            # after this, then get SIGINT's default back (exec resets handled signals)
            old = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
                   signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler)}
        try:
            try:
                self.start()
            except BaseException:
                self.stop()
                raise
            return self.wait()
        finally:
            for sig, handler in old.items():
                signal.signal(sig, signal.SIG_DFL if handler is None else handler)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


def run_graph(scenario: Scenario, extra=(), **kw) -> RunResult:
    """Run ``scenario``'s graph (plus ``extra`` :class:`NodeSpec` s) to the end; see
    :class:`Graph` for the keywords."""
    with Graph(scenario, extra, **kw) as g:
        return g.run()
