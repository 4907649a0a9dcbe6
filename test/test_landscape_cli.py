"""``esdi landscape`` on the paper's scenario files (in-process through esdi_ros.cli.main)."""
import json

import pytest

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
    assert png.stat().st_size > 20000


@pytest.mark.parametrize('argv, message', [
    (['--region', '0', '1', '2'], 'needs four values'),
    (['--region', '1', '0', '0', '1'], 'X0 < X1'),
    (['--grid', '3'], 'grid'),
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
