"""Start a scenario's node graph, each node its own OS process (``esdi run``; there is
no ``ros2 launch`` here).

Usage::

    from esdi_ros import launch
    from esdi_ros.core import scenario
    sc = scenario.load('config/fig4_disk_a1.yaml')
    result = launch.run_graph(sc)                       # blocks; progress on stderr
    result.check()                                      # raises NodeFailure unless ok
    result.summary['final_position']                    # the plant's summary line

    # one more node, which the plant waits for before step 0:
    rec = launch.NodeSpec('recorder', params={'bag': 'out/run1'}, ends_itself=False)
    launch.run_graph(sc, [rec])

Each node runs as ``sys.executable -m esdi_ros.nodes.<name> --ros-args -r __node:=<name>
--params-file <run dir>/params.yaml [--params-file <run dir>/<name>.params.yaml]`` (no
console scripts or installed data files needed), in its own session, with stdout and
stderr in ``<run dir>/<name>.log``.  ``params.yaml`` is the validated scenario
(:meth:`Scenario.write_params_file`: complete values, ``use_sim_time`` for all but the
plant) with ``plant.wait_for`` = the graph's other nodes plus every extra node with
``wait=True``: the plant starts step 0 only when all of them have reported their
endpoints matched (readiness handshake, :mod:`esdi_ros.nodes.common`).

DDS isolation: ``ROS_DOMAIN_ID`` is ``domain_id`` if given, else the environment's
``ROS_DOMAIN_ID`` if set, else a random domain in 1..200 whose Fast DDS discovery ports
(participants 0..3) are free on this machine.  ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is
``discovery_range`` if given, else the environment's, else ``LOCALHOST``.  Fast DDS gets
the profile :data:`FASTDDS_PROFILE` (<run dir>/fastdds.xml: 50 ms heartbeats).

End: when the plant exits with 0 the run is complete; nodes with ``ends_itself=True``
get ``finish_timeout`` s to exit on their own, then every node still running gets
SIGINT, after ``grace`` s SIGTERM, after 2 s more SIGKILL -- first the graph's nodes
(each waits until its messages are acknowledged, :func:`esdi_ros.nodes.common.wait_acked`),
then, once they have exited, the ``stop_last`` nodes (the recorder), which so receive
every message the others sent.  If any node exits before
the plant has finished, or the plant fails, or the launcher gets Ctrl-C / SIGTERM, the
same stop sequence runs at once; if the launcher itself is killed, each node gets
SIGTERM from the kernel (PR_SET_PDEATHSIG).  The Fast DDS shared-memory files (``/dev/shm/fastrtps_*``)
that a SIGKILLed node owned are removed unless another process still uses them (see
:func:`owned_shm`).
The result names the first node that failed, its error line and its log.
"""
from __future__ import annotations

import json
import os
import random
import re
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
from .core.scenario import Scenario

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

_PROGRESS = re.compile(r': step (\d+) of (\d+), t = ([0-9.eE+-]+) s, ([0-9.]+) steps/s, ([0-9.eE+-]+) x real time')
_SUMMARY = re.compile(r'^\S+: summary (\{.*\})\s*$')


class NodeFailure(EsdiError):
    """A node of the graph failed (the message names it and quotes its error)."""


@dataclass
class NodeSpec:
    """One process of the graph.

    ``module`` (default ``esdi_ros.nodes.<name>``) runs with ``python -m``; ``argv``
    replaces ``[sys.executable, '-m', module]`` (e.g. a script).  ``params`` (nested or
    dotted keys) go into ``<name>.params.yaml`` after the scenario's file (with
    ``use_sim_time: true`` unless given).  ``wait``: the plant waits for this node's
    readiness report (the node must run a :class:`~esdi_ros.nodes.common.ReadyReporter`).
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

    def command(self, params_files) -> list:
        head = list(self.argv) if self.argv else [sys.executable, '-m', self.module or f'esdi_ros.nodes.{self.name}']
        cmd = head + ['--ros-args', '-r', f'__node:={self.name}']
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

    @property
    def ok(self) -> bool:
        return self.returncode == 0

    def check(self) -> 'RunResult':
        if not self.ok:
            raise NodeFailure(self.message + (f'\n--- last lines of {self.logs.get(self.failed)}:\n{self.log_tail}'
                                              if self.log_tail else ''))
        return self


# --- DDS environment -------------------------------------------------------------------------

def _ports_free(domain: int, participants: int = 4) -> bool:
    """True if the unicast discovery and user ports of participants 0..participants-1 of
    ``domain`` (Fast DDS defaults: 7400 + 250 d + 10 + 2 p, + 11 + 2 p) can be bound."""
    base = 7400 + 250 * domain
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
        if _ports_free(d):
            return d
    raise EsdiError('no free ROS_DOMAIN_ID found in 1..200 (50 tried); pass --domain-id')


def discovery_range(value=None, env=None) -> str:
    env = os.environ if env is None else env
    value = value or env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') or 'LOCALHOST'
    if value not in DISCOVERY_RANGES:
        raise ParameterError(f'ROS_AUTOMATIC_DISCOVERY_RANGE = {value!r}: expected one of {", ".join(DISCOVERY_RANGES)}')
    return value


# --- shared-memory files of killed processes -----------------------------------------------
#
# Fast DDS's shared-memory transport keeps, per participant, a segment
# /dev/shm/fastrtps_<id> and, per listening port, /dev/shm/fastrtps_port<N>, each with a
# lock file <name>_el that the owner holds open.  SIGINT/SIGTERM clean them up; SIGKILL
# leaves them.  The launcher removes only what the killed process owned (it held the
# _el open): its own segment, and port files of the run's domain (ports 7400 + 250 d ..
# 7400 + 250 d + 249, used by no one else), and only when no live process maps or opens
# them.  Port files outside the domain's range (shared with other domains) are left.

def shm_files(pid: int) -> set:
    """/dev/shm/fastrtps_* lock files (``_el``) that process ``pid`` holds open: the
    segment and ports it owns."""
    out = set()
    try:
        for fd in os.listdir(f'/proc/{pid}/fd'):
            try:
                target = os.readlink(f'/proc/{pid}/fd/{fd}')
            except OSError:
                continue
            if target.startswith('/dev/shm/fastrtps_') and target.endswith('_el'):
                out.add(target)
    except OSError:
        pass
    return out


def _users(files: set) -> set:
    """Those of ``files`` that some live process maps or has open."""
    used = set()
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/maps', encoding='utf-8', errors='replace') as fh:
                for line in fh:
                    path = line.rstrip('\n').split(None, 5)[5:]
                    if path and path[0] in files:
                        used.add(path[0])
            for fd in os.listdir(f'/proc/{entry}/fd'):
                try:
                    target = os.readlink(f'/proc/{entry}/fd/{fd}')
                except OSError:
                    continue
                if target in files:
                    used.add(target)
        except OSError:
            continue
    return used


def owned_shm(locks: set, domain_id: int) -> set:
    """The files behind the ``_el`` locks a process held: its segment, and its ports of
    ``domain_id`` (module comment)."""
    lo = 7400 + 250 * domain_id
    out = set()
    for lock in locks:
        base = lock[:-3]
        name = os.path.basename(base)[len('fastrtps_'):]
        if name.startswith('port'):
            try:
                port = int(name[4:])
            except ValueError:
                continue
            if not lo <= port < lo + 250:
                continue
        out |= {base, lock}
    return out


def remove_stale_shm(files: set) -> list:
    """Remove those of ``files`` that exist and that no live process uses."""
    cand = {f for f in files if f.startswith('/dev/shm/fastrtps_') and os.path.exists(f)}
    removed = []
    for f in sorted(cand - _users(cand)):
        try:
            os.unlink(f)
            removed.append(f)
        except OSError:
            pass
    return removed


# --- the launcher --------------------------------------------------------------------------------

def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f'signal {-code}'


def _error_line(log: Path) -> str:
    """The last ``<node>: error: ...`` line of a log (or '')."""
    try:
        lines = log.read_text(errors='replace').splitlines()
    except OSError:
        return ''
    for line in reversed(lines):
        if ': error: ' in line:
            return line.strip()
    return ''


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


class Graph:
    """The processes of one run (module docstring).  ``run()`` = ``start()`` + ``wait()``
    with the stop sequence guaranteed; use it as a context manager to be safe too."""

    def __init__(self, scenario: Scenario, extra=(), *, run_dir=None, domain_id=None, discovery=None,
                 progress=None, grace: float = 5.0, finish_timeout: float = 10.0, stream=None):
        self.sc = scenario
        self.extra = list(extra)
        names = [n for n in scenario.nodes] + [x.name for x in self.extra]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ParameterError(f'node name {sorted(dup)[0]!r} given twice')
        self.domain_id = choose_domain_id(domain_id)
        self.discovery = discovery_range(discovery)
        self.run_dir = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix='esdi-run-'))
        self.stream = stream or sys.stderr
        self.progress = self.stream.isatty() if progress is None else progress
        self.grace, self.finish_timeout = grace, finish_timeout
        plant = scenario.plant_node
        self.plant = plant
        waits = tuple(n for n in scenario.nodes if n != plant) + tuple(x.name for x in self.extra if x.wait)
        if 'wait_for' in scenario.node(plant):
            scenario = scenario.with_values(plant, wait_for=waits)
        self.scenario = scenario
        self.specs = [NodeSpec(n) for n in scenario.nodes if n != plant] + self.extra + [NodeSpec(plant)]
        self.procs: dict = {}
        self.logs: dict = {}
        self.shm: dict = {}
        self.summary = None
        self.step = (0, scenario.steps, 0.0, 0.0, 0.0)    # k, N, t, steps/s, rtf
        self._reader = None
        self._stopping = False
        self._self_ending = {x.name for x in self.extra if x.ends_itself}
        self._stop_last = {x.name for x in self.extra if x.stop_last}
        self.stop_log: dict = {}                            # {node: {signal name / 'exited': monotonic s}}

    # -- start --------------------------------------------------------------------------------------
    def env(self) -> dict:
        env = dict(os.environ)
        pkg_root = str(Path(__file__).resolve().parents[1])
        env['PYTHONPATH'] = pkg_root + (os.pathsep + env['PYTHONPATH'] if env.get('PYTHONPATH') else '')
        env.update(ROS_DOMAIN_ID=str(self.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE=self.discovery,
                   PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
        if not env.get('FASTRTPS_DEFAULT_PROFILES_FILE'):
            env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(self.run_dir / 'fastdds.xml')
        return env

    def write_files(self) -> dict:
        """params.yaml and one params file per extra node with ``params``: {name: [files]}."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        main = self.run_dir / 'params.yaml'
        self.scenario.write_params_file(main)
        (self.run_dir / 'fastdds.xml').write_text(FASTDDS_PROFILE)
        files = {}
        for spec in self.specs:
            files[spec.name] = [main]
            if spec.params:
                p = self.run_dir / f'{spec.name}.params.yaml'
                body = {'use_sim_time': True, **spec.params}
                with open(p, 'w', encoding='utf-8') as fh:
                    yaml.safe_dump({spec.name: {'ros__parameters': body}}, fh, sort_keys=False)
                files[spec.name].append(p)
        return files

    def start(self):
        files = self.write_files()
        env = self.env()
        commands = {}
        for spec in self.specs:
            log = self.run_dir / f'{spec.name}.log'
            self.logs[spec.name] = log
            cmd = spec.command(files[spec.name])
            commands[spec.name] = cmd
            is_plant = spec.name == self.plant
            fh = open(log, 'w', encoding='utf-8', buffering=1)       # line-buffered: tail -f works
            try:
                self.procs[spec.name] = subprocess.Popen(       # (no thread runs yet: preexec_fn is safe)
                    cmd, env=env, stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_die_with_parent,
                    stdout=subprocess.PIPE if is_plant else fh, stderr=subprocess.STDOUT, text=True, bufsize=1)
            except OSError as err:
                fh.close()
                self.stop()
                raise EsdiError(f'cannot start node {spec.name!r} ({" ".join(cmd)}): {err}') from None
            if is_plant:
                self._reader = threading.Thread(target=self._read_plant, args=(self.procs[spec.name], fh), daemon=True)
                self._reader.start()
            else:
                fh.close()
        self._write_run_json(commands=commands)

    def _write_run_json(self, **extra):
        info = {'scenario': self.sc.source, 'domain_id': self.domain_id, 'discovery_range': self.discovery,
                'pids': {n: p.pid for n, p in self.procs.items()}, **extra}
        path = self.run_dir / 'run.json'
        old = json.loads(path.read_text()) if path.exists() else {}
        old.update(info)
        path.write_text(json.dumps(old, indent=1))

    def _read_plant(self, proc, fh):
        with fh:
            for line in proc.stdout:
                fh.write(line)
                m = _PROGRESS.search(line)
                if m:
                    self.step = (int(m[1]), int(m[2]), float(m[3]), float(m[4]), float(m[5]))
                    continue
                m = _SUMMARY.match(line)
                if m:
                    try:
                        self.summary = json.loads(m[1])
                    except ValueError:
                        pass
                    fh.flush()

    # -- wait -----------------------------------------------------------------------------------------
    def wait(self) -> RunResult:
        bar = None
        if self.progress:
            from tqdm import tqdm
            bar = tqdm(total=self.scenario.steps, unit='step', desc=f'esdi run ({self.scenario.node(self.plant)["mode"]})',
                       file=self.stream, dynamic_ncols=True, mininterval=0.5)
        failed, message, code = None, '', 0
        last_shm = 0.0
        try:
            while True:
                plant_rc = self.procs[self.plant].poll()
                if plant_rc is not None:
                    self._join_reader()
                    if plant_rc != 0:
                        failed, message, code = self.plant, self._failure(self.plant, plant_rc), 1
                    break
                dead = [(n, p.returncode) for n, p in self.procs.items() if n != self.plant and p.poll() is not None
                        and not (p.returncode == 0 and n in self._self_ending)]
                if dead:
                    failed, message, code = dead[0][0], self._failure(*dead[0]), 1
                    break
                now = time.monotonic()
                if now - last_shm > 1.0:
                    last_shm = now
                    for n, p in self.procs.items():
                        self.shm[n] = self.shm.get(n, set()) | shm_files(p.pid)
                if bar is not None:
                    k, n, t, rate, rtf = self.step
                    bar.update(k - bar.n)
                    bar.set_postfix_str(f't = {t:.4g} s, {rtf:.3g}x real time', refresh=False)
                time.sleep(0.1)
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
        # a node that exited with an error while the others were stopped
        if code == 0:
            for n, p in self.procs.items():
                if p.returncode not in (0, None) and n != self.plant:
                    failed, message, code = n, self._failure(n, p.returncode, after_end=True), 1
                    break
            if code == 0 and self.summary is None:
                failed, message, code = self.plant, f"node '{self.plant}' exited without its summary line", 1
        removed = self._clean_shm()
        result = RunResult(code, self.run_dir, self.domain_id, failed, message, self.summary, dict(self.logs),
                           {n: p.pid for n, p in self.procs.items()}, {n: p.returncode for n, p in self.procs.items()},
                           _tail(self.logs[failed]) if failed else '', removed)
        t0 = min((t for d in self.stop_log.values() for t in d.values()), default=0.0)
        self._write_run_json(exit_codes=result.exit_codes, returncode=code, failed=failed, message=message,
                             summary=self.summary, removed_shm=removed,
                             stop={n: {k: round(t - t0, 4) for k, t in d.items()} for n, d in self.stop_log.items()})
        return result

    def _join_reader(self):
        if self._reader is not None:
            self._reader.join(timeout=5.0)

    def _failure(self, name: str, rc: int, after_end: bool = False) -> str:
        how = f'was killed by {_signal_name(rc)}' if rc < 0 else f'exited with code {rc}'
        when = 'while the graph was stopping' if after_end else \
            f'at step {self.step[0]} of {self.scenario.steps}' if self.step[0] else 'before step 0'
        err = _error_line(self.logs[name])
        return f"node '{name}' {how} {when}" + (f': {err}' if err else '')

    def _await_self_ending(self):
        waiting = [s.name for s in self.extra if s.ends_itself]
        deadline = time.monotonic() + self.finish_timeout
        while waiting and time.monotonic() < deadline:
            waiting = [n for n in waiting if self.procs[n].poll() is None]
            time.sleep(0.05)

    # -- stop -------------------------------------------------------------------------------------------
    def stop(self):
        """Stop every running node in two rounds: first the graph's nodes, then the
        ``stop_last`` ones (the recorder), so that these receive everything the others
        sent (each node waits for its messages to be acknowledged before it exits).
        Each round: SIGINT, SIGTERM after ``grace`` s, SIGKILL 2 s later.  The times
        go into run.json (``stop``)."""
        if self._stopping:
            return
        self._stopping = True
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if threading.current_thread() is threading.main_thread() \
            else None
        try:
            first = [n for n in self.procs if n not in self._stop_last]
            for names in (first, [n for n in self.procs if n in self._stop_last]):
                self._stop_round(names)
            self._join_reader()
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)

    def _stop_round(self, names):
        procs = {n: self.procs[n] for n in names}
        for sig, wait in ((signal.SIGINT, self.grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 5.0)):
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
                for n, p in alive.items():
                    if p.poll() is not None:
                        self.stop_log[n].setdefault('exited', time.monotonic())
                time.sleep(0.02)
            for n, p in alive.items():
                if p.poll() is not None:
                    self.stop_log[n].setdefault('exited', time.monotonic())

    def _clean_shm(self) -> list:
        files = set()
        for n, p in self.procs.items():
            if p.returncode is not None and p.returncode < 0 and p.returncode not in (-signal.SIGINT, -signal.SIGTERM):
                files |= owned_shm(self.shm.get(n, set()), self.domain_id)
        return remove_stale_shm(files) if files else []

    # -- all in one ---------------------------------------------------------------------------------------
    def run(self) -> RunResult:
        old = None
        if threading.current_thread() is threading.main_thread():
            def on_term(signum, frame):
                raise _Terminated()
            old = signal.signal(signal.SIGTERM, on_term)
        try:
            try:
                self.start()
            except BaseException:
                self.stop()
                raise
            return self.wait()
        finally:
            if old is not None:
                signal.signal(signal.SIGTERM, old)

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
