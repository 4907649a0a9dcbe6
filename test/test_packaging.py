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
@pytest.mark.timeout(600)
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
    for graph in ('source_seeking', 'classical_es'):              # where `ros2 launch esdi_ros …` looks
        assert (prefix / f'share/esdi_ros/launch/{graph}.launch.yaml').is_file(), graph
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


# --- complete dependencies: the imports against setup.py, requirements.txt and package.xml ---------
#
# Every third-party top-level module that esdi_ros/ imports (ast scan of every `import`, the
# standard library -- sys.stdlib_module_names -- excluded) is declared in all three files:
#
# * a ROS 2 package (rclpy, the message packages: a module whose distribution is the ROS wheel
#   ros-<name with dashes>): package.xml names it (the ROS package = the module's name); on PyPI
#   it comes with the ROS wheels, ROS_WHEELS of setup.py (extras_require['ros']) and the same
#   lines in requirements.txt, i.e. its ros-<name> distribution is among what they pull in;
# * any other module: its distribution (importlib.metadata.packages_distributions) is in setup.py
#   install_requires and requirements.txt, and package.xml has its rosdep key (ROSDEP) or, where
#   rosdistro has none, lists it in its "pip-only:" comment and the README gives the pip fallback.

#: rosdep keys of rosdistro's rosdep/python.yaml (ros/rosdistro, read at commit 000730dc5f91) for
#: the PyPI distributions of install_requires; None: python.yaml has no key for it (pip only)
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'numba': 'python3-numba', 'pyyaml': 'python3-yaml',
          'matplotlib': 'python3-matplotlib', 'pillow': 'python3-pil', 'tqdm': 'python3-tqdm',
          'mcap': None, 'mcap-ros2-support': None, 'zstandard': None, 'lz4': None, 'distributed': None}
#: install_requires entries that no module imports directly, and why they are declared
INDIRECT = {'setuptools': 'the build back-end (ament_python template)',
            'zstandard': "mcap's zstd chunk compression (core/bag.py compression='zstd')",
            'lz4': "mcap's lz4 chunk compression (core/bag.py compression='lz4')"}


def _canon(name: str) -> str:
    import re
    return re.sub(r'[-_.]+', '-', name).lower()


def imported_modules() -> dict:
    """{third-party top-level module: [files importing it]} over esdi_ros/ (absolute imports)."""
    import ast
    found = {}
    for path in sorted((ROOT / 'esdi_ros').rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top != 'esdi_ros':
                    found.setdefault(top, []).append(str(path.relative_to(ROOT)))
    return found


def _setup_list(name) -> list:
    import ast
    tree = ast.parse((ROOT / 'setup.py').read_text())
    node = next(n for n in tree.body if isinstance(n, ast.Assign) and getattr(n.targets[0], 'id', None) == name)
    return ast.literal_eval(node.value)


def requirements_txt() -> list:
    from packaging.requirements import Requirement
    lines = (line.split('#', 1)[0].strip() for line in (ROOT / 'requirements.txt').read_text().splitlines())
    return [Requirement(line) for line in lines if line]


def package_xml() -> tuple:
    """(exec_depend keys, the distributions of its "pip-only:" comment)."""
    import re
    text = (ROOT / 'package.xml').read_text()
    root = ET.fromstring(text)
    m = re.search(r'pip-only:([^>]*?)-->', text)
    return {e.text.strip() for e in root.findall('exec_depend')}, set(m[1].split()) if m else set()


def requirement_closure(reqs) -> set:
    """The canonical names of the installed distributions ``reqs`` pull in, extras followed."""
    import importlib.metadata as md
    from packaging.requirements import Requirement
    seen, todo = set(), [(r.name, frozenset(r.extras)) for r in reqs]
    while todo:
        name, extras = todo.pop()
        if (_canon(name), extras) in seen:
            continue
        seen.add((_canon(name), extras))
        try:
            dist = md.distribution(name)
        except md.PackageNotFoundError:
            continue
        for line in dist.requires or []:
            r = Requirement(line)
            if r.marker is None or any(r.marker.evaluate({'extra': e}) for e in (extras or {''})):
                todo.append((r.name, frozenset(r.extras)))
    return {n for n, _ in seen}


def test_every_imported_module_is_declared_in_setup_requirements_and_package_xml():
    import importlib.metadata as md
    from packaging.requirements import Requirement
    dists = md.packages_distributions()
    install = {_canon(Requirement(r).name) for r in _setup_list('INSTALL_REQUIRES')}
    ros_wheels = [Requirement(r) for r in _setup_list('ROS_WHEELS')]
    reqs = requirements_txt()
    req_names = {_canon(r.name) for r in reqs}
    keys, pip_only = package_xml()
    readme = (ROOT / 'README.md').read_text()
    assert {(_canon(r.name), frozenset(r.extras)) for r in ros_wheels} <= \
        {(_canon(r.name), frozenset(r.extras)) for r in reqs}, 'setup.py ROS_WHEELS are not in requirements.txt'
    ros_closure = requirement_closure(ros_wheels)
    errors, used = [], set()
    for module, files in sorted(imported_modules().items()):
        where = f'{module} (imported by {files[0]})'
        names = {_canon(d) for d in dists.get(module, [])}
        if not names:
            errors.append(f'{where}: no installed distribution provides it')
        elif _canon(f'ros-{module}') in names:                 # a ROS 2 package from the ROS wheels
            if module not in keys:
                errors.append(f'{where}: package.xml has no <exec_depend>{module}</exec_depend>')
            if _canon(f'ros-{module}') not in ros_closure:
                errors.append(f'{where}: ros-{module} is not pulled in by setup.py ROS_WHEELS {ros_wheels}')
        else:
            (dist,) = names
            used.add(dist)
            if dist not in install:
                errors.append(f'{where}: distribution {dist} is not in setup.py install_requires')
            if dist not in req_names:
                errors.append(f'{where}: distribution {dist} is not in requirements.txt')
            if dist not in ROSDEP:
                errors.append(f'{where}: distribution {dist} has no entry in ROSDEP (test_packaging.py)')
    for dist in sorted(install - used):
        if dist not in INDIRECT:
            errors.append(f'setup.py install_requires {dist}: no module of esdi_ros imports it (INDIRECT says why '
                          'an entry is needed otherwise)')
        elif dist not in req_names:
            errors.append(f'setup.py install_requires {dist}: not in requirements.txt')
    for dist in sorted(install):
        if dist == 'setuptools':
            continue
        key = ROSDEP.get(dist, '?')
        if key is None:
            if dist not in pip_only:
                errors.append(f'{dist}: no rosdep key, but package.xml\'s "pip-only:" comment does not list it')
            if not any(line.startswith('pip install') and dist in line.split() for line in readme.splitlines()):
                errors.append(f'{dist}: no rosdep key, and README.md has no "pip install" line naming it')
        elif key not in keys:
            errors.append(f'{dist}: package.xml has no <exec_depend>{key}</exec_depend>')
    ros_modules = {m for m in imported_modules() if _canon(f'ros-{m}') in {_canon(d) for d in dists.get(m, [])}}
    for key in sorted(keys - ros_modules - {k for k in ROSDEP.values() if k}):
        errors.append(f'package.xml <exec_depend>{key}</exec_depend>: neither an imported ROS package nor a '
                      "rosdep key of rosdistro's python.yaml for a declared distribution (ROSDEP)")
    assert not errors, '\n'.join(errors)


def test_the_dependency_check_finds_what_is_missing(monkeypatch):
    """The check above fails for an undeclared import and for a package.xml key that is not a
    known rosdep key (what package.xml had before: python3-mcap-pip, python3-distributed)."""
    import re
    real = package_xml()
    monkeypatch.setattr(sys.modules[__name__], 'package_xml',
                        lambda: (real[0] | {'python3-mcap-pip'}, real[1]))
    with pytest.raises(AssertionError, match=re.escape('<exec_depend>python3-mcap-pip</exec_depend>: neither')):
        test_every_imported_module_is_declared_in_setup_requirements_and_package_xml()
    monkeypatch.setattr(sys.modules[__name__], 'package_xml', lambda: (real[0] - {'diagnostic_msgs'}, real[1]))
    with pytest.raises(AssertionError, match='diagnostic_msgs .*package.xml has no'):
        test_every_imported_module_is_declared_in_setup_requirements_and_package_xml()
    monkeypatch.setattr(sys.modules[__name__], 'package_xml', lambda: real)
    mods = imported_modules()
    monkeypatch.setattr(sys.modules[__name__], 'imported_modules', lambda: {**mods, 'psutil': ['esdi_ros/x.py']})
    with pytest.raises(AssertionError, match='psutil .*distribution psutil is not in setup.py install_requires'):
        test_every_imported_module_is_declared_in_setup_requirements_and_package_xml()


# --- launch files for ROS installs ------------------------------------------------------------

def launch_nodes(path) -> tuple:
    """(declared arguments {name: entry}, nodes [entry]) of a YAML launch file, checked for the
    shape of the launch_yaml front end: a mapping with one key ``launch`` holding a list of
    one-key mappings (``arg`` / ``node``)."""
    import yaml
    doc = yaml.safe_load(path.read_text(encoding='utf-8'))
    assert isinstance(doc, dict) and list(doc) == ['launch'] and isinstance(doc['launch'], list), \
        f'{path.name}: expected a mapping with the single key "launch" holding a list of actions'
    args, nodes = {}, []
    for i, action in enumerate(doc['launch']):
        assert isinstance(action, dict) and len(action) == 1, f'{path.name}: action {i} is not a one-key mapping'
        (kind, body), = action.items()
        assert kind in ('arg', 'node') and isinstance(body, dict), f'{path.name}: action {i}: {kind!r}'
        if kind == 'arg':
            assert set(body) <= {'name', 'default', 'description'} and 'name' in body, f'{path.name}: arg {body}'
            args[body['name']] = body
        else:
            assert set(body) <= {'pkg', 'exec', 'name', 'namespace', 'output', 'param', 'remap', 'args'} and \
                {'pkg', 'exec', 'name'} <= set(body), f'{path.name}: node {body}'
            nodes.append(body)
    return args, nodes


def test_one_launch_file_per_graph_starts_its_nodes_with_the_scenario_file():
    """launch/<graph>.launch.yaml: valid YAML in the launch file shape; the argument ``scenario``
    (its default an installed scenario of that graph); exactly the graph's nodes
    (esdi_ros/core/graphs.py), each an executable setup.py declares, named as in the graph,
    with the scenario file as its parameter file."""
    import yaml

    from esdi_ros.core import graphs
    exes = executables()
    files = sorted((ROOT / 'launch').glob('*.launch.yaml'))
    assert [f.name for f in files] == sorted(f'{g}.launch.yaml' for g in graphs.GRAPHS)
    for name, spec in graphs.GRAPHS.items():
        path = ROOT / 'launch' / f'{name}.launch.yaml'
        args, nodes = launch_nodes(path)
        assert list(args) == ['scenario'], f'{path.name}: arguments {list(args)}'
        default = args['scenario'].get('default', '')
        prefix = '$(find-pkg-share esdi_ros)/config/'
        assert default.startswith(prefix), f'{path.name}: scenario default {default!r}'
        shipped = ROOT / 'config' / default[len(prefix):]
        assert yaml.safe_load(shipped.read_text())['esdi']['ros__parameters']['graph'] == name, shipped
        assert [n['name'] for n in nodes] == list(spec.node_names), f'{path.name}: nodes'
        for n in nodes:
            where = f'{path.name}: node {n["name"]}'
            assert n['pkg'] == 'esdi_ros', where
            assert n['exec'] in exes, f'{where}: executable {n["exec"]!r} is not in setup.py EXECUTABLES'
            module = spec.node(n['name']).module
            assert exes[n['exec']] == module, f'{where}: {n["exec"]} runs {exes[n["exec"]]}, the graph says {module}'
            assert n.get('param') == [{'from': '$(var scenario)'}], f'{where}: param {n.get("param")}'


def test_launch_check_rejects_a_wrong_launch_file(tmp_path):
    bad = tmp_path / 'x.launch.yaml'
    bad.write_text('launch:\n- node: {pkg: esdi_ros, exec: plant}\n')
    with pytest.raises(AssertionError, match='node'):
        launch_nodes(bad)
    bad.write_text('- node: {pkg: esdi_ros, exec: plant, name: plant}\n')
    with pytest.raises(AssertionError, match='single key "launch"'):
        launch_nodes(bad)


# --- a plain pip install into a fresh venv ------------------------------------------------------

def _run(cmd, timeout, **kw):
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw)
    assert proc.returncode == 0, f'{" ".join(map(str, cmd))} exited with {proc.returncode}:\n' \
                                 f'{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}'
    return proc


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(1500)          # its steps' own limits (pytest.ini's 300 s is for the others)
def test_fresh_venv_pip_install_records_a_bag(tmp_path):
    """A new venv with the ROS wheels, then `pip install .` of the package alone (not editable,
    pinned by constraints.txt; the machine's pip cache and wheel directories serve the
    files): the console scripts, the data files and every dependency are installed, and
    `esdi run --bag` from that venv records a 1 s run (on this session's ROS domain, on this
    machine) that `esdi check` passes.  Slow: ~90 s on this 2-core machine when quiet (venv
    6-10 s, ROS wheels 17-24 s, the package and its dependencies 26-37 s -- unpacking ~150
    wheels --, `esdi run` with its first imports and its plot 17-30 s, `esdi check` 2-5 s);
    several minutes under load."""
    src = tmp_path / 'src'
    _copy_package(src)                                   # the build writes build/ and *.egg-info there
    venv = tmp_path / 'venv'
    _run([sys.executable, '-m', 'venv', venv], 120)
    py, bin_ = venv / 'bin' / 'python', venv / 'bin'
    # Python writes its bytecode caches as on a user's machine (this machine's environment
    # sets PYTHONDONTWRITEBYTECODE: with it and pip's --no-compile every process of the run
    # compiled numpy, rclpy, scipy and matplotlib from source, 35 s for a 1 s run)
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', 'VIRTUAL_ENV', 'AMENT_PREFIX_PATH', 'PYTHONDONTWRITEBYTECODE')}
    env.update(PATH=f'{bin_}:{env["PATH"]}', ROS_DOMAIN_ID=os.environ['ROS_DOMAIN_ID'],
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', MPLBACKEND='Agg')
    pip = [py, '-m', 'pip', 'install', '--quiet', '--disable-pip-version-check', '--no-compile', '-c',
           ROOT / 'constraints.txt']
    _run(pip + _setup_list('ROS_WHEELS'), 600, env=env, cwd=tmp_path)
    _run(pip + [src], 900, env=env, cwd=tmp_path)
    # the package is the installed copy, with its scripts and data files
    where = _run([py, '-c', 'import esdi_ros, esdi_ros.figures as f; print(esdi_ros.__file__); print(f.CONFIG)'],
                 120, env=env, cwd=tmp_path).stdout.split()
    assert where[0].startswith(str(venv)) and 'site-packages' in where[0], where
    assert where[1] == str(venv / 'share' / 'esdi_ros' / 'config'), where
    for graph in ('source_seeking', 'classical_es'):
        assert (venv / 'share' / 'esdi_ros' / 'launch' / f'{graph}.launch.yaml').is_file(), graph
    missing = [exe for exe in executables() if not (bin_ / exe).is_file()]
    assert not missing, f'not installed into {bin_}: {missing}'
    _run([py, '-m', 'pip', 'check'], 120, env=env, cwd=tmp_path)
    bag = tmp_path / 'bag'
    run = _run([bin_ / 'esdi', 'run', venv / 'share/esdi_ros/config/fig4_disk_a1.yaml', '--set', 'plant.duration=1.0',
                '--bag', bag, '--no-progress'], 300, env=env, cwd=tmp_path)
    assert f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}' in run.stderr, run.stderr
    assert (bag / 'metadata.yaml').is_file() and list(bag.glob('*.mcap')), sorted(p.name for p in bag.iterdir())
    check = _run([bin_ / 'esdi', 'check', bag, '--expect', 'any'], 300, env=env, cwd=tmp_path)   # 1 s: not converged
    assert 'PASSED' in check.stdout, check.stdout
