"""Two "hosts" on this machine for tests of a ROS 2 graph split across a network (not a
test file): two Linux network namespaces joined by a veth pair.

    with netns.two_hosts() as hosts:
        subprocess.run(hosts.cmd(hosts.a, ['ip', 'addr']))

Each host has ``lo`` (up) and one end of the veth, named ``veth0`` in both, with an
address of a /30 in 198.18.0.0/15 (the range set aside for benchmarking networks, RFC
2544) derived from the process id, so that parallel sessions do not clash.  The veth has
the MULTICAST flag (checked), and each namespace a route ``224.0.0.0/4 dev veth0``: a
namespace has no default route, so a multicast send that does not name its interface would
fail with ENETUNREACH.  Fast DDS 2.14 does not need it: its SUBNET discovery (SPDP to
239.255.0.1) was seen to work without the route too.  The veth is made inside the
namespaces (``ip -n A link add ... peer ... netns B``), so no interface, address or route
of the machine itself is created or touched.  IPv6 is off in both namespaces, so the veth
carries only the IPv4 that the tests send.

The namespaces are ``esdi-<pid>-a`` and ``esdi-<pid>-b``; on exit (also when the body
raises) both are deleted, which deletes the veth.  Namespaces ``esdi-<pid>-*`` whose pid
is no longer running (a session that was killed) are deleted on entry.

``unavailable()`` says why namespaces cannot be made here (for ``pytest.skip``), or None.

Processes run with ``hosts.cmd(ns, argv)`` (``ip netns exec NS argv...``: the command is
exec'd, same pid, environment inherited) share this machine's file systems, /dev/shm
included, and its clocks; only the network stack is the namespace's own.
"""
import contextlib
import functools
import os
import re
import shutil
import subprocess

PREFIX = 'esdi'
VETH = 'veth0'
_NAME = re.compile(rf'^{PREFIX}-(\d+)-(\S+)$')
_active = set()                   # pids whose pair is up in this process (no nesting)


def _ip(*args, check=True, timeout=10):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check, timeout=timeout)


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def names(pid: int | None = None) -> tuple:
    pid = os.getpid() if pid is None else pid
    return f'{PREFIX}-{pid}-a', f'{PREFIX}-{pid}-b'


def addresses(pid: int | None = None) -> tuple:
    """The two host addresses of this pid's /30 in 198.18.0.0/15: 198.18.X.Y+1 and +2
    (X = pid // 64 % 256, Y = pid % 64 * 4)."""
    pid = os.getpid() if pid is None else pid
    x, y = pid // 64 % 256, pid % 64 * 4
    return f'198.18.{x}.{y + 1}', f'198.18.{x}.{y + 2}'


def list_namespaces() -> list:
    r = _ip('netns', 'list', check=False)
    return [line.split()[0] for line in r.stdout.splitlines() if line.strip()]


def delete(ns: str) -> bool:
    """Delete namespace ``ns`` if it exists (idempotent); True if it is gone."""
    if ns not in list_namespaces():
        return True
    r = _ip('netns', 'del', ns, check=False)
    return r.returncode == 0 or ns not in list_namespaces()


def remove_stale() -> list:
    """Delete the namespaces ``esdi-<pid>-*`` whose pid is not running; their names."""
    removed = []
    for ns in list_namespaces():
        m = _NAME.match(ns)
        if m and not _pid_running(int(m.group(1))) and delete(ns):
            removed.append(ns)
    return removed


@functools.lru_cache(maxsize=1)
def unavailable() -> str | None:
    """Why network namespaces cannot be used here, or None."""
    if os.geteuid() != 0:
        return 'network namespaces need root (ip netns add)'
    if shutil.which('ip') is None:
        return "'ip' (iproute2) is not installed"
    probe = f'{PREFIX}-{os.getpid()}-probe'
    try:
        r = _ip('netns', 'add', probe, check=False)
        if r.returncode != 0:
            return f'ip netns add not permitted: {r.stderr.strip()}'
        r = _ip('-n', probe, 'link', 'add', 'p0', 'type', 'veth', 'peer', 'name', 'p1', check=False)
        if r.returncode != 0:
            return f'no veth in a network namespace: {r.stderr.strip()}'
    except (OSError, subprocess.SubprocessError) as e:
        return f'ip netns failed: {e}'
    finally:
        delete(probe)
    return None


class Hosts:
    """The pair: ``a``, ``b`` (namespace names), ``addr_a``, ``addr_b``, ``veth``."""

    def __init__(self, pid: int):
        self.a, self.b = names(pid)
        self.addr_a, self.addr_b = addresses(pid)
        self.veth = VETH

    def cmd(self, ns: str, argv) -> list:
        """``argv`` run in namespace ``ns``."""
        if ns not in (self.a, self.b):
            raise ValueError(f'not one of this pair: {ns}')
        return ['ip', 'netns', 'exec', ns, *argv]

    def addr(self, ns: str) -> str:
        return {self.a: self.addr_a, self.b: self.addr_b}[ns]

    def peer(self, ns: str) -> str:
        """The other namespace's address."""
        return {self.a: self.addr_b, self.b: self.addr_a}[ns]

    def counters(self, ns: str) -> dict:
        """The veth's counters in ``ns`` ({'rx_packets': .., 'tx_packets': .., 'rx_bytes':
        .., 'tx_bytes': ..}), from /sys/class/net of the namespace's own /sys."""
        out = {}
        for key in ('rx_packets', 'tx_packets', 'rx_bytes', 'tx_bytes'):
            r = subprocess.run(self.cmd(ns, ['cat', f'/sys/class/net/{self.veth}/statistics/{key}']),
                               capture_output=True, text=True, check=True, timeout=10)
            out[key] = int(r.stdout)
        return out

    def cleanup(self):
        """Delete both namespaces (and so the veth); idempotent."""
        for ns in (self.a, self.b):
            delete(ns)

    def __repr__(self):
        return f'Hosts({self.a}={self.addr_a}, {self.b}={self.addr_b})'


def _setup(h: Hosts):
    for ns in (h.a, h.b):
        _ip('netns', 'add', ns)
        # no IPv6 (router solicitations, MLD reports): the veth counts only what the test sends
        subprocess.run(h.cmd(ns, ['sysctl', '-qw', 'net.ipv6.conf.all.disable_ipv6=1',
                                  'net.ipv6.conf.default.disable_ipv6=1']),
                       capture_output=True, check=False, timeout=10)
    _ip('-n', h.a, 'link', 'add', VETH, 'type', 'veth', 'peer', 'name', VETH, 'netns', h.b)
    for ns in (h.a, h.b):
        _ip('-n', ns, 'link', 'set', 'lo', 'up')
        _ip('-n', ns, 'addr', 'add', f'{h.addr(ns)}/30', 'dev', VETH)
        _ip('-n', ns, 'link', 'set', VETH, 'multicast', 'on', 'up')
        _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', VETH)
    for ns in (h.a, h.b):
        flags = _ip('-n', ns, 'link', 'show', VETH).stdout
        if 'MULTICAST' not in flags.split('>')[0]:
            raise RuntimeError(f'{VETH} in {ns} has no MULTICAST flag: {flags}')


@contextlib.contextmanager
def two_hosts():
    """Two namespaces joined by a veth (module comment); yields a :class:`Hosts`."""
    reason = unavailable()
    if reason:
        raise RuntimeError(reason)
    pid = os.getpid()
    if pid in _active:
        raise RuntimeError('two_hosts() is already in use in this process (no nesting)')
    remove_stale()
    h = Hosts(pid)
    h.cleanup()                   # left over from an earlier use in this process
    _active.add(pid)
    try:
        _setup(h)
        yield h
    finally:
        h.cleanup()
        _active.discard(pid)
