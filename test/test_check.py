"""esdi check / plot / bag / simulate --bag on offline bags of the Fig. 4 scenarios.

Horizon 40 s (the paper runs 200 s): long enough to decide the outcome -- a = 1 is then
0.014 m from the origin (and converging), a = 1/2 sits at psi_bar_M's local maximum near
(-1.93, 1.93), 2.73 m from it -- see `esdi simulate ... --duration 40`."""
import json
import pathlib

import numpy as np
import pytest

from esdi_ros import cli
from esdi_ros.core import bag, cdr

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config'
HORIZON = '40'


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('fig4')
    out = {}
    for name, cfg in (('a1', 'fig4_disk_a1.yaml'), ('a05', 'fig4_disk_a05.yaml')):
        out[name] = d / name
        assert cli.main(['simulate', str(CONFIG / cfg), '--duration', HORIZON, '--bag', str(out[name])]) == 0
    return out


def _check(capsys, *args):
    capsys.readouterr()
    code = cli.main(['check', *map(str, args), '--json'])
    return code, json.loads(capsys.readouterr().out)


def test_fig4_verdicts(bags, capsys):
    code, r = _check(capsys, bags['a1'])
    assert code == 0 and r['passed'] and r['converged']
    # 40 s: centre 0.0135 m from the source (tolerance 0.5 m decides: trapped runs are 2.7 m away)
    assert r['distance_to_source'] < 0.02
    assert r['local_maximum_is_global']
    assert np.linalg.norm(r['local_maximum_psi_bar']) < 1e-6     # psi_bar_1's only maximizer: 0
    assert 20 < r['first_within_tolerance_s'] < 35                # arrives at ~30 s (Fig. 4 right)
    assert r['radius'] == pytest.approx(1.0, abs=0.02)           # orbits on the disk boundary, a = 1
    code, r = _check(capsys, bags['a05'])
    assert code == 1 and not r['passed'] and not r['converged'] and r['checks'] == {'messages': True,
                                                                                    'outcome': False}
    assert np.allclose(r['centre'], [-1.93, 1.93], atol=0.01)
    # the centre sits on psi_bar_(1/2)'s local maximum near (-1.93, 1.93), not the global one
    assert r['distance_to_local_maximum'] < 0.01 and not r['local_maximum_is_global']
    assert np.allclose(r['local_maximum_psi_bar'], [-1.929, 1.929], atol=2e-3)
    assert r['radius'] == pytest.approx(0.5, abs=0.01)
    assert _check(capsys, bags['a05'], '--expect', 'trapped')[0] == 0
    assert _check(capsys, bags['a1'], '--expect', 'trapped')[0] == 1
    assert _check(capsys, bags['a05'], '--tolerance', '3')[0] == 0   # 2.73 m < 3 m


def test_message_counts_complete(bags, capsys):
    _, r = _check(capsys, bags['a1'])
    n = int(float(HORIZON) * 200)
    assert r['samples'] == n
    for rel, m in r['messages'].items():
        last = n if rel == '/clock' else n - 1            # the plant's final /clock t_N
        assert m['count'] == last + 1 and m['ok'] and m['missing'] == m['duplicates'] == m['off_grid'] == 0, rel
        assert m['first_s'] == 0 and m['last_s'] == pytest.approx(last / 200, abs=1e-12)
    assert r['message_count_spread'] == 1


def test_resimulation(bags, capsys):
    code, r = _check(capsys, bags['a05'], '--resimulate', '--expect', 'trapped')
    # same scenario, same arithmetic: the recorded positions are the simulated ones exactly
    assert code == 0 and r['resimulation']['max_deviation_m'] == 0.0
    code, r = _check(capsys, bags['a05'], '--scenario', CONFIG / 'fig4_disk_a05.yaml',
                     '--set', 'plant.mass=1.001', '--expect', 'trapped')
    assert code == 1 and r['checks']['resimulation'] is False
    assert r['resimulation']['max_deviation_m'] > 1e-6


def test_gaps_duplicates_and_off_grid_times_are_found(bags, tmp_path, capsys):
    src = bag.BagReader(bags['a1'])
    h = 5_000_000

    def edited():
        for m in src.messages():
            k = m.log_time // h
            if m.topic == '/signal' and 100 <= k < 103:
                continue                                   # a gap of 3 samples at 0.5 s
            yield m
            if m.topic == '/position' and k == 200:
                yield m                                    # a duplicate at 1.0 s
            if m.topic == '/eta' and k == 300:
                yield bag.BagMessage(m.topic, m.log_time + 1, m.publish_time, m.sequence, m.data)
    out = tmp_path / 'edited'
    bag.rewrite(src, out, edited())
    code, r = _check(capsys, out)
    assert code == 1 and r['checks']['messages'] is False and r['checks']['outcome'] is True
    m = r['messages']
    assert m['signal']['missing'] == 3 and m['signal']['gaps_s'] == [[0.5, 0.51]]
    assert m['position']['duplicates'] == 1 and m['position']['missing'] == 0
    assert m['eta']['off_grid'] == 1
    assert all(m[t]['ok'] for t in ('velocity', 'force', 'signal_hp', '/clock'))
    capsys.readouterr()
    cli.main(['check', str(out)])
    text = capsys.readouterr().out
    assert '3 samples missing (0.5..0.51 s)' in text and '1 duplicates' in text and 'FAILED: messages' in text


def test_the_grid_of_the_check_is_step_stamp_ns():
    """The check's vectorised sample times (recording.step_stamps_ns) are step_stamp_ns's,
    integer for integer: every k of a 200 000-step run at the periods of the scenarios, of
    1 kHz and 1/3 s, and random k up to 2**31 (t = k h still fits int64 ns)."""
    from esdi_ros.core import recording
    rng = np.random.default_rng(7)
    for h in (0.005, 0.001, 0.1, 0.4, 1 / 3, 0.0025, 1 / 1024):
        k = np.r_[np.arange(200_001), rng.integers(0, 2**31, 20_000)]
        ref = np.array([recording.step_stamp_ns(int(i), h) for i in k], dtype=np.int64)
        assert np.array_equal(recording.step_stamps_ns(k, h), ref), h


def test_bag_without_scenario(tmp_path, capsys):
    p = tmp_path / 'bare'
    with bag.BagWriter(p) as w:
        w.add_topic('/position', cdr.POINT_STAMPED)
        for k in range(100):
            w.write('/position', k * 5_000_000, cdr.encode_stamped(k * 5_000_000, 'world', 0.0, 0.0, 0.0))
    assert cli.main(['check', str(p)]) == 2
    assert 'stores no scenario; pass --scenario FILE' in capsys.readouterr().err
    assert cli.main(['check', str(p), '--set', 'plant.mass=2.0']) == 2
    assert '--set applies to a --scenario file' in capsys.readouterr().err


def test_plot_writes_the_figure(bags, tmp_path, capsys):
    from matplotlib.image import imread
    out = tmp_path / 'plots' / 'a05.png'
    assert cli.main(['plot', str(bags['a05']), '--out', str(out), '--grid', '40', '--dpi', '50']) == 0
    img = imread(out)
    assert img.shape[:2] == (round(10.2 * 50), 12 * 50)       # the figure size at 50 dpi
    assert img[..., :3].std() > 0.1                           # not blank
    assert cli.main(['plot', str(bags['a05']), '--out', str(tmp_path / 'x.png'), '--grid', '3']) == 2


def test_simulate_bag_cli(tmp_path, capsys):
    p = tmp_path / 'b'
    assert cli.main(['simulate', str(CONFIG / 'fig4_disk_a1.yaml'), '--duration', '1', '--bag', str(p)]) == 0
    assert bag.BagReader(p).message_count == 7 * 200 + 1
    assert cli.main(['simulate', str(CONFIG / 'fig4_disk_a1.yaml'), '--duration', '1', '--bag', str(p)]) == 2
    assert 'refusing to overwrite' in capsys.readouterr().err
    assert cli.main(['simulate', str(CONFIG / 'fig4_disk_a1.yaml'), '--averaged', '--bag', str(tmp_path / 'c')]) == 2
    assert 'digital model' in capsys.readouterr().err and not (tmp_path / 'c').exists()


def test_bag_info_and_compare_cli(bags, capsys):
    capsys.readouterr()
    assert cli.main(['bag', 'info', str(bags['a1']), '--json']) == 0
    info = json.loads(capsys.readouterr().out)
    assert info['complete'] and info['scenario'] and info['messages'] == 7 * 8000 + 1
    assert {t['name']: (t['type'], t['messages'], t['metadata_yaml_count']) for t in info['topics']}['/position'] \
        == (cdr.POINT_STAMPED, 8000, 8000)
    assert cli.main(['bag', 'compare', str(bags['a1']), str(bags['a1'])]) == 0
    capsys.readouterr()
    assert cli.main(['bag', 'compare', str(bags['a1']), str(bags['a05']), '--json']) == 1
    res = json.loads(capsys.readouterr().out)['topics']
    assert res['/clock']['passed'] and res['/clock']['identical_payloads'] == 8001   # same times
    assert res['position']['log_times_equal'] and not res['position']['passed']
    assert res['position']['max_value_difference'] > 1                            # different runs
