"""The bag format (esdi_ros.core.bag / cdr) against independent readers: rosbags, mcap,
mcap_ros2, rclpy's serializer; crash recovery and repair; disk full.  No ROS graph."""
import errno
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from esdi_ros.core import bag, cdr, recording, scenario, simulate

ROOT = pathlib.Path(__file__).resolve().parents[1]
# 2 s of Fig. 4 (a = 1): 400 samples x 7 topics; enough messages for many chunks
SHORT = ['plant.duration=2.0']


@pytest.fixture(scope='module')
def traj():
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml', SHORT)
    return simulate.run_digital(sc)


@pytest.fixture(scope='module')
def offline_bag(traj, tmp_path_factory):
    path = tmp_path_factory.mktemp('bags') / 'fig4_a1'
    recording.write_trajectory(path, traj, chunk_size=4096)
    return path


# --- CDR and message definitions --------------------------------------------------------

def _msgs():
    """(type, our bytes, field dict) for each of the four types, awkward values included."""
    return [
        (cdr.CLOCK, cdr.encode_clock(3_005_000_000), {'clock': {'sec': 3, 'nanosec': 5_000_000}}),
        (cdr.FLOAT64, cdr.encode_float64(-1.25e-7), {'data': -1.25e-7}),
        (cdr.POINT_STAMPED, cdr.encode_stamped(1_999_999_999, 'world', 1.5, -2.0, 0.25),
         {'header': {'stamp': {'sec': 1, 'nanosec': 999_999_999}, 'frame_id': 'world'},
          'point': {'x': 1.5, 'y': -2.0, 'z': 0.25}}),
        (cdr.VECTOR3_STAMPED, cdr.encode_stamped(7, 'a_longer_frame', 1e300, -0.0, 3.0),
         {'header': {'stamp': {'sec': 0, 'nanosec': 7}, 'frame_id': 'a_longer_frame'},
          'vector': {'x': 1e300, 'y': -0.0, 'z': 3.0}}),
    ]


def test_cdr_is_byte_identical_to_mcap_ros2_and_rosbags():
    from mcap_ros2._dynamic import serialize_dynamic
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    for type_name, data, fields in _msgs():
        enc = serialize_dynamic(type_name, cdr.message_definition(type_name))[type_name]
        assert enc(fields) == data, type_name
        assert cdr.decode(type_name, data) == fields
        msg = ts.deserialize_cdr(data, type_name)
        assert ts.serialize_cdr(msg, type_name) == data, type_name


@pytest.mark.ros
def test_cdr_matches_rclpy_except_padding():
    """rclpy (Fast CDR) leaves the alignment padding after frame_id uninitialized, so its
    bytes equal ours everywhere else and decode to the same values."""
    from rclpy.serialization import serialize_message
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64
    c = Clock()
    c.clock.sec, c.clock.nanosec = 3, 5_000_000
    p = PointStamped()
    p.header.stamp.sec, p.header.stamp.nanosec, p.header.frame_id = 1, 999_999_999, 'world'
    p.point.x, p.point.y, p.point.z = 1.5, -2.0, 0.25
    v = Vector3Stamped()
    v.header.stamp.nanosec, v.header.frame_id = 7, 'a_longer_frame'
    v.vector.x, v.vector.y, v.vector.z = 1e300, -0.0, 3.0
    ours = {t: d for t, d, _ in _msgs()}
    theirs = {cdr.CLOCK: serialize_message(c), cdr.FLOAT64: serialize_message(Float64(data=-1.25e-7)),
              cdr.POINT_STAMPED: serialize_message(p), cdr.VECTOR3_STAMPED: serialize_message(v)}
    for t, data in theirs.items():
        assert len(data) == len(ours[t])
        assert cdr.decode(t, data) == cdr.decode(t, ours[t])
        if t in cdr.STAMPED_TYPES:
            n = len(cdr.decode(t, data)['header']['frame_id']) + 1
            pad = slice(4 + 12 + n, 4 + 12 + n + (-(12 + n) % 8))
            assert data[:pad.start] == ours[t][:pad.start] and data[pad.stop:] == ours[t][pad.stop:]
        else:
            assert data == ours[t]


def test_message_definition_as_rosbag2_writes_it():
    """rosbag2's LocalMessageDefinitionSource: the .msg text, then each dependency once,
    sorted at each level, depth first, after 80 '=' and 'MSG: <name as in the .msg>'."""
    text = cdr.message_definition(cdr.POINT_STAMPED)
    blocks = text.split('\n' + '=' * 80 + '\n')
    assert blocks[0] == cdr.interface_file(cdr.POINT_STAMPED).read_text()
    names = [b.split('\n', 1)[0] for b in blocks[1:]]
    assert names == ['MSG: geometry_msgs/Point', 'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    for b in blocks[1:]:
        name, body = b.split('\n', 1)
        assert body == cdr.interface_file(name[len('MSG: '):]).read_text()
    assert cdr.message_definition(cdr.FLOAT64) == cdr.interface_file(cdr.FLOAT64).read_text()
    # the hash is rosidl's (the same string the recorder gets from discovery)
    assert cdr.type_hash(cdr.FLOAT64) == 'RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a'
    with pytest.raises(cdr.MessageTypeError, match='no share/nope_msgs/msg/X.msg'):
        cdr.message_definition('nope_msgs/msg/X')


def test_decode_arrays_agrees_with_one_by_one():
    datas = [cdr.encode_stamped(k * 5_000_000, 'world', k * 0.1, -k, 0.5) for k in range(50)]
    t, v = cdr.decode_arrays(cdr.POINT_STAMPED, datas)
    assert np.array_equal(t, np.arange(50) * 5_000_000)
    assert np.array_equal(v, np.array([cdr.values(cdr.POINT_STAMPED, d)[1:] for d in datas]))
    mixed = datas[:3] + [cdr.encode_stamped(1, 'w', 9.0, 8.0, 7.0)]      # unequal lengths: slow path
    t, v = cdr.decode_arrays(cdr.POINT_STAMPED, mixed)
    assert t[-1] == 1 and v[-1].tolist() == [9.0, 8.0, 7.0]


def test_fast_decoders_agree_with_decode_and_refuse_bad_buffers():
    """The nodes' per-message decoders (cdr.stamped_numbers, float64_value, clock_ns: a
    struct call for the leading fields) give decode()'s numbers for every frame_id length up to 17 (each
    padding case twice) and random values, and name the type and the fault of a short or
    big-endian buffer as decode() does."""
    rng = np.random.default_rng(8)
    for n in range(18):
        for _ in range(20):
            t = int(rng.integers(0, 2**31 * 10**9))
            x, y, z = rng.normal(scale=1e6, size=3)
            for type_name in cdr.STAMPED_TYPES:
                data = cdr.encode_stamped(t, 'f' * n, x, y, z)
                d = cdr.decode(type_name, data)
                xyz = d['point' if type_name == cdr.POINT_STAMPED else 'vector']
                assert cdr.stamped_numbers(data, type_name) == (t, xyz['x'], xyz['y'], xyz['z']) == (t, x, y, z)
                assert cdr.values(type_name, data) == (t, x, y, z)
            assert cdr.clock_ns(cdr.encode_clock(t)) == t == cdr.values(cdr.CLOCK, cdr.encode_clock(t))[0]
            assert cdr.float64_value(cdr.encode_float64(x)) == x == cdr.decode(cdr.FLOAT64, cdr.encode_float64(x))['data']
    good = cdr.encode_stamped(5, 'world', 1.0, 2.0, 3.0)
    big_endian = b'\x00\x00' + good[2:]
    cases = [(cdr.stamped_numbers, b'', 'CDR buffer of 0 bytes, need at least 16'),
             (cdr.stamped_numbers, good[:-1], f'CDR buffer of {len(good) - 1} bytes, need at least {len(good)}'),
             (cdr.stamped_numbers, big_endian, 'encapsulation 00000000 is not CDR little endian'),
             (cdr.float64_value, b'\x00\x01', 'Float64: CDR buffer of 2 bytes, need at least 12'),
             (cdr.float64_value, b'\x00\x00' + cdr.encode_float64(1.0)[2:], 'Float64: encapsulation'),
             (cdr.clock_ns, cdr.encode_clock(5)[:11], 'Clock: CDR buffer of 11 bytes, need at least 12'),
             (cdr.clock_ns, b'\x00\x00' + cdr.encode_clock(5)[2:], 'Clock: encapsulation')]
    for decoder, data, message in cases:
        with pytest.raises(cdr.CdrError, match=message):
            decoder(data)


# --- the bag of a run, read by others ------------------------------------------------------

def test_offline_bag_opens_with_rosbags_and_values_match(offline_bag, traj):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    n = len(traj.t)
    got = {}
    with AnyReader([offline_bag]) as r:                    # its typestore: from the bag's msgdefs
        # one message per topic and sample, and the plant's last /clock t_N
        assert {c.topic: c.msgcount for c in r.connections} == {
            recording.resolve_topic(rel): n + (rel == '/clock') for rel in recording.graph_topics('source_seeking')}
        for conn, t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            other = jazzy.deserialize_cdr(raw, conn.msgtype)      # the stock Jazzy type store
            got.setdefault(conn.topic, []).append((t, msg, other))
    h_ns = 5_000_000
    for topic, rows in got.items():
        assert [t for t, _, _ in rows] == [k * h_ns for k in range(n + (topic == '/clock'))], topic
    q = np.array([[m.point.x, m.point.y] for _, m, _ in got['/position']])
    q2 = np.array([[m.point.x, m.point.y] for _, _, m in got['/position']])
    f = np.array([[m.vector.x, m.vector.y] for _, m, _ in got['/force']])
    assert np.array_equal(q, traj.q) and np.array_equal(q2, traj.q) and np.array_equal(f, traj.f)
    for topic, key in (('/signal', 'y'), ('/eta', 'eta'), ('/signal_hp', 'y_hp')):
        assert np.array_equal([m.data for _, m, _ in got[topic]], traj.data[key])
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m, _ in got['/velocity']]
    assert stamps == [k * h_ns for k in range(n)]
    assert all(m.header.frame_id == 'world' for _, m, _ in got['/position'])
    assert [m.clock.sec * 10**9 + m.clock.nanosec for _, m, _ in got['/clock']] == stamps + [n * h_ns]


def test_offline_bag_opens_with_mcap_reader(offline_bag, traj):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    mcap_file = offline_bag / bag.mcap_name(offline_bag)
    with open(mcap_file, 'rb') as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()], validate_crcs=True)
        assert r.get_header().profile == 'ros2'
        s = r.get_summary()
        assert {sch.encoding for sch in s.schemas.values()} == {'ros2msg'}
        assert {ch.message_encoding for ch in s.channels.values()} == {'cdr'}
        assert all('offered_qos_profiles' in ch.metadata and ch.metadata['topic_type_hash'].startswith('RIHS01_')
                   for ch in s.channels.values())
        assert s.statistics.chunk_count == len(s.chunk_indexes) > 10
        assert all(ci.compression == 'zstd' and ci.message_index_length > 0 for ci in s.chunk_indexes)
        assert [m.name for m in r.iter_metadata()] == ['rosbag2']
        att = list(r.iter_attachments())
        assert [a.name for a in att] == ['scenario.yaml']
        q = [(m.log_time, d.point.x, d.point.y)
             for _, ch, m, d in r.iter_decoded_messages(topics=['/position'])]
    assert np.array_equal(np.array(q)[:, 1:], traj.q)
    # the stored scenario is the run's scenario
    sc = recording.load_scenario_yaml(att[0].data.decode(), 'x')
    assert sc.values == traj.scenario.values


def test_metadata_yaml_agrees_with_the_file(offline_bag):
    from mcap.reader import make_reader
    meta = yaml.safe_load((offline_bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap' and meta['ros_distro'] == 'jazzy'
    assert meta['relative_file_paths'] == [bag.mcap_name(offline_bag)]
    with open(offline_bag / meta['relative_file_paths'][0], 'rb') as fh:
        s = make_reader(fh).get_summary()
    channels = {ch.topic: ch for ch in s.channels.values()}
    listed = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert set(listed) == set(channels)
    for name, entry in listed.items():
        ch, tm = channels[name], entry['topic_metadata']
        assert tm['type'] == s.schemas[ch.schema_id].name
        assert tm['serialization_format'] == ch.message_encoding == 'cdr'
        assert tm['offered_qos_profiles'] == yaml.safe_load(ch.metadata['offered_qos_profiles'])
        assert tm['type_description_hash'] == ch.metadata['topic_type_hash'] == cdr.type_hash(tm['type'])
        assert entry['message_count'] == s.statistics.channel_message_counts[ch.id]
    assert meta['message_count'] == s.statistics.message_count == meta['files'][0]['message_count']
    assert meta['duration']['nanoseconds'] == s.statistics.message_end_time - s.statistics.message_start_time
    assert meta['starting_time']['nanoseconds_since_epoch'] == s.statistics.message_start_time
    assert meta['custom_data'] == {'esdi_ros.scenario': 'scenario.yaml'}


def test_qos_yaml_is_the_rosbag2_layout():
    """What rosbag2 (yaml-cpp) writes for a Fast DDS publisher on Jazzy, and v8 integers."""
    assert bag.qos_yaml([bag.QosProfile(durability='transient_local')]) == '\n'.join([
        '- history: unknown', '  depth: 0', '  reliability: reliable', '  durability: transient_local',
        '  deadline:', '    sec: 9223372036', '    nsec: 854775807', '  lifespan:', '    sec: 9223372036',
        '    nsec: 854775807', '  liveliness: automatic', '  liveliness_lease_duration:', '    sec: 9223372036',
        '    nsec: 854775807', '  avoid_ros_namespace_conventions: false'])
    v8 = bag.parse_qos('- {history: 1, depth: 5, reliability: 2, durability: 1, deadline: {sec: 0, nsec: 0}, '
                       'lifespan: {sec: 0, nsec: 0}, liveliness: 1, liveliness_lease_duration: {sec: 0, nsec: 0}, '
                       'avoid_ros_namespace_conventions: false}')
    assert v8 == [bag.QosProfile('keep_last', 5, 'best_effort', 'transient_local', (0, 0), (0, 0), 'automatic',
                                 (0, 0), False)]


def test_writer_refuses_to_overwrite(offline_bag, tmp_path):
    with pytest.raises(bag.BagExistsError, match='already exists; refusing to overwrite'):
        bag.BagWriter(offline_bag)
    (tmp_path / 'file').write_text('x')
    with pytest.raises(bag.BagExistsError):
        bag.BagWriter(tmp_path / 'file')


# --- crashes, torn files, disk full ---------------------------------------------------------

def _write_and_die(path, steps, chunk_size):
    """A child process that writes `steps` samples of 2 topics and kills itself (SIGKILL)."""
    code = f'''
import os, signal
from esdi_ros.core import bag, cdr
w = bag.BagWriter({str(path)!r}, chunk_size={chunk_size},
                  attachments={{'scenario.yaml': ('application/yaml', b'a: 1\\n')}})
w.add_topic('/clock', cdr.CLOCK)
w.add_topic('/position', cdr.POINT_STAMPED)
for k in range({steps}):
    t = k * 5_000_000
    w.write('/clock', t, cdr.encode_clock(t))
    w.write('/position', t, cdr.encode_stamped(t, 'world', float(k), 0.0, 0.0))
os.kill(os.getpid(), signal.SIGKILL)
'''
    r = subprocess.run([sys.executable, '-c', code], capture_output=True)
    assert r.returncode == -signal.SIGKILL, r.stderr.decode()


def _assert_prefix(reader, topic, decode):
    """The messages of `topic` are samples 0, 1, ..., n-1 (nothing inside is missing)."""
    msgs = reader.topic_messages(topic)
    ks = [decode(m[bag.DATA]) for m in msgs]
    assert ks == list(range(len(ks)))
    return len(ks)


def test_sigkill_loses_at_most_the_last_chunk_and_repair_finishes_the_bag(tmp_path):
    path = tmp_path / 'killed'
    steps = 3000
    _write_and_die(path, steps, chunk_size=4096)
    assert not (path / 'metadata.yaml').exists()
    r = bag.BagReader(path)                                 # reads what is there, no repair needed
    assert not r.complete and any('not finished' in n for n in r.notes)
    n = _assert_prefix(r, '/position', lambda d: int(cdr.values(cdr.POINT_STAMPED, d)[1]))
    assert _assert_prefix(r, '/clock', lambda d: cdr.leading_time_ns(d) // 5_000_000) >= n
    # one chunk is 4096 B uncompressed, ~60 B per message: at most ~70 samples lost
    assert steps - 80 <= n < steps
    assert r.attachment('scenario.yaml') == b'a: 1\n'
    rep = bag.repair(path)
    assert rep.metadata_written and not rep.was_complete
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    with open(path / bag.mcap_name(path), 'rb') as fh:
        mr = make_reader(fh, validate_crcs=True)
        assert mr.get_summary().statistics.channel_message_counts[2] == n
        assert sum(1 for _ in mr.iter_messages()) == r.message_count
        assert [m.name for m in mr.iter_metadata()] == ['rosbag2']
    with AnyReader([path]) as ar:
        assert {c.topic: c.msgcount for c in ar.connections}['/position'] == n
    assert bag.BagReader(path).complete
    assert 'nothing to repair' in str(bag.repair(path))


def test_torn_files_read_and_repair_at_every_kind_of_cut(offline_bag, tmp_path):
    """Cut a finished file inside the data section -- in a chunk, between records, inside
    a message index -- and check: the reader gives a prefix of every topic, and after
    repair mcap (with CRCs) and rosbags read exactly that."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    src = offline_bag / bag.mcap_name(offline_bag)
    full = bag.BagReader(offline_bag)
    s = bag.scan(src)
    c = s.chunks[len(s.chunks) // 2]
    idx = min(c.index_offsets.values())
    cuts = {'inside a chunk': c.offset + c.length // 2, 'after a chunk': c.offset + c.length,
            'inside the message indexes': idx + 20, 'after the indexes': c.offset + c.length + c.index_length,
            'inside the header of a record': c.offset + 5}
    blob = src.read_bytes()
    for what, cut in cuts.items():
        d = tmp_path / what.replace(' ', '_')
        d.mkdir()
        (d / 'x.mcap').write_bytes(blob[:cut])
        r = bag.BagReader(d)
        assert not r.complete, what
        for topic in full.topics:
            mine = [m[bag.DATA] for m in r.topic_messages(topic)]
            assert mine == [m[bag.DATA] for m in full.topic_messages(topic)][:len(mine)], (what, topic)
        kept = r.message_count
        assert 0 < kept < full.message_count
        bag.repair(d)
        with open(d / 'x.mcap', 'rb') as fh:
            mr = make_reader(fh, validate_crcs=True)
            assert sum(1 for _ in mr.iter_messages()) == kept == mr.get_summary().statistics.message_count, what
            assert all(ci.message_index_length > 0 for ci in mr.get_summary().chunk_indexes), what
        with AnyReader([d]) as ar:
            assert sum(1 for _ in ar.messages()) == kept, what


def test_disk_full_is_a_clear_error_and_keeps_what_was_written(tmp_path, monkeypatch):
    """The sink fails with ENOSPC in the middle of a chunk write: BagWriteError says so,
    the torn write is cut and the file finished in place, readable by mcap."""
    from mcap.reader import make_reader
    budget = {'bytes': 30_000}
    real = bag._Sink.write

    def write(self, data):
        if self.committed + len(data) > budget['bytes']:
            budget['bytes'] = 10**9                   # the salvage may write its summary
            os.write(self.fd, bytes(data[:100]))      # a torn record on disk
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data)
    monkeypatch.setattr(bag._Sink, 'write', write)
    path = tmp_path / 'full'
    w = bag.BagWriter(path, chunk_size=2048)
    w.add_topic('/signal', cdr.FLOAT64)
    with pytest.raises(bag.BagWriteError, match='No space left on device') as err:
        for k in range(100_000):
            w.write('/signal', k, cdr.encode_float64(float(k)))
    assert 'the bag was finished with the' in str(err.value)
    with pytest.raises(bag.BagWriteError):            # the writer stays failed
        w.write('/signal', 0, cdr.encode_float64(0.0))
    r = bag.BagReader(path)
    assert r.complete and (path / 'metadata.yaml').is_file()
    vals = [cdr.values(cdr.FLOAT64, m[bag.DATA])[0] for m in r.topic_messages('/signal')]
    # the failing write may be the message indexes after a complete chunk holding message k
    assert vals == [float(k) for k in range(len(vals))] and 0 < len(vals) <= k + 1
    assert f'finished with the {len(vals)} messages' in str(err.value)
    with open(path / bag.mcap_name(path), 'rb') as fh:
        assert sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages()) == len(vals)


def test_reader_errors_are_one_line(tmp_path):
    with pytest.raises(bag.BagError, match='no such bag'):
        bag.BagReader(tmp_path / 'nope')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(bag.BagError, match='no .mcap file'):
        bag.BagReader(tmp_path / 'empty')
    (tmp_path / 'bad.mcap').write_bytes(b'not an mcap file at all')
    with pytest.raises(bag.BagError, match='not an MCAP file'):
        bag.BagReader(tmp_path / 'bad.mcap')
