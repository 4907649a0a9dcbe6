"""Test-session set-up shared by every test.

DDS isolation: this session picks its own ROS_DOMAIN_ID (from its process id, in
1..200 so Fast DDS port numbers stay valid) and keeps discovery on this machine, so
parallel sessions and other runs on the machine do not hear each other.  Child
processes (nodes started by tests) inherit both variables.  Each test then runs in a
domain of its own (:func:`own_domain`; module fixtures keep the session's), and the
processes it started end with it: a participant that hangs, or a port it left locked,
cannot reach the next test in its domain.  pytest-timeout (pytest.ini) fails a test that
runs longer than 300 s; one still running 60 s later (blocked in C code, where SIGALRM's
handler never runs) ends the session with its tracebacks (:func:`_hard_stop`), as does the
session's own timer at ``ESDI_TEST_SESSION_HARD_MIN`` (75) minutes; and the session stops
before its next test once it has run ``ESDI_TEST_BUDGET_MIN`` (60) minutes: a hang is a
failure that names its test, not a CI job killed at its limit.

Logs: ``ROS_LOG_DIR`` is a directory of this session (rcl's node logs, and ``esdi run``'s
run directories, which go there when it is set); it is removed at the end when the session
passed, else kept and named in the summary.

Nothing leaked: every process the session starts inherits ``ESDI_TEST_SESSION`` (unique
to this session); a thread notes, every 0.2 s, the Fast DDS shared-memory locks
(``/dev/shm/fastrtps_*_el``) that each such process holds.  At the end the session
fails if a process of its own is still running; a segment, port file or port mutex one of
its processes owned that is still in /dev/shm with no live process using it (a process
that was SIGKILLed and not cleaned up: ``esdi_ros.launch.kill_and_clean``) is reported
with its owner's command, removed, and fails the session (``ESDI_LEAKS_FATAL=0``: reported
only); so does any other Fast DDS file that appeared during the session and that no live
process uses (one no lock file names: a segment whose creation failed).
Segments of other sessions and of processes still alive are not looked at.
"""
import faulthandler
import glob
import os
import pathlib
import random
import shutil
import sys
import tempfile
import threading
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'

SESSION_DOMAIN = 1 + os.getpid() % 200         # module fixtures' (each test has its own: own_domain)
os.environ['ROS_DOMAIN_ID'] = str(SESSION_DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')
LOG_DIR = tempfile.mkdtemp(prefix='esdi-test-logs-')
os.environ['ROS_LOG_DIR'] = LOG_DIR


@pytest.fixture
def config_dir():
    return CONFIG


# --- nothing leaked --------------------------------------------------------------------------

SESSION_ENV = 'ESDI_TEST_SESSION'
os.environ[SESSION_ENV] = f'{os.getpid()}-{time.time_ns()}'


class SessionWatch(threading.Thread):
    """The session's processes (by ``ESDI_TEST_SESSION`` in their environment) and the
    Fast DDS locks they hold, sampled every ``period`` s."""

    def __init__(self, period=0.2):
        super().__init__(name='esdi-leak-watch', daemon=True)
        self.period, self.halt = period, threading.Event()
        self.token = f'{SESSION_ENV}={os.environ[SESSION_ENV]}'.encode()
        self.ours, self.others, self.locks = {}, set(), {}
        #: the Fast DDS files there before the session: any other one left at the end that no live
        #: process uses is the session's, also one no lock file names (a segment whose creation
        #: failed, e.g. under RLIMIT_FSIZE, is a 1-byte file without its _el)
        self.before = set(glob.glob('/dev/shm/fastrtps_*') + glob.glob('/dev/shm/sem.fastrtps_*'))
        self.mutex = threading.Lock()       # the thread's scans and the tests' (own_domain)

    def run(self):
        while not self.halt.wait(self.period):
            self.scan()

    def scan(self):
        with self.mutex:
            self._scan()

    def _scan(self):
        from esdi_ros import shm
        for entry in os.listdir('/proc'):
            if not entry.isdigit() or int(entry) == os.getpid():
                continue
            try:
                with open(f'/proc/{entry}/stat', 'rb') as fh:
                    key = (int(entry), fh.read().rsplit(b')', 1)[1].split()[19])      # pid, start time
                if key in self.others:
                    continue
                if key not in self.ours:
                    with open(f'/proc/{entry}/environ', 'rb') as fh:
                        if self.token not in fh.read().split(b'\0'):
                            self.others.add(key)
                            continue
                    with open(f'/proc/{entry}/cmdline', 'rb') as fh:
                        self.ours[key] = fh.read().replace(b'\0', b' ').decode(errors='replace').strip()
            except (OSError, IndexError):
                continue
            for lock in shm.shm_files(int(entry)):
                self.locks.setdefault(lock, self.ours.get(key, ''))

    def alive(self) -> dict:
        """{pid: command} of the session's processes still running (not zombies); the
        standard library's multiprocessing resource tracker (which a Dask LocalCluster
        starts in this process, test_sweeps.py) and forkserver are not counted: they end
        with their parent, the session."""
        from esdi_ros import launch
        with self.mutex:
            ours = list(self.ours.items())
        return {pid: cmd for (pid, _), cmd in ours
                if launch.process_running(pid) and 'multiprocessing.resource_tracker' not in cmd
                and 'multiprocessing.forkserver' not in cmd}

    def locks_seen(self) -> set:
        """The Fast DDS lock files the session's processes have been seen holding."""
        with self.mutex:
            return set(self.locks)

    def finish(self, wait=10.0) -> list:
        """Stop watching; the problems found (processes left running, shared memory leaked)."""
        from esdi_ros import launch, shm
        self.halt.set()
        self.join()
        self.scan()
        deadline = time.monotonic() + wait
        while self.alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        problems = [f'process {pid} left running: {cmd[:200]}' for pid, cmd in self.alive().items()]
        for pid in self.alive():
            launch.kill_and_clean(pid)
        for lock, cmd in sorted(self.locks.items()):
            leaked = sorted(f for f in shm.owned_shm({lock}) if os.path.exists(f))
            if leaked:
                removed = shm.remove_stale_shm(set(leaked))
                problems += [f'Fast DDS shared memory left behind (now removed): {f} (owner: {cmd[:160]})'
                             for f in removed]
        new = set(glob.glob('/dev/shm/fastrtps_*') + glob.glob('/dev/shm/sem.fastrtps_*')) - self.before
        problems += [f'Fast DDS shared memory left behind (now removed): {f} (owner unknown: no lock file names it)'
                     for f in shm.remove_stale_shm(new)]
        return problems


_WATCH = SessionWatch()


def pytest_sessionstart(session):
    _WATCH.start()
    # what no test's own limit covers (a module fixture blocked in C code): the whole session
    limit = SESSION_HARD_MIN * 60
    hard = threading.Timer(limit, _hard_stop, (session.config, 'the test session', limit))
    hard.daemon = True
    hard.start()


# --- one domain per test, and what a test started ends with it --------------------------------

class Domains:
    """ROS_DOMAIN_IDs for the tests: round robin over 1..200 (shuffled; not the session's
    own), skipping a domain whose discovery ports some process has bound (another session's
    test, a run on the machine) or of whose ports /dev/shm still holds a file (a port that a
    killed process may have left locked: one CI run of 583 tests saw every participant of
    the session's domain hang from one test on)."""

    def __init__(self, session_domain: int):
        self.order = [d for d in range(1, 201) if d != session_domain]
        random.Random(os.getpid()).shuffle(self.order)
        self.turn = 0

    def take(self) -> int:
        from esdi_ros import launch, shm
        for _ in self.order:
            d = self.order[self.turn % len(self.order)]
            self.turn += 1
            if not shm.port_files(shm.domain_ports(d)) and launch.ports_free(d):
                return d
        raise RuntimeError('no ROS_DOMAIN_ID in 1..200 is free and clean for the next test')


_DOMAINS = Domains(SESSION_DOMAIN)
#: minutes after which the session stops before its next test (CI gives the whole job 90):
#: a session that hangs still prints what failed
BUDGET_MIN = float(os.environ.get('ESDI_TEST_BUDGET_MIN', '60'))
_START = time.monotonic()
#: s a test's processes may take to end after it (a node's DDS teardown: ~0.5-1.5 s;
#: ESDI_TEST_LEFTOVER_GRACE)
LEFTOVER_GRACE = float(os.environ.get('ESDI_TEST_LEFTOVER_GRACE', '15'))
#: s after pytest-timeout's limit at which a test that is still running -- blocked in C code
#: (a Fast DDS call in this process), where SIGALRM's Python handler never runs -- ends the
#: session with every thread's traceback (:func:`_hard_stop`; ESDI_TEST_HARD_MARGIN)
HARD_MARGIN = float(os.environ.get('ESDI_TEST_HARD_MARGIN', '60'))
#: minutes after which the session ends that way whatever it is doing (CI's limit is 90;
#: ESDI_TEST_SESSION_HARD_MIN)
SESSION_HARD_MIN = float(os.environ.get('ESDI_TEST_SESSION_HARD_MIN', str(BUDGET_MIN + 15)))


def _hard_stop(config, nodeid: str, after: float):
    """Run by a timer thread: print which test is stuck and every thread's traceback on the
    real stderr (pytest's capture suspended), then end the session with exit code 1."""
    capman = config.pluginmanager.getplugin('capturemanager')
    if capman is not None:
        capman.suspend_global_capture()
    sys.stderr.write(f'\n{nodeid}: still running {after:g} s after its start, past its timeout: blocked where '
                     'SIGALRM cannot reach it (C code?); the test session stops here (exit code 1). Threads:\n')
    sys.stderr.flush()
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    sys.stderr.flush()
    os._exit(1)


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    """Before the test's fixtures: stop the session once it has run :data:`BUDGET_MIN`."""
    elapsed = (time.monotonic() - _START) / 60
    if elapsed > BUDGET_MIN:
        pytest.exit(f'the test session has run {elapsed:.0f} min, more than its budget of {BUDGET_MIN:g} '
                    '(ESDI_TEST_BUDGET_MIN): stopped before the next test', returncode=1)


def _timeout(item) -> float:
    """pytest-timeout's limit for ``item`` (its marker, else pytest.ini's)."""
    marker = item.get_closest_marker('timeout')
    if marker is not None and marker.args:
        return float(marker.args[0])
    return float(item.config.getini('timeout') or 0)


@pytest.fixture(autouse=True)
def own_domain(request, monkeypatch):
    """Each test gets its own ROS_DOMAIN_ID (:class:`Domains`).  The processes it started
    that still run :data:`LEFTOVER_GRACE` s after it are killed (with their Fast DDS files,
    ``launch.kill_and_clean``) and reported as an error of the test, so that neither a hung
    participant nor a port it holds reaches the next test; then the port files of its domain
    that no live process uses, and the shared ports (7000 + participant index) its processes
    were seen holding if no live process uses them, are removed -- what the launcher does
    after a run, for processes a test started by hand (Fast DDS itself can leave such a file
    when two processes close a port at once; with one domain a session, the next test's
    participants reused and then removed it).  Module-scoped fixtures that a test requests
    are set up before this one and run in the session's domain (one fetched with
    ``request.getfixturevalue`` runs in the test's).  A test still running
    :data:`HARD_MARGIN` s after its timeout ends the session (:func:`_hard_stop`)."""
    from esdi_ros import launch, shm
    limit = _timeout(request.node)
    hard = threading.Timer(limit + HARD_MARGIN, _hard_stop, (request.config, request.node.nodeid, limit + HARD_MARGIN))
    hard.daemon = True
    if limit > 0:
        hard.start()
    domain = _DOMAINS.take()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    _WATCH.scan()
    before, locks_before = set(_WATCH.alive()), _WATCH.locks_seen()
    yield
    left, states = {}, {}
    try:
        deadline = time.monotonic() + LEFTOVER_GRACE
        while True:
            _WATCH.scan()
            left = {pid: cmd for pid, cmd in _WATCH.alive().items() if pid not in before}
            if not left or time.monotonic() > deadline:
                break
            time.sleep(0.1)
    finally:                                  # (also when pytest-timeout fires in the wait)
        states = {pid: _state(pid) for pid in left}
        if left:
            launch.kill_and_clean(list(left))
        shared = shm.owned_shm(_WATCH.locks_seen() - locks_before) & shm.port_files(shm.SHARED_PORTS)
        shm.remove_stale_shm(shm.port_files(shm.domain_ports(domain)) | shared)
        hard.cancel()
    if left:
        pytest.fail(f'{len(left)} process(es) this test started still ran {LEFTOVER_GRACE:g} s after it (now '
                    'killed): ' + '; '.join(f'{pid} [{states[pid]}] {cmd[:160]}' for pid, cmd in left.items()),
                    pytrace=False)


def _state(pid: int) -> str:
    """A process's state letter and where in the kernel it waits (/proc)."""
    from esdi_ros import launch
    try:
        state = launch.process_state(pid)
        with open(f'/proc/{pid}/wchan') as fh:
            return f'{state} {fh.read().strip() or "-"}' if state else 'gone'
    except OSError:
        return 'gone'


#: a process left running or shared memory left behind fails the session (ESDI_LEAKS_FATAL=0:
#: shared memory is only reported)
LEAKS_FATAL = os.environ.get('ESDI_LEAKS_FATAL', '1') != '0'


@pytest.hookimpl(trylast=True)          # after pytest's own, which tears down the fixtures still up
def pytest_sessionfinish(session, exitstatus):
    session.config._esdi_leaks = _WATCH.finish()
    fatal = [p for p in session.config._esdi_leaks if LEAKS_FATAL or p.startswith('process ')]
    if fatal and session.exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    if session.exitstatus == 0:
        shutil.rmtree(LOG_DIR, ignore_errors=True)


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if os.path.isdir(LOG_DIR):
        terminalreporter.write_line(f'node and run logs of this session kept in {LOG_DIR}')
    problems = getattr(config, '_esdi_leaks', [])
    if problems:
        terminalreporter.section('left behind by the test session', sep='=', red=True)
        for line in problems:
            terminalreporter.write_line(line)
