"""Status events from the nodes to the launcher: one JSON object a line.

When ``esdi run`` (:mod:`esdi_ros.launch`) starts a node it sets ``ESDI_STATUS_FILE`` to
a file in the run directory; every node appends its events there with :func:`emit`, one
``write`` of one line each (``O_APPEND``: lines of several processes never interleave).
Without the variable (a node started by hand, ``ros2 run``) nothing is written.

Events (every one has ``event``, ``node`` -- the node's name -- and ``pid``):

``progress``  the plant, once a second: ``k``, ``n``, ``t`` (s), ``steps_per_s``,
              ``real_time_factor``;
``summary``   the plant, at the end: ``summary`` (the plant's summary dict);
``error``     a node that fails: ``message`` (one line, what the node's log says too);
``finished``  a node that has ended by itself: ``code`` (0 done, 1 failed, 2 bad parameters);
``dds``       a process whose nodes are created, once, under its first node's name: ``files``
              (the Fast DDS shared-memory lock files it holds, :func:`esdi_ros.shm.shm_files`),
              which the launcher removes with what they lock if the process is killed;
``teardown``  every node of a process that has stopped -- its messages acknowledged, its
              files closed -- and now destroys its nodes and DDS participant: ``code``
              (the process's exit code to be; the launcher kills a process stuck there).

The human-readable lines stay in the logs; the launcher reads only this file.
"""
from __future__ import annotations

import json
import os

ENV = 'ESDI_STATUS_FILE'
#: set by ``esdi run --only`` on a host without the plant, '<t_N ns>:<start timeout s>:<step
#: timeout s>': a node on /clock ends itself once its clock reads t_N, and fails when no
#: /clock after t_0 arrives within the start timeout + 5 s, or its clock stops for the step
#: timeout + 5 s (the plant's host is not reached, or has stopped)
END_ENV = 'ESDI_END_AT'


def emit(event: str, node: str, **fields) -> bool:
    """Append one event (module docstring); False if there is no status file or the
    write failed (the run goes on: status is for the launcher, not for the loop)."""
    path = os.environ.get(ENV)
    if not path:
        return False
    line = json.dumps({'event': event, 'node': node, 'pid': os.getpid(), **fields}) + '\n'
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line.encode('utf-8'))
        finally:
            os.close(fd)
    except OSError:
        return False
    return True
