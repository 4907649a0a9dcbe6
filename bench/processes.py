"""What the benches share for their child processes: they die with the bench, and they are
stopped (SIGINT, then SIGKILL) in a ``finally``."""
from __future__ import annotations

import signal
import subprocess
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
            p.kill()
            p.wait()
