"""The package's layers, read from the import statements (``ast``; nothing is imported):

* ``esdi_ros/core`` imports neither rclpy (nor any ROS Python package) nor anything of
  esdi_ros outside the core (nodes, commands, launch, cli, figures);
* in ``esdi_ros/nodes`` a node module (one executable: listed in setup.py's EXECUTABLES
  or run as ``python -m``, i.e. with an ``if __name__ == '__main__'`` block) imports no
  other node module, only the core and the shared modules; a shared module imports no
  node module.
"""
import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
PKG = ROOT / 'esdi_ros'
NODES = PKG / 'nodes'
#: the nodes there are today (a new node is found by setup.py or its __main__ block)
KNOWN_NODES = {'plant', 'sensor', 'highpass', 'controller', 'recorder', 'replay', 'siso_plant', 'es_controller',
               'field_map'}
#: top-level packages the core must not import
ROS_PACKAGES = ('rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'rosidl_parser', 'builtin_interfaces',
                'rosgraph_msgs')


def module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT).with_suffix('')
    parts = rel.parts[:-1] if rel.name == '__init__' else rel.parts
    return '.'.join(parts)


def imports(path: pathlib.Path, package: str | None = None) -> set:
    """The modules ``path`` imports, absolute (anywhere in the file, also inside functions):
    for ``from M import a`` both M and M.a (a may be a submodule); also literal
    ``importlib.import_module('...')`` / ``__import__('...')`` calls.  Relative imports
    resolve against ``package`` (default: the package of ``path`` in the repository)."""
    tree = ast.parse(path.read_text(encoding='utf-8'), str(path))
    if package is None:
        package = module_name(path) if path.name == '__init__.py' else module_name(path).rpartition('.')[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')
                base = base[:len(base) - (node.level - 1)]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.add(mod)
            out.update(f'{mod}.{a.name}' for a in node.names if a.name != '*')
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and (getattr(node.func, 'attr', None) == 'import_module' or getattr(node.func, 'id', None)
                   in ('import_module', '__import__'))):
            out.add(node.args[0].value)
    return out


def setup_node_modules() -> set:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    table = next(n for n in tree.body if isinstance(n, ast.Assign) and getattr(n.targets[0], 'id', '') == 'EXECUTABLES')
    return {m.rsplit('.', 1)[1] for m in ast.literal_eval(table.value).values() if m.startswith('esdi_ros.nodes.')}


def runs_as_main(path: pathlib.Path) -> bool:
    """True if the module has an ``if __name__ == '__main__':`` block."""
    for node in ast.parse(path.read_text(encoding='utf-8')).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare):
            sides = [node.test.left, *node.test.comparators]
            if any(isinstance(s, ast.Name) and s.id == '__name__' for s in sides) and \
               any(isinstance(s, ast.Constant) and s.value == '__main__' for s in sides):
                return True
    return False


def node_package():
    """({node module: path}, {shared module: path}) of esdi_ros/nodes."""
    from_setup = setup_node_modules()
    nodes, shared = {}, {}
    for path in sorted(NODES.glob('*.py')):
        if path.name == '__init__.py':
            continue
        (nodes if path.stem in from_setup or runs_as_main(path) else shared)[path.stem] = path
    return nodes, shared


def test_the_node_modules_are_found():
    nodes, shared = node_package()
    assert KNOWN_NODES <= set(nodes), sorted(KNOWN_NODES - set(nodes))
    assert setup_node_modules() <= set(nodes)
    assert {'messages', 'parameters', 'readiness', 'runtime'} <= set(shared)


def test_no_node_module_imports_another_node_module():
    nodes, shared = node_package()
    bad = []
    for name, path in nodes.items():
        others = {f'esdi_ros.nodes.{n}' for n in nodes if n != name}
        bad += [f'{path.relative_to(ROOT)} imports {m}' for m in sorted(imports(path) & others)]
    assert not bad, 'a node module imports another node module (move what they share to a shared module ' \
                    f'of esdi_ros/nodes: {", ".join(sorted(shared))}):\n' + '\n'.join(bad)


def test_shared_node_modules_import_no_node_module():
    nodes, shared = node_package()
    node_mods = {f'esdi_ros.nodes.{n}' for n in nodes}
    bad = [f'{path.relative_to(ROOT)} imports {m}' for path in shared.values() for m in sorted(imports(path) & node_mods)]
    assert not bad, '\n'.join(bad)


def test_the_core_imports_neither_ros_nor_the_rest_of_esdi_ros():
    bad = []
    for path in sorted((PKG / 'core').glob('*.py')):
        for m in sorted(imports(path)):
            top = m.split('.')[0]
            if top in ROS_PACKAGES or top.endswith('_msgs') or top.startswith('rosidl'):
                bad.append(f'{path.relative_to(ROOT)} imports {m} (ROS)')
            elif top == 'esdi_ros' and '.' in m and not m.startswith('esdi_ros.core'):
                bad.append(f'{path.relative_to(ROOT)} imports {m}')
    assert not bad, '\n'.join(bad)


def test_the_import_reader_sees_what_it_must(tmp_path):
    """The checks above rest on imports(): relative, absolute, nested and dynamic imports."""
    pkg = tmp_path / 'esdi_ros' / 'nodes'
    pkg.mkdir(parents=True)
    f = pkg / 'probe.py'
    f.write_text('from . import plant, runtime\nfrom .siso_plant import X\nfrom ..core import bag\n'
                 'import esdi_ros.nodes.sensor\ndef f():\n    from esdi_ros.nodes import recorder\n'
                 "    importlib.import_module('esdi_ros.nodes.replay')\n")
    global ROOT
    old, ROOT = ROOT, tmp_path
    try:
        got = imports(f)
    finally:
        ROOT = old
    assert {'esdi_ros.nodes.plant', 'esdi_ros.nodes.runtime', 'esdi_ros.nodes.siso_plant', 'esdi_ros.core.bag',
            'esdi_ros.nodes.sensor', 'esdi_ros.nodes.recorder', 'esdi_ros.nodes.replay'} <= got
