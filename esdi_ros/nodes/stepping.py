"""The plants' stepping machinery (:class:`SteppingPlant`): the start after the readiness
handshake, lockstep and realtime stepping, the watchdog, the progress lines and the
summary line that ``esdi run`` reads.  The ``plant`` (:class:`esdi_ros.nodes.plant.Plant`,
input ``force``) and the ``siso_plant`` (:class:`esdi_ros.nodes.siso_plant.SisoPlant`,
input ``theta``) add their state, endpoints and step.  A plant runs on wall-clock time; it
is the only publisher of /clock, which the other nodes follow (``use_sim_time``).

Start
    The plant publishes sample 0 only when the graph is up and matched: every node in
    ``wait_for`` has sent its readiness report and all endpoints among them are matched
    (:mod:`esdi_ros.nodes.readiness`).  After ``start_timeout`` s without that it stops
    with an error that lists what is missing.

``mode: lockstep`` (default)
    Step k -> k+1 happens when the input of sample k arrives (the plant: the force stamped
    t_k; the siso_plant: the k-th theta), never otherwise, so the run is deterministic and
    equals ``esdi simulate`` bit for bit.  An input that is not the waiting step's (the
    plant: a force with any other stamp; the siso_plant: a theta while no step waits for
    one) -- a lost, duplicated or reordered sample -- stops the plant with an error; so
    does waiting longer than ``step_timeout`` s, naming the node and topic it waits for
    and the chain upstream of it.

``mode: realtime``
    A thread of its own (not an rclpy timer) steps the plant at absolute deadlines on the
    monotonic clock: step k -> k+1 is due at t_start + (k+1) h / real_time_factor; the
    thread sleeps until then (``clock_nanosleep`` with ``TIMER_ABSTIME``: no drift, no
    rounding of relative sleeps), then runs every step whose deadline has passed (at most
    :data:`MAX_CATCH_UP` at once), applying the latest input received (zero-order hold;
    zero before the first), each published, so simulated time keeps pace with the wall
    clock.  ``rt_priority`` 1-99 asks for SCHED_FIFO at that priority for this thread
    and then, if granted, at one less (at least 1) for the thread that runs the process's
    callbacks -- the executor's, which in a composed process runs the whole chain sensor ->
    highpass -> controller -> plant and the recorder's writing (:func:`request_realtime`;
    back to normal scheduling when the run stops, :meth:`halt`): at normal priority that thread, holding
    the GIL, was preempted by other processes while the stepping thread waited for the GIL
    (priority inversion; ``esdi run --mode realtime`` at 1 kHz composed with two busy
    processes: 3.4-10 % late steps and a force age of 0.4-2.2 samples in five runs with the
    stepping thread alone under SCHED_FIFO, 0.24-12 % (median 0.9 %) and 0.01-0.49 in ten
    runs with both).  Where the process may not (no
    CAP_SYS_NICE, RLIMIT_RTPRIO too low), one warning line and normal scheduling.  At the end the plant reports the
    achieved rate, late steps (run more than half a period after their deadline), missed
    slots, the jitter (:func:`tick_statistics`), the input age in samples (0: the input
    of the previous sample had arrived in time), the loop's round-trip latency and
    whether the real-time priority was applied.

``clock_source: fleet`` (one robot of a fleet, :mod:`esdi_ros.nodes.fleet_clock`)
    The plant publishes no /clock and has no readiness monitor of its own: it reports its
    readiness like the other nodes, starts when the fleet clock publishes /clock t_0, and
    in lockstep steps k -> k+1 only once both its input of sample k and /clock t_(k+1)
    have arrived (in either order).  The fleet clock publishes t_(k+1) when every robot's
    input of sample k has arrived, so no robot's step k+1 starts before every robot has
    finished step k: one simulated time for the fleet.  Without /clock t_0 it fails after
    ``start_timeout`` + 10 s, and a step that waits fails after ``step_timeout`` + 10 s (the
    fleet clock's own timeouts, whose errors name what is missing, come first).

At the end it publishes /clock = t_N (own clock), waits until its messages are acknowledged, prints
one line ``<name>: summary {json}`` on stdout (steps, final state, wall time, rates) and
sends the same summary as a ``summary`` event on the status channel
(:mod:`esdi_ros.nodes.status`, what the launcher reads), then ends with code 0.  While
running it prints ``<name>: step k of N, t = ... s, ...`` once per second and sends the
same as a ``progress`` event.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import sys
import threading
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from ..core.errors import ParameterError
from . import status
from .callbacks import guarded, steady_clock
from .messages import clock, read_clock, sample_index, step_stamp_ns
from .readiness import ReadinessMonitor, first_problems
from .runtime import EsdiNode, status_name

__all__ = ['SteppingPlant', 'RunningStats', 'tick_statistics', 'PROGRESS_PERIOD', 'ACK_TIMEOUT', 'SENT_RING',
           'MAX_CATCH_UP']

#: wall-clock seconds between progress lines
PROGRESS_PERIOD = 1.0
#: how long (s, in total) the plant waits at the end until every reliable subscriber has
#: acknowledged its messages (a slow listener, e.g. a recorder, may still need
#: retransmissions).  Fast DDS acknowledges after the writer's next heartbeat: with its
#: default period of 3 s that takes ~2.5 s (measured); esdi run sets 50 ms (launch.py,
#: FASTDDS_PROFILE): ~0.06 s.
ACK_TIMEOUT = 5.0
RCLError = _rclpy.RCLError
#: realtime: publish times kept for the round-trip latency (samples)
SENT_RING = 4096
#: realtime: steps one wake-up may take to catch up with deadlines that passed meanwhile
MAX_CATCH_UP = 10
#: realtime: the longest the stepping thread waits for the GIL (s; Python's default 5 ms;
#: set to a tenth of the period, within 50 us .. 5 ms)
SWITCH_INTERVAL = 0.005


# --- the realtime thread's clock and scheduling ------------------------------------------------

class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


try:
    _clock_nanosleep = ctypes.CDLL(None, use_errno=True).clock_nanosleep
except (OSError, AttributeError):             # not Linux / glibc: relative sleeps
    _clock_nanosleep = None
_CLOCK_MONOTONIC, _TIMER_ABSTIME, _EINTR = 1, 1, 4


def sleep_until(deadline: float):
    """Sleep until ``deadline`` on the clock of :func:`time.monotonic` (CLOCK_MONOTONIC on
    Linux): ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` (the GIL is released
    meanwhile), else ``time.sleep`` of what is left."""
    if _clock_nanosleep is not None:
        sec = int(deadline)
        ts = _Timespec(sec, int((deadline - sec) * 1e9))
        while _clock_nanosleep(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == _EINTR:
            pass
        return
    left = deadline - time.monotonic()
    if left > 0:
        time.sleep(left)


def request_realtime(priority: int):
    """Ask for SCHED_FIFO at ``priority`` (1-99) for the calling thread; 0: nothing.
    Returns None when applied (or not asked), else why it was refused."""
    if not priority:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, AttributeError) as err:
        return getattr(err, 'strerror', None) or str(err)
    return None


class SteppingPlant(EsdiNode):
    """What both plants share (module docstring).  A subclass's ``build`` calls
    ``super().build(p)`` and then creates the state, ``self.step``, the publishers
    (``clock_pub``, ``data_pubs``: those whose acknowledgements the end waits for) and the
    input subscription (``input_sub``, whose callback calls :meth:`advance` in lockstep
    and :meth:`take_input` in realtime); it implements :meth:`publish_sample` (which
    sets ``expected_ns``, ``sent_at`` and ``sent_wall``), :meth:`apply`,
    :meth:`input_name` and :meth:`final_report`."""

    REPORT = False          # the plant waits for the others; nobody waits for it (own clock)
    SIM_TIME = False        # it publishes /clock (own clock) or reads it raw (fleet)

    def setup(self, argv):
        super().setup(argv)
        if not self.own_clock:          # a fleet's robot: the fleet clock waits for its report
            from .readiness import ReadyReporter
            self.reporter = ReadyReporter(self, running=lambda: self.state != 'waiting')

    def make_clock(self, msg_type, qos):
        """The /clock publisher (own clock), or None and a raw /clock subscription
        (``clock_source: fleet``, module docstring)."""
        if self.own_clock:
            return self.create_publisher(msg_type, '/clock', qos)
        self.tick_sub = self.create_subscription(msg_type, '/clock', self.on_tick, qos, raw=True)
        return None

    def build(self, p):
        """The stepping machinery from the plant's values ``p``."""
        if self.get_parameter('use_sim_time').value:
            raise ParameterError('use_sim_time = True: expected false: the plant publishes /clock and '
                                 'runs on wall-clock time')
        self.h = 1.0 / p['sample_rate']
        self.n = int(round(p['duration'] / self.h))            # Scenario.steps
        if self.n < 1:
            raise ParameterError(f"duration = {p['duration']!r}: expected at least one sample period "
                                 f'h = {self.h:g} s')
        self.mode = p['mode']
        self.period = self.h / p['real_time_factor']
        self.start_timeout, self.step_timeout = p['start_timeout'], p['step_timeout']
        self.k = 0
        self.state = 'waiting'
        self.own_clock = p['clock_source'] == 'own'
        if not self.own_clock and self.mode != 'lockstep':
            raise ParameterError("clock_source = 'fleet': expected mode = 'lockstep' (a fleet runs on one "
                                 'simulated time)')
        self.tick = -1                                     # fleet: the latest /clock sample
        self.pending = None                                # fleet: the input of step k, waiting for tick k+1
        self.monitor = ReadinessMonitor(self, p['wait_for']) if self.own_clock else None
        if self.monitor is not None:
            self.monitor.on_change = self.check_ready
        self.created = time.monotonic()
        self.watchdog = self.create_timer(0.1, self.on_watchdog, clock=steady_clock())
        self.rt_priority = p['rt_priority']
        self.rt_applied = False
        self._rt_asked = threading.Event()                 # the stepping thread has asked for its priority
        self.rt_callbacks_priority = 0                     # SCHED_FIFO priority of the callbacks' thread (0: normal)
        self.rt_callbacks_tid = None                       # that thread (its priority is reset by halt)
        self.rt_thread = None
        # realtime bookkeeping
        self.held = ((0.0, 0.0), -1)                       # the input applied (zero-order hold), its sample
        self.sent_wall = np.zeros(SENT_RING)               # wall time sample k was sent, at k % SENT_RING
        # O(1) memory: a realtime run of any length keeps its bookkeeping constant (bench/soak.py)
        self.lags = RunningStats(threshold=self.period / 2)  # s after its slot, per step (above: late)
        self.ages = RunningStats(threshold=0.5)            # samples, per step (above: stale)
        self.latencies = RunningStats()                    # s, round trip per input taken
        self.forces_received = self.forces_out_of_order = 0

    # -- start ---------------------------------------------------------------------------
    def check_ready(self):
        if self.state == 'waiting' and self.monitor.ready():
            self.start()

    def start(self):
        self.state = 'running'
        waited = time.monotonic() - self.created
        how = (f'graph matched after {waited:.2f} s ({", ".join(self.monitor.wanted.values())})'
               if self.monitor is not None else f'fleet clock started after {waited:.2f} s')
        self.get_logger().info(f'{how}; running {self.n} steps of h = {self.h:g} s ({self.mode})')
        self.t0 = self.last_print = self.last_force_wall = time.monotonic()
        self.publish_sample()
        if self.mode == 'realtime':
            self.t_timer = time.monotonic()
            self.slot = 0
            # the thread must get the GIL at its deadline, not after the interpreter's default
            # switch interval (5 ms) while an executor thread runs callbacks (composed nodes)
            sys.setswitchinterval(min(SWITCH_INTERVAL, max(self.period / 10, 5e-5)))
            self.rt_thread = threading.Thread(target=self.realtime_loop, name=f'{self.get_name()} realtime',
                                              daemon=True)
            self.rt_thread.start()
            # this thread runs the callbacks (start is called from one): just below the stepping
            # thread, once that one has its priority (never above it); back to normal in halt()
            self._rt_asked.wait(timeout=1.0)
            if self.rt_applied:
                why = request_realtime(max(self.rt_priority - 1, 1))
                if why is None:
                    self.rt_callbacks_tid = threading.get_native_id()
                    self.rt_callbacks_priority = os.sched_getparam(0).sched_priority
                else:
                    self.get_logger().warning(f'rt_priority = {self.rt_priority}: SCHED_FIFO refused for the '
                                              f"callbacks' thread ({why}); it runs with normal scheduling")

    # -- one sample ----------------------------------------------------------------------------
    def publish_sample(self):
        """Publish sample k (stamped t_k) of the state."""
        raise NotImplementedError

    def apply(self, u):
        """One step of the state under the held input u."""
        raise NotImplementedError

    def lockstep_input(self, u):
        """lockstep: the input of step k has arrived: step now (own clock), or once /clock
        t_(k+1) is in too (fleet)."""
        if self.own_clock or self.tick > self.k:
            self.advance(u)
        else:
            self.pending = u

    @guarded
    def on_tick(self, data: bytes):
        """fleet: /clock t_j from the fleet clock (t_0: start; t_(k+1): step k may end)."""
        j = sample_index(read_clock(data), self.h)
        if j <= self.tick:
            return
        self.tick = j
        if self.state == 'waiting' and j == 0:
            self.start()
        elif self.state == 'running' and self.pending is not None and j > self.k:
            u, self.pending = self.pending, None
            self.advance(u)

    def advance(self, u):
        self.apply(u)
        self.k += 1
        if self.k == self.n:
            self.complete()
        else:
            self.publish_sample()

    def take_input(self, j: int, u):
        """realtime: keep ``u``, the input of sample ``j``, if it is newer than the one held
        (one assignment of ``held``: the realtime thread reads it whole)."""
        now = time.monotonic()
        self.forces_received += 1
        if j <= self.held[1] or not 0 <= j < self.n:
            self.forces_out_of_order += 1
            return
        self.held = (u, j)
        self.last_force_wall = now
        self.latencies.add(now - self.sent_wall[j % SENT_RING])

    def realtime_loop(self):
        """The realtime thread (module docstring): sleep to the next deadline, run every
        step that is due."""
        why = request_realtime(self.rt_priority)
        self.rt_applied = bool(self.rt_priority) and why is None
        self._rt_asked.set()
        if why is not None:
            self.get_logger().warning(f'rt_priority = {self.rt_priority}: SCHED_FIFO refused ({why}); '
                                      'running with normal scheduling')
        try:
            while self.state == 'running':
                sleep_until(self.t_timer + (self.k + 1) * self.period)
                now = time.monotonic()
                due = int((now - self.t_timer) / self.period)          # steps whose deadline passed
                self.slot = due
                for _ in range(min(max(due - self.k, 1), MAX_CATCH_UP)):
                    if self.state != 'running':
                        break
                    self.lags.add(now - (self.t_timer + (self.k + 1) * self.period))
                    u, j = self.held
                    self.ages.add(self.k - j)            # 0: the input of sample k is here
                    self.advance(u)
        except Exception as err:                         # noqa: BLE001 -- reported, the run ends
            if self.state != 'stopped' and self.exit_code is None:
                self.fail(f'realtime loop: {type(err).__name__}: {err}')

    def halt(self):
        """The run is being stopped (:func:`~esdi_ros.nodes.runtime.run_nodes`, right after
        spinning ends): no more steps; the realtime thread ends (at most its current step
        or, in :meth:`complete`, its wait for acknowledgements)."""
        if self.state in ('waiting', 'running'):
            self.state = 'stopped'
        if self.rt_callbacks_tid is not None:           # the rest of the process (drain, shutdown): normal
            with contextlib.suppress(OSError):
                os.sched_setscheduler(self.rt_callbacks_tid, os.SCHED_OTHER, os.sched_param(0))
            self.rt_callbacks_tid = None
        if self.rt_thread is not None and self.rt_thread is not threading.current_thread():
            self.rt_thread.join(timeout=ACK_TIMEOUT + 1.0)

    # -- watchdog, progress, end -------------------------------------------------------------
    @guarded
    def on_watchdog(self):
        now = time.monotonic()
        if self.state == 'waiting' and self.monitor is None:
            # 10 s after the fleet clock's own timeout: its error, which names what is missing, comes first
            if now - self.created > self.start_timeout + 10.0:
                self.fail(f'no /clock t_0 from the fleet clock after start_timeout + 10 = '
                          f'{self.start_timeout + 10:g} s: is the fleet_clock running (and matched)?')
            return
        if self.state == 'waiting':
            if self.monitor.ready():
                self.start()
            elif now - self.created > self.start_timeout:
                self.fail(f'the graph is not up and matched after start_timeout = {self.start_timeout:g} s: '
                          + first_problems(self.monitor.problems()))
            return
        if self.state != 'running':
            return
        last = self.sent_at if self.mode == 'lockstep' else self.last_force_wall
        # a fleet's plant waits 10 s longer than the fleet clock, whose error names the robot behind
        if now - last > self.step_timeout + (0.0 if self.own_clock else 10.0):
            self.fail(self.stall_message())
            return
        if now - self.last_print >= PROGRESS_PERIOD:
            self.last_print = now
            wall = now - self.t0
            print(f'{self.get_name()}: step {self.k} of {self.n}, t = {self.k * self.h:.6g} s, '
                  f'{self.k / wall:.0f} steps/s, {self.k * self.h / wall:.3g} x real time', flush=True)
            status.emit('progress', status_name(self), k=self.k, n=self.n, t=self.k * self.h,
                        steps_per_s=self.k / wall, real_time_factor=self.k * self.h / wall)

    def _short(self, name: str) -> str:
        ns = self.get_namespace().rstrip('/') + '/'
        return name[len(ns):] if name.startswith(ns) else name

    def input_name(self) -> str:
        """What the plant waits for each step (for messages)."""
        raise NotImplementedError

    def final_report(self) -> tuple:
        """(summary fields of the final state, the same as text)."""
        raise NotImplementedError

    def stall_message(self) -> str:
        if self.pending is not None:
            return (f'no /clock t = {(self.k + 1) * self.h:.6g} s from the fleet clock within {self.step_timeout:g} s '
                    f'(this robot\'s {self.input_name()} of step {self.k} is in): another robot is behind')
        if self.monitor is None:
            return (f'no {self.input_name()} for step {self.k} (t = {self.k * self.h:.6g} s) within '
                    f"{self.step_timeout:g} s on topic '{self._short(self.input_sub.topic_name)}'")
        topic = self.input_sub.topic_name
        chain = self.monitor.upstream(topic)
        who = (f"node '{self._short(chain[0][0])}' on topic '{self._short(topic)}'" if chain
               else f"a publisher on topic '{self._short(topic)}'")
        up = ''.join(f", which waits for node '{self._short(n)}' on '{self._short(t)}'" for n, t in chain[1:])
        if self.mode == 'lockstep':
            what = (f'no {self.input_name()} for step {self.k} (t = {self.k * self.h:.6g} s) within '
                    f'{self.step_timeout:g} s')
        else:
            what = (f'no new {self.input_name()} for {self.step_timeout:g} s (at step {self.k}, '
                    f't = {self.k * self.h:.6g} s)')
        return f'{what}; waiting for {who}{up}'

    def complete(self):
        self.state = 'done'
        wall = time.monotonic() - self.t0
        if self.clock_pub is not None:
            self.clock_pub.publish(clock(step_stamp_ns(self.n, self.h)))
        final, final_text = self.final_report()
        s = {**self.summary(wall, final), 'final_text': final_text}
        print(f'{self.get_name()}: summary {json.dumps(s)}', flush=True)
        text = (f"done: {self.n} steps, t = {s['t_end']:g} s in {wall:.2f} s wall ({s['steps_per_s']:.0f} steps/s, "
                f"{s['real_time_factor']:.3g} x real time); {final_text}")
        if self.mode == 'realtime':
            text += (f"; realtime: {s['achieved_rate_hz']:.1f} of {s['target_rate_hz']:g} Hz, "
                     f"{s['late_steps']} late steps, {s['missed_slots']} missed slots "
                     f"({100 * s['late_fraction']:.2f} %), jitter {s['tick_jitter_ms']:.3f} ms, stale forces {s['stale_steps']}, force age max "
                     f"{s['force_age_max_samples']} samples, round trip {s['round_trip_ms_mean']:.2f} ms mean")
        self.get_logger().info(text)
        deadline = time.monotonic() + ACK_TIMEOUT
        try:
            for pub in self.data_pubs:
                pub.wait_for_all_acked(Duration(seconds=max(deadline - time.monotonic(), 0.0)))
        except RCLError:                # stopped (SIGINT) meanwhile: the context is gone
            pass
        status.emit('summary', status_name(self), summary=s)
        self.finish(0)

    def summary(self, wall: float, final: dict) -> dict:
        s = {'node': self.get_name(), 'mode': self.mode, 'steps': self.n, 'h': self.h, 't_end': self.n * self.h,
             **final, 'wall_s': wall, 'steps_per_s': self.n / wall, 'real_time_factor': self.n * self.h / wall}
        if self.mode == 'realtime':
            s.update(tick_statistics_of(self.lags, self.period, self.slot))
            ages, lat = self.ages, self.latencies
            s.update({'target_rate_hz': 1.0 / self.period, 'achieved_rate_hz': self.n / wall,
                      'stale_steps': ages.above,
                      'force_age_max_samples': int(ages.max) if ages.n else 0,
                      'force_age_mean_samples': ages.mean,
                      'round_trip_ms_mean': lat.mean * 1e3, 'round_trip_ms_max': (lat.max if lat.n else 0.0) * 1e3,
                      'forces_received': self.forces_received, 'forces_out_of_order': self.forces_out_of_order,
                      'rt_priority': self.rt_priority, 'rt_priority_applied': self.rt_applied,
                      'rt_callbacks_priority': self.rt_callbacks_priority})
        return s


def tick_statistics(lags, period: float, slots: int) -> dict:
    """Timer statistics of the realtime steps: ``lags`` (s after its slot: step i is due
    i periods after the timer started), one per step, and the number of ``slots`` that
    had passed at the last tick.

    ``late_steps``: steps run more than half a period after their slot (a late tick, or
    a catch-up step after a skipped slot); ``missed_slots``: slots that never got their
    step (more than MAX_CATCH_UP behind: simulated time fell behind the wall clock by
    that many steps); ``late_fraction`` = (late + missed) / slots; ``tick_jitter_ms``:
    standard deviation of the lags, ``tick_lag_ms_max`` the largest; ``behind_ms``: the
    lag of the last step."""
    stats = RunningStats(threshold=period / 2)
    for lag in lags:
        stats.add(float(lag))
    return tick_statistics_of(stats, period, slots)


def tick_statistics_of(lags: 'RunningStats', period: float, slots: int) -> dict:
    """:func:`tick_statistics` of the lags collected in ``lags`` (threshold: half a period)."""
    if lags.n == 0:
        return {'late_steps': 0, 'missed_slots': 0, 'late_fraction': 0.0, 'tick_jitter_ms': 0.0,
                'tick_lag_ms_max': 0.0, 'behind_ms': 0.0}
    late = lags.above
    missed = max(int(slots) - lags.n, 0)
    return {'late_steps': late, 'missed_slots': missed, 'late_fraction': (late + missed) / max(slots, lags.n),
            'tick_jitter_ms': lags.std * 1e3, 'tick_lag_ms_max': lags.max * 1e3, 'behind_ms': lags.last * 1e3}


class RunningStats:
    """Count, mean, standard deviation (Welford's update), maximum and last value of a stream
    of numbers, and how many exceed ``threshold`` -- in constant memory, so the plant's
    realtime bookkeeping does not grow with the run (a list per step grew the plant's
    resident memory by ~14 % over 10 minutes at 200 Hz, bench/soak.py)."""

    __slots__ = ('n', 'mean', '_m2', 'max', 'last', 'threshold', 'above')

    def __init__(self, threshold: float = math.inf):
        self.n, self.mean, self._m2, self.max, self.last = 0, 0.0, 0.0, -math.inf, 0.0
        self.threshold, self.above = threshold, 0

    def add(self, x: float):
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self._m2 += d * (x - self.mean)
        if x > self.max:
            self.max = x
        if x > self.threshold:
            self.above += 1
        self.last = x

    @property
    def std(self) -> float:
        """The population standard deviation (numpy's ``std``)."""
        return math.sqrt(self._m2 / self.n) if self.n else 0.0
