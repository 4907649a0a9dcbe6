"""The package installs both ways: as an ament_python package built by colcon (the
layout `ros2 run esdi_ros <exe>` needs) and with pip into a venv (console scripts)."""
import os
import pathlib
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent


def executables():
    """The EXECUTABLES table of setup.py (read with ast: running setup.py would build)."""
    import ast
    tree = ast.parse((ROOT / 'setup.py').read_text())
    node = next(n for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == 'EXECUTABLES')
    return ast.literal_eval(node.value)


def test_package_xml_is_format_3_ament_python_with_its_dependencies():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.tag == 'package' and root.get('format') == '3'
    assert root.findtext('name') == 'esdi_ros'
    assert root.find('export/build_type').text == 'ament_python'
    deps = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'std_msgs', 'geometry_msgs', 'rosgraph_msgs'} <= deps
    assert (ROOT / 'resource' / 'esdi_ros').is_file()
    assert 'install_scripts=$base/lib/esdi_ros' in (ROOT / 'setup.cfg').read_text()


def _copy_package(dst):
    """The files git would check out (no .venv, build outputs or caches)."""
    files = subprocess.run(['git', 'ls-files', '--cached', '--others', '--exclude-standard'],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for rel in files:
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)


@pytest.mark.skipif(not (BIN / 'colcon').exists(), reason='colcon is installed by make venv')
def test_colcon_build_gives_the_ros2_run_layout(tmp_path):
    src = tmp_path / 'src' / 'esdi_ros'
    _copy_package(src)
    env = dict(os.environ, PATH=f'{BIN}:{os.environ["PATH"]}')
    proc = subprocess.run([str(BIN / 'colcon'), '--log-base', str(tmp_path / 'log'), 'build',
                           '--base-paths', str(tmp_path / 'src'), '--build-base', str(tmp_path / 'build'),
                           '--install-base', str(tmp_path / 'install')],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    prefix = tmp_path / 'install' / 'esdi_ros'
    # what `ros2 run esdi_ros <exe>` looks up: the ament index marker and lib/<pkg>/<exe>
    assert (prefix / 'share/ament_index/resource_index/packages/esdi_ros').is_file()
    assert (prefix / 'share/esdi_ros/package.xml').is_file()
    assert (prefix / 'share/esdi_ros/config/fig4_disk_a1.yaml').is_file()
    for exe in executables():
        path = prefix / 'lib' / 'esdi_ros' / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    # the installed entry point runs from the install space alone
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    run = subprocess.run([str(prefix / 'lib/esdi_ros/esdi'), '--help'], capture_output=True, text=True,
                         env=dict(env, PYTHONPATH=str(site)), cwd=tmp_path, timeout=60)
    assert run.returncode == 0 and 'simulate' in run.stdout, run.stderr


def test_venv_console_scripts_exist():
    """make venv installs the package with pip: console scripts land in the venv's bin/."""
    missing = [exe for exe in executables() if not (BIN / exe).exists()]
    assert not missing, f'not in {BIN}: {missing} (run make venv)'
