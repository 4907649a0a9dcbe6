"""The core's storage layer, read from the import statements (``ast``; nothing is imported
for that check) and used on a bag of no graph:

* ``esdi_ros/core/bag.py`` (rosbag2/MCAP storage) knows no graph and no scenario: it
  imports neither ``esdi_ros.core.scenario`` nor ``esdi_ros.core.graphs`` nor
  ``esdi_ros.core.recording`` (the graphs' bags, on top of it) -- anywhere in the file,
  also inside functions, also dynamically;
* its attachments are generic: any names, read back by name, all copied by ``rewrite``,
  named in metadata.yaml by ``repair`` as by the writer.
"""
import ast
import pathlib
import subprocess
import sys

import pytest
import yaml

from esdi_ros.core import bag, cdr
from test_layers import imports

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORE = ROOT / 'esdi_ros' / 'core'
#: what the storage must not know
FORBIDDEN = ('esdi_ros.core.scenario', 'esdi_ros.core.graphs', 'esdi_ros.core.recording')


def imported_modules(path: pathlib.Path) -> set:
    """The modules ``path`` imports (absolute names), anywhere in the file, relative imports
    resolved against esdi_ros.core (the reader of test_layers.py)."""
    return imports(path, 'esdi_ros.core')


def _forbidden(path) -> list:
    return sorted(m for m in imported_modules(path)
                  if any(m == f or m.startswith(f + '.') for f in FORBIDDEN))


def test_the_storage_imports_no_graph_no_scenario_no_recording():
    bad = _forbidden(CORE / 'bag.py')
    assert not bad, f'esdi_ros/core/bag.py is storage only; it imports {bad} (move that to recording.py)'


def test_importing_the_storage_loads_no_graph_no_scenario():
    """The same at run time: a fresh interpreter that imports bag has loaded none of
    them."""
    code = ('import sys, esdi_ros.core.bag as b; b.BagReader; '
            "print(sorted(m for m in sys.modules if m.startswith('esdi_ros')))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True).stdout
    loaded = ast.literal_eval(out.strip())
    assert 'esdi_ros.core.bag' in loaded and not set(loaded) & set(FORBIDDEN), loaded


def test_the_import_reader_sees_nested_relative_and_dynamic_imports(tmp_path):
    f = tmp_path / 'probe.py'
    f.write_text('from . import cdr\ndef f():\n    from . import graphs\n    from .scenario import load\n'
                 "    import esdi_ros.core.recording\n    importlib.import_module('esdi_ros.core.scenario')\n")
    got = imported_modules(f)
    assert {'esdi_ros.core.cdr', 'esdi_ros.core.graphs', 'esdi_ros.core.scenario', 'esdi_ros.core.scenario.load',
            'esdi_ros.core.recording'} <= got
    assert _forbidden(f) == ['esdi_ros.core.graphs', 'esdi_ros.core.recording', 'esdi_ros.core.scenario',
                             'esdi_ros.core.scenario.load']
    # the recording sits on the storage (and may know the graphs)
    assert 'esdi_ros.core.bag' in imported_modules(CORE / 'recording.py')


def test_attachments_are_generic(tmp_path):
    """Two attachments of no particular meaning: stored in the MCAP file and beside it,
    named in custom_data after the writer's entries, read back by name, all copied by
    rewrite, and named the same way by repair of a torn copy."""
    att = {'notes.txt': ('text/plain', b'hello\n'), 'blob.bin': ('application/octet-stream', bytes(range(256)))}
    path = tmp_path / 'b'
    with bag.BagWriter(path, attachments=att, custom_data={'x': '1'}, chunk_size=256) as w:
        w.add_topic('/clock', cdr.CLOCK)
        for k in range(200):
            w.write('/clock', k, cdr.encode_clock(k))
    meta = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data'] == {'x': '1', 'esdi_ros.notes': 'notes.txt', 'esdi_ros.blob': 'blob.bin'}
    assert (path / 'notes.txt').read_bytes() == b'hello\n' and (path / 'blob.bin').read_bytes() == bytes(range(256))
    r = bag.BagReader(path)
    assert list(r.attachments) == ['notes.txt', 'blob.bin']
    assert r.attachment('notes.txt') == b'hello\n' and r.attachment('blob.bin') == bytes(range(256))
    assert r.attachment('scenario.yaml') is None and r.attachment('metadata.yaml') is None
    # rewrite copies every attachment, media types included
    bag.rewrite(r, tmp_path / 'c', r.messages())
    c = bag.BagReader(tmp_path / 'c')
    assert {n: (a.media_type, bytes(a.data)) for n, a in c.attachments.items()} == att
    assert c.message_count == r.message_count
    # a torn copy (no metadata.yaml): repair names the attachments as the writer did
    torn = tmp_path / 'torn'
    torn.mkdir()
    blob = (path / bag.mcap_name(path)).read_bytes()
    (torn / 'x.mcap').write_bytes(blob[:len(blob) // 2])
    rep = bag.repair(torn)
    assert rep.metadata_written and not rep.was_complete
    meta = yaml.safe_load((torn / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data'] == {'esdi_ros.notes': 'notes.txt', 'esdi_ros.blob': 'blob.bin'}
    assert bag.BagReader(torn).attachment('notes.txt') == b'hello\n'


def test_an_attachment_cannot_overwrite_the_bag(tmp_path):
    for name in ('metadata.yaml', 'x.mcap', '../escape', 'a/b', '', '.'):
        with pytest.raises(bag.BagError, match='attachment'):
            bag.BagWriter(tmp_path / 'b', attachments={name: ('text/plain', b'')})
        assert not (tmp_path / 'b').exists()          # refused before anything is written
