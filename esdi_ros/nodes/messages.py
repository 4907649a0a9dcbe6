"""What the esdi_ros nodes send: QoS profiles, time stamps, the CDR bytes of the data
messages and message classes by type name.

QoS
    Every data topic and /clock is reliable, volatile, keep last :data:`DATA_DEPTH`
    (:func:`data_qos`); the classical graph's data publishers keep :data:`RECORD_DEPTH`
    (:func:`record_qos`) for a lagging recorder; the readiness reports are reliable,
    transient local, depth 1 (:func:`ready_qos`).

Time stamps
    Sample k has the stamp t_k = k h in ns (:func:`esdi_ros.core.recording.step_stamp_ns`);
    the controllers recover k = round(t / h) (:func:`sample_index`) and evaluate their
    laws at the float k * h, exactly the time the offline simulator uses.

Data messages
    The nodes publish and subscribe raw: the CDR bytes that :mod:`esdi_ros.core.cdr`
    encodes and decodes (:func:`stamped`, :func:`float64`, :func:`clock`,
    :func:`read_stamped`, :func:`read_float64`) -- the bytes rclpy would send, and those
    of the offline bags.
"""
from __future__ import annotations

import importlib

from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core import cdr
from ..core.recording import FRAME_ID, step_stamp_ns
from ..core.errors import ParameterError

__all__ = ['FRAME_ID', 'DATA_DEPTH', 'RECORD_DEPTH', 'data_qos', 'record_qos', 'ready_qos', 'step_stamp_ns', 'read_clock',
           'stamp_msg', 'stamp_ns', 'sample_index', 'stamped', 'float64', 'clock', 'read_stamped', 'read_float64',
           'message_class']

#: keep-last depth of every data topic; lockstep has one sample per topic in flight,
#: realtime tolerates a lag of this many samples before the queues drop any
DATA_DEPTH = 10000
#: keep-last depth of the classical graph's publishers: the recorder's default queue depth.
#: In lockstep the loop has one sample in flight, but a recorder may lag further behind,
#: and a reliable keep-last writer drops what a reader has not acknowledged once its
#: history is full (measured: 1 to 3 % of theta_hat lost in mid-run with depth 100 at
#: 400-800 steps/s and a recorder of 8 topics; none in mid-run with 1000 on a quiet machine,
#: but 23 of 15 000 states lost with 1000 in a full test run on 2 busy cores, 2026-12-16: the
#: recorder lagged more than 1000 samples; 10000, as every data topic, tolerates 13 s of lag
#: at 760 steps/s).
RECORD_DEPTH = 10000


# --- QoS -------------------------------------------------------------------------------

def data_qos():
    """Reliable, volatile, keep last :data:`DATA_DEPTH`: every data topic and /clock."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DATA_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def record_qos():
    """:func:`data_qos` with the history depth :data:`RECORD_DEPTH`: the data publishers of
    the classical graph (the siso_plant's state and signal, the es_controller's three)."""
    qos = data_qos()
    qos.depth = RECORD_DEPTH
    return qos


def ready_qos():
    """Reliable, transient local, keep last 1: a late subscriber gets each node's last report."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


# --- stamps ----------------------------------------------------------------------------

def stamp_msg(t_ns: int):
    """builtin_interfaces/Time of t_ns (ns)."""
    sec, nsec = cdr.split_ns(t_ns)
    return Time(sec=sec, nanosec=nsec)


def stamp_ns(stamp) -> int:
    """ns of a builtin_interfaces/Time."""
    return cdr.join_ns(stamp.sec, stamp.nanosec)


def sample_index(t_ns: int, h: float) -> int:
    """The sample k whose stamp is t_ns = round(k h 1e9) ns."""
    return int(round(t_ns / (h * 1e9)))


# --- CDR bytes of the data messages ----------------------------------------------------

def stamped(t_ns: int, x: float, y: float, z: float = 0.0) -> bytes:
    """The serialized PointStamped / Vector3Stamped (frame ``world``) of (t_ns, x, y, z):
    the nodes publish CDR bytes made by :mod:`esdi_ros.core.cdr` (the bytes rclpy would
    send, and those of the offline bags) -- about 3x cheaper per message than rclpy's
    message objects, which matters in the lockstep chain (bench/graph.py)."""
    return cdr.encode_stamped(t_ns, FRAME_ID, x, y, z)


def float64(value: float) -> bytes:
    """The serialized std_msgs/Float64."""
    return cdr.encode_float64(value)


def clock(t_ns: int) -> bytes:
    """The serialized rosgraph_msgs/Clock."""
    return cdr.encode_clock(t_ns)


#: t_ns of a serialized rosgraph_msgs/Clock
read_clock = cdr.clock_ns
#: (t_ns, x, y, z) of a serialized PointStamped / Vector3Stamped
read_stamped = cdr.stamped_numbers
#: the value of a serialized std_msgs/Float64
read_float64 = cdr.float64_value


# --- message classes -------------------------------------------------------------------

def message_class(type_name: str):
    """The Python message class of 'pkg/msg/Type' (the recorder's subscriptions and the
    replay's publishers of any recorded type)."""
    pkg, ns, name = cdr.split_type(type_name)
    try:
        return getattr(importlib.import_module(f'{pkg}.{ns}'), name)
    except (ImportError, AttributeError):
        raise ParameterError(f'message type {type_name}: the Python package {pkg} is not installed') from None
