"""What a sweep shows (esdi_ros.figures.sweep_figure): the basin map of a grid of starts and
the outcome against the dither size with the windows of Assumption 4 shaded.

The batches are short (20-60 s simulated, a handful of runs): these tests check what the
figure draws against the BatchResult and the landscape search, not the physics of long
runs (README: the 200 s sweep from (-9, 7)).
"""
import json
import pathlib

import numpy as np
import pytest
from test_landscape import origin_pitchforks

from esdi_ros import cli, figures
from esdi_ros.core import landscape as L, scenario, simulate as sim
from esdi_ros.core.errors import ParameterError

PNG = b'\x89PNG\r\n\x1a\n'
FIG4 = pathlib.Path(__file__).resolve().parents[1] / 'config' / 'fig4_disk_a1.yaml'


@pytest.fixture(scope='module')
def fig4():
    return scenario.load(FIG4)


def test_basin_map_counts_match_the_batch(fig4, tmp_path):
    xs, ys = np.meshgrid(np.linspace(-3.0, 3.0, 3), np.linspace(-3.0, 3.0, 3))
    res = sim.run_batch(fig4, initial_positions=np.c_[xs.ravel(), ys.ravel()], duration=60.0)
    out = figures.sweep_figure(fig4, res, 0.5, tmp_path / 'basin.png', grid=41)
    assert (tmp_path / 'basin.png').read_bytes()[:8] == PNG and out['file'] == str(tmp_path / 'basin.png')
    ok = res.distance <= 0.5
    assert out['kind'] == 'basin' and out['runs'] == 9
    assert out['converged'] == int(ok.sum()) and out['trapped'] == int((~ok).sum())
    assert 0 < out['converged'] < 9                     # both colours drawn (60 s: 6 of 9)
    # the square spanned by the starts (and the source), padded by half their spacing 3 m
    assert out['region'] == [-4.5, 4.5, -4.5, 4.5]


def test_basin_map_of_starts_off_the_source_includes_the_source(fig4, tmp_path):
    res = sim.run_batch(fig4, initial_positions=[[2.0, 2.0], [4.0, 2.0], [2.0, 4.0], [4.0, 4.0]],
                        scales=0.5, duration=20.0)
    out = figures.sweep_figure(fig4, res, 0.5, tmp_path / 'b.png', grid=33)
    x0, x1, y0, y1 = out['region']
    assert x0 <= -1.0 and y0 <= -1.0 and x1 >= 5.0 and y1 >= 5.0 and x1 - x0 == y1 - y0
    assert out['converged'] + out['trapped'] == 4 == out['runs']


def test_scale_sweep_shades_the_windows_of_esdi_landscape(fig4, tmp_path, capsys):
    """The shaded windows are the ones ``esdi landscape --min-radius`` reports over the same
    sizes (same scan, tol and grid: identical numbers), and the window's upper edge brackets
    A_C (test_landscape.py) to tol.  Sizes 1.2 .. 1.5 and 2 scan points: one bracket to
    bisect, so that the two searches take ~6 s (the lower edge: test_landscape_cli.py)."""
    scales = np.linspace(1.2, 1.5, 3)
    res = sim.run_batch(fig4, scales=scales, duration=20.0)
    out = figures.sweep_figure(fig4, res, 0.5, tmp_path / 'scales.png', landscape_grid=61, scan=2, tol=1e-2)
    assert (tmp_path / 'scales.png').read_bytes()[:8] == PNG
    assert out['kind'] == 'scales' and out['variable'] == 'disk radius a'
    assert out['sizes'] == pytest.approx(scales.tolist(), abs=1e-15)       # radius = scale x a, a = 1
    assert out['converged_runs'] == (res.distance <= 0.5).tolist()
    assert out['converged'] == int(np.sum(res.distance <= 0.5))
    assert out['fraction_converged'] == [[pytest.approx(s), float(c)] for s, c in
                                         zip(scales, res.distance <= 0.5)]
    assert out['search'] == {'range': [pytest.approx(1.2), pytest.approx(1.5)], 'scan': 2, 'tol': 1e-2,
                             'grid': 61, 'evaluations': out['search']['evaluations']}
    lo, hi = out['search']['range']
    code = cli.main(['landscape', str(FIG4), '--min-radius', '--grid', '61', '--radius-range', repr(lo),
                     repr(hi), '--scan', '2', '--tol', '0.01', '--json'])
    assert code == 0
    assert out['windows'] == json.loads(capsys.readouterr().out)['min_radius']['windows']
    assert out['shaded'] == [(w['holds_from'], w['holds_to']) for w in out['windows']]
    (w,) = out['windows']
    assert w['lower'] is None and w['holds_from'] == pytest.approx(1.2)
    assert w['upper'][1] - w['upper'][0] <= 1e-2
    assert w['upper'][0] - 1e-4 <= origin_pitchforks()[0] < w['upper'][1] + 1e-4


def test_scale_sweep_with_given_windows_and_a_mass_ratio(fig4, tmp_path):
    # mu/m = 0.8: the traced disk has radius 0.8 a (eq. 24); sizes are scale x 0.8 m
    sc = fig4.with_overrides(['controller.mu=0.8'])
    res = sim.run_batch(sc, scales=[1.0, 1.5, 2.0], duration=20.0)
    given = [L.Window((0.97, 0.98), (1.35, 1.36), 0.98, 1.35)]
    out = figures.sweep_figure(sc, res, 0.5, tmp_path / 's.png', windows=given)
    assert out['sizes'] == pytest.approx([0.8, 1.2, 1.6], abs=1e-12)
    assert out['search'] is None and out['shaded'] == [(0.98, 1.35)]
    assert out['windows'] == [given[0].as_dict()]


def test_bad_input(fig4, tmp_path, config_dir):
    res = sim.run_batch(fig4, initial_positions=[[1.0, 1.0], [2.0, 2.0]], scales=[1.0, 1.2], duration=1.0)
    with pytest.raises(ParameterError, match='both vary'):
        figures.sweep_figure(fig4, res, 0.5, tmp_path / 'x.png')
    ok = sim.run_batch(fig4, initial_positions=[[1.0, 1.0], [2.0, 2.0]], duration=1.0)
    with pytest.raises(ParameterError, match=r'^tolerance = 0\.0: expected a distance > 0 m') as err:
        figures.sweep_figure(fig4, ok, 0.0, tmp_path / 'x.png')
    assert err.value.argument == 'tolerance'
    (tmp_path / 'file').write_text('')
    with pytest.raises(ParameterError, match=r'^png = .*cannot write the image') as err:
        figures.sweep_figure(fig4, ok, 0.5, tmp_path / 'file' / 'x.png', grid=17)
    assert err.value.argument == 'png'
    es = scenario.load(config_dir / 'fig2_a04.yaml')
    with pytest.raises(ParameterError, match='source-seeking graph'):
        figures.sweep_figure(es, ok, 0.5, tmp_path / 'x.png')
