"""The ROS 2 message types of the node graph without rclpy: definitions, hashes and CDR.

The node graph publishes four message types (issue 3):

=====================================  ==================================================
``rosgraph_msgs/msg/Clock``            ``/clock``: the simulated time t_k
``geometry_msgs/msg/PointStamped``     ``position`` q_k (m)
``geometry_msgs/msg/Vector3Stamped``   ``velocity`` v_k (m/s), ``force`` f_k (N)
``std_msgs/msg/Float64``               ``signal`` y_k, ``eta`` eta_k, ``signal_hp`` y_k - eta_k
=====================================  ==================================================

This module gives, for any message type installed as a ``.msg`` file:

* :func:`message_definition` -- the complete ``ros2msg`` definition text exactly as
  rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) stores it in an MCAP schema:
  the type's ``.msg`` file, then each dependency not yet included, preceded by a line of
  80 ``=`` and ``MSG: pkg/Type``, dependencies in sorted order, depth first;
* :func:`type_hash` -- the ``RIHS01_...`` type description hash that rosidl generated
  (``share/<pkg>/msg/<Type>.json``), which rosbag2 stores as ``type_description_hash``;

and, for the four types above, CDR encoding (:func:`encode_stamped`,
:func:`encode_float64`, :func:`encode_clock`) and decoding (:func:`decode`,
:func:`stamp_ns`; the numbers alone, for the nodes' per-message path:
:func:`stamped_numbers`, :func:`float64_value`, :func:`clock_ns`) with ``struct``.  The
encoding is XCDR1 little endian with the encapsulation header ``00 01 00 00`` and zero
padding: byte-identical to ``mcap_ros2`` and ``rosbags`` and, apart from the padding
bytes (which rclpy / Fast CDR leave uninitialized), to
``rclpy.serialization.serialize_message`` (test/test_bag.py).  It is
~50x faster than the generic serializers, which matters for a 280 000-message bag.
Other types decode through ``mcap_ros2``'s dynamic decoder (:func:`decoder_for`).

Nothing here imports rclpy.  Interface files are found in ``<prefix>/share/<pkg>/msg``
for the prefixes of ``AMENT_PREFIX_PATH``, of the installed Python package of ``<pkg>``
and of ``sys.prefix`` (a venv with the ROS wheels has them in ``.venv/share``).
"""
from __future__ import annotations

import functools
import importlib.util
import json
import os
import pathlib
import re
import struct
import sys

from .errors import EsdiError

CLOCK = 'rosgraph_msgs/msg/Clock'
POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
FLOAT64 = 'std_msgs/msg/Float64'
#: the types with a fast codec here
FAST_TYPES = (CLOCK, POINT_STAMPED, VECTOR3_STAMPED, FLOAT64)
STAMPED_TYPES = (POINT_STAMPED, VECTOR3_STAMPED)

#: XCDR1, little endian (what Fast DDS publishes on x86/ARM)
ENCAPSULATION = b'\x00\x01\x00\x00'
NS = 1_000_000_000

_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
               'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
# rosbag2_cpp's MSG_FIELD_TYPE_REGEX (std::regex ECMAScript, '^' = start of text only)
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')
DELIMITER = '=' * 80 + '\n'


class MessageTypeError(EsdiError):
    """A message type is unknown, malformed or its interface files are not installed."""


class CdrError(EsdiError):
    """A CDR buffer is too short or malformed for its type."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, 'msg', 'Type')."""
    m = _TYPE_NAME.match(type_name)
    if not m:
        raise MessageTypeError(f'message type {type_name!r}: expected package/msg/Type')
    return m.group(1), m.group(2) or 'msg', m.group(3)


def _prefixes(package: str):
    for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if p:
            yield pathlib.Path(p)
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py
        yield from pathlib.Path(spec.origin).resolve().parents
    yield pathlib.Path(sys.prefix)


@functools.lru_cache(maxsize=None)
def interface_file(type_name: str, extension: str = '.msg') -> pathlib.Path:
    """The installed interface file share/<pkg>/<msg>/<Type><extension> of a type."""
    pkg, ns, name = split_type(type_name)
    tried = []
    for prefix in _prefixes(pkg):
        path = prefix / 'share' / pkg / ns / (name + extension)
        if path.is_file():
            return path
        tried.append(str(prefix))
    raise MessageTypeError(f'message type {type_name}: no share/{pkg}/{ns}/{name}{extension} under '
                           f'{", ".join(dict.fromkeys(tried))} (is the {pkg} package installed?)')


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if '/' in t else f'{package}/{t}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 writes it (module
    docstring); dependency names are spelled as in the .msg files (``std_msgs/Header``)."""
    seen: set[str] = set()

    def append(t: str, depth: int) -> str:
        if depth <= 0:
            raise MessageTypeError(f'message type {type_name}: definitions nest too deep')
        text = interface_file(t).read_text(encoding='utf-8')
        out = text
        for dep in _dependencies(text, split_type(t)[0]):
            if dep not in seen:
                seen.add(dep)
                out += '\n' + DELIMITER + f'MSG: {dep}\n' + append(dep, depth - 1)
        return out

    return append(type_name, 50)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash of ``type_name`` (from rosidl's .json), or ''."""
    pkg, ns, name = split_type(type_name)
    full = f'{pkg}/{ns}/{name}'
    try:
        doc = json.loads(interface_file(full, '.json').read_text(encoding='utf-8'))
    except (MessageTypeError, ValueError):
        return ''
    for entry in doc.get('type_hashes', ()):
        if entry.get('type_name') == full:
            return str(entry.get('hash_string', ''))
    return ''


# --- time stamps ---------------------------------------------------------------------

def split_ns(t_ns: int) -> tuple[int, int]:
    """Nanoseconds -> (sec, nanosec) of builtin_interfaces/Time (nanosec in [0, 1e9))."""
    sec, nsec = divmod(int(t_ns), NS)
    return sec, nsec


def join_ns(sec: int, nanosec: int) -> int:
    return sec * NS + nanosec


# --- encoding ------------------------------------------------------------------------

_CLOCK = struct.Struct('<4siI')
_FLOAT64 = struct.Struct('<4sd')
_HEAD = struct.Struct('<iII')            # stamp.sec, stamp.nanosec, len(frame_id) + 1
_XYZ = struct.Struct('<3d')


def encode_clock(t_ns: int) -> bytes:
    """CDR of rosgraph_msgs/msg/Clock with clock = t_ns (ns)."""
    sec, nsec = divmod(int(t_ns), NS)                   # split_ns, inline (the nodes' per-step path)
    return _CLOCK.pack(ENCAPSULATION, sec, nsec)


def encode_float64(value: float) -> bytes:
    """CDR of std_msgs/msg/Float64."""
    return _FLOAT64.pack(ENCAPSULATION, value)


@functools.lru_cache(maxsize=64)
def _frame(frame_id: str) -> tuple[bytes, int]:
    raw = frame_id.encode('utf-8') + b'\x00'
    end = _HEAD.size + len(raw)              # offset after the string, relative to the payload
    return raw + b'\x00' * (-end % 8), len(raw)


@functools.lru_cache(maxsize=64)
def _stamped_layout(frame_id: str) -> tuple:
    """(struct of the whole message, the padded frame bytes, len(frame_id) + 1)."""
    frame, n = _frame(frame_id)
    return struct.Struct(f'<4siII{len(frame)}s3d'), frame, n


def encode_stamped(t_ns: int, frame_id: str, x: float, y: float, z: float) -> bytes:
    """CDR of geometry_msgs/msg/PointStamped or Vector3Stamped (same layout: a Header
    and three float64) with header.stamp = t_ns (ns): one struct call."""
    layout, frame, n = _stamped_layout(frame_id)
    sec, nsec = divmod(int(t_ns), NS)
    return layout.pack(ENCAPSULATION, sec, nsec, n, frame, x, y, z)


# --- decoding ------------------------------------------------------------------------

def _check(data, size, type_name):
    if len(data) < size:
        raise CdrError(f'{type_name}: CDR buffer of {len(data)} bytes, need at least {size}')
    if bytes(data[:2]) != ENCAPSULATION[:2]:
        raise CdrError(f'{type_name}: encapsulation {bytes(data[:4]).hex()} is not CDR little '
                       'endian (00 01)')


# the leading fields of the fast types, the 4-byte encapsulation header's first 2 bytes included
_LITTLE_ENDIAN = ENCAPSULATION[:2]                      # those 2 bytes of CDR little endian
_CLOCK_HEAD = struct.Struct('<2s2xiI')                  # kind, sec, nanosec
_FLOAT64_HEAD = struct.Struct('<2s2xd')                 # kind, data
_STAMPED_HEAD = struct.Struct('<2s2xiII')               # kind, stamp.sec, stamp.nanosec, len(frame_id) + 1


def _stamped(data, type_name):
    _check(data, 4 + _HEAD.size, type_name)
    sec, nsec, n = _HEAD.unpack_from(data, 4)
    end = _HEAD.size + n
    off = 4 + end + (-end % 8)
    _check(data, off + 24, type_name)
    frame = bytes(data[4 + _HEAD.size:4 + end - 1]).decode('utf-8')
    return join_ns(sec, nsec), frame, _XYZ.unpack_from(data, off)


# The three decoders of the nodes' per-message path (a lockstep step of the separate graph
# decodes five messages and three /clock stamps): a struct call for the leading fields (and
# one for x, y, z), the checks of :func:`_check` on what it gives, and _check's error messages
# for a short or foreign buffer -- about 4x faster than decode() (README, Benchmarks).

def stamped_numbers(data, type_name: str = POINT_STAMPED) -> tuple:
    """(t_ns, x, y, z) of a PointStamped / Vector3Stamped (``values`` of the stamped types;
    the frame is skipped, not decoded)."""
    try:
        kind, sec, nsec, n = _STAMPED_HEAD.unpack_from(data)
        end = 12 + n                                     # payload offset after the frame string
        x, y, z = _XYZ.unpack_from(data, 4 + end + (-end % 8))
    except struct.error:
        pass
    else:
        if kind != _LITTLE_ENDIAN:
            _check(data, 0, type_name)                  # raises CdrError: not little endian
        return sec * NS + nsec, x, y, z
    _stamped(data, type_name)                           # a short buffer: raises CdrError naming its size
    raise CdrError(f'{type_name}: CDR buffer of {len(data)} bytes is too short')


def float64_value(data) -> float:
    """The value of a std_msgs/Float64."""
    if len(data) < _FLOAT64.size:
        _check(data, _FLOAT64.size, FLOAT64)            # raises CdrError
    kind, value = _FLOAT64_HEAD.unpack_from(data)
    if kind != _LITTLE_ENDIAN:
        _check(data, 0, FLOAT64)
    return value


def clock_ns(data) -> int:
    """t_ns of a rosgraph_msgs/Clock."""
    if len(data) < _CLOCK.size:
        _check(data, _CLOCK.size, CLOCK)                # raises CdrError
    kind, sec, nsec = _CLOCK_HEAD.unpack_from(data)
    if kind != _LITTLE_ENDIAN:
        _check(data, 0, CLOCK)
    return sec * NS + nsec


@functools.lru_cache(maxsize=None)
def stamp_kind(type_name: str) -> str | None:
    """Where a message of this type carries its time: 'clock' (rosgraph_msgs/Clock),
    'header' (the first field is a std_msgs/Header, so the stamp is the first 8 bytes of
    the payload) or None."""
    if type_name == CLOCK:
        return 'clock'
    if type_name in STAMPED_TYPES:
        return 'header'
    try:
        text = interface_file(type_name).read_text(encoding='utf-8')
    except MessageTypeError:
        return None
    for line in text.splitlines():
        line = line.split('#', 1)[0].split()
        if line:
            return 'header' if line[0] in ('std_msgs/Header', 'Header') and \
                (line[0] != 'Header' or split_type(type_name)[0] == 'std_msgs') else None
    return None


def stamp_ns(type_name: str, data) -> int | None:
    """The time a message carries (header.stamp, or Clock.clock) in ns; None for a type
    without one (:func:`stamp_kind`).  Reads only the first 12 bytes."""
    if stamp_kind(type_name) is None:
        return None
    _check(data, 12, type_name)
    return leading_time_ns(data)


def leading_time_ns(data) -> int:
    """The builtin_interfaces/Time that starts a CDR payload (Clock.clock, Header.stamp), ns."""
    if len(data) < 12:
        raise CdrError(f'a CDR buffer of {len(data)} bytes holds no time stamp (need 12)')
    sec, nsec = struct.unpack_from('<iI', data, 4)
    return join_ns(sec, nsec)


def decode(type_name: str, data, msgdef: str | None = None) -> dict:
    """A message as a nested dict (field names as in the .msg files), e.g. PointStamped ->
    {'header': {'stamp': {'sec', 'nanosec'}, 'frame_id'}, 'point': {'x', 'y', 'z'}}."""
    if type_name == FLOAT64:
        _check(data, _FLOAT64.size, type_name)
        return {'data': _FLOAT64.unpack_from(data)[1]}
    if type_name == CLOCK:
        _check(data, _CLOCK.size, type_name)
        _, sec, nsec = _CLOCK.unpack_from(data)
        return {'clock': {'sec': sec, 'nanosec': nsec}}
    if type_name in STAMPED_TYPES:
        t, frame, xyz = _stamped(data, type_name)
        sec, nsec = split_ns(t)
        key = 'point' if type_name == POINT_STAMPED else 'vector'
        return {'header': {'stamp': {'sec': sec, 'nanosec': nsec}, 'frame_id': frame},
                key: dict(zip('xyz', xyz))}
    return _to_dict(decoder_for(type_name, msgdef)(bytes(data)))


def values(type_name: str, data) -> tuple:
    """The numbers of a message of a FAST_TYPES type: (t_ns, x, y, z) for the stamped
    types, (t_ns,) for Clock, (value,) for Float64."""
    if type_name == FLOAT64:
        return (float64_value(data),)
    if type_name == CLOCK:
        return (clock_ns(data),)
    if type_name in STAMPED_TYPES:
        return stamped_numbers(data, type_name)
    raise MessageTypeError(f'{type_name}: no fast decoder (types with one: {", ".join(FAST_TYPES)})')


@functools.lru_cache(maxsize=None)
def _dynamic(type_name: str, msgdef: str):
    from mcap_ros2._dynamic import generate_dynamic
    return generate_dynamic(type_name, msgdef)[type_name]


def decoder_for(type_name: str, msgdef: str | None = None):
    """A function CDR bytes -> message object for any type (mcap_ros2's dynamic decoder
    built from ``msgdef``, by default the installed definition)."""
    return _dynamic(type_name, msgdef if msgdef is not None else message_definition(type_name))


def _to_dict(obj):
    slots = getattr(obj, '__slots__', None)
    if slots is None:
        if isinstance(obj, list):
            return [_to_dict(x) for x in obj]
        return obj
    return {name: _to_dict(getattr(obj, name)) for name in slots}


def decode_arrays(type_name: str, datas):
    """Decode many messages of one FAST_TYPES type at once: (stamps, values) with stamps
    (N,) int64 ns (None for Float64) and values (N, 3) for the stamped types, (N,) for
    Float64 (the data) and Clock (the clock in s).  Messages of equal length (the graph's:
    one frame_id) are decoded with numpy in one go, others one by one."""
    import numpy as np
    n = len(datas)
    lengths = {len(d) for d in datas}
    if n and len(lengths) == 1:
        width = lengths.pop()
        buf = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(n, width)
        if width >= 4 and np.all(buf[:, 0] == 0) and np.all(buf[:, 1] == 1):
            def col(start, stop, dtype):
                return np.ascontiguousarray(buf[:, start:stop]).view(dtype)
            if type_name == FLOAT64 and width >= _FLOAT64.size:
                return None, col(4, 12, '<f8').ravel()
            if type_name == CLOCK and width >= _CLOCK.size:
                t = col(4, 8, '<i4').ravel().astype(np.int64) * NS + col(8, 12, '<u4').ravel()
                return t, t / 1e9
            if type_name in STAMPED_TYPES and width >= 16:
                strlen = col(12, 16, '<u4').ravel()
                if np.all(strlen == strlen[0]):
                    end = _HEAD.size + int(strlen[0])
                    off = 4 + end + (-end % 8)
                    if width >= off + 24:
                        t = col(4, 8, '<i4').ravel().astype(np.int64) * NS + col(8, 12, '<u4').ravel()
                        return t, col(off, off + 24, '<f8').reshape(n, 3)
    vals = [values(type_name, d) for d in datas]
    if type_name == FLOAT64:
        return None, np.array([v[0] for v in vals], dtype=float)
    t = np.array([v[0] for v in vals], dtype=np.int64)
    if type_name == CLOCK:
        return t, t / 1e9
    return t, np.array([v[1:] for v in vals], dtype=float).reshape(-1, 3)
