"""``esdi landscape`` on the paper's scenario files (in-process through esdi_ros.cli.main)."""
import json
import re

import numpy as np
import pytest
from test_landscape import origin_curvature, origin_pitchforks, saddle_node

from esdi_ros import cli


def run(capsys, *argv):
    code = cli.main(['landscape', *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_fig4_half_radius_json_and_png(capsys, config_dir, tmp_path):
    png = tmp_path / 'a05.png'
    code, out, _ = run(capsys, config_dir / 'fig4_disk_a05.yaml', '--grid', 121, '--json', '--png', png)
    assert code == 0
    r = json.loads(out)
    # default region: the square of half-width 4/3 |q(0) - 0|_inf = 12 m, as in Fig. 4
    assert r['region'] == [-12.0, 12.0, -12.0, 12.0]
    assert r['counts']['maximum'] == 25 and len(r['local_maxima']) == 25
    assert r['holds'] is False and r['assumption'] == 4 and r['method'] == 'fft'
    assert r['distance'] < 1e-9
    assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 20000


def test_fig4_unit_radius_text_report(capsys, config_dir):
    code, out, _ = run(capsys, config_dir / 'fig4_disk_a1.yaml', '--grid', 121)
    assert code == 0
    assert 'verdict: HOLDS' in out and 'critical points        1 maximum' in out


def test_fig2_min_radius_matches_closed_form(capsys, config_dir, tmp_path):
    png = tmp_path / 'a04.png'
    code, out, _ = run(capsys, config_dir / 'fig2_a04.yaml', '--min-radius', '--tol', 1e-4, '--json',
                       '--png', png)
    assert code == 0
    r = json.loads(out)
    s = r['min_radius']
    assert r['holds'] is False and r['counts'] == {'maximum': 2, 'minimum': 1, 'saddle': 0, 'degenerate': 0}
    assert s['a_fail'] < r['closed_form_threshold'] <= s['a_hold'] and s['a_hold'] - s['a_fail'] <= 1e-4
    # one window, open at the top of the default range 2 x 0.4 (test_landscape.py: one on all a > 0)
    assert len(s['windows']) == 1
    w = s['windows'][0]
    assert w['lower'] == [s['a_fail'], s['a_hold']] and w['upper'] is None and w['open_above']
    assert w['holds_to'] == s['range'][1] == pytest.approx(0.8)
    assert png.stat().st_size > 20000


def test_fig4_window_of_radii_json(capsys, config_dir):
    """Fig. 4's window (not in the paper): Assumption 4 holds from the saddle-node A_SN =
    0.979126 to the pitchfork at the origin A_C = 1.358695, both computed in test_landscape.py
    without the critical-point search.  Each edge is bisected to tol = 1e-3; the slack 1e-4
    covers the grid (edges agree on 61, 121, 201 points to 6e-6) and is a tenth of tol.  The
    61-point grid: the same verdicts as 201 next to both edges (test_landscape.py) at a fifth
    of the time."""
    code, out, _ = run(capsys, config_dir / 'fig4_disk_a1.yaml', '--grid', 61, '--min-radius',
                       '--radius-range', 0.9, 1.5, '--scan', 4, '--json')
    assert code == 0
    s = json.loads(out)['min_radius']
    tol, slack = 1e-3, 1e-4
    assert s['variable'] == 'disk radius a' and s['range'] == [0.9, 1.5] and s['tolerance'] == tol
    assert [h for _, h in s['scan']] == [False, True, True, False]
    assert len(s['windows']) == 1
    w = s['windows'][0]
    (fail_lo, hold_lo), (hold_hi, fail_hi) = w['lower'], w['upper']
    assert 0 < hold_lo - fail_lo <= tol and 0 < fail_hi - hold_hi <= tol
    assert fail_lo - slack < saddle_node()[1] <= hold_lo + slack
    assert hold_hi - slack <= origin_pitchforks()[0] < fail_hi + slack
    assert [s['a_fail'], s['a_hold']] == w['lower']            # min_radius's outputs, as before
    assert (w['holds_from'], w['holds_to']) == (hold_lo, hold_hi)
    assert not w['open_below'] and not w['open_above']
    assert s['holds_again_after_failing'] == [1.5]


def test_fig4_windows_text_report_matches_json(capsys, config_dir):
    # a short search (2 scan points, tol 1e-2): the upper edge only, open below at 1.2
    argv = [config_dir / 'fig4_disk_a1.yaml', '--grid', 61, '--min-radius', '--radius-range', 1.2, 1.5,
            '--scan', 2, '--tol', 1e-2]
    code, out, _ = run(capsys, *argv, '--json')
    assert code == 0
    w = json.loads(out)['min_radius']['windows']
    assert len(w) == 1 and w[0]['lower'] is None and w[0]['upper'][0] <= origin_pitchforks()[0] < w[0]['upper'][1]
    code, text, _ = run(capsys, *argv)
    assert code == 0
    assert 'windows of disk radius a in [1.2, 1.5] where the conditions hold (each edge bracketed to 0.01):' in text
    line = re.search(r'^ +1\. hold already at (\S+) \(the low end\); hold at (\S+), fail again from (\S+)$',
                     text, re.M)
    assert line, text
    assert [float(v) for v in line.groups()] == pytest.approx([1.2, *w[0]['upper']], rel=1e-5)   # %.6g


def test_fig4_radius_1_6_four_maxima_none_at_the_source(capsys, config_dir):
    """The paper's Fig. 4 scenario with a = 1.6: the disk average flips the sign of the
    cos 3q ripple (multiplier 2 J1(3a)/(3a) = -0.124 at a = 1.6), the origin is a minimum
    and psi_bar_M has four maxima (+-0.675296, +-0.675296) (test_landscape.py: from the
    diagonal profile alone).  Grid 61: the critical points are Newton's, to 1e-13, on any
    grid that finds them (201 gives the same 6 digits)."""
    code, out, _ = run(capsys, config_dir / 'fig4_disk_a1.yaml', '--set', 'controller.manifold.radius=1.6',
                       '--grid', 61, '--json')
    assert code == 0
    r = json.loads(out)
    assert r['disk_radius_a'] == pytest.approx(1.6, abs=1e-15) and r['holds'] is False
    assert r['counts'] == {'maximum': 4, 'minimum': 1, 'saddle': 4, 'degenerate': 0}
    q = np.array([m['q'] for m in r['local_maxima']])
    assert np.allclose(np.abs(q), 0.675296, atol=1e-6)
    assert sorted(map(tuple, np.sign(q))) == [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    assert r['distance'] == pytest.approx(0.675296 * np.sqrt(2), abs=1e-6)
    origin = min(r['critical_points'], key=lambda p: np.hypot(*p['q']))
    assert np.hypot(*origin['q']) < 1e-9 and origin['kind'] == 'minimum'
    assert np.allclose(origin['hessian_eigenvalues'], origin_curvature(1.6), rtol=0, atol=1e-6)


@pytest.mark.parametrize('argv, message', [
    (['--region', '0', '1', '2'], 'needs four values'),
    (['--region', '1', '0', '0', '1'], 'X0 < X1'),
    (['--grid', '3'], 'grid'),
    (['--min-radius', '--scan', '1'], '--scan 1: expected a whole number >= 2'),
    (['--min-radius', '--tol', '-1'], '--tol -1.0: expected a number > 0'),
    (['--min-radius', '--radius-range', '1', '0.5'], '--radius-range 1 0.5: expected finite 0 < low < high'),
])
def test_bad_arguments_give_one_line_errors(capsys, config_dir, argv, message):
    code, out, err = run(capsys, config_dir / 'fig4_disk_a1.yaml', *argv)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_core_errors_name_arguments_and_the_command_names_flags(config_dir, capsys):
    """The core says ``grid = 3`` (its argument); ``esdi landscape`` says ``--grid 3``."""
    import pytest
    from esdi_ros.core import landscape
    from esdi_ros.core.errors import ParameterError
    with pytest.raises(ParameterError, match=r'^region = 1 0 0 1: expected finite X0 < X1') as err:
        landscape.Region(1.0, 0.0, 0.0, 1.0)
    assert err.value.argument == 'region'
    code, _, errtext = run(capsys, config_dir / 'fig4_disk_a1.yaml', '--grid', '3')
    assert code == 2 and 'esdi landscape: error: --grid 3: expected a whole number' in errtext, errtext
