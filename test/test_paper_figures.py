"""``esdi figures --out DIR`` writes Figs. 2, 3 and 4 as PNGs, and the numbers it prints are
the simulator's."""
import contextlib
import io
import json
import struct

import numpy as np
import pytest

from esdi_ros import cli
from esdi_ros.core import scenario, simulate as sim

from conftest import CONFIG


@pytest.fixture(scope='module')
def figures(tmp_path_factory):
    out = tmp_path_factory.mktemp('figures')
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(['figures', '--out', str(out), '--json', '--dpi', '80', '--grid', '121'])
    assert rc == 0
    return out, json.loads(buf.getvalue())


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n', f'{path} is not a PNG'
    assert data[12:16] == b'IHDR'
    return struct.unpack('>II', data[16:24])


# minimum fraction of coloured pixels (max - min channel > 0.2): curves on white for Fig. 2
# (measured 1.5 %), heat maps for Figs. 3 and 4 (22 %, 18 %)
@pytest.mark.parametrize('name,min_w,min_h,colour', [('fig2.png', 800, 500, 0.008), ('fig3.png', 800, 350, 0.1),
                                                     ('fig4.png', 1200, 400, 0.1)])
def test_figures_are_valid_pngs_of_sensible_size_with_content(figures, name, min_w, min_h, colour):
    from matplotlib.image import imread
    out, _ = figures
    path = out / name
    w, h = _png_size(path)
    assert w >= min_w and h >= min_h, (w, h)               # 80 dpi: fig sizes 11x7.2, 11x4.8, 16x5.4 in
    assert path.stat().st_size > 30_000                     # a blank canvas compresses to a few kB
    img = imread(path)[..., :3]
    assert img.std() > 0.1                                  # not a blank image
    chroma = img.max(axis=-1) - img.min(axis=-1)
    assert np.mean(chroma > 0.2) > colour


def test_printed_numbers_are_the_simulators(figures):
    _, numbers = figures
    # Fig. 4: orbit centres of the digital loop, identical to a fresh run (same code path)
    for a, name in (('0.5', 'fig4_disk_a05.yaml'), ('1.0', 'fig4_disk_a1.yaml')):
        o = sim.run_digital(scenario.load(CONFIG / name)).orbit()
        np.testing.assert_allclose(numbers['fig4'][a]['centre'], o.centre, rtol=0, atol=1e-12)
        assert numbers['fig4'][a]['radius'] == pytest.approx(o.radius, abs=1e-12)
    assert numbers['fig4']['1.0']['distance_to_source'] < 0.005
    assert numbers['fig4']['0.5']['distance_to_source'] > 2.0
    # Fig. 2: the mean of theta_hat over the last dither period, and the maxima of psi_bar_a
    for a, name in (('0.4', 'fig2_a04.yaml'), ('0.7', 'fig2_a07.yaml')):
        sc = scenario.load(CONFIG / name)
        tr = sim.run_digital(sc)
        n = int(round(sc.dither_period() / sc.h))
        assert numbers['fig2'][a]['theta_hat_last_period_mean'] == pytest.approx(tr.theta_hat[-n:].mean(), abs=1e-12)
    np.testing.assert_allclose(numbers['fig2']['0.4']['psi_bar_maximizers'], [-0.4985, 0.9329], atol=1e-4)
    np.testing.assert_allclose(numbers['fig2']['0.7']['psi_bar_maximizers'], [0.7791], atol=1e-4)
    # Fig. 3: theta_hat approaches 1 (0.9948 at 60000 s)
    assert abs(numbers['fig3']['theta_hat_last_period_mean'] - 1.0) < 0.01


def test_figures_command_reports_bad_arguments(tmp_path, capsys):
    assert cli.main(['figures', '--out', str(tmp_path), '--dpi', '5']) == 2
    assert '--dpi 5: expected 20 .. 600' in capsys.readouterr().err
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    assert cli.main(['figures', '--out', str(blocker / 'sub')]) == 2
    assert 'cannot write the figures' in capsys.readouterr().err
