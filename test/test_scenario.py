"""Scenario files: every shipped file loads, and every kind of bad input is an error
that names the file, the key, the value and what is allowed."""
import glob
import pathlib

import pytest
import yaml

from esdi_ros.core import params, scenario
from esdi_ros.core.errors import ParameterError, ScenarioError

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = sorted(glob.glob(str(ROOT / 'config' / '*.yaml')))
FIG4 = ROOT / 'config' / 'fig4_disk_a1.yaml'


def fig4_doc():
    return yaml.safe_load(FIG4.read_text())


def write(tmp_path, doc, name='s.yaml'):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.mark.parametrize('path', CONFIGS, ids=lambda p: pathlib.Path(p).name)
def test_shipped_scenarios_load_and_every_key_is_declared(path):
    from esdi_ros.core import fleet
    sc = fleet.load(path).first                  # a fleet file: its first robot (they share the graph)
    raw = yaml.safe_load(pathlib.Path(path).read_text())
    # every key the file sets is a parameter some node of the graph declares (rclpy would
    # silently ignore the others, so the loader must have caught them; this re-checks it)
    for section, body in raw.items():
        if section in ('esdi',):
            continue
        flat = scenario.flatten(body['ros__parameters'])
        nodes = sc.nodes if section == '/**' else [section.rsplit('/', 1)[-1]]     # /a05/plant, /**/plant
        declared = set().union(*({s.name for s in params.specs_for(n, sc.node(n))} for n in nodes))
        assert set(flat) - {'use_sim_time'} <= declared, (section, set(flat) - declared)


def test_fig4_values_are_the_papers():
    sc = scenario.load(FIG4)           # Section 4.3: m = kappa = c = omega_H = 1, eps = 0.1
    assert sc.node('plant')['mass'] == 1.0 and sc.node('plant')['damping'] == 1.0
    assert sc.node('plant')['initial_position'] == (-9.0, 7.0)
    assert sc.node('controller')['epsilon'] == 0.1 and sc.node('controller')['c'] == 1.0
    assert sc.node('highpass')['omega_h'] == 1.0 and sc.node('highpass')['eta0'] == 0.0
    assert sc.manifold().kind == 'disk' and sc.manifold().area == pytest.approx(3.141592653589793)
    assert sc.h == 0.005 and sc.steps == 40000


@pytest.mark.parametrize('node,key,value,expect', [
    ('plant', 'mass', -1.0, "plant.mass = -1.0: expected a floating-point number > 0 [kg]"),
    ('plant', 'mass', 0.0, "plant.mass = 0.0: expected a floating-point number > 0"),
    ('plant', 'mass', 1, "plant.mass = 1: expected a floating-point number > 0 [kg] (write 1.0"),
    ('plant', 'mass', 'heavy', "plant.mass = 'heavy'"),
    ('plant', 'mass', float('nan'), 'not finite'),
    ('plant', 'damping', float('inf'), 'not finite'),
    ('controller', 'epsilon', 0.0, 'controller.epsilon = 0.0: expected a floating-point number > 0'),
    ('controller', 'epsilon', -0.1, 'controller.epsilon = -0.1'),
    ('plant', 'initial_position', [1.0], 'plant.initial_position = [1.0]: expected a list of '
     'floating-point numbers of length 2'),
    ('plant', 'mode', 'fast', "plant.mode = 'fast': expected one of 'lockstep', 'realtime'"),
    ('sensor', 'noise_seed', -3, 'sensor.noise_seed = -3: expected an integer >= 0'),
    ('sensor', 'noise_seed', 1.5, 'sensor.noise_seed = 1.5: expected an integer'),
    ('plant', 'colour', 'red', 'plant.colour: unknown parameter; plant declares:'),
    ('controller', 'manifold.radius', -1.0, 'controller.manifold.radius = -1.0'),
    ('controller', 'manifold.semi_axes', [1.0, 1.0], 'controller.manifold.semi_axes: unknown parameter'),
])
def test_bad_values_name_file_key_value_and_allowed(tmp_path, node, key, value, expect):
    doc = fig4_doc()
    sec = scenario.flatten(doc[node]['ros__parameters'])
    sec[key] = value
    doc[node]['ros__parameters'] = scenario._nest(sec)
    path = write(tmp_path, doc)
    with pytest.raises(ParameterError) as info:
        scenario.load(path)
    msg = str(info.value)
    assert msg.startswith(str(path)), msg
    assert expect in msg, msg


def test_unknown_section_and_bad_structure(tmp_path):
    doc = fig4_doc()
    doc['plnat'] = {'ros__parameters': {'mass': 1.0}}
    with pytest.raises(ScenarioError, match="section 'plnat': unknown section; the source_seeking graph"):
        scenario.load(write(tmp_path, doc))
    doc = fig4_doc()
    doc['siso_plant'] = {'ros__parameters': {'initial_state': [0.0, 0.0]}}
    with pytest.raises(ScenarioError, match="section 'siso_plant': it belongs to the classical_es graph"):
        scenario.load(write(tmp_path, doc))
    doc = fig4_doc()
    doc['plant']['ros__parameters']['use_sim_time'] = True
    with pytest.raises(ScenarioError, match='plant.use_sim_time = True: the plant publishes /clock'):
        scenario.load(write(tmp_path, doc))
    doc = fig4_doc()
    doc['plant'] = {'mass': 1.0}
    with pytest.raises(ScenarioError, match="section 'plant' must contain exactly one key, ros__parameters"):
        scenario.load(write(tmp_path, doc))
    with pytest.raises(ScenarioError, match='expected a mapping'):
        scenario.load(write(tmp_path, [1, 2]))
    bad = tmp_path / 'broken.yaml'
    bad.write_text('plant: [\n')
    with pytest.raises(ScenarioError, match='broken.yaml: not valid YAML'):
        scenario.load(bad)
    with pytest.raises(ScenarioError, match='no such scenario file'):
        scenario.load(tmp_path / 'missing.yaml')


def test_shared_key_nobody_declares_is_an_error(tmp_path):
    doc = fig4_doc()
    doc['/**']['ros__parameters']['sample_rat'] = 200.0
    with pytest.raises(ScenarioError, match=r'/\*\*\.sample_rat: no node of the source_seeking graph'):
        scenario.load(write(tmp_path, doc))


def test_sample_period_must_resolve_the_dither(tmp_path):
    # eps = 0.1: dither period 2 pi eps = 0.628 s; 20 samples need >= 31.8 Hz
    doc = fig4_doc()
    doc['/**']['ros__parameters']['sample_rate'] = 30.0
    with pytest.raises(ScenarioError, match=r'sample_rate = 30 Hz does not resolve the dither: 18\.8 samples'):
        scenario.load(write(tmp_path, doc))
    doc['/**']['ros__parameters']['sample_rate'] = 32.0
    assert scenario.load(write(tmp_path, doc)).h == 1 / 32
    # a star curve with harmonics up to 5 needs 5x the rate
    doc['controller']['ros__parameters']['manifold'] = {
        'type': 'star', 'radius': 1.0, 'fourier_cos': [0.0, 0.0, 0.0, 0.1], 'fourier_sin': [0.0]}
    with pytest.raises(ScenarioError, match=r'highest harmonic, 2 pi epsilon / 5'):
        scenario.load(write(tmp_path, doc))


def test_invalid_manifold_and_field_are_reported_with_the_file(tmp_path):
    doc = fig4_doc()
    doc['controller']['ros__parameters']['manifold'] = {
        'type': 'star', 'radius': 1.0, 'fourier_cos': [0.0, 1.5], 'fourier_sin': [0.0]}
    with pytest.raises(ScenarioError, match=r's\.yaml: star: r\(phi\) must stay > 0'):
        scenario.load(write(tmp_path, doc))
    doc = fig4_doc()
    doc['sensor']['ros__parameters']['field'] = {'type': 'polynomial'}
    with pytest.raises(ScenarioError, match='source seeking needs a 2-D field'):
        scenario.load(write(tmp_path, doc))


def test_overrides_and_their_errors():
    sc = scenario.load(FIG4)
    s2 = sc.with_overrides(['plant.mass=2', 'controller.manifold.radius=0.5'])
    assert s2.node('plant')['mass'] == 2.0 and isinstance(s2.node('plant')['mass'], float)
    assert s2.manifold().area == pytest.approx(3.141592653589793 / 4)
    assert sc.node('plant')['mass'] == 1.0                       # the original is unchanged
    with pytest.raises(ParameterError, match="expected node.param=value"):
        sc.with_overrides(['mass=2'])
    with pytest.raises(ParameterError, match="no node 'bogus' in the source_seeking graph"):
        sc.with_overrides(['bogus.x=1'])
    with pytest.raises(ParameterError, match=r'plant\.mass = -2: expected'):
        sc.with_overrides(['plant.mass=-2'])
    s3 = sc.with_overrides(['controller.manifold.type=ellipse', 'controller.manifold.semi_axes=[1.0, 0.5]'])
    assert s3.manifold().kind == 'ellipse'


def test_params_file_round_trip(tmp_path):
    sc = scenario.load(FIG4).with_overrides(['controller.manifold.radius=0.75'])
    out = sc.write_params_file(tmp_path / 'p.yaml')
    doc = yaml.safe_load(pathlib.Path(out).read_text())
    assert doc['controller']['ros__parameters']['use_sim_time'] is True
    assert 'use_sim_time' not in doc['plant']['ros__parameters']      # the plant owns the clock
    again = scenario.load(out)
    assert again.values == sc.values


def test_spec_descriptions_carry_units_and_ranges():
    for node, table in params.NODE_SPECS.items():
        for spec in table:
            assert spec.description, (node, spec.name)
            spec.validate(list(spec.default) if isinstance(spec.default, list) else spec.default)
    mass = next(s for s in params.NODE_SPECS['plant'] if s.name == 'mass')
    assert mass.type == 'double' and mass.ros_description().endswith('[kg]')
    assert mass.allowed() == 'a floating-point number > 0 [kg]'


def test_shared_override_and_the_classical_rate_limit():
    sc = scenario.load(ROOT / 'config' / 'fig2_a04.yaml')
    # the plant's fastest rate is |-2| (double eigenvalue of eq. 17 under the feedback):
    # 20 samples per 1/2 s need exactly 2 Hz, which must be accepted despite rounding
    s2 = sc.with_overrides(['/**.sample_rate=2'])
    assert s2.h == 0.5 and all(s2.node(n)['sample_rate'] == 2.0 for n in s2.nodes if 'sample_rate' in s2.node(n))
    with pytest.raises(ScenarioError, match=r'sample_rate = 1.9 Hz does not resolve the dither: 19 samples'):
        sc.with_overrides(['/**.sample_rate=1.9'])
    with pytest.raises(ScenarioError, match=r'/\*\*\.sample_rat: no node'):
        sc.with_overrides(['/**.sample_rat=2.0'])


def test_readme_parameter_tables_are_current():
    readme = (ROOT / 'README.md').read_text()
    section = readme.split('<!-- BEGIN PARAMETERS -->\n', 1)[1].split('<!-- END PARAMETERS -->', 1)[0]
    assert section == params.markdown_tables(), 'run: python -m esdi_ros.core.params (README Parameters)'


# --- files that are not parameter files: one line naming the file (and the line), no trace ---

def test_a_file_that_is_not_text_is_refused_naming_the_file(tmp_path):
    import random
    p = tmp_path / 'noise.yaml'
    p.write_bytes(random.Random(1).randbytes(4000))
    with pytest.raises(ScenarioError) as exc:
        scenario.load(p)
    text = str(exc.value)
    assert text.startswith(f'{p}: not a text file: line ') and 'is not UTF-8' in text and '\n' not in text
    p.write_bytes(b'plant:\n  ros__parameters:\n    mass: 1.0\x00\n')
    with pytest.raises(ScenarioError, match=r'noise\.yaml: not a text file: line 3 holds a NUL byte'):
        scenario.load(p)
    p.write_bytes(b'plant:\n  ros__parameters:\n    mass: "\xff"\n')
    with pytest.raises(ScenarioError, match=r"noise\.yaml: not a text file: line 3 \(byte 37\) is not UTF-8"):
        scenario.load(p)
    with pytest.raises(ScenarioError, match='is a directory, not a scenario file'):
        scenario.load(tmp_path)


def test_a_key_given_twice_names_the_key_and_both_lines(tmp_path):
    text = FIG4.read_text().replace('    epsilon: 0.1              # s\n',
                                    '    epsilon: 0.1              # s\n    c: 1.0\n    epsilon: 0.2\n')
    p = tmp_path / 'twice.yaml'
    p.write_text(text)
    first = text.splitlines().index('    epsilon: 0.1              # s') + 1
    with pytest.raises(ScenarioError) as exc:
        scenario.load(p)
    assert str(exc.value) == (f"{p}: line {first + 2}: key 'epsilon' given twice in one mapping "
                              f"(lines {first} and {first + 2}); each key may appear once")
    for text, expect in [      # a section given twice, a nested mapping's key, a flow mapping: the same
            ('plant:\n  ros__parameters: {mass: 1.0}\nplant:\n  ros__parameters: {mass: 2.0}\n',
             r"line 3: key 'plant' given twice in one mapping \(lines 1 and 3\)"),
            ('controller:\n  ros__parameters:\n    manifold: {type: disk, radius: 1.0, radius: 0.5}\n',
             r"line 3: key 'radius' given twice .*\(lines 3 and 3\)"),
            # the same parameter as a dotted key and nested, the same node as 'plant' and '/plant'
            ('controller:\n  ros__parameters:\n    manifold.radius: 0.5\n    manifold: {radius: 1.0}\n',
             r'controller\.manifold\.radius: parameter given twice \(as a dotted'),
            ('plant:\n  ros__parameters: {mass: 1.0}\n/plant:\n  ros__parameters: {mass: 2.0}\n',
             r"section '/plant': node 'plant' given twice")]:
        p.write_text(text)
        with pytest.raises(ScenarioError, match=expect):
            scenario.load(p)
    # '<<' merges may still be overridden (YAML's own rule)
    assert scenario.parse_override('plant.x={<<: {a: 1}, a: 2}')[2] == {'a': 2}


def test_yaml_errors_name_the_file_and_line(tmp_path):
    p = tmp_path / 'bad.yaml'
    p.write_text('plant:\n  ros__parameters:\n    mass: [1.0\n')
    with pytest.raises(ScenarioError) as exc:
        scenario.load(p)
    assert str(exc.value) == (f"{p}: not valid YAML: line 4, column 1: expected ',' or ']', but got '<stream end>' "
                              "(while parsing a flow sequence at line 3, column 11)")
    p.write_text('plant:\n  ros__parameters:\n    mass: 1.0\n   damping: 1.0\n')
    with pytest.raises(ScenarioError, match=r'bad\.yaml: not valid YAML: line 4, column 4: '):
        scenario.load(p)
    p.write_text('plant:\n  ros__parameters:\n    mass: &m 1.0\n    damping: *m\n')
    with pytest.raises(ScenarioError, match=r'bad\.yaml: not valid YAML: line 4, column 14: alias \*m is not allowed: '
                       'ROS 2 parameter files do not support YAML aliases'):
        scenario.load(p)
    p.write_text('plant: &a\n  ros__parameters:\n    x: *a\n')       # was a RecursionError
    with pytest.raises(ScenarioError, match=r'bad\.yaml: not valid YAML: line 3, column 8: alias \*a is not allowed'):
        scenario.load(p)
    p.write_text('plant:\n  ros__parameters:\n    mass: 1.0\x07\n')
    with pytest.raises(ScenarioError, match=r"bad\.yaml: not valid YAML: unacceptable character #x0007"):
        scenario.load(p)
    p.write_text('[' * 5000)
    with pytest.raises(ScenarioError, match=r'bad\.yaml: not a parameter file: nested too deeply'):
        scenario.load(p)


@pytest.mark.parametrize('value,expect', [
    ('[1.0', r"the value is not valid YAML \(line 1, column 5: expected ',' or '\]'"),
    ('{a: 1, a: 2}', r"the value is not valid YAML \(line 1, column 8: key 'a' given twice"),
    ('*x', r'alias \*x is not allowed'),
    ("'open", r'the value is not valid YAML \(line 1, column 6: found unexpected end of stream'),
    ('!!python/object:os.system', r"could not determine a constructor for the tag 'tag:yaml.org,2002:python/object:os"),
])
def test_set_values_that_are_not_yaml(value, expect):
    with pytest.raises(ParameterError, match=expect) as exc:
        scenario.load(FIG4, [f'plant.mass={value}'])
    text = str(exc.value)
    assert text.startswith(f"--set {f'plant.mass={value}'!r}: ") and text.endswith('such as 2.0, true, text or [1.0, 2.0]')
    assert '\n' not in text


def test_bad_files_are_one_line_from_the_command(tmp_path):
    import subprocess
    import sys
    p = tmp_path / 'bin.yaml'
    p.write_bytes(b'\x89PNG\r\n\x1a\n' + bytes(range(256)))
    r = subprocess.run([sys.executable, '-m', 'esdi_ros.cli', 'simulate', str(p)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and r.stderr.startswith(f"esdi simulate: error: {p}: not a text file: line 1 (byte 0) "
                                                     "is not UTF-8 (b'\\x89')"), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
