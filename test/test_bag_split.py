"""Bags split over several MCAP files (issue 11, item 4): the writer splits as rosbag2 does
(by size on disk, by log-time duration), every file is a complete MCAP file, metadata.yaml
lists them; the reader, rosbags, esdi check / plot / replay / bag info read them; esdi bag
convert; a crash leaves the earlier files complete and esdi bag repair finishes the last."""
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from esdi_ros import cli
from esdi_ros.core import bag, cdr, checks, recording, scenario, simulate

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent
H_NS = 5_000_000
# 2 s of Fig. 4 (a = 1): samples k = 0..399 at t_k = k h, h = 5 ms, x 7 topics, and /clock t_N:
# 2801 messages; chunks of 4096 B uncompressed (~1.1 kB with zstd) give many chunks per file
SHORT = ['plant.duration=2.0']
SIZE = 20_000


@pytest.fixture(scope='module')
def traj():
    return simulate.run_digital(scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml', SHORT))


@pytest.fixture(scope='module')
def bags(traj, tmp_path_factory):
    d = tmp_path_factory.mktemp('split')
    recording.write_trajectory(d / 'one', traj, chunk_size=4096)
    recording.write_trajectory(d / 'by_size', traj, chunk_size=4096, max_bag_size=SIZE)
    recording.write_trajectory(d / 'by_time', traj, chunk_size=4096, max_bag_duration=0.5)
    return d


def _meta(path):
    return yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']


def _check_files(path):
    """Each file alone, by the mcap library (CRCs checked): summary statistics equal
    metadata.yaml's entry; every channel and schema; the attachment in the first file
    only.  The bag's totals are the sums.  Returns the entries and the summaries."""
    from mcap.reader import make_reader
    meta = _meta(path)
    names = [bag.mcap_name(path, i) for i in range(len(meta['files']))]
    assert meta['relative_file_paths'] == names == [f['path'] for f in meta['files']]
    assert sorted(p.name for p in path.glob('*.mcap')) == sorted(names)
    sums = []
    for i, f in enumerate(meta['files']):
        with open(path / f['path'], 'rb') as fh:
            r = make_reader(fh, validate_crcs=True)
            s = r.get_summary()
            n = sum(1 for _ in r.iter_messages())
            att = [a.name for a in r.iter_attachments()]
            [rosbag2] = [m for m in r.iter_metadata() if m.name == 'rosbag2']
        st = s.statistics
        assert n == st.message_count == f['message_count'] > 0
        assert f['starting_time']['nanoseconds_since_epoch'] == st.message_start_time
        assert f['duration']['nanoseconds'] == st.message_end_time - st.message_start_time
        assert len(s.channels) == 7 and len(s.schemas) == 4
        assert att == (['scenario.yaml'] if i == 0 else [])
        own = yaml.safe_load(rosbag2.metadata['serialized_metadata'])       # the file describes itself
        assert own['relative_file_paths'] == [f['path']] and own['message_count'] == n
        sums.append(s)
    assert meta['message_count'] == sum(f['message_count'] for f in meta['files']) == 2801
    for t in meta['topics_with_message_count']:
        ids = [{c.topic: c.id for c in s.channels.values()}[t['topic_metadata']['name']] for s in sums]
        assert t['message_count'] == sum(s.statistics.channel_message_counts.get(i, 0) for s, i in zip(sums, ids))
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in meta['files']]
    ends = [s + f['duration']['nanoseconds'] for s, f in zip(starts, meta['files'])]
    assert meta['starting_time']['nanoseconds_since_epoch'] == starts[0] == 0
    assert meta['duration']['nanoseconds'] == max(ends) == 400 * H_NS
    return meta['files'], sums


def test_split_by_size(bags):
    """A file ends at the first chunk boundary at or after max_bag_size bytes."""
    path = bags / 'by_size'
    files, _ = _check_files(path)
    assert len(files) >= 4
    for f in files[:-1]:
        s = bag.scan(path / f['path'])
        ends = [c.offset + c.length + c.index_length for c in s.chunks]
        assert ends[-2] < SIZE <= ends[-1], f['path']
    # the log times of the files follow each other (one writer, messages in time order)
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files]
    assert starts == sorted(starts)


def test_split_by_duration(bags):
    """rosbag2's rule: a new file before a message more than 0.5 s after the file's first:
    [0, 0.5], [0.505, 1.005], [1.01, 1.51], [1.515, 2.0] s."""
    files, _ = _check_files(bags / 'by_time')
    assert [f['starting_time']['nanoseconds_since_epoch'] for f in files] == [0, 101 * H_NS, 202 * H_NS, 303 * H_NS]
    assert [f['duration']['nanoseconds'] for f in files] == [100 * H_NS] * 3 + [97 * H_NS]
    assert [f['message_count'] for f in files] == [707, 707, 707, 97 * 7 + 1]


def test_split_by_size_or_duration_whichever_comes_first(traj, bags, tmp_path):
    recording.write_trajectory(tmp_path / 'b', traj, chunk_size=4096, max_bag_size=SIZE, max_bag_duration=0.3)
    files, _ = _check_files(tmp_path / 'b')
    for f in files[:-1]:
        s = bag.scan(tmp_path / 'b' / f['path'])
        ends = [c.offset + c.length + c.index_length for c in s.chunks]
        assert ends[-2] < SIZE and f['duration']['nanoseconds'] <= 300_000_000
        assert ends[-1] >= SIZE or f['duration']['nanoseconds'] == 300_000_000     # the limit that cut it
    assert len(files) > len(_meta(bags / 'by_size')['files'])


def _same_messages(a, b):
    ma = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in a.messages()]
    mb = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in b.messages()]
    return ma == mb


@pytest.mark.parametrize('name', ['by_size', 'by_time'])
def test_reader_reassembles_the_run(bags, traj, name):
    one, split = bag.BagReader(bags / 'one'), bag.BagReader(bags / name)
    assert split.complete and split.notes == [] and len(split.files) == len(split.mcap_paths) >= 4
    assert _same_messages(one, split)
    assert {n: t.message_count for n, t in split.topics.items()} == {n: t.message_count for n, t in one.topics.items()}
    run = recording.read_run(bags / name)
    assert run.scenario is not None and run.scenario.values == traj.scenario.values
    assert np.array_equal(run['position'].values[:, :2], traj.q) and np.array_equal(run['force'].values[:, :2], traj.f)
    assert checks.compare_runs(recording.read_run(bags / 'one'), run, 0.0)['passed']
    rep = checks.check_run(run, expect='any')
    assert rep['checks']['messages'] and rep['complete']


def test_rosbags_reads_the_split_bag(bags):
    from rosbags.highlevel import AnyReader
    got = {}
    for name in ('one', 'by_size', 'by_time'):
        with AnyReader([bags / name]) as r:
            counts = {c.topic: c.msgcount for c in r.connections}
            got[name] = (counts, [(c.topic, t, raw) for c, t, raw in r.messages()])
            pos = [r.deserialize(raw, c.msgtype).point.x for c, t, raw in r.messages() if c.topic == '/position']
            assert len(pos) == 400
    assert got['by_size'][0] == got['one'][0] == {**{t: 400 for t in got['one'][0]}, '/clock': 401}
    for name in ('by_size', 'by_time'):
        assert got[name][1] == got['one'][1], name


def test_esdi_bag_info_check_plot_read_a_split_bag(bags, capsys, tmp_path):
    path = str(bags / 'by_time')
    assert cli.main(['bag', 'info', path]) == 0
    out = capsys.readouterr().out
    assert '2801 messages' in out and 'files: 4 (split)' in out and 'by_time_3.mcap' in out and 'note' not in out
    assert cli.main(['bag', 'info', path, '--json']) == 0
    import json
    rep = json.loads(capsys.readouterr().out)
    assert [f['messages'] for f in rep['files']] == [707, 707, 707, 680]
    assert cli.main(['check', path, '--expect', 'any']) == 0
    assert 'no gaps, duplicates or off-grid times' in capsys.readouterr().out
    assert cli.main(['plot', path, '--out', str(tmp_path / 'p.png'), '--grid', '16']) == 0
    assert (tmp_path / 'p.png').stat().st_size > 10_000
    assert cli.main(['bag', 'compare', str(bags / 'one'), path, '--tolerance', '0']) == 0


# --- convert --------------------------------------------------------------------------------

def test_convert_topics_window_compression_and_resplit(bags, tmp_path, capsys):
    out = tmp_path / 'c'
    assert cli.main(['bag', 'convert', str(bags / 'by_size'), str(out), '--topics', '/position', '/clock',
                     '--start', '0.5', '--end', '1.5', '--compression', 'lz4', '--max-bag-duration', '0.25']) == 0
    assert 'wrote' in capsys.readouterr().out
    src, c = bag.BagReader(bags / 'one'), bag.BagReader(out)
    want = [(m.topic, m.log_time, m.data) for m in src.messages(['/position', '/clock'])
            if 500_000_000 <= m.log_time <= 1_500_000_000]
    assert [(m.topic, m.log_time, m.data) for m in c.messages()] == want and len(want) == 2 * 201
    assert set(c.topics) == {'/position', '/clock'}
    assert {s.chunk.compression for p in c.mcap_paths for s in bag.scan(p).chunks} == {'lz4'}
    meta = _meta(out)
    assert len(meta['files']) == 4 and [f['message_count'] for f in meta['files']] == [102, 102, 102, 96]
    assert meta['custom_data'] == _meta(bags / 'one')['custom_data'] == {'esdi_ros.scenario': 'scenario.yaml'}
    assert c.attachment('scenario.yaml') == src.attachment('scenario.yaml') is not None
    assert (out / 'scenario.yaml').read_bytes() == src.attachment('scenario.yaml')
    # a split bag back into one file: the same bag as the unsplit one, compression kept (zstd)
    bag.convert(bags / 'by_time', tmp_path / 'joined')
    j = bag.BagReader(tmp_path / 'joined')
    assert len(j.mcap_paths) == 1 and j.compression == 'zstd' and _same_messages(j, src)
    assert checks.compare_runs(recording.read_run(bags / 'one'), recording.read_run(tmp_path / 'joined'), 0.0)['passed']


@pytest.mark.parametrize('argv, message', [
    (['--max-bag-size', '-5'], '--max-bag-size -5: expected 0 (no split) or a whole number of bytes >= 1024'),
    (['--max-bag-size', '100'], '--max-bag-size 100: expected 0 (no split)'),
    (['--max-bag-duration', '-1'], '--max-bag-duration -1.0: expected 0 (no split) or a duration > 0 s'),
    (['--max-bag-duration', 'nan'], '--max-bag-duration nan: expected 0'),
    (['--start', '1.5', '--end', '0.5'], '--start 1.5: expected at most end = 0.5'),
    (['--start', '-1'], '--start -1.0: expected a log time >= 0 s'),
    (['--topics', '/nope', '/clock'], '--topics /nope: not in'),
    (['--start', '5'], 'no message with log time in [5, end] s (the bag spans 0 .. 2 s)'),
    (['--chunk-size', '10'], '--chunk-size 10: expected a number of bytes >= 1024'),
])
def test_convert_refuses_bad_input_in_one_line(bags, tmp_path, capsys, argv, message):
    out = tmp_path / 'c'
    assert cli.main(['bag', 'convert', str(bags / 'by_time'), str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith('esdi bag: error: ') and message in err and err.count('\n') == 1, err
    assert not out.exists()


def test_convert_refuses_an_existing_output_and_a_missing_input(bags, tmp_path, capsys):
    assert cli.main(['bag', 'convert', str(bags / 'by_time'), str(bags / 'one')]) == 2
    assert 'already exists; refusing to overwrite' in capsys.readouterr().err
    assert cli.main(['bag', 'convert', str(tmp_path / 'nope'), str(tmp_path / 'c')]) == 2
    assert 'no such bag' in capsys.readouterr().err and not (tmp_path / 'c').exists()


def test_run_refuses_bad_split_limits_before_starting(tmp_path, capsys):
    cfg = str(ROOT / 'config' / 'fig4_disk_a1.yaml')
    assert cli.main(['run', cfg, '--bag', str(tmp_path / 'b'), '--max-bag-size', '-1']) == 2
    assert capsys.readouterr().err.strip() == ('esdi run: error: --max-bag-size -1: expected 0 (no split) or a '
                                               'whole number of bytes >= 1024')
    assert cli.main(['run', cfg, '--max-bag-duration', '10']) == 2
    assert '--max-bag-duration splits a recording: give --bag' in capsys.readouterr().err
    assert not (tmp_path / 'b').exists()
    with pytest.raises(bag.ParameterError, match='max_bag_size = 1023'):
        bag.BagWriter(tmp_path / 'w', max_bag_size=1023)
    assert not (tmp_path / 'w').exists()


def test_split_directory_without_metadata_and_stray_files(bags, tmp_path):
    """Without metadata.yaml the files are taken in index order (_10 after _9); other
    .mcap names beside them are refused; a file metadata.yaml lists must exist."""
    import shutil
    d = tmp_path / 'renamed'
    shutil.copytree(bags / 'by_time', d)
    (d / 'metadata.yaml').unlink()
    r = bag.BagReader(d)                 # the files keep their old name by_time_<i>.mcap
    assert [p.name for p in r.mcap_paths] == [f'by_time_{i}.mcap' for i in range(4)]
    assert r.notes == ['metadata.yaml is missing'] and _same_messages(r, bag.BagReader(bags / 'one'))
    (d / 'other.mcap').write_bytes((d / 'by_time_0.mcap').read_bytes())
    with pytest.raises(bag.BagError, match='several .mcap files .* not the files <name>_0.mcap'):
        bag.BagReader(d)
    e = tmp_path / 'lost'
    shutil.copytree(bags / 'by_time', e)
    (e / 'by_time_2.mcap').unlink()
    with pytest.raises(bag.BagError, match='metadata.yaml lists by_time_2.mcap, which is missing'):
        bag.BagReader(e)


# --- faults -----------------------------------------------------------------------------------

def _write_split_and_die(path, steps):
    code = f'''
import os, signal
from esdi_ros.core import bag, cdr
w = bag.BagWriter({str(path)!r}, chunk_size=4096, max_bag_size=16384,
                  attachments={{'scenario.yaml': ('application/yaml', b'a: 1\\n')}})
w.add_topic('/clock', cdr.CLOCK)
w.add_topic('/position', cdr.POINT_STAMPED)
for k in range({steps}):
    t = k * {H_NS}
    w.write('/clock', t, cdr.encode_clock(t))
    w.write('/position', t, cdr.encode_stamped(t, 'world', float(k), 0.0, 0.0))
os.kill(os.getpid(), signal.SIGKILL)
'''
    r = subprocess.run([sys.executable, '-c', code], capture_output=True)
    assert r.returncode == -signal.SIGKILL, r.stderr.decode()


def _positions(reader):
    return [int(cdr.values(cdr.POINT_STAMPED, m[bag.DATA])[1]) for m in reader.topic_messages('/position')]


def test_sigkill_of_a_splitting_writer_keeps_the_earlier_files_and_repair_finishes_the_last(tmp_path):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    path = tmp_path / 'killed'
    _write_split_and_die(path, 5000)
    files = sorted(path.glob('*.mcap'), key=lambda p: int(p.stem.rsplit('_', 1)[1]))
    assert len(files) >= 3 and not (path / 'metadata.yaml').exists()
    for f in files[:-1]:                       # finished at the rollover: complete on their own
        with open(f, 'rb') as fh:
            assert make_reader(fh, validate_crcs=True).get_summary().statistics.message_count > 0
    assert not bag.scan(files[-1]).complete
    r = bag.BagReader(path)
    assert not r.complete and any(n.startswith(f'{files[-1].name}: the MCAP file was not finished') for n in r.notes)
    ks = _positions(r)
    assert ks == list(range(len(ks))) and 5000 - 80 <= len(ks) < 5000      # at most the last chunk lost
    rep = bag.repair(path)
    assert rep.metadata_written and [f[0] for f in rep.finished] == [files[-1].name] and rep.files == len(files)
    assert f'finished {files[-1].name} in place' in str(rep)
    meta = _meta(path)
    assert meta['relative_file_paths'] == [f.name for f in files] and meta['message_count'] == r.message_count
    assert meta['custom_data'] == {'esdi_ros.scenario': 'scenario.yaml'}
    with AnyReader([path]) as ar:
        assert {c.topic: c.msgcount for c in ar.connections}['/position'] == len(ks)
        assert sum(1 for _ in ar.messages()) == r.message_count
    again = bag.BagReader(path)
    assert again.complete and again.notes == [] and _positions(again) == ks
    assert 'nothing to repair' in str(bag.repair(path))


@pytest.mark.parametrize('where', ['inside a chunk', 'inside the summary', 'only the magic', 'empty'])
def test_repair_of_a_truncated_last_file(bags, tmp_path, where):
    """The last file of a finished split bag cut short: the reader reads every file (a
    note names the cut one and metadata.yaml's stale count), repair finishes it in place
    (or drops it if no header is left) and rewrites metadata.yaml; mcap and rosbags
    then read exactly what is left."""
    import shutil
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    d = tmp_path / 'b'
    shutil.copytree(bags / 'by_size', d)
    names = _meta(d)['relative_file_paths']
    last = d / names[-1]
    s = bag.scan(last)
    cut = {'inside a chunk': s.chunks[-1].offset + s.chunks[-1].length // 2, 'inside the summary': s.data_end + 100,
           'only the magic': 8, 'empty': 0}[where]
    last.write_bytes(last.read_bytes()[:cut])
    full = bag.BagReader(bags / 'by_size')
    if where in ('only the magic', 'empty'):
        if where == 'empty':
            with pytest.raises(bag.BagError, match='not an MCAP file'):
                bag.BagReader(d)
        rep = bag.repair(d)
        assert rep.removed == [(names[-1], cut)] and not last.exists() and f'removed {names[-1]}' in str(rep)
        assert _meta(d)['relative_file_paths'] == names[:-1]
        kept = sum(f.message_count for f in full.files[:-1])
    else:
        r = bag.BagReader(d)
        assert not r.complete and any(n.startswith(f'{names[-1]}: the MCAP file was not finished') for n in r.notes)
        if where == 'inside a chunk':
            assert any('metadata.yaml says' in n for n in r.notes)
        kept = r.message_count
        rep = bag.repair(d)
        assert [f[0] for f in rep.finished] == [names[-1]] and rep.metadata_written
    r = bag.BagReader(d)
    assert r.complete and r.notes == [] and r.message_count == kept == _meta(d)['message_count']
    for topic in full.topics:                  # a prefix of every topic
        mine = [m[bag.DATA] for m in r.topic_messages(topic)]
        assert mine == [m[bag.DATA] for m in full.topic_messages(topic)][:len(mine)]
    for name in _meta(d)['relative_file_paths']:
        with open(d / name, 'rb') as fh:
            mr = make_reader(fh, validate_crcs=True)
            assert sum(1 for _ in mr.iter_messages()) == mr.get_summary().statistics.message_count
            assert sum(1 for m in mr.iter_metadata() if m.name == 'rosbag2') == 1
    with AnyReader([d]) as ar:
        assert sum(1 for _ in ar.messages()) == kept
    assert 'nothing to repair' in str(bag.repair(d))


def test_disk_full_at_a_rollover_keeps_the_finished_files(tmp_path, monkeypatch):
    """ENOSPC when the next file is created: the writer stops with BagWriteError, the
    files before are complete and metadata.yaml lists them."""
    real = bag._Sink.__init__

    def sink(self, path, fsync=False):
        if path.name.endswith('_2.mcap'):
            raise OSError(28, os.strerror(28))
        real(self, path, fsync)
    monkeypatch.setattr(bag._Sink, '__init__', sink)
    w = bag.BagWriter(tmp_path / 'b', chunk_size=2048, max_bag_size=4096)
    w.add_topic('/signal', cdr.FLOAT64)
    with pytest.raises(bag.BagWriteError, match='No space left on device') as err:
        for k in range(100_000):
            w.write('/signal', k, cdr.encode_float64(float(k)))
    assert 'the bag was finished with the' in str(err.value)
    r = bag.BagReader(tmp_path / 'b')
    assert r.complete and [p.name for p in r.mcap_paths] == ['b_0.mcap', 'b_1.mcap']
    vals = [cdr.values(cdr.FLOAT64, m[bag.DATA])[0] for m in r.topic_messages('/signal')]
    assert vals == [float(i) for i in range(k)]          # every message before the failing one


# --- ROS -----------------------------------------------------------------------------------

@pytest.mark.ros
def test_esdi_run_records_a_split_bag_that_check_and_replay_accept(tmp_path):
    out = tmp_path / 'ros'
    cmd = [str(BIN / 'esdi'), 'run', str(ROOT / 'config' / 'fig4_disk_a1.yaml'), '--duration', '2', '--bag', str(out),
           '--max-bag-size', '1048576', '--max-bag-duration', '0.5', '--no-progress']
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    assert 'messages: 7 topics, 400 .. 401 each, no gaps, duplicates or off-grid times' in r.stdout
    meta = _meta(out)
    assert meta['message_count'] == 2801 and len(meta['files']) in (4, 5)
    files, _ = _check_files(out)
    # in arrival order a message of step k can come after /clock k+1 (so a file may begin a
    # step before the one that opened it), but no file spans more than 0.5 s
    assert all(f['duration']['nanoseconds'] <= 100 * H_NS for f in files), files
    # esdi check (in this process: the imports are paid already) and the offline bag of the same run
    assert cli.main(['check', str(out), '--expect', 'any', '--resimulate']) == 0
    run = recording.read_run(out)
    recording.write_trajectory(tmp_path / 'offline', simulate.run_digital(run.scenario))
    assert checks.compare_runs(recording.read_run(tmp_path / 'offline'), run)['passed']
    env = {**os.environ, 'ROS_DOMAIN_ID': str(100 + os.getpid() % 100), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    rp = subprocess.run([str(BIN / 'esdi'), 'replay', str(out), '--rate', '100', '--topics', '/position'],
                        capture_output=True, text=True, timeout=60, env=env)
    assert rp.returncode == 0 and 'played 400 messages' in rp.stderr, rp.stderr


@pytest.mark.ros
def test_recorder_refuses_a_bad_split_size(tmp_path):
    rec = subprocess.run([str(BIN / 'recorder'), '--ros-args', '-p', f'bag:={tmp_path / "b"}',
                          '-p', 'max_bag_size:=100'], capture_output=True, text=True, timeout=60)
    assert rec.returncode == 2, rec.stderr
    assert 'recorder: error: max_bag_size = 100: expected 0 (no split) or a whole number of bytes >= 1024' in rec.stderr
    assert 'Traceback' not in rec.stderr and not (tmp_path / 'b').exists()
