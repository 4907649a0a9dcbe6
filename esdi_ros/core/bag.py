"""rosbag2 bags (MCAP storage) without rclpy: writer, reader and repair.

This module is storage only: topics, types, QoS, serialized messages, attachments,
metadata.  It knows no node graph and no scenario (it imports neither
:mod:`esdi_ros.core.graphs` nor :mod:`esdi_ros.core.scenario`; ``test/test_layers_core.py``);
what this project records -- the graphs' topics, the stored scenario, the decoded runs --
is :mod:`esdi_ros.core.recording`, on top of it.

A bag is a directory, as ``ros2 bag record -s mcap`` on ROS 2 Jazzy writes it::

    PATH/metadata.yaml        rosbag2_bagfile_information, version 9
    PATH/<name>_0.mcap        the messages (<name> = the directory's name)
    PATH/<name>_1.mcap, ...   a split bag's further files (below)
    PATH/<attachment>         esdi_ros: a copy of each attachment (see below)

Splitting (``ros2 bag record --max-bag-size / --max-bag-duration``; ``BagWriter(max_bag_size=,
max_bag_duration=)``, 0 = no split): before each message the writer starts the next file
if the current one holds >= max_bag_size bytes on disk and at least one chunk, or if the
message's log time lies more than max_bag_duration after the file's first message
(rosbag2's SequentialWriter::should_split_bagfile).  The finished file gets its last
chunk, its own ``rosbag2`` metadata record (its topics and counts), summary and footer, so
each file is a complete MCAP file; the next repeats every schema and channel.
metadata.yaml lists every file (``relative_file_paths``; ``files``: path, starting_time,
duration, message_count); it is written at close (as rosbag2 does), :func:`repair`
writes it after a crash.  The reader merges the files in log-time order.

The MCAP file follows the MCAP ROS 2 profile as rosbag2_storage_mcap writes it:
header profile ``ros2``; one Schema per message type, encoding ``ros2msg``, with the
complete definition text (:func:`esdi_ros.core.cdr.message_definition`); one Channel per
topic, message encoding ``cdr``, with metadata ``offered_qos_profiles`` (the YAML
rosbag2 writes, :func:`qos_yaml`) and ``topic_type_hash``; messages in chunks of about
``chunk_size`` bytes, zstd-compressed, each followed by its message indexes; a Metadata
record ``rosbag2`` (key ``serialized_metadata``) and the summary section (schemas,
channels, statistics, chunk / attachment / metadata indexes, summary offsets).

Time: the log time of each message is the *simulated* time it belongs to (ns), so a
bag plots against the simulation's own time axis; the publish time is the wall-clock
time the publisher sent it (ns since the epoch), or the log time for offline bags.

Attachments: each attachment (``BagWriter(attachments={name: (media_type, bytes)})``)
is an MCAP attachment written right after the MCAP header (of the first file of a split
bag only: rosbag2 has no attachments; the reader looks in every file), so that it survives a crash,
and a copy ``PATH/<name>`` beside the MCAP file; metadata.yaml names it in
``custom_data`` (:func:`attachment_key`: ``esdi_ros.<name without its suffix>: <name>``,
after the writer's own entries; :func:`repair` names them the same way).  Read them with
:meth:`BagReader.attachment`; :func:`rewrite` copies them all.  (The recording stores its
scenario as the attachment ``scenario.yaml``: :mod:`esdi_ros.core.recording`.)

Crash safety: the writer hands every finished record to the operating system at once
(no user-space buffer), so after a SIGKILL the file holds every chunk finished before
it, and only the chunk being filled is lost.  Such a file has no summary, and the
directory no metadata.yaml; :class:`BagReader` reads it anyway (by scanning the
records, ignoring the torn tail) and :func:`repair` finishes it in place: it cuts the
torn tail, appends the summary section computed from the chunks, and writes
metadata.yaml.  A write error (disk full) stops the writer with :class:`BagWriteError`;
it cuts the torn record and tries to finish the file in place, so what was written is
readable either way.
"""
from __future__ import annotations

import errno
import functools
import io
import math
import struct
import os
import pathlib
import re
import time
import zlib
import operator
from collections import defaultdict
import dataclasses
from dataclasses import dataclass, field

import yaml
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer,
                          Header, Message, MessageIndex, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.stream_reader import get_chunk_data_stream
from mcap.writer import CompressionType, IndexType, Writer

from . import cdr
from .errors import EsdiError, ParameterError

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9
MAGIC = b'\x89MCAP0\r\n'
#: uncompressed bytes per chunk (rosbag2's MCAP default is 768 KiB; smaller chunks lose
#: less on a crash, larger ones compress better)
DEFAULT_CHUNK_SIZE = 256 * 1024
#: RMW_DURATION_INFINITE as rosbag2 writes it: {sec: 9223372036, nsec: 854775807}
INFINITE = (9223372036, 854775807)
LIBRARY = 'esdi_ros'


class BagError(EsdiError):
    """A bag cannot be opened, read or written."""


class BagExistsError(BagError):
    """The writer refuses to overwrite an existing bag."""


class BagWriteError(BagError):
    """Writing failed (disk full, I/O error); what was written before stays readable."""


# --- QoS -------------------------------------------------------------------------------

_HISTORY = ('system_default', 'keep_last', 'keep_all', 'unknown')
_RELIABILITY = ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available')
_DURABILITY = ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available')
_LIVELINESS = ('system_default', 'automatic', 'manual_by_node', 'manual_by_topic', 'unknown',
               'best_available')


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile as rosbag2 stores it (metadata version 9: policy names in
    lower case, durations as (sec, nsec)).  The defaults are what Fast DDS reports for a
    publisher with rclpy's default profile, as ``get_publishers_info_by_topic`` returns
    it: history 'unknown', depth 0 (discovery does not carry them), infinite durations."""

    history: str = 'unknown'
    depth: int = 0
    reliability: str = 'reliable'
    durability: str = 'volatile'
    deadline: tuple = INFINITE
    lifespan: tuple = INFINITE
    liveliness: str = 'automatic'
    liveliness_lease_duration: tuple = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> dict:
        def dur(d):
            return {'sec': int(d[0]), 'nsec': int(d[1])}
        return {'history': self.history, 'depth': int(self.depth), 'reliability': self.reliability,
                'durability': self.durability, 'deadline': dur(self.deadline),
                'lifespan': dur(self.lifespan), 'liveliness': self.liveliness,
                'liveliness_lease_duration': dur(self.liveliness_lease_duration),
                'avoid_ros_namespace_conventions': bool(self.avoid_ros_namespace_conventions)}

    @classmethod
    def from_dict(cls, d: dict) -> 'QosProfile':
        """From a v9 mapping (names) or a v8 one (rmw enum integers)."""
        def name(value, names):
            if isinstance(value, int) and 0 <= value < len(names):
                return names[value]
            return str(value).lower()

        def dur(v):
            return (int(v['sec']), int(v['nsec']))
        try:
            return cls(name(d['history'], _HISTORY), int(d['depth']), name(d['reliability'], _RELIABILITY),
                       name(d['durability'], _DURABILITY), dur(d['deadline']), dur(d['lifespan']),
                       name(d['liveliness'], _LIVELINESS), dur(d['liveliness_lease_duration']),
                       bool(d['avoid_ros_namespace_conventions']))
        except (KeyError, TypeError, ValueError) as err:
            raise BagError(f'offered_qos_profiles: malformed profile {d!r} ({err})') from None

    @classmethod
    def from_enums(cls, history, depth, reliability, durability, deadline_ns, lifespan_ns,
                   liveliness, lease_ns, avoid) -> 'QosProfile':
        """From rmw enum values and durations in ns (what rclpy's QoSProfile holds)."""
        def dur(ns):
            ns = int(ns)
            return INFINITE if ns >= 2**63 - 1 else divmod(ns, 1_000_000_000)
        return cls(_HISTORY[history] if history < len(_HISTORY) else 'unknown', int(depth),
                   _RELIABILITY[reliability] if reliability < len(_RELIABILITY) else 'unknown',
                   _DURABILITY[durability] if durability < len(_DURABILITY) else 'unknown',
                   dur(deadline_ns), dur(lifespan_ns),
                   _LIVELINESS[liveliness] if liveliness < len(_LIVELINESS) else 'unknown',
                   dur(lease_ns), bool(avoid))


class _RosbagDumper(yaml.SafeDumper):
    """YAML in the layout of yaml-cpp, which rosbag2 uses: sequences indented under their
    key, empty strings as "", null as ~."""

    def increase_indent(self, flow=False, indentless=False):
        return super().increase_indent(flow, False)


_RosbagDumper.add_representer(
    str, lambda d, s: d.represent_scalar('tag:yaml.org,2002:str', s, style='"' if s == '' else None))
_RosbagDumper.add_representer(type(None), lambda d, _: d.represent_scalar('tag:yaml.org,2002:null', '~'))


def _dump(obj) -> str:
    return yaml.dump(obj, Dumper=_RosbagDumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=100000)


def qos_yaml(profiles) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel, as rosbag2's
    serialize_rclcpp_qos_vector writes it (YAML sequence, no trailing newline)."""
    return _dump([p.as_dict() for p in profiles]).rstrip('\n')


def parse_qos(value) -> list[QosProfile]:
    """offered_qos_profiles from a channel's YAML string or a metadata.yaml list."""
    if value in (None, ''):
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as err:
            raise BagError(f'offered_qos_profiles is not valid YAML: {err}') from None
    if not isinstance(value, list):
        raise BagError(f'offered_qos_profiles: expected a list, got {value!r}')
    return [QosProfile.from_dict(d) for d in value]


# --- topics ----------------------------------------------------------------------------

@dataclass
class TopicInfo:
    """A topic of a bag: absolute name, type, QoS profiles offered when recorded."""

    name: str
    type: str
    offered_qos: tuple = ()
    type_hash: str = ''
    serialization_format: str = 'cdr'
    message_count: int = 0

    def metadata_entry(self) -> dict:
        return {'topic_metadata': {'name': self.name, 'type': self.type,
                                   'serialization_format': self.serialization_format,
                                   'offered_qos_profiles': [p.as_dict() for p in self.offered_qos],
                                   'type_description_hash': self.type_hash},
                'message_count': int(self.message_count)}


@dataclass
class FileInfo:
    """One MCAP file of a bag as metadata.yaml's ``files`` lists it: the file name
    (relative to the bag directory), the log times of its first and last message (ns)
    and its message count."""

    path: str
    start: int = 0
    end: int = 0
    message_count: int = 0

    def add(self, log_time: int):
        self.start = log_time if not self.message_count else min(self.start, log_time)
        self.end = log_time if not self.message_count else max(self.end, log_time)
        self.message_count += 1

    def entry(self) -> dict:
        n = self.message_count
        return {'path': self.path, 'starting_time': {'nanoseconds_since_epoch': int(self.start if n else 0)},
                'duration': {'nanoseconds': int(self.end - self.start if n else 0)}, 'message_count': int(n)}


def bag_metadata(topics, files, start_ns: int = 0, end_ns: int = 0, custom_data=None,
                 ros_distro: str | None = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping (version 9, keys in rosbag2's order).
    ``files``: the bag's :class:`FileInfo` list, in order (rosbag2: ``relative_file_paths``
    and ``files``, one entry per file); or one file name, which then holds every message,
    from ``start_ns`` to ``end_ns``.  The bag's starting time is the earliest of its files',
    its duration reaches to the latest message of any file."""
    count = sum(t.message_count for t in topics)
    if isinstance(files, str):
        files = [FileInfo(files, start_ns, end_ns, count)]
    used = [f for f in files if f.message_count]
    start = min((f.start for f in used), default=0) if count else 0
    duration = max((f.end for f in used), default=0) - start if count else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': int(duration)},
        'starting_time': {'nanoseconds_since_epoch': int(start)},
        'message_count': int(count),
        'topics_with_message_count': [t.metadata_entry() for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [f.entry() for f in files],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy',
    }


def _write_atomic(path: pathlib.Path, data: bytes, fsync: bool = False):
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as fh:
        fh.write(data)
        if fsync:
            fh.flush()
            os.fsync(fh.fileno())
    os.replace(tmp, path)


def _write_text_atomic(path: pathlib.Path, text: str, fsync: bool = False):
    _write_atomic(path, text.encode('utf-8'), fsync)


def mcap_name(path, index: int = 0) -> str:
    """The name rosbag2 gives file ``index`` (0, 1, ...) of bag directory ``path``:
    ``<name>_<index>.mcap``, <name> the directory's name (SequentialWriter::format_storage_uri
    and the MCAP storage's suffix)."""
    return f'{pathlib.Path(path).name}_{int(index)}.mcap'


#: the smallest ``max_bag_size`` that splits (rosbag2_storage_mcap's get_minimum_split_file_size)
MIN_SPLIT_SIZE = 1024


def split_limits(max_bag_size=0, max_bag_duration=0.0) -> tuple[int, int]:
    """(size in bytes, duration in ns) of a bag's split limits, 0 = no split (rosbag2's
    --max-bag-size / --max-bag-duration); a bad value is a ParameterError naming it."""
    if isinstance(max_bag_size, bool) or not isinstance(max_bag_size, int) \
            or not (max_bag_size == 0 or max_bag_size >= MIN_SPLIT_SIZE):
        raise ParameterError(f'max_bag_size = {max_bag_size!r}: expected 0 (no split) or a whole number of '
                             f'bytes >= {MIN_SPLIT_SIZE}', argument='max_bag_size')
    try:
        ok = not isinstance(max_bag_duration, bool) and float(max_bag_duration) >= 0 \
            and math.isfinite(float(max_bag_duration))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ParameterError(f'max_bag_duration = {max_bag_duration!r}: expected 0 (no split) or a duration '
                             '> 0 s (log time)', argument='max_bag_duration')
    return max_bag_size, int(round(float(max_bag_duration) * 1e9))


def attachment_key(name: str) -> str:
    """The ``custom_data`` key that names attachment ``name`` in metadata.yaml:
    ``esdi_ros.<name without its suffix>`` (module docstring)."""
    return f'{LIBRARY}.{pathlib.PurePath(name).stem}'


def attachments_custom_data(names) -> dict:
    """{:func:`attachment_key` (name): name} for the attachment ``names``, in their order."""
    return {attachment_key(n): n for n in names}


def _is_attachment_name(name, mcap_file: str) -> bool:
    """Whether ``name`` can be an attachment (its copy a plain file of the bag directory
    that is neither metadata.yaml nor an MCAP file)."""
    return (isinstance(name, str) and name not in ('', '.', '..') and '/' not in name and '\\' not in name
            and name not in (METADATA_FILE, mcap_file) and not name.endswith(('.mcap', '.tmp')))


# --- writer ----------------------------------------------------------------------------

class _Sink:
    """Append-only output for mcap's Writer without a user-space buffer: each write (a
    whole number of records) goes to the OS at once, so a killed process keeps it.
    ``committed`` is the end of the last write that completed."""

    def __init__(self, path: pathlib.Path, fsync: bool = False):
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, 'O_BINARY', 0), 0o644)
        self.committed = 0
        self.fsync = fsync

    def write(self, data) -> int:
        view = memoryview(data)
        done = 0
        while done < len(view):
            done += os.write(self.fd, view[done:])
        self.committed += done
        return done

    def tell(self) -> int:
        return self.committed

    def flush(self):
        if self.fsync:
            os.fsync(self.fd)

    def close(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


@functools.cache
def _library() -> str:
    from importlib.metadata import PackageNotFoundError, version
    out = []
    for dist, name in (('esdi_ros', LIBRARY), ('mcap', 'mcap-python')):
        try:
            out.append(f'{name} {version(dist)}')
        except PackageNotFoundError:
            out.append(name)
    return '; '.join(out)


def _describe(err: OSError) -> str:
    if err.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return f'{err.strerror} (no space left for the bag)'
    return err.strerror or str(err)


class BagWriter:
    """Write a rosbag2 bag (module docstring).

    Parameters
    ----------
    path : directory to create; an existing path is refused (:class:`BagExistsError`)
    chunk_size : uncompressed bytes per chunk (a crash loses at most one chunk)
    compression : 'zstd', 'lz4' or 'none'
    attachments : {name: (media_type, bytes)} written right after the MCAP header of the
        first file, each also as ``path/<name>`` and named in ``custom_data`` (module docstring)
    custom_data : str -> str entries for metadata.yaml's ``custom_data``
    fsync : fsync after each flush and at close (survives power loss, slower)
    max_bag_size : split: start a new file before a message once the current one holds
        this many bytes on disk and at least one chunk (0: no split; else >= 1024)
    max_bag_duration : split: start a new file before a message whose log time lies more
        than this many seconds after the current file's first message (0: no split)

    Use as a context manager, or call :meth:`close`.  Messages are written in the order
    given; log times need not be monotonic.
    """

    def __init__(self, path, chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = 'zstd',
                 attachments: dict | None = None, custom_data: dict | None = None, fsync: bool = False,
                 ros_distro: str | None = None, max_bag_size: int = 0, max_bag_duration: float = 0.0):
        self.path = pathlib.Path(path)
        if os.path.lexists(self.path):
            raise BagExistsError(f'{self.path}: already exists; refusing to overwrite a bag '
                                 '(choose another path or remove it)')
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}
        if compression not in comp:
            raise BagError(f'compression {compression!r}: expected one of {", ".join(comp)}')
        if not (isinstance(chunk_size, int) and chunk_size > 0):
            raise BagError(f'chunk_size = {chunk_size!r}: expected a positive number of bytes')
        self.max_bag_size, self._max_duration_ns = split_limits(max_bag_size, max_bag_duration)
        for name in attachments or {}:
            if not _is_attachment_name(name, mcap_name(self.path)):
                raise BagError(f'attachment {name!r}: expected a plain file name other than '
                               f'{METADATA_FILE} and *.mcap')
        try:
            self.path.mkdir(parents=True)
        except OSError as err:
            raise BagError(f'{self.path}: cannot create the bag directory: {err.strerror}') from None
        self.custom_data = dict(custom_data or {})
        self.ros_distro = ros_distro
        self._compression = comp[compression]
        self._chunk_size = chunk_size
        self._fsync = fsync
        self._topics: dict[str, TopicInfo] = {}
        self._msgdef: dict[str, str] = {}
        self._qos_text: dict[str, str] = {}
        self.files: list[FileInfo] = []
        self.closed = False
        self.failed: BagWriteError | None = None
        self._sink = None
        self._open_file()
        for name, (media_type, data) in (attachments or {}).items():
            self._guard(self._writer.add_attachment, time.time_ns(), 0, name, media_type, bytes(data))
            self.custom_data.setdefault(attachment_key(name), name)
            _write_atomic(self.path / name, bytes(data))
        self._base = self._sink.committed

    # -- files -----------------------------------------------------------------------------
    def _open_file(self):
        """Start file ``len(self.files)``: MCAP header, then every topic registered so far."""
        self.file_name = mcap_name(self.path, len(self.files))
        self.mcap_path = self.path / self.file_name
        self._sink = _Sink(self.mcap_path, self._fsync)
        self._writer = Writer(self._sink, chunk_size=self._chunk_size, compression=self._compression,
                              index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                              use_chunking=True, use_statistics=True, use_summary_offsets=True,
                              enable_crcs=True)
        self.files.append(FileInfo(self.file_name))
        self._file_counts = {name: 0 for name in self._topics}
        self._channel: dict[str, int] = {}
        self._schema: dict[str, int] = {}
        self._guard(self._writer.start, 'ros2', _library())
        for info in self._topics.values():
            self._register(info)
        self._base = self._sink.committed

    def _register(self, info: 'TopicInfo'):
        if info.type not in self._schema:
            self._schema[info.type] = self._guard(self._writer.register_schema, info.type, 'ros2msg',
                                                  self._msgdef[info.type].encode('utf-8'))
        if info.name not in self._qos_text:                  # YAML is slow: once per topic, not per file
            self._qos_text[info.name] = qos_yaml(info.offered_qos)
        self._channel[info.name] = self._guard(
            self._writer.register_channel, info.name, 'cdr', self._schema[info.type],
            {'offered_qos_profiles': self._qos_text[info.name], 'topic_type_hash': info.type_hash})

    def _finish_file(self):
        """The current file's last chunk, its ``rosbag2`` metadata record (this file's
        topics, counts and times), summary and footer."""
        topics = [dataclasses.replace(t, message_count=self._file_counts.get(n, 0)) for n, t in self._topics.items()]
        meta = bag_metadata(topics, [self.files[-1]], custom_data=self.custom_data, ros_distro=self.ros_distro)
        self._guard(self._writer.add_metadata, 'rosbag2', {'serialized_metadata': _dump(meta)})
        self._guard(self._writer.finish)
        self._sink.flush()

    def _should_split(self, log_time: int) -> bool:
        f = self.files[-1]
        if not f.message_count:
            return False
        if self.max_bag_size and self._sink.committed >= self.max_bag_size and self._sink.committed > self._base:
            return True
        return bool(self._max_duration_ns) and log_time - f.start > self._max_duration_ns

    def _rollover(self):
        """Finish the current file and start the next one (rosbag2's split_bagfile)."""
        self._finish_file()
        self._sink.close()
        self._open_file()

    # -- topics and messages ---------------------------------------------------------------
    @property
    def topics(self) -> dict:
        return self._topics

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self._topics.values())

    def add_topic(self, name: str, type_name: str, offered_qos=(QosProfile(),), type_hash: str | None = None,
                  msgdef: str | None = None) -> TopicInfo:
        """Register a topic (absolute name) of a message type; the schema is the installed
        definition unless ``msgdef`` is given.  Registering a topic again is a no-op."""
        if name in self._topics:
            if self._topics[name].type != type_name:
                raise BagError(f'topic {name}: registered as {self._topics[name].type}, not {type_name}')
            return self._topics[name]
        if type_name not in self._msgdef:
            self._msgdef[type_name] = msgdef if msgdef is not None else cdr.message_definition(type_name)
        info = TopicInfo(name, type_name, tuple(offered_qos),
                         cdr.type_hash(type_name) if type_hash is None else type_hash)
        self._register(info)
        self._topics[name] = info
        self._file_counts[name] = 0
        return info

    def write(self, topic: str, log_time: int, data, publish_time: int | None = None, sequence: int = 0):
        """Append one serialized message; times in ns (log time: simulated time).  Starts
        a new file first if the current one reached a split limit."""
        if topic not in self._topics:
            raise BagError(f'topic {topic}: not registered with add_topic')
        log_time = int(log_time)
        if log_time < 0:
            raise BagError(f'topic {topic}: log time {log_time} ns is negative')
        if self._should_split(log_time):
            self._guard(self._rollover)
        self._guard(self._writer.add_message, self._channel[topic], log_time, data,
                    log_time if publish_time is None else int(publish_time), int(sequence) & 0xFFFFFFFF)
        self._topics[topic].message_count += 1
        self._file_counts[topic] += 1
        self.files[-1].add(log_time)

    def flush(self):
        """Finish the chunk being filled and hand it to the OS (what a crash keeps)."""
        self._guard(self._writer.flush)

    def metadata(self) -> dict:
        return bag_metadata(list(self._topics.values()), self.files, custom_data=self.custom_data,
                            ros_distro=self.ros_distro)

    def close(self) -> dict:
        """Finish the MCAP file (last chunk, summary) and write metadata.yaml; idempotent."""
        if self.closed:
            return self.metadata()
        try:
            if self.failed is None:
                self._finish_file()
        finally:
            self.closed = True
            self._sink.close()
        meta = self.metadata()
        if self.failed is not None:          # the salvage wrote metadata.yaml from what the files hold
            return meta
        try:
            _write_text_atomic(self.path / METADATA_FILE, _dump({'rosbag2_bagfile_information': meta}),
                               self._fsync)
        except OSError as err:
            raise BagWriteError(f'{self.path / METADATA_FILE}: cannot write: {_describe(err)}; the MCAP '
                                'files are complete (esdi bag repair writes metadata.yaml later)') from None
        return meta

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if not self.closed:
            try:
                self.close()
            except BagWriteError:
                if exc[0] is None:
                    raise
        return False

    def _guard(self, fn, *args):
        if self.failed is not None:
            raise self.failed
        try:
            return fn(*args)
        except OSError as err:
            kept = self._salvage()
            self.failed = BagWriteError(f'{self.mcap_path}: write failed: {_describe(err)}; {kept}')
            raise self.failed from None

    def _salvage(self) -> str:
        """After a write error: cut the torn record and try to finish the file in place
        (earlier files of a split bag are finished already); says what the bag holds now."""
        self.closed = True
        fd, self._sink.fd = self._sink.fd, None
        if fd is not None:
            try:
                os.ftruncate(fd, self._sink.committed)
            except OSError:
                pass
            finally:
                os.close(fd)
        try:
            rep = repair(self.path, custom_data=self.custom_data)
        except (BagError, OSError):
            return ('the bag keeps every chunk finished before, but no summary fitted: '
                    f'run `esdi bag repair {self.path}` when there is space')
        return f'the bag was finished with the {rep.messages} messages written before (every finished chunk)'


# --- scanning (reading without relying on the summary) -----------------------------------

#: a message read from a file (the fields of mcap's Message record)
#: (channel_id, sequence, log_time, publish_time, data): plain tuples, which are ~4x
#: cheaper to make than namedtuples (a bag of a 200 s run has 280 000 of them)
Msg = tuple
CID, SEQ, LOG, PUB, DATA = range(5)
_MSG_HEAD = struct.Struct('<HIQQ')


def _chunk_records(chunk: Chunk) -> tuple[list, list]:
    """The records of a chunk -- Schema and Channel records, and messages as :data:`Msg`
    (parsed with one struct call each; mcap's breakup_chunk is ~10x slower) -- and the
    offset of each in the uncompressed chunk."""
    stream, n = get_chunk_data_stream(chunk)
    data = stream.read(n) if n else b''
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise BagError(f'chunk CRC mismatch (stored {chunk.uncompressed_crc:#010x}, '
                       f'computed {zlib.crc32(data):#010x})')
    out, offsets = [], []
    pos = 0
    unpack = _MSG_HEAD.unpack_from
    while pos < n:
        if pos + 9 > n:
            raise BagError(f'chunk record at {pos} is torn')
        opcode = data[pos]
        length = int.from_bytes(data[pos + 1:pos + 9], 'little')
        body = pos + 9
        end = body + length
        if end > n:
            raise BagError(f'chunk record at {pos} is torn')
        if opcode == Opcode.MESSAGE:
            cid, seq, log, pub = unpack(data, body)
            out.append((cid, seq, log, pub, data[body + 22:end]))
        elif opcode == Opcode.SCHEMA:
            out.append(Schema.read(ReadDataStream(io.BytesIO(data[body:end]))))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(ReadDataStream(io.BytesIO(data[body:end]))))
        else:
            pos = end
            continue
        offsets.append(pos)
        pos = end
    return out, offsets


@dataclass
class _ChunkInfo:
    offset: int
    length: int
    chunk: Chunk
    records: list
    record_offsets: list
    index_offsets: dict = field(default_factory=dict)
    index_length: int = 0


@dataclass
class Scan:
    """What a linear pass over an MCAP file finds.  ``good_end`` is the end of the last
    complete record of the data section; ``complete`` whether a footer was reached."""

    header: Header | None = None
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    chunks: list = field(default_factory=list)
    attachments: list = field(default_factory=list)       # (offset, length, Attachment)
    metadata: list = field(default_factory=list)          # (offset, length, Metadata)
    loose_messages: list = field(default_factory=list)    # messages outside chunks
    good_end: int = 8
    data_end: int | None = None
    complete: bool = False
    size: int = 0
    problem: str = ''

    def messages(self):
        """Every message, in file order."""
        for c in self.chunks:
            for r in c.records:
                if type(r) is tuple:
                    yield r
        yield from self.loose_messages


def scan(path) -> Scan:
    """Read an MCAP file record by record up to its footer or its first torn / corrupt
    record (a crashed writer), decompressing every chunk."""
    path = pathlib.Path(path)
    try:
        blob = path.read_bytes()
    except OSError as err:
        raise BagError(f'{path}: cannot read: {err.strerror}') from None
    s = Scan(size=len(blob))
    if blob[:8] != MAGIC:
        raise BagError(f'{path}: not an MCAP file (bad magic {blob[:8]!r})')
    pos = 8
    n = len(blob)
    while True:
        if pos + 9 > n:
            if pos < n:
                s.problem = f'torn record at byte {pos} ({n - pos} bytes)'
            break
        opcode = blob[pos]
        length = int.from_bytes(blob[pos + 1:pos + 9], 'little')
        body_start, end = pos + 9, pos + 9 + length
        if end > n:
            s.problem = f'torn record (opcode 0x{opcode:02x}) at byte {pos}: {n - pos} of {9 + length} bytes'
            break
        stream = ReadDataStream(io.BytesIO(blob[body_start:end]))
        try:
            if opcode == Opcode.HEADER:
                s.header = Header.read(stream)
            elif opcode == Opcode.SCHEMA:
                r = Schema.read(stream)
                s.schemas[r.id] = r
            elif opcode == Opcode.CHANNEL:
                r = Channel.read(stream)
                s.channels[r.id] = r
            elif opcode == Opcode.MESSAGE:
                m = Message.read(stream, length)
                s.loose_messages.append((m.channel_id, m.sequence, m.log_time, m.publish_time, m.data))
            elif opcode == Opcode.CHUNK:
                chunk = Chunk.read(stream)
                records, offsets = _chunk_records(chunk)
                for r in records:
                    if isinstance(r, Schema):
                        s.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        s.channels[r.id] = r
                s.chunks.append(_ChunkInfo(pos, end - pos, chunk, records, offsets))
            elif opcode == Opcode.MESSAGE_INDEX:
                if s.chunks:                  # only the channel id matters here
                    c = s.chunks[-1]
                    c.index_offsets[int.from_bytes(blob[body_start:body_start + 2], 'little')] = pos
                    c.index_length = end - (c.offset + c.length)
            elif opcode == Opcode.ATTACHMENT:
                s.attachments.append((pos, end - pos, Attachment.read(stream)))
            elif opcode == Opcode.METADATA:
                s.metadata.append((pos, end - pos, Metadata.read(stream)))
            elif opcode == Opcode.DATA_END:
                s.data_end = pos
                s.good_end = end
                pos = end
                break
            elif opcode == Opcode.FOOTER:
                s.complete = True
                break
        except Exception as err:              # corrupt body (CRC, decompression, truncation)
            s.problem = f'corrupt record (opcode 0x{opcode:02x}) at byte {pos}: {err}'
            break
        pos = end
        s.good_end = end
    if s.data_end is not None:
        # a finished data section: the summary and footer follow
        s.complete = blob.endswith(MAGIC) and len(blob) >= s.good_end + 37 + 8
    return s


def topics_of(s: Scan) -> dict:
    """{topic: TopicInfo} of a scan, with the message counts the file holds."""
    topics, by_channel = {}, {}
    for cid, ch in sorted(s.channels.items()):
        sch = s.schemas.get(ch.schema_id)
        info = TopicInfo(ch.topic, sch.name if sch else '', tuple(parse_qos(ch.metadata.get('offered_qos_profiles'))),
                         ch.metadata.get('topic_type_hash', ''), ch.message_encoding)
        topics[ch.topic] = info
        by_channel[cid] = info
    for m in s.messages():
        if m[CID] in by_channel:
            by_channel[m[CID]].message_count += 1
    return topics, by_channel


def _chunk_message_index(c: _ChunkInfo) -> dict:
    """{channel: [(log_time, offset in the uncompressed chunk)]}: a chunk's message indexes."""
    out = defaultdict(list)
    for r, off in zip(c.records, c.record_offsets):
        if type(r) is tuple:
            out[r[CID]].append((r[LOG], off))
    return out


def _finish_in_place(path: pathlib.Path, s: Scan, rosbag2_metadata: str):
    """Cut the file after its last complete data record and append what a finished file
    has after it: the ``rosbag2`` Metadata record, DataEnd, the summary section (schemas,
    channels, statistics, chunk / attachment / metadata indexes, summary offsets) and the
    footer.  A chunk whose message indexes are torn gets them rebuilt."""
    last = s.chunks[-1] if s.chunks else None
    cut = s.good_end if s.data_end is None else s.data_end     # torn summary: write it again from DataEnd
    rebuild = False
    if last is not None and s.good_end == last.offset + last.length + last.index_length:
        have = {r[CID] for r in last.records if type(r) is tuple}
        rebuild = set(last.index_offsets) != have
        if rebuild:
            cut = last.offset + last.length
    with open(path, 'r+b') as fh:
        try:
            _append_summary(fh, s, cut, last if rebuild else None, rosbag2_metadata)
        except BaseException:
            fh.truncate(cut)
            raise


def _append_summary(fh, s: Scan, cut: int, rebuild: _ChunkInfo | None, rosbag2_metadata: str):
    fh.truncate(cut)
    fh.seek(cut)
    b = RecordBuilder()
    if rebuild is not None:
        rebuild.index_offsets = {}
        for cid, recs in sorted(_chunk_message_index(rebuild).items()):
            rebuild.index_offsets[cid] = cut + b.count
            MessageIndex(cid, recs).write(b)
        rebuild.index_length = b.count
    metadata = list(s.metadata)
    if rosbag2_metadata and not any(m.name == 'rosbag2' for _, _, m in metadata):
        start = cut + b.count
        rec = Metadata(name='rosbag2', metadata={'serialized_metadata': rosbag2_metadata})
        rec.write(b)
        metadata.append((start, cut + b.count - start, rec))
    counts = defaultdict(int)
    times = []
    for m in s.messages():
        counts[m[CID]] += 1
        times.append(m[LOG])
    stats = Statistics(attachment_count=len(s.attachments), channel_count=len(s.channels),
                       channel_message_counts=counts, chunk_count=len(s.chunks), message_count=len(times),
                       message_end_time=max(times, default=0), message_start_time=min(times, default=0),
                       metadata_count=len(metadata), schema_count=len(s.schemas))
    DataEnd(0).write(b)
    head = b.end()
    summary_start = cut + len(head)
    sb = RecordBuilder()
    groups = []

    def group(opcode, records):
        start = sb.count
        for r in records:
            r.write(sb)
        groups.append(SummaryOffset(opcode, summary_start + start, sb.count - start))
    group(Opcode.SCHEMA, s.schemas.values())
    group(Opcode.CHANNEL, s.channels.values())
    group(Opcode.STATISTICS, [stats])
    group(Opcode.CHUNK_INDEX, [ChunkIndex(
        message_start_time=c.chunk.message_start_time, message_end_time=c.chunk.message_end_time,
        chunk_start_offset=c.offset, chunk_length=c.length, message_index_offsets=c.index_offsets,
        message_index_length=c.index_length, compression=c.chunk.compression,
        compressed_size=len(c.chunk.data), uncompressed_size=c.chunk.uncompressed_size) for c in s.chunks])
    group(Opcode.ATTACHMENT_INDEX, [AttachmentIndex(
        offset=o, length=n, create_time=a.create_time, log_time=a.log_time, data_size=len(a.data),
        name=a.name, media_type=a.media_type) for o, n, a in s.attachments])
    group(Opcode.METADATA_INDEX, [MetadataIndex(offset=o, length=n, name=m.name) for o, n, m in metadata])
    offsets_start = summary_start + sb.count
    for g in groups:
        g.write(sb)
    summary = sb.end()
    crc = zlib.crc32(summary)
    crc = zlib.crc32(bytes([Opcode.FOOTER]) + (20).to_bytes(8, 'little') + summary_start.to_bytes(8, 'little')
                     + offsets_start.to_bytes(8, 'little'), crc)
    fb = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc).write(fb)
    fh.write(head + summary + fb.end() + MAGIC)
    fh.flush()
    os.fsync(fh.fileno())


@dataclass
class RepairReport:
    """What :func:`repair` did: ``finished``: (file, chunks, messages, bytes cut) of each
    file finished in place; ``removed``: files dropped (a last file without a complete
    MCAP header holds no message); totals over the bag's files."""

    path: str
    mcap: str
    messages: int
    chunks: int
    cut_bytes: int
    was_complete: bool
    metadata_written: bool
    problem: str = ''
    finished: list = field(default_factory=list)
    removed: list = field(default_factory=list)
    files: int = 1

    def __str__(self):
        if self.was_complete and not self.metadata_written:
            return (f'{self.path}: complete, nothing to repair ({self.messages} messages'
                    + (f' in {self.files} files' if self.files > 1 else '') + ')')
        what = [f'finished {name} in place ({chunks} chunks, {n} messages'
                + (f'; cut a torn tail of {cut} bytes' if cut else '') + ')' for name, chunks, n, cut in self.finished]
        what += [f'removed {name} ({size} bytes, no complete MCAP header: no message)' for name, size in self.removed]
        if self.metadata_written:
            what.append(f'wrote {METADATA_FILE} ({self.files} file{"s" if self.files != 1 else ""}, '
                        f'{self.messages} messages)')
        return f'{self.path}: ' + '; '.join(what)


_SPLIT_FILE = re.compile(r'(.*)_(\d+)\.mcap')


def _read_metadata(meta: pathlib.Path) -> dict:
    try:
        info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as err:
        raise BagError(f'{meta}: not a rosbag2 metadata file ({err})') from None
    if not isinstance(info, dict):
        raise BagError(f'{meta}: not a rosbag2 metadata file (rosbag2_bagfile_information is not a mapping)')
    return info


def _locate(path) -> tuple[pathlib.Path | None, list[pathlib.Path]]:
    """(bag directory or None for a bare file, its MCAP files in order) of a bag path:
    the files metadata.yaml lists, else the directory's ``*.mcap`` -- one file of any
    name, or several named ``<name>_<index>.mcap`` (one <name>), in index order."""
    p = pathlib.Path(path)
    if p.is_dir():
        meta = p / METADATA_FILE
        if meta.is_file():
            files = _read_metadata(meta).get('relative_file_paths')
            if files:
                if not isinstance(files, list) or not all(isinstance(f, str) and f for f in files):
                    raise BagError(f'{meta}: relative_file_paths: expected a list of file names, got {files!r}')
                missing = [f for f in files if not (p / f).is_file()]
                if missing:
                    raise BagError(f'{p}: {METADATA_FILE} lists {", ".join(missing)}, which '
                                   f'{"is" if len(missing) == 1 else "are"} missing')
                return p, [p / f for f in files]
        cands = sorted(p.glob('*.mcap'))
        if not cands:
            raise BagError(f'{p}: no .mcap file in this directory (not a bag?)')
        if len(cands) > 1:
            parts = [_SPLIT_FILE.fullmatch(c.name) for c in cands]
            if not all(parts) or len({m.group(1) for m in parts}) != 1 \
                    or len({int(m.group(2)) for m in parts}) != len(parts):
                raise BagError(f'{p}: several .mcap files ({", ".join(c.name for c in cands)}) that are not the '
                               'files <name>_0.mcap, <name>_1.mcap, ... of one split bag, and no '
                               f'{METADATA_FILE} that lists them')
            cands = [c for _, c in sorted(zip((int(m.group(2)) for m in parts), cands))]
        return p, cands
    if p.is_file():
        return None, [p]
    raise BagError(f'{p}: no such bag (expected a bag directory or an .mcap file)')


def _file_info(name: str, s: Scan) -> FileInfo:
    f = FileInfo(name)
    for m in s.messages():
        f.add(m[LOG])
    return f


def repair(path, custom_data=None) -> RepairReport:
    """Make a bag that a crashed or killed writer left readable by any tool: finish each
    MCAP file that has no summary in place (of a split bag the last one, normally; a last
    file without a complete header holds no message and is removed), and write
    metadata.yaml if it is missing or a file was finished.  A complete bag is left
    untouched.  ``custom_data`` for metadata.yaml defaults to metadata.yaml's (if there
    is one), else to naming the attachments (:func:`attachments_custom_data`; none: null)."""
    bag_dir, paths = _locate(path)
    scans, removed = [], []
    for i, mcap_path in enumerate(paths):
        last = i == len(paths) - 1 and i > 0
        try:
            s = scan(mcap_path)
        except BagError:
            if not (last and mcap_path.stat().st_size < len(MAGIC)):
                raise
            s = None
        if s is None or s.header is None:
            if not last:
                raise BagError(f'{mcap_path}: no complete MCAP header; nothing to recover')
            removed.append((mcap_path.name, mcap_path.stat().st_size))
            mcap_path.unlink()
            continue
        scans.append((mcap_path, s))
    old_meta = None
    if bag_dir is not None and (bag_dir / METADATA_FILE).is_file():
        old_meta = _read_metadata(bag_dir / METADATA_FILE)
    if custom_data is None and isinstance(old_meta, dict) and old_meta.get('custom_data'):
        custom_data = old_meta['custom_data']
    if custom_data is None:
        custom_data = attachments_custom_data(dict.fromkeys(a.name for _, s in scans
                                                            for _, _, a in s.attachments)) or None
    infos, totals, finished = [], {}, []
    for mcap_path, s in scans:
        topics, _ = topics_of(s)
        f = _file_info(mcap_path.name, s)
        infos.append(f)
        for name, t in topics.items():
            if name in totals:
                totals[name].message_count += t.message_count
            else:
                totals[name] = dataclasses.replace(t)
        if not s.complete:
            _finish_in_place(mcap_path, s, _dump(bag_metadata(list(topics.values()), [f], custom_data=custom_data)))
            finished.append((mcap_path.name, len(s.chunks), f.message_count, s.size - s.good_end))
    wrote = False
    if bag_dir is not None and (old_meta is None or finished or removed):
        meta = bag_metadata(list(totals.values()), infos, custom_data=custom_data)
        _write_text_atomic(bag_dir / METADATA_FILE, _dump({'rosbag2_bagfile_information': meta}))
        wrote = True
    return RepairReport(str(path), ', '.join(f.path for f in infos), sum(f.message_count for f in infos),
                        sum(len(s.chunks) for _, s in scans), sum(c for *_, c in finished),
                        not finished and not removed, wrote, '; '.join(s.problem for _, s in scans if s.problem),
                        finished, removed, len(infos))


# --- reader ----------------------------------------------------------------------------

@dataclass(frozen=True)
class BagMessage:
    """One message: absolute topic name, log time (ns, simulated), publish time (ns),
    the publisher's sequence number and the serialized CDR bytes."""

    topic: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


class BagReader:
    """Read a bag directory (or a bare .mcap file), complete or left by a crash, split
    into several files or not.

    ``topics``: {name: TopicInfo} with message counts from the files themselves;
    ``messages(topics)``: messages in log-time order across the files (ties in file
    order -- file by file, in each the order they were received); ``attachments``:
    {name: MCAP Attachment record} of every file (the first of a name wins);
    ``attachment(name)``: an attachment's bytes or None; ``complete``: whether every MCAP
    file was finished; ``notes``: what was recovered; ``metadata``: metadata.yaml's
    mapping (None if missing); ``mcap_paths``: the files (``mcap_path`` the first);
    ``files``: a :class:`FileInfo` per file, from the file itself; ``compression``: the
    first chunk's ('zstd', 'lz4', 'none').
    """

    def __init__(self, path):
        self.path = pathlib.Path(path)
        self.bag_dir, self.mcap_paths = _locate(path)
        self.mcap_path = self.mcap_paths[0]
        self.notes = []
        self.metadata = None
        if self.bag_dir is not None:
            meta = self.bag_dir / METADATA_FILE
            if meta.is_file():
                self.metadata = _read_metadata(meta)
            else:
                self.notes.append(f'{METADATA_FILE} is missing')
        self.topics: dict[str, TopicInfo] = {}
        self._by_channel: dict[int, TopicInfo] = {}
        self._schema_text: dict[str, str] = {}
        self.attachments, self.mcap_metadata, self.files = {}, {}, []
        self.compression = None
        self.complete = True
        gid = {}                                       # topic -> channel id in this reader
        msgs = []
        several = len(self.mcap_paths) > 1
        for mcap_path in self.mcap_paths:
            s = scan(mcap_path)
            if s.header is None or s.header.profile != 'ros2':
                raise BagError(f'{mcap_path}: MCAP profile is '
                               f'{s.header.profile if s.header else "missing"!r}, expected ros2')
            if not self.files:
                self.header = s.header
            if not s.complete:
                self.notes.append((f'{mcap_path.name}: ' if several else '')
                                  + f'the MCAP file was not finished (crashed writer?): read {len(s.chunks)} '
                                  f'complete chunks' + (f'; {s.problem}' if s.problem else '')
                                  + '; run `esdi bag repair` to make it readable by other tools')
            if self.compression is None and s.chunks:
                self.compression = s.chunks[0].chunk.compression or 'none'
            topics, by_channel = topics_of(s)
            remap = {}
            for cid, info in by_channel.items():
                known = self.topics.get(info.name)
                if known is None:
                    gid[info.name] = cid if cid not in self._by_channel else max(self._by_channel) + 1
                    self.topics[info.name] = known = dataclasses.replace(info, message_count=0)
                    self._by_channel[gid[info.name]] = known
                    self._schema_text[info.name] = s.schemas[s.channels[cid].schema_id].data.decode('utf-8') \
                        if s.channels[cid].schema_id in s.schemas else ''
                elif known.type != info.type:
                    raise BagError(f'{mcap_path}: topic {info.name} has type {info.type}, but {known.type} '
                                   f'in {self.mcap_paths[0].name}')
                known.message_count += info.message_count
                remap[cid] = gid[info.name]
            file_msgs = list(s.messages())
            for m in file_msgs:
                if m[CID] not in by_channel:
                    raise BagError(f'{mcap_path}: message on unknown channel {m[CID]}')
            if any(k != v for k, v in remap.items()):
                file_msgs = [(remap[m[CID]],) + m[1:] for m in file_msgs]
            msgs.extend(file_msgs)
            self.files.append(_file_info(mcap_path.name, s))
            self.complete = self.complete and s.complete
            for _, _, a in s.attachments:
                self.attachments.setdefault(a.name, a)
            for _, _, m in s.metadata:
                self.mcap_metadata.setdefault(m.name, m.metadata)
        self.compression = self.compression or 'zstd'
        per = defaultdict(list)
        for m in msgs:
            per[m[CID]].append(m)
        by_log = operator.itemgetter(LOG)
        msgs.sort(key=by_log)                          # stable: ties stay in file order
        self._messages = msgs
        self._per_topic = {self._by_channel[cid].name: sorted(v, key=by_log)
                           for cid, v in per.items()}
        self.start_time = msgs[0][LOG] if msgs else 0
        self.end_time = msgs[-1][LOG] if msgs else 0
        if self.metadata is not None and isinstance(self.metadata.get('files'), list):
            listed = {f.get('path'): f.get('message_count') for f in self.metadata['files'] if isinstance(f, dict)}
            for f in self.files:
                if f.path in listed and listed[f.path] != f.message_count:
                    self.notes.append(f'{METADATA_FILE} says {listed[f.path]} messages in {f.path}, '
                                      f'the file holds {f.message_count}')

    @property
    def message_count(self) -> int:
        return len(self._messages)

    def schema_text(self, topic: str) -> str:
        try:
            return self._schema_text[topic]
        except KeyError:
            raise BagError(f'{self.path}: no topic {topic}') from None

    def attachment(self, name: str) -> bytes | None:
        """The data of attachment ``name``: the MCAP attachment, else (a bag directory) its
        copy ``PATH/<name>`` beside the MCAP files; None if there is neither."""
        a = self.attachments.get(name)
        if a is not None:
            return bytes(a.data)
        if self.bag_dir is not None and _is_attachment_name(name, self.mcap_path.name) \
                and (self.bag_dir / name).is_file():
            return (self.bag_dir / name).read_bytes()
        return None

    def messages(self, topics=None):
        """BagMessages in log-time order, optionally only of ``topics`` (names)."""
        want = None if topics is None else set(topics)
        for m in self._messages:
            info = self._by_channel[m[CID]]
            if want is None or info.name in want:
                yield BagMessage(info.name, m[LOG], m[PUB], m[SEQ], m[DATA])

    def topic_messages(self, topic: str) -> list:
        """The messages of one topic as :data:`Msg` tuples (index with CID, SEQ, LOG, PUB,
        DATA), in log-time order."""
        return self._per_topic.get(topic, [])


def rewrite(src: BagReader, dst_path, messages, topics=None, **kw) -> dict:
    """Write ``messages`` (BagMessages) to a new bag with ``src``'s topics (or those of
    ``topics``), QoS, schemas and attachments (all of them, as they are); ``kw`` go to
    :class:`BagWriter` (compression, split limits, custom_data, ...)."""
    att = {name: (a.media_type, bytes(a.data)) for name, a in src.attachments.items()}
    with BagWriter(dst_path, attachments=att, **kw) as w:
        for name, t in src.topics.items():
            if topics is None or name in topics:
                w.add_topic(name, t.type, t.offered_qos, t.type_hash, src.schema_text(name))
        for m in messages:
            w.write(m.topic, m.log_time, m.data, m.publish_time, m.sequence)
    return w.metadata()


def convert(src_path, dst_path, topics=None, start=None, end=None, compression=None, **kw) -> dict:
    """``ros2 bag convert`` for these bags: a new bag at ``dst_path`` from the bag (split
    or not) at ``src_path``: only ``topics`` (names; default all), only the messages with
    log time in [``start``, ``end``] (seconds, both inclusive as rosbag2's time range;
    default the whole bag), chunks compressed with ``compression`` (default the source's),
    the attachments and metadata.yaml's custom_data copied; ``kw`` go to
    :class:`BagWriter` (``max_bag_size``, ``max_bag_duration``, ``chunk_size``).  Every
    argument is checked before anything is written."""
    dst = pathlib.Path(dst_path)
    if os.path.lexists(dst):
        raise BagExistsError(f'{dst}: already exists; refusing to overwrite a bag (choose another path or remove it)')
    for name, v in (('start', start), ('end', end)):
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ParameterError(f'{name} = {v!r}: expected a log time >= 0 s', argument=name)
    if start is not None and end is not None and start > end:
        raise ParameterError(f'start = {start!r}: expected at most end = {end!r}', argument='start')
    split_limits(kw.get('max_bag_size', 0), kw.get('max_bag_duration', 0.0))
    src = BagReader(src_path)
    if topics is not None:
        topics = list(dict.fromkeys(topics))
        unknown = [t for t in topics if t not in src.topics]
        if unknown or not topics:
            raise ParameterError(f'topics = {" ".join(unknown) or "(none)"}: not in {src_path} (it has '
                                 f'{", ".join(src.topics)})', argument='topics')
    lo = -1 if start is None else int(round(start * 1e9))
    hi = math.inf if end is None else int(round(end * 1e9))
    msgs = [m for m in src.messages(topics) if lo <= m.log_time <= hi]
    if not msgs:
        raise BagError(f'{src_path}: no message' + (f' of {", ".join(topics)}' if topics else '')
                       + f' with log time in [{0 if start is None else start:g}, '
                       f'{"end" if end is None else format(end, "g")}] s (the bag spans '
                       f'{src.start_time / 1e9:g} .. {src.end_time / 1e9:g} s)')
    custom = dict((src.metadata or {}).get('custom_data') or {})
    return rewrite(src, dst, msgs, topics=topics, compression=compression or src.compression,
                   custom_data=custom, **kw)


__all__ = ['BagError', 'BagExistsError', 'BagWriteError', 'BagMessage', 'BagReader', 'BagWriter', 'FileInfo',
           'MIN_SPLIT_SIZE', 'convert', 'split_limits',
           'QosProfile', 'TopicInfo', 'attachment_key', 'attachments_custom_data', 'bag_metadata', 'mcap_name',
           'parse_qos', 'qos_yaml', 'repair', 'scan', 'rewrite']

