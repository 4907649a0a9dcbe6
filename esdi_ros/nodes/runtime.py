"""How an esdi_ros node runs: the base class :class:`EsdiNode`, the executor, spinning,
the clean stop, :func:`main` (one node per process) and :func:`run_nodes` (several nodes in
one process on one executor: the ``container``, ``esdi run --compose``).

:func:`main` runs an :class:`EsdiNode` subclass until it finishes, fails, or gets SIGINT /
SIGTERM; rclpy's own signal handlers are off (:func:`init_stoppable`), so a stopped node
first waits until every reliable subscriber has acknowledged what it published
(:func:`wait_acked`, at most :data:`STOP_ACK_TIMEOUT` s), then exits.  Exit codes: 0 done
or stopped, 1 failed at run time, 2 bad parameters or command line (one line
``<node>: error: ...`` on stderr).  The recorder and the replay, which are no
:class:`EsdiNode`, use :func:`stoppable` and :func:`make_executor` in their own ``main``.
"""
from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import sys
import threading
import time
import traceback

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from .. import shm
from ..core.errors import EsdiError
from . import intraprocess, status, timesource
from .callbacks import steady_clock
from .parameters import declare_parameters, params_files, refuse_invalid_changes
from .readiness import INFRASTRUCTURE, READY_TOPIC, ReadyReporter

__all__ = ['EsdiNode', 'main', 'make_executor', 'spin', 'init_stoppable', 'stoppable', 'wait_acked',
           'STOP_ACK_TIMEOUT']

#: how long (s) a node that gets SIGINT / SIGTERM waits for every reliable subscriber to
#: acknowledge what its publishers sent, before it exits (esdi run's launcher stops the
#: graph's nodes first and the recorder only after they have exited, so the recorder
#: gets every sample; Fast DDS acknowledges within ~0.06 s with esdi run's 50 ms
#: heartbeats).  The launcher escalates to SIGTERM after 5 s (plus
#: ``launch.STOP_PER_NODE`` per node of a composed process).
STOP_ACK_TIMEOUT = 2.0
END_ENV = status.END_ENV
#: how often (s) :func:`run_nodes` looks for SIGINT / SIGTERM and for nodes that have ended
#: without :meth:`EsdiNode.wake` (the recorder) while it spins (so SIGINT stops spinning
#: within this; each return from the spin and the next call cost time: at 0.05 s a composed
#: Fig. 4 ran ~10 % slower than at 0.5 s, two runs each, near this machine's noise); it does
#: not look after every
#: callback (``spin_once`` in a Python loop: a sixth of a 65-node process's time went to
#: that loop and to the executor's per-call context check)
END_CHECK_PERIOD = 0.2
#: s a process may spend in Fast DDS's teardown (destroying its nodes and its participant,
#: after the ``teardown`` status event) before it ends itself, with its threads' tracebacks
#: on stderr and exit code 1 (``faulthandler``): a node started by hand that hits the
#: deadlock of :func:`release_ros` does not hang for ever (the launcher does not wait this
#: long: ``launch.TEARDOWN_LIMIT``); plus this much per node (257 nodes took 30 s to stop)
TEARDOWN_EXIT = 30.0
TEARDOWN_EXIT_PER_NODE = 0.2
#: a node's name here: its process blocks after its ``teardown`` event as if Fast DDS had
#: deadlocked (deaf to SIGINT / SIGTERM; test_launch.py checks that the launcher kills it)
TEARDOWN_HANG_ENV = 'ESDI_TEST_TEARDOWN_HANG'


class _Wake:
    """A future that :func:`run_nodes` spins until: a node that ends completes it (callable
    from any thread: the realtime plant's), and a steady timer every
    :data:`END_CHECK_PERIOD`; :meth:`reset` after each return of the spin
    gives a new one (the executors add a done-callback per spin call, which must not pile
    up on one future), :meth:`close` when the loop is over (no callback into the executor
    after that).  SIGINT / SIGTERM do not complete it: a signal handler that took the
    future's lock while the main thread held it would deadlock; the timer's next tick
    brings them in, within :data:`END_CHECK_PERIOD`."""

    def __init__(self):
        self.future = Future()
        self.closed = False

    def __call__(self):
        future = self.future
        if not self.closed and not future.done():
            future.set_result(True)

    def reset(self):
        self.future = Future()

    def close(self):
        self.closed = True


class EsdiNode(Node):
    """Base class of the esdi_ros nodes, created with the default name ``KEY``
    (remappable with ``--ros-args -r __node:=NAME``).

    ``KEY`` names the node's entry in NODE_SPECS; :meth:`setup` declares and validates the
    parameters, calls :meth:`build` (the subclass creates its core objects and endpoints)
    and starts the :class:`~esdi_ros.nodes.readiness.ReadyReporter`.  A node ends itself
    with :meth:`finish` or :meth:`fail` (``exit_code`` / ``error``), which :func:`main`
    turns into the exit code and one line on stderr."""

    KEY = ''
    REPORT = True           # run a ReadyReporter
    SIM_TIME = True         # may run on /clock (False: the plant)

    def __init__(self, namespace: str | None = None):
        super().__init__(self.KEY, namespace=namespace)
        self.exit_code = None
        self.error = None

    def setup(self, argv):
        self.values = declare_parameters(self, self.KEY, argv)
        self.build(self.values)
        refuse_invalid_changes(self, self.KEY, self.values, sim_time=self.SIM_TIME)
        self.reporter = ReadyReporter(self) if self.REPORT else None
        end = os.environ.get(END_ENV)
        if end and self.get_parameter('use_sim_time').value:
            parts = end.split(':')
            self._end_ns, timeout, self._end_stall = int(parts[0]), float(parts[1]), float(parts[2]) + 5.0
            self._end_deadline = time.monotonic() + timeout + 5.0
            self._end_seen = (0, time.monotonic())          # (clock ns, when it last moved)
            self._end_timer = self.create_timer(0.1, self._check_end, clock=steady_clock())

    def _check_end(self):
        """``--only`` without the plant (:data:`END_ENV`): end at t_N; fail without /clock."""
        now, wall = self.get_clock().now().nanoseconds, time.monotonic()
        if now != self._end_seen[0]:
            self._end_seen = (now, wall)
        if now >= self._end_ns:
            self.finish(0)
        elif now == 0 and wall > self._end_deadline:
            self.fail('no /clock from the plant: it runs on another host? check that it was started with the '
                      'same --domain-id and --discovery-range (SUBNET across hosts) and that this host reaches it '
                      '(multicast, or --peers ADDR)')
        elif now > 0 and wall - self._end_seen[1] > self._end_stall:
            self.fail(f'/clock stopped at t = {now * 1e-9:.6g} s for {self._end_stall:g} s before the end '
                      f'(t = {self._end_ns * 1e-9:.6g} s): the plant\'s host stopped or is no longer reached')

    def build(self, values: dict):
        raise NotImplementedError

    def finish(self, code: int = 0):
        if self.exit_code is None:
            self.exit_code = code
            self.wake()

    def fail(self, message: str, code: int = 1):
        if self.exit_code is None:
            self.error = message
            self.exit_code = code
            self.wake()

    def wake(self):
        """Set by :func:`run_nodes`: return from spinning now (this node has ended)."""


def make_executor(context=None):
    """rclpy's EventsExecutor (about 3x the lockstep rate of the SingleThreadedExecutor on
    the 4-process ring here, bench/graph.py) unless ESDI_EXECUTOR=single.  Spun with
    ``spin_until_future_complete`` (:func:`run_nodes`) or ``spin_once``: its ``spin()``
    does not run timers in this rclpy (7.1)."""
    if os.environ.get('ESDI_EXECUTOR', 'events') == 'single':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def spin(node, done=lambda: False, executor=None):
    """Spin ``node`` (on :func:`make_executor`'s executor unless given) until ``done()``
    or until SIGINT / SIGTERM shut the context down."""
    if executor is None:
        executor = make_executor()
        executor.add_node(node)
    try:
        while rclpy.ok() and not done():
            executor.spin_once(timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def init_stoppable(argv) -> threading.Event:
    """rclpy.init without rclpy's signal handlers (which would shut the context down at
    once, dropping what the publishers have not delivered yet): SIGINT and SIGTERM set
    the returned Event instead; the caller stops spinning, waits for the acknowledgements
    (:func:`wait_acked`) and shuts rclpy down."""
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def release_ros(executor=None):
    """Release the process's Fast DDS participant and its shared memory now, while the
    interpreter runs: shut ``executor`` down (it holds its nodes' handles: the participant
    goes with the last node's; a composed process's executor, kept by the intra-process
    delivery, otherwise lived until the exit), shut rclpy down and destroy its context --
    not in Fast DDS's static destructor at the process's exit (``~DomainParticipantFactory``),
    where nothing watches it.  Fast DDS 2.14's teardown can
    deadlock with its own discovery threads when the graph's other processes leave at the
    same moment (16 robot processes stopped together: 1 stop in 4 hung; gdb, 2026-12-16: the
    main thread in ``DomainParticipantImpl::disable`` -> ``set_listener`` waiting for a
    listener that a ``dds.udp`` thread holds in ``onWriterDiscovery``, blocked on a mutex;
    or in ``ResourceEvent::unregister_timer`` while deleting a DataReader, as Fast-DDS issue
    6193): :func:`run_nodes` announces it (``teardown`` status event; the launcher kills a
    process stuck there, ``launch.TEARDOWN_LIMIT``) and watches it (:data:`TEARDOWN_EXIT`)."""
    if executor is not None:
        executor.shutdown()
    context = rclpy.get_default_context()         # try_shutdown replaces the default context
    rclpy.try_shutdown()
    context.destroy()


@contextlib.contextmanager
def stoppable(argv):
    """:func:`init_stoppable` as a context manager (the replay): SIGINT and SIGTERM set the
    yielded Event, so the publishers can still be acknowledged; at the end rclpy is shut
    down and its context released (:func:`release_ros`: destroyed once the caller's
    executor is gone)."""
    stop = init_stoppable(argv)
    try:
        yield stop
    finally:
        release_ros()


def wait_acked(node, timeout: float = STOP_ACK_TIMEOUT) -> list:
    """Wait (at most ``timeout`` s in all) until every reliable subscriber has acknowledged
    the messages of ``node``'s data publishers (not /rosout, /parameter_events and the
    readiness reports); returns the topics still unacknowledged."""
    deadline = time.monotonic() + timeout
    left = []
    for pub in list(node.publishers):
        topic = pub.topic_name
        if topic in INFRASTRUCTURE or topic.rsplit('/', 1)[-1] == READY_TOPIC:
            continue
        try:
            if not pub.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 0.0))):
                left.append(topic)
        except _rclpy.RCLError:
            left.append(topic)
    return left


def main(cls, args=None) -> int:
    """Run the node class ``cls`` on its own (:func:`run_nodes` with one class): until it
    finishes, fails, or gets SIGINT/SIGTERM; then wait until its messages are
    acknowledged (:func:`wait_acked`) and exit.  Exit codes: 0 done or stopped, 1 failed
    at run time, 2 bad parameters or command line."""
    return run_nodes([cls], args)


# --- running nodes: one, or several in one process --------------------------------------

def create(cls, argv, namespace: str | None = None):
    """A node of class ``cls`` set up from the command line ``argv``: ``cls.create(argv)``
    where the class has it (the recorder), else ``cls(namespace)`` then ``setup(argv)``
    (``namespace`` None: the command line's ``__ns``, else the root)."""
    if hasattr(cls, 'create'):
        return cls.create(argv) if namespace is None else cls.create(argv, namespace=namespace)
    node = cls(namespace)
    try:
        node.setup(argv)
    except BaseException:
        node.destroy_node()
        raise
    return node


def status_name(node) -> str:
    """A node's name on the status channel: its fully qualified name without the leading
    slash ('a05/plant'; 'plant' at the root), the launcher's key of the node."""
    fqn = getattr(node, 'get_fully_qualified_name', None)
    return fqn().lstrip('/') if fqn is not None else node.get_name()


def _argv_namespace(argv) -> str:
    """The ``-r __ns:=/NS`` of a command line ('' if none)."""
    for a in argv:
        if a.startswith('__ns:='):
            return a[len('__ns:='):].strip('/')
    return ''


def _name(node_or_cls, namespace=None, argv=()) -> str:
    try:
        return status_name(node_or_cls)
    except (AttributeError, TypeError):
        base = getattr(node_or_cls, 'KEY', '') or getattr(node_or_cls, '__name__', 'node')
        ns = (namespace or '').strip('/') or _argv_namespace(argv)
        return f'{ns}/{base}' if ns else base


def _report_end(node):
    """The node has ended by itself: its error line (stderr and status) and ``finished``."""
    node.reported = True
    name = status_name(node)
    if node.error:
        print(f'{name}: error: {node.error}', file=sys.stderr, flush=True)
        status.emit('error', name, message=node.error)
    status.emit('finished', name, code=node.exit_code)


def run_nodes(classes, args=None, label: str | None = None, namespaces=None) -> int:
    """Run one node per class of ``classes`` in this process, on one executor (with
    :class:`~esdi_ros.nodes.intraprocess.LocalDelivery` between them when there are
    several), until every one has ended by itself (:meth:`EsdiNode.finish` / :meth:`EsdiNode.fail`), one has
    failed, or SIGINT / SIGTERM arrives; then stop them: first every node without
    ``STOP_LAST`` waits until its messages are acknowledged (:func:`wait_acked`), then
    the ``STOP_LAST`` nodes (the recorder) take what is still queued (``drain``) and
    close (``close``).  A node whose callback raises is named (``<node>: error: ...`` on
    stderr, an ``error`` event on the status channel) and the process exits with 1.
    Exit codes: 0 done or stopped, 1 a node failed at run time, 2 bad parameters or
    command line (``label`` names the process in messages about the command line);
    ``namespaces``: one per class (None: the command line's)."""
    argv = sys.argv if args is None else args
    label = label or _name(classes[0])
    for path in params_files(argv):
        if not os.path.isfile(path):
            print(f'{label}: error: --params-file {path}: no such file', file=sys.stderr)
            return 2
    try:
        stop = init_stoppable(argv)
    except Exception as err:                   # rcl's argument / params-file parser
        print(f'{label}: error: bad command line: {" ".join(str(err).split())}', file=sys.stderr)
        return 2
    nodes, code, executor = [], 0, None
    try:
        for cls, ns in zip(classes, namespaces or [None] * len(classes)):
            try:
                nodes.append(create(cls, argv, ns))
            except EsdiError as err:
                name = _name(cls, ns, argv)
                print(f'{name}: error: {err}', file=sys.stderr)
                status.emit('error', name, message=str(err))
                status.emit('finished', name, code=2)
                code = 2
                return 2
        # this process's Fast DDS files, to the launcher now, before the plant can step: it
        # removes them should the process be killed, whenever that happens (esdi_ros.shm)
        status.emit('dds', status_name(nodes[0]), files=sorted(shm.shm_files(os.getpid())))
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        timesource.share(nodes)
        running = list(nodes)
        wake = _Wake()
        for node in nodes:
            node.wake = wake
        # the EventsExecutor's spin_until_future_complete returns at its timeout only when idle:
        # a lockstep graph never is, so a steady timer completes the future every period
        nodes[0].create_timer(END_CHECK_PERIOD, wake, clock=steady_clock())
        # several nodes: messages between them are handed over directly (nodes/intraprocess.py)
        local = intraprocess.LocalDelivery(executor, nodes, wake) if len(nodes) > 1 and intraprocess.enabled() \
            else None
        while running:
            try:
                executor.spin_until_future_complete(wake.future, timeout_sec=END_CHECK_PERIOD)
                if local is not None and local.failure() is not None:
                    raise local.failure()
            except (KeyboardInterrupt, ExternalShutdownException):
                break
            except Exception as err:             # a bug in a callback: name its node, keep the trace
                _report_bug(err, _node_of(err, nodes, label))
                code = 1
                break
            wake.reset()
            for node in [n for n in running if n.exit_code is not None]:   # before the stop check: a
                running.remove(node)                                         # node that failed as the
                _report_end(node)                                            # signal came is reported
                code = max(code, node.exit_code)
            if code or stop.is_set() or not rclpy.ok():
                break
        wake.close()
        for node in nodes:                       # no more steps (a realtime plant's thread)
            halt = getattr(node, 'halt', None)
            if halt is not None:
                halt()
        last = [n for n in nodes if getattr(n, 'STOP_LAST', False)]
        if local is not None:                    # what is still queued: to the recorder, as DDS would
            dropped = local.close(keep_running=last if code == 0 else ())
            if dropped:
                print(f'{label}: warning: {dropped} messages between the nodes of this process were dropped (the '
                      f'executor lagged more than {intraprocess.DATA_DEPTH} samples, or the stop took longer than '
                      f'{intraprocess.CLOSE_LIMIT:g} s)', file=sys.stderr)
            if code == 0 and local.failure() is not None:
                err = local.failure()
                _report_bug(err, _node_of(err, nodes, label))
                code = 1
        first = [n for n in nodes if not getattr(n, 'STOP_LAST', False)]
        deadline = time.monotonic() + STOP_ACK_TIMEOUT          # one budget for the whole process
        for node in first:
            left = wait_acked(node, max(deadline - time.monotonic(), 0.0))
            if left:
                print(f'{node.get_name()}: warning: not acknowledged by every subscriber within '
                      f'{STOP_ACK_TIMEOUT:g} s: ' + ', '.join(left), file=sys.stderr)
        if last and code == 0:
            for node in first:                   # the recorder drains alone: the loop is over
                executor.remove_node(node)
            for node in last:
                node.drain(executor)
    finally:
        if sys.exc_info()[0] is not None:        # an exception leaves run_nodes: not a clean stop
            code = max(code, 1)
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                c = close()
                if c:
                    code = max(code, c)
        # the work is done (acknowledged, the bag closed): what is left is Fast DDS's teardown,
        # which can deadlock (release_ros); the launcher may kill a process stuck there
        names = [status_name(node) for node in nodes]
        for name in names:
            status.emit('teardown', name, code=code)
        watched = _watch_teardown(len(nodes))
        try:
            if os.environ.get(TEARDOWN_HANG_ENV) in names:
                while True:                      # the test's stand-in for Fast DDS's deadlock
                    time.sleep(1.0)
            for node in nodes:
                node.destroy_node()
            local = None                          # it holds the executor
            release_ros(executor)
        finally:
            if watched:
                faulthandler.cancel_dump_traceback_later()
    return code


def _watch_teardown(nodes: int) -> bool:
    """Arm faulthandler's exit after :data:`TEARDOWN_EXIT` s (+ per node) on the process's
    own stderr; False where there is none to write to (the teardown is then not watched)."""
    try:
        faulthandler.dump_traceback_later(TEARDOWN_EXIT + TEARDOWN_EXIT_PER_NODE * nodes, exit=True,
                                          file=sys.__stderr__)
    except (AttributeError, ValueError, OSError, RuntimeError):   # no usable fd 2
        return False
    return True


def _report_bug(err: BaseException, name: str):
    """A callback of node ``name`` raised ``err`` (a bug): its error line with the trace
    (stderr) and the status channel's ``error`` and ``finished``."""
    print(f'{name}: error: {type(err).__name__}: {err}', file=sys.stderr)
    traceback.print_exception(err)
    status.emit('error', name, message=f'{type(err).__name__}: {err}')
    status.emit('finished', name, code=1)


def _node_of(err: BaseException, nodes, label: str) -> str:
    """The name of the node whose method raised ``err`` (the innermost frame of the
    traceback whose ``self`` is one of ``nodes``), else the only node's, else ``label``."""
    import traceback as tb_
    found = None
    for frame, _ in tb_.walk_tb(err.__traceback__):
        me = frame.f_locals.get('self')
        if any(me is n for n in nodes):
            found = me
    if found is not None:
        return status_name(found)
    return status_name(nodes[0]) if len(nodes) == 1 else label
