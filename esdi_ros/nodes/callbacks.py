"""What the esdi_ros nodes' callbacks and timers share: :func:`guarded` (a callback that
the shutdown interrupts ends quietly) and :func:`steady_clock` (timers that run before
the first /clock)."""
from __future__ import annotations

import functools

import rclpy
from rclpy.clock import Clock, ClockType

__all__ = ['guarded', 'steady_clock']


def guarded(callback):
    """Decorate a callback: an exception raised because the context was shut down meanwhile
    (SIGINT / SIGTERM arrived during the callback, e.g. "publisher's context is invalid")
    ends it quietly; any other exception propagates (a bug keeps its trace)."""
    @functools.wraps(callback)
    def run(*args, **kw):
        try:
            return callback(*args, **kw)
        except Exception:
            if rclpy.ok():
                raise
            return None
    return run


def steady_clock():
    """A steady clock for timers: sim-time nodes have no /clock before step 0."""
    return Clock(clock_type=ClockType.STEADY_TIME)
