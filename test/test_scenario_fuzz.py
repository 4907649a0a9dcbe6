"""The scenario loader under property-based fuzzing (hypothesis): arbitrary YAML documents,
near-valid scenarios (config/fig4_disk_a1.yaml, fig2_a04.yaml, star_example.yaml with
mutated keys, values, types and sections), the shipped files' text with bytes changed,
arbitrary byte strings and --set values give either a valid Scenario or an EsdiError --
never any other exception.

Deterministic (``derandomize``: the same examples every run) and bounded (580 examples)."""
import copy
import math
import pathlib

import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from esdi_ros.core import graphs, params, scenario
from esdi_ros.core.errors import EsdiError

ROOT = pathlib.Path(__file__).resolve().parents[1]
BASES = [ROOT / 'config' / name for name in ('fig4_disk_a1.yaml', 'fig2_a04.yaml', 'star_example.yaml')]
DOCS = [yaml.safe_load(p.read_text()) for p in BASES]
TEXTS = [p.read_bytes() for p in BASES]



def fuzz(examples):
    """Deterministic, bounded: a valid scenario takes ~0.1 s to load (its manifold's checks),
    an error ~1 ms; the counts keep the file at ~8 s of CPU (~30 s on this machine loaded
    with other test sessions)."""
    return settings(derandomize=True, max_examples=examples, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


# every name the loader knows: nodes, parameters, type choices
NODES = sorted({n for g in graphs.GRAPHS.values() for n in g.node_names} | set(scenario.OPTIONAL_NODES)
               | {'esdi', '/**'})
KEYS = sorted({s.name for n in params.NODE_SPECS for s in params.specs_for(n)}
              | {s.name for specs in (*params.FIELD_SPECS.values(), *params.MANIFOLD_SPECS.values()) for s in specs}
              | {'graph', 'use_sim_time', 'ros__parameters'})
WORDS = sorted(set(params.FIELD_SPECS) | set(params.MANIFOLD_SPECS) | set(graphs.GRAPHS)
               | {'lockstep', 'realtime', 'zstd', '', '.', '/', '~', '*', '1e999', 'nan', '.inf', 'null'})

scalars = (st.none() | st.booleans() | st.integers(-10**20, 10**20)
           | st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e3, 1e3) | st.floats(1e-12, 1e-3)
           | st.sampled_from(WORDS) | st.text(max_size=8))
values = st.recursive(scalars, lambda c: st.lists(c, max_size=5) | st.dictionaries(
    st.sampled_from(KEYS) | st.text(max_size=6) | st.integers(-3, 3), c, max_size=4), max_leaves=12)
documents = st.recursive(scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(
    st.sampled_from(NODES + KEYS) | scalars.filter(lambda x: x == x), c, max_size=4), max_leaves=16)


def outcome(path):
    """Load ``path``: a Scenario that works (its objects build), or an EsdiError."""
    try:
        sc = scenario.load(path)
    except EsdiError as err:
        assert str(err) and str(err).count('\n') <= 2, str(err)
        return None
    assert isinstance(sc, scenario.Scenario)
    assert sc.steps >= 1 and math.isfinite(sc.h) and sc.h > 0
    sc.field()
    if sc.graph == 'source_seeking':
        sc.force_law()
        sc.plant_step()
    return sc


@pytest.fixture(scope='module')
def path(tmp_path_factory):
    return tmp_path_factory.mktemp('fuzz') / 'scenario.yaml'


def _write_doc(path, doc):
    try:
        path.write_text(yaml.safe_dump(doc, allow_unicode=True), encoding='utf-8')
    except (yaml.YAMLError, UnicodeEncodeError):     # lone surrogates and the like: not writable as a file
        return False
    return True


@fuzz(150)
@given(doc=documents)
def test_arbitrary_yaml_documents(path, doc):
    if _write_doc(path, doc):
        outcome(path)


@st.composite
def mutated(draw):
    """One of the shipped scenarios with a few keys, values or types changed."""
    doc = copy.deepcopy(draw(st.sampled_from(DOCS)))
    for _ in range(draw(st.integers(1, 4))):
        section = draw(st.sampled_from(sorted(doc)))
        body = doc[section]['ros__parameters']
        flat = scenario.flatten(body)
        what = draw(st.sampled_from(['value', 'type', 'drop', 'rename', 'add', 'section', 'choice']))
        key = draw(st.sampled_from(sorted(flat))) if flat else 'x'
        if what == 'value':
            flat[key] = draw(values)
        elif what == 'type' and key in flat:          # the same number as another type
            v = flat[key]
            flat[key] = draw(st.sampled_from([str(v), [v], {'v': v}, True, int(v) if isinstance(v, float)
                                              and math.isfinite(v) else 1]))
        elif what == 'drop':
            flat.pop(key, None)
        elif what == 'rename' and key in flat:
            flat[draw(st.sampled_from(KEYS))] = flat.pop(key)
        elif what == 'add':
            flat[draw(st.sampled_from(KEYS))] = draw(values)
        elif what == 'section':
            doc[draw(st.sampled_from(NODES))] = doc.pop(section)
            continue
        elif what == 'choice':                         # another field / manifold / graph and its keys
            k, choices = draw(st.sampled_from([('field.type', params.FIELD_SPECS), ('manifold.type',
                              params.MANIFOLD_SPECS), ('graph', graphs.GRAPHS), ('mode', ('lockstep', 'realtime'))]))
            flat[k] = draw(st.sampled_from(sorted(choices)))
            if k.endswith('.type'):
                for spec in choices[flat[k]]:
                    if draw(st.booleans()):
                        flat[spec.name] = draw(values | st.just(spec.default))
        doc[section]['ros__parameters'] = scenario._nest(flat)
    return doc


@fuzz(40)
@given(doc=mutated())
def test_near_valid_scenarios(path, doc):
    _write_doc(path, doc) and outcome(path)


@fuzz(40)
@given(data=st.data())
def test_shipped_files_with_bytes_changed(path, data):
    text = bytearray(data.draw(st.sampled_from(TEXTS)))
    for _ in range(data.draw(st.integers(1, 6))):
        i = data.draw(st.integers(0, len(text)))
        cut = data.draw(st.integers(0, 12))
        new = data.draw(st.binary(max_size=6) | st.sampled_from(
            [b'\n', b'  ', b':', b'- ', b'[', b'{', b'&a ', b'*a', b'<<: ', b'!!binary ', b'"', b'\t', b'#',
             b'\n    epsilon: 0.2', b'\n    mass: 1.0', b'\xff', b'\x00', b'\xef\xbb\xbf', b'1e400', b'.nan']))
        text[i:i + cut] = new
    path.write_bytes(bytes(text))
    outcome(path)


@fuzz(300)
@given(data=st.binary(max_size=400))
def test_arbitrary_bytes(path, data):
    path.write_bytes(data)
    outcome(path)


@fuzz(60)
@given(value=st.text(max_size=30) | st.binary(max_size=30).map(lambda b: b.decode('latin-1')))
def test_arbitrary_set_values(value):
    try:
        scenario.load(BASES[0], [f'controller.manifold.radius={value}', f'plant.initial_position={value}'])
    except EsdiError:
        pass
