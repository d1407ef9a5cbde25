"""The layering of docs/architecture.md: what import-linter cannot see by itself.

``lint-imports`` (run by tools/run_tests.sh, i.e. ``make test`` and CI) checks the contracts of ``.importlinter``.
Its layers are lists of modules (the CLI modules sit next to library modules in postprocess/, so the layers
cannot be whole packages); these tests make sure that every module is in exactly one layer, so a
new module cannot slip past the contracts, that the ROS contract covers every module below the nodes, and
that no module imports another module's private names (import-linter has no contract for that).
"""

import ast
import configparser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROOT_PACKAGES = ('walker_ros', 'walker_sim', 'walker_daq', 'walker_analysis')

# Private names imported across modules that are allowed for now (each with the issue that removes it): none.
KNOWN_PRIVATE_IMPORTS: set[tuple[str, str, str]] = set()


def _config():
    cp = configparser.ConfigParser()
    cp.read(ROOT / '.importlinter')
    return cp


def _lines(text):
    return [x.strip() for x in text.strip().splitlines() if x.strip()]


def _layers():
    """Module names of each layer of the layers contract, top first."""
    text = _config()['importlinter:contract:layers']['layers']
    return [{m.strip().strip('()') for m in line.replace('|', ':').split(':') if m.strip()} for line in _lines(text)]


def _module_name(path):
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts = parts[:-1]
    return '.'.join(parts)


def _modules():
    """{module name: path} of every module of the three packages."""
    return {
        _module_name(p): p
        for pkg in ROOT_PACKAGES
        for p in sorted((ROOT / pkg).rglob('*.py'))
        if '__pycache__' not in p.parts
    }


def _covering(module, names):
    return {n for n in names if module == n or module.startswith(n + '.')}


def test_every_module_is_in_exactly_one_layer():
    layers = _layers()
    assert len(layers) == 4  # nodes and CLIs, analysis, acquisition and data, physics
    declared = set().union(*layers)
    modules = _modules()
    assert declared <= set(modules), sorted(declared - set(modules))  # no stale names in the contract
    outside, twice = [], []
    for name, path in modules.items():
        hits = [i for i, layer in enumerate(layers) if _covering(name, layer)]
        if len(hits) > 1 or len(_covering(name, declared)) > 1:
            twice.append(name)
        elif not hits:
            # a package __init__ above the layers (walker_sim, walker_analysis.stability, ...): must import nothing
            imports = [n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, (ast.Import, ast.ImportFrom))]
            if path.name != '__init__.py' or imports:
                outside.append(name)
    assert not outside, f'modules in no layer of .importlinter (add them to the layers contract): {outside}'
    assert not twice, f'modules in two layers: {twice}'


def test_ros_contract_covers_every_module_below_the_nodes():
    sources = set(_lines(_config()['importlinter:contract:ros-in-nodes']['source_modules']))
    assert sources == set().union(*_layers()[1:])


def _private_imports():
    modules = _modules()
    found = set()
    for me, path in modules.items():
        package = me if path.name == '__init__.py' else me.rpartition('.')[0]
        tree = ast.parse(path.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split('.')[: len(package.split('.')) - (node.level - 1)]
                    target = '.'.join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ''
                for a in node.names:
                    if f'{target}.{a.name}' in modules:
                        aliases[a.asname or a.name] = f'{target}.{a.name}'
                    elif target in modules and target != me and a.name.startswith('_') and not a.name.startswith('__'):
                        found.add((me, target, a.name))
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in modules and a.asname:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith('_')
                and not node.attr.startswith('__')
                and aliases[node.value.id] != me
            ):
                found.add((me, aliases[node.value.id], node.attr))
    return found


@pytest.mark.slow
def test_no_private_names_imported_across_modules():
    found = _private_imports()
    new = sorted(found - KNOWN_PRIVATE_IMPORTS)
    assert not new, f'private names imported from another module (make them public or move the code): {new}'


def test_the_private_name_check_sees_an_import(tmp_path, monkeypatch):
    """The scanner finds ``from walker_sim.x import _y`` and ``module._y`` (it can fail)."""
    pkg = tmp_path / 'walker_sim'
    pkg.mkdir()
    (pkg / '__init__.py').write_text('')
    (pkg / 'a.py').write_text('_Y = 1\n')
    (pkg / 'b.py').write_text('from walker_sim.a import _Y\nfrom walker_sim import a as m\nZ = m._Y\n')
    monkeypatch.setattr(__import__(__name__), 'ROOT', tmp_path)
    monkeypatch.setattr(__import__(__name__), 'ROOT_PACKAGES', ('walker_sim',))
    assert _private_imports() == {('walker_sim.b', 'walker_sim.a', '_Y')}


@pytest.mark.slow
def test_lint_imports_contracts_hold():
    """The same check as tools/run_tests.sh, so a plain pytest run sees a broken contract too."""
    import shutil
    import subprocess
    import sys

    exe = shutil.which('lint-imports', path=str(Path(sys.executable).parent)) or shutil.which('lint-imports')
    if exe is None:
        pytest.skip('import-linter is not installed (make setup installs it)')
    run = subprocess.run(
        [exe, '--no-cache', '--config', str(ROOT / '.importlinter')],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
