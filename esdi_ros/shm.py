"""Fast DDS's shared-memory files (``/dev/shm/fastrtps_*``): which a process holds, which
belong to a segment or port no live process uses, and their removal.  Used by the
launcher (:mod:`esdi_ros.launch`, once a run's processes have ended), by the nodes (which
report their own files when they are up: :func:`esdi_ros.nodes.runtime.run_nodes`) and by
the tests' leak check.

Fast DDS's shared-memory transport keeps, per participant, a segment
/dev/shm/fastrtps_<id> and, per listening port, /dev/shm/fastrtps_port<N>, each with a
lock file <name>_el that the owner holds open, and per port a named mutex
/dev/shm/sem.fastrtps_port<N>_mutex.  SIGINT/SIGTERM clean them up; SIGKILL leaves them
(0.5 MB a participant).  Ports are of two kinds: those of the run's domain
(7400 + 250 d + ...) and 7000 + participant index, which participants of *every* domain on
the machine open and which Fast DDS removes when its count of users drops to zero.  A
user that was killed is never subtracted, and two processes of different runs that close
the same port at the same moment can both miss the last decrement (seen once in a few
hundred runs of the test suite): the file then stays, though no one uses it.  So the
launcher, when all its processes have ended, removes every file its processes owned
(they held the _el open) that still exists and that no live process maps or has open --
what ``fastdds shm clean`` does, restricted to the run's own files.  Like that tool, it
races with a participant that opens the same shared port between the look at /proc and
the unlink (microseconds); that participant then listens on a port file no one else finds
until Fast DDS's own health check recreates it.  Processes of other users, whose maps
cannot be read, count as not using the files.
"""
import os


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


def owned_shm(locks: set) -> set:
    """The files behind the ``_el`` locks a process held: its segment, its ports and the
    ports' mutexes (module docstring)."""
    out = set()
    for lock in locks:
        base = lock[:-3]
        name = os.path.basename(base)[len('fastrtps_'):]
        if name.startswith('port'):
            out.add(os.path.join(os.path.dirname(base), f'sem.fastrtps_{name}_mutex'))
        out |= {base, lock}
    return out


def _shm_group(f: str) -> str:
    """The segment or port a file belongs to: ``fastrtps_X`` for ``fastrtps_X``,
    ``fastrtps_X_el`` and ``sem.fastrtps_X_mutex``."""
    name = os.path.basename(f)
    if name.startswith('sem.'):
        name = name[len('sem.'):].removesuffix('_mutex')
    return name.removesuffix('_el')


def stale_shm(files: set) -> list:
    """Those of ``files`` that exist and belong to a segment or port none of whose files
    (data, lock, mutex) a live process uses, sorted."""
    cand = {f for f in files if f.startswith(('/dev/shm/fastrtps_', '/dev/shm/sem.fastrtps_')) and os.path.exists(f)}
    busy = {_shm_group(f) for f in _users(cand)}
    return sorted(f for f in cand if _shm_group(f) not in busy)


def remove_stale_shm(files: set) -> list:
    """Remove :func:`stale_shm` of ``files``; returns those removed."""
    removed = []
    for f in stale_shm(files):
        try:
            os.unlink(f)
            removed.append(f)
        except OSError:
            pass
    return removed


#: the ports 7000 + participant index, which participants of every domain open
SHARED_PORTS = range(7000, 7400)


def port_files(ports) -> set:
    """The files in /dev/shm of the ports ``ports`` (a range): each port's data, lock and
    mutex."""
    out = set()
    for name in os.listdir('/dev/shm'):
        group = _shm_group(name)
        number = group.removeprefix('fastrtps_port')
        if group.startswith('fastrtps_port') and number.isdigit() and int(number) in ports:
            out.add(os.path.join('/dev/shm', name))
    return out


def domain_ports(domain: int) -> range:
    """The ports of ROS domain ``domain`` (Fast DDS: 7400 + 250 d ... + 249)."""
    return range(7400 + 250 * domain, 7650 + 250 * domain)
