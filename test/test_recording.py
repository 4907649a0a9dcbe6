"""The graphs' bags follow the graph description (esdi_ros.core.recording over
esdi_ros.core.graphs): a toy graph entry -- source seeking with one more per-step topic,
``signal_copy`` (the sensor's y once more) -- changes what the offline bag of a
trajectory holds, what read_run reads back and the recorder's default topics, with no
other table to edit.  Offline: no ROS process."""
import dataclasses
import pathlib

import numpy as np
import pytest

from esdi_ros.core import bag, cdr, graphs, recording, scenario, simulate
from esdi_ros.core.errors import ParameterError

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def toy(monkeypatch):
    """graphs.GRAPHS with an extra entry 'toy': source seeking plus ``signal_copy``."""
    ss = graphs.GRAPHS['source_seeking']
    signal = ss.topic('signal')
    topics = list(ss.topics)
    topics.insert(topics.index(signal) + 1, dataclasses.replace(signal, name='signal_copy', subscribers=()))
    spec = dataclasses.replace(ss, name='toy', title='toy graph (test)', topics=tuple(topics))
    monkeypatch.setattr(graphs, 'GRAPHS', {**graphs.GRAPHS, 'toy': spec})
    # the loader's list of graph names is fixed when it is imported: let it take the toy one
    esdi = scenario.ESDI_SPECS[0]
    monkeypatch.setattr(scenario, 'ESDI_SPECS', [dataclasses.replace(esdi, choices=(*esdi.choices, 'toy')),
                                                 *scenario.ESDI_SPECS[1:]])
    return spec


@pytest.fixture(scope='module')
def ss_traj():
    sc = scenario.load(ROOT / 'config' / 'fig4_disk_a1.yaml', ['plant.duration=1.0'])
    return simulate.run_digital(sc, duration=1.0)


def _toy_traj(tr):
    return dataclasses.replace(tr, scenario=dataclasses.replace(tr.scenario, graph='toy'))


def test_the_topics_table_is_the_graph_description(toy):
    want = {t.name: (t.type, t.key) for t in toy.step_topics}
    assert list(recording.graph_topics('toy')) == ['/clock', 'position', 'velocity', 'signal', 'signal_copy',
                                                   'eta', 'signal_hp', 'force']
    assert recording.graph_topics('toy') == want == recording.TOPICS['toy']
    assert recording.graph_topics('toy')['signal_copy'] == (cdr.FLOAT64, 'y')
    assert set(recording.TOPICS) == set(graphs.GRAPHS) and 'toy' in recording.TOPICS
    # the shipped graphs: their per-step topics, in step order
    for name, spec in graphs.GRAPHS.items():
        assert list(recording.graph_topics(name)) == [t.name for t in spec.step_topics]
    assert 'signal_copy' not in recording.graph_topics('source_seeking')
    with pytest.raises(ParameterError, match="graph 'nope'"):
        recording.graph_topics('nope')


def test_offline_bag_and_read_run_follow_the_table(toy, ss_traj, tmp_path):
    tr = _toy_traj(ss_traj)
    n = len(tr.t)
    recording.write_trajectory(tmp_path / 'toy', tr)
    recording.write_trajectory(tmp_path / 'ss', ss_traj)
    r = bag.BagReader(tmp_path / 'toy')
    # exactly the toy graph's step topics, registered in step order, one message per sample
    assert list(r.topics) == [recording.resolve_topic(t.name) for t in toy.step_topics]
    assert {k: t.message_count for k, t in r.topics.items()} == {
        recording.resolve_topic(t.name): n + (t.name == '/clock') for t in toy.step_topics}
    # within a step, signal_copy comes right after signal
    first = [m.topic for m in r.messages()][:len(toy.step_topics)]
    assert first == [recording.resolve_topic(t.name) for t in toy.step_topics]
    # every other topic is the source-seeking bag's, byte for byte; the copy is the signal
    s = bag.BagReader(tmp_path / 'ss')
    for topic in s.topics:
        assert [m[bag.DATA] for m in r.topic_messages(topic)] == [m[bag.DATA] for m in s.topic_messages(topic)]
    assert [m[bag.DATA] for m in r.topic_messages('/signal_copy')] == [m[bag.DATA] for m in s.topic_messages('/signal')]
    # the stored scenario names the toy graph, and read_run reads the toy graph's topics back
    assert recording.stored_scenario(r).startswith('# scenario stored by esdi_ros from ')
    run = recording.read_run(tmp_path / 'toy')
    assert run.graph == 'toy' and run.scenario.graph == 'toy' and run.spec is toy and run.namespace == '/'
    assert list(run.series) == list(recording.graph_topics('toy')) == list(run.topics)
    assert np.array_equal(run['signal_copy'].values, tr.y) and np.array_equal(run['signal'].values, tr.y)
    assert np.array_equal(run['position'].values[:, :2], tr.q)
    # the source-seeking bag read as such has no copy
    assert 'signal_copy' not in recording.read_run(tmp_path / 'ss').series


def test_recorder_default_topics_follow_the_table(toy, ss_traj):
    pytest.importorskip('rclpy')
    from esdi_ros.nodes.recorder import default_topics
    sc = ss_traj.scenario
    toy_sc = _toy_traj(ss_traj).scenario
    assert default_topics([''], toy_sc) == list(recording.graph_topics('toy'))
    # as before: the source-seeking graph's topics, also without a scenario
    assert default_topics([''], sc) == list(recording.graph_topics('source_seeking')) == default_topics([''], None)
    assert default_topics(['a', '', '/b'], toy_sc) == ['a', '/b']


def test_every_graph_description_is_consistent():
    """Each GraphSpec names functions that exist, node classes that exist in their modules
    (what the container imports), topics published and taken by its own nodes, and a
    plant that owns /clock and is the last node (started last)."""
    import importlib
    from esdi_ros.core import graphs
    for spec in graphs.GRAPHS.values():
        for what, ref in spec.impl.items():
            if ref is not None:
                assert callable(spec.function(what)), (spec.name, what)
        for node in (*spec.nodes, *graphs.TOOL_NODES):
            assert isinstance(getattr(importlib.import_module(node.module), node.cls), type), node
        names = set(spec.node_names)
        assert spec.node_names[-1] == spec.plant and spec.topic('/clock').publisher == spec.plant
        assert spec.field_node in names and spec.state_topic in {t.name for t in spec.step_topics}
        for t in spec.topics:
            assert t.publisher in names and set(t.subscribers) <= names, (spec.name, t)
