"""A ROS 2 graph split across two "hosts" (network namespaces joined by a veth, test/netns.py):
what makes rclpy nodes (Fast DDS) in one host find and talk to those in the other.

Findings (ROS 2 Jazzy, rmw_fastrtps_cpp 8.4, Fast DDS 2.14), each one a test below:

* ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (both sides): found by multicast SPDP over the
  veth (test_multihost.py runs the graph so).  Fast DDS sends multicast out of each
  interface itself, so it does not even need the namespace's ``224.0.0.0/4`` route (netns.py
  adds it anyway).  Latency over the veth measured 0.6-0.8 ms one way, as on one host: the
  Python work dominates.
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (both sides): no multicast at all, and the
  two hosts never meet (not one packet on the veth) -- until ``ROS_STATIC_PEERS`` names the
  other side's address (one side naming the other is enough; the test sets it on both).
  ``OFF`` ignores ``ROS_STATIC_PEERS`` (rcl does not read them): nothing then, either.
* Shared memory: the two hosts share /dev/shm, and each participant creates its SHM
  transport, but Fast DDS 2.x takes two participants for "the same host" only if their host
  ids match, and the host id is a hash of the IPv4 addresses that the process sees: the two
  namespaces differ, so every sample crosses the veth (one packet per sample).  Two
  processes inside one namespace do use SHM (the control, on ``lo``).
  ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (or a ``FASTRTPS_DEFAULT_PROFILES_FILE`` with
  ``useBuiltinTransports=false`` and a UDPv4 transport) turns SHM off under SUBNET, but
  under LOCALHOST rmw_fastrtps installs its own transports (SHM + UDPv4) and both are
  ignored.

Every child process inherits the session's ``ROS_DOMAIN_ID`` (test/conftest.py) and is
stopped with SIGINT; a test fails if one does not end or leaves Fast DDS shared memory.
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import threading

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import netns  # noqa: E402

from esdi_ros import launch, shm  # noqa: E402

pytestmark = pytest.mark.ros

ROOT = pathlib.Path(__file__).resolve().parents[1]
PYTHON = str(ROOT / '.venv' / 'bin' / 'python') if (ROOT / '.venv' / 'bin' / 'python').exists() else sys.executable
#: DDS settings a child must not inherit from whoever ran pytest (each test sets its own)
DDS_VARS = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS', 'ROS_LOCALHOST_ONLY',
            'FASTDDS_BUILTIN_TRANSPORTS', 'FASTRTPS_DEFAULT_PROFILES_FILE', 'RMW_FASTRTPS_USE_QOS_FROM_XML',
            'ROS_DISCOVERY_SERVER')
WINDOW = 200          # samples counted between the 5th and the 205th
RATE = 200.0          # Hz
#: in a window of WINDOW samples: at least this many packets (on the veth) or UDP
#: datagrams when the samples come by UDP, at most SHM when they come by shared memory
#: (one packet a sample by UDP; seen: 190..211 by UDP, 0..16 by SHM)
UDP, SHM = WINDOW // 2, WINDOW // 4

PUB = '''
import sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

rclpy.init()
node = rclpy.create_node('netns_pub')
pub = node.create_publisher(Float64, '/netns_test', QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
node.create_timer(1.0 / float(sys.argv[1]), lambda: pub.publish(Float64(data=time.monotonic())))
print('ready', flush=True)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
'''

# receives SKIP + WINDOW samples (or gives up after TIMEOUT s), prints one JSON line: how many,
# the one-way latency (the data is the publisher's CLOCK_MONOTONIC, which the namespaces
# share) and the packets each interface of its namespace received during the window (the
# window is marked by samples taken from the queue: up to a few samples already received
# when it opens are missed, hence the thresholds below)
SUB = '''
import json, statistics, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

def rx_packets():
    # this process's network namespace: packets received by each interface, and UDP
    # datagrams delivered to a socket ('udp'; those for no socket, such as the unicast
    # announcements to the ports of participants that do not exist, are not counted)
    out = {}
    with open('/proc/net/dev') as fh:
        for line in fh:
            name, _, rest = line.partition(':')
            if rest:
                out[name.strip()] = int(rest.split()[1])
    with open('/proc/net/snmp') as fh:
        head, values = [line.split() for line in fh if line.startswith('Udp:')][:2]
    out['udp'] = int(values[head.index('InDatagrams')])
    return out

window, timeout, skip = int(sys.argv[1]), float(sys.argv[2]), 5
rclpy.init()
node = rclpy.create_node('netns_sub')
lat, marks = [], {}
def on_msg(m):
    lat.append(time.monotonic() - m.data)
    if len(lat) == skip:
        marks['start'] = rx_packets()
    elif len(lat) == skip + window:
        marks['end'] = rx_packets()
node.create_subscription(Float64, '/netns_test', on_msg, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
t0 = time.monotonic()
try:
    while 'end' not in marks and time.monotonic() - t0 < timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
out = {'received': len(lat)}
if 'end' in marks:
    w = sorted(lat[skip:skip + window])
    out.update(latency_ms_median=1e3 * statistics.median(w), latency_ms_p90=1e3 * w[9 * len(w) // 10],
               rx_packets={k: v - marks['start'].get(k, 0) for k, v in marks['end'].items()})
print(json.dumps(out), flush=True)
sys.exit(0 if 'end' in marks else 1)
'''

# pong echoes /ping to /pong; ping sends one at a time, N + 10 (the first 10 not counted)
def dds_env(**dds) -> dict:
    """The environment of a child: this session's (ROS_DOMAIN_ID, ESDI_TEST_SESSION, ...)
    with no DDS setting but ``dds``."""
    env = {k: v for k, v in os.environ.items() if k not in DDS_VARS}
    env['ROS_DOMAIN_ID'] = os.environ['ROS_DOMAIN_ID']
    env.update(dds)
    return env


class Child:
    """A process started in a namespace; notes the Fast DDS shared-memory locks it holds
    (every 0.05 s) so that :meth:`stop` can check it left none of its files behind."""

    def __init__(self, argv, env, log: pathlib.Path):
        self.log = log
        self.out = open(log, 'w')
        self.p = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=self.out, text=True)
        self.locks, self.stdout = set(), ''
        self._halt = threading.Event()
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        self._sampler.start()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _sample(self):
        while not self._halt.is_set() and self.p.poll() is None:
            self.locks |= shm.shm_files(self.p.pid)
            self._halt.wait(0.05)

    def _read(self):
        for line in self.p.stdout:
            self.stdout += line

    def wait(self, timeout) -> int:
        """Wait for it to end by itself (SIGINT if it does not)."""
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            return self.stop()

    def result(self) -> dict:
        self._reader.join(5)
        lines = [line for line in self.stdout.splitlines() if line.startswith('{')]
        assert lines, f'no result from {self.p.args}:\n{self.stdout}\n{self.log.read_text()[-2000:]}'
        return json.loads(lines[-1])

    def stop(self, timeout=10.0) -> int:
        """SIGINT, wait; SIGKILL (and clean up) and fail if it does not end; fail if it left
        Fast DDS shared memory."""
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
        try:
            rc = self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            launch.kill_and_clean(self.p)
            pytest.fail(f'{self.p.args} did not end on SIGINT within {timeout} s')
        self._halt.set()
        self._sampler.join()
        self._reader.join(5)
        self.out.close()
        return rc


def assert_no_shm_left(*children):
    """Once they all ended: none of the Fast DDS files that ``children`` owned is still
    there, but for ports that another live process (another session's) uses too."""
    leaked = shm.stale_shm(shm.owned_shm(set().union(*(c.locks for c in children))))
    assert not leaked, f'Fast DDS shared memory left behind: {leaked}'


@pytest.fixture
def hosts():
    reason = netns.unavailable()
    if reason:
        pytest.skip(reason)
    with netns.two_hosts() as h:
        yield h
    assert not {h.a, h.b} & set(netns.list_namespaces()), 'namespaces left behind'


@pytest.fixture
def scripts(tmp_path):
    out = {}
    for name, text in (('pub', PUB), ('sub', SUB)):
        out[name] = tmp_path / f'{name}.py'
        out[name].write_text(text)
    return out


def stream(h, scripts, tmp_path, pub_ns, sub_ns, pub_env, sub_env, timeout=12.0) -> dict:
    """A publisher in ``pub_ns``, a subscriber in ``sub_ns``: the subscriber's result."""
    tag = f'{len(list(tmp_path.glob("*.log")))}'
    pub = Child(h.cmd(pub_ns, [PYTHON, str(scripts['pub']), str(RATE)]), pub_env, tmp_path / f'pub{tag}.log')
    try:
        sub = Child(h.cmd(sub_ns, [PYTHON, str(scripts['sub']), str(WINDOW), str(timeout)]), sub_env,
                    tmp_path / f'sub{tag}.log')
        try:
            sub.wait(timeout + 15)
        finally:
            sub.stop()
        res = sub.result()
        res['pub_shm_locks'] = len(pub.locks)
        print(f'{pub_ns} -> {sub_ns}: {res}')
    finally:
        pub.stop()
    assert_no_shm_left(pub, sub)
    return res


def test_static_peers_are_what_connects_localhost_discovery(hosts, scripts, tmp_path):
    """LOCALHOST on both sides: nothing (not a packet on the veth) without ROS_STATIC_PEERS;
    with each side naming the other's address the samples flow over the veth."""
    local = dds_env(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    before = {ns: hosts.counters(ns) for ns in (hosts.a, hosts.b)}
    res = stream(hosts, scripts, tmp_path, hosts.a, hosts.b, local, local, timeout=3.0)
    assert res['received'] == 0, res
    for ns in (hosts.a, hosts.b):
        assert hosts.counters(ns) == before[ns], f'LOCALHOST sent something on the veth of {ns}'

    res = stream(hosts, scripts, tmp_path, hosts.a, hosts.b,
                 dds_env(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_STATIC_PEERS=hosts.addr_b),
                 dds_env(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_STATIC_PEERS=hosts.addr_a))
    assert res['received'] >= WINDOW, res
    assert res['rx_packets'][netns.VETH] >= UDP, res


def test_shared_memory_is_not_used_between_the_hosts(hosts, scripts, tmp_path):
    """Both participants have their SHM transport (they hold /dev/shm locks) and share
    /dev/shm, yet between the hosts every sample is a packet on the veth; the control, two
    processes in one host, gets its samples through SHM (next to no UDP datagrams)."""
    env = dds_env(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    across = stream(hosts, scripts, tmp_path, hosts.a, hosts.b, env, env)
    assert across['received'] >= WINDOW and across['pub_shm_locks'] >= 1, across
    assert across['rx_packets'][netns.VETH] >= UDP and across['rx_packets']['udp'] >= UDP, across

    one_host = stream(hosts, scripts, tmp_path, hosts.a, hosts.a, env, env)
    assert one_host['received'] >= WINDOW, one_host
    assert one_host['rx_packets']['udp'] <= SHM, one_host


def test_builtin_transports_udpv4_turns_shared_memory_off(hosts, scripts, tmp_path):
    """On one host FASTDDS_BUILTIN_TRANSPORTS=UDPv4 sends every sample over lo under SUBNET;
    under LOCALHOST rmw_fastrtps sets its own transports (SHM + UDPv4) and the variable has
    no effect (samples through SHM again)."""
    udp = stream(hosts, scripts, tmp_path, hosts.a, hosts.a,
                 *[dds_env(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', FASTDDS_BUILTIN_TRANSPORTS='UDPv4')] * 2)
    assert udp['received'] >= WINDOW and udp['rx_packets']['udp'] >= UDP and udp['rx_packets']['lo'] >= UDP, udp
    assert udp['pub_shm_locks'] == 0, udp                          # no SHM transport at all

    local = stream(hosts, scripts, tmp_path, hosts.a, hosts.a,
                   *[dds_env(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', FASTDDS_BUILTIN_TRANSPORTS='UDPv4')] * 2)
    assert local['received'] >= WINDOW and local['rx_packets']['udp'] <= SHM, local
    assert local['pub_shm_locks'] >= 1, local
