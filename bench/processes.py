"""What the benches share for their child processes: they die with the bench, they are
stopped (SIGINT, then SIGKILL and the removal of the Fast DDS shared memory a killed
process leaves) in a ``finally``, and the ROS ones start rclpy with a
quiet stop flag and the nodes' executor."""
from __future__ import annotations

import os
import signal
import subprocess
import threading
import time


def die_with_parent():
    """In the child before exec: SIGTERM when the bench dies (PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def stop_all(procs, grace: float = 10.0):
    """SIGINT to every running process of ``procs``, SIGKILL after ``grace`` s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.wait(timeout=max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:
            from esdi_ros.launch import kill_and_clean
            kill_and_clean(p)                     # SIGKILL, and the Fast DDS files it leaves


def make_executor():
    """EventsExecutor (SingleThreadedExecutor with ESDI_EXECUTOR=single), as the nodes.
    Spun with spin_until_future_complete (timeout) or spin_once: EventsExecutor.spin() does
    not run timers in this rclpy."""
    if os.environ.get('ESDI_EXECUTOR', 'events') == 'single':
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def init_ros() -> threading.Event:
    """rclpy.init without rclpy's signal handlers: SIGINT / SIGTERM set the returned flag,
    the process leaves its spin loop and exits cleanly (exit code 0)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return stop
