"""The package's layers: imports point one way, and every module imports on its own."""
import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'orient_traj'
# The pure-numpy core: it imports nothing of the layers above it, nor their libraries.
CORE = ('errors', 'text', 'rotations', 'jet', 'interpolate', 'timing', 'trajectory')
ABOVE_CORE = ('orient_traj.ros', 'orient_traj.bag', 'orient_traj.cli', 'orient_traj.series',
              'orient_traj.compare', 'orient_traj.plot', 'orient_traj.gui', 'rclpy', 'yaml',
              'mcap', 'matplotlib', 'viser')
# The GUI is an optional extra: nothing but the CLI's gui command imports it or its library.
GUI = ('orient_traj.gui', 'viser', 'websockets', 'playwright')
# ROS client library and message packages: only ros/ and bag/ touch them.
ROS = ('rclpy', 'rosidl_runtime_py', 'builtin_interfaces', 'geometry_msgs', 'nav_msgs',
       'std_msgs', 'std_srvs', 'visualization_msgs', 'rcl_interfaces', 'rosgraph_msgs',
       'diagnostic_msgs')


def _modules():
    for path in sorted(PACKAGE.rglob('*.py')):
        parts = path.relative_to(ROOT).with_suffix('').parts
        if parts[-1] == '__init__':
            parts = parts[:-1]
        yield '.'.join(parts), path


MODULES = dict(_modules())


def _imports(path, module):
    """Every module `path` imports, at load time or inside functions."""
    package = module if path.name == '__init__.py' else module.rpartition('.')[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                anchor = package.split('.')[:len(package.split('.')) - node.level + 1]
                base = '.'.join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f'{base}.{alias.name}' for alias in node.names)
    return found


def _within(name, prefixes):
    return any(name == prefix or name.startswith(prefix + '.') for prefix in prefixes)


def test_every_module_is_seen():
    """The rules below look at the whole package (a guard against a wrong root)."""
    assert {'orient_traj', 'orient_traj.trajectory', 'orient_traj.ros.node',
            'orient_traj.bag.reader', 'orient_traj.cli'} <= set(MODULES)


@pytest.mark.parametrize('module', sorted(MODULES))
def test_layering(module):
    """Only ros/ and bag/ touch rclpy; nothing imports cli, only cli's gui the GUI; core alone."""
    imported = _imports(MODULES[module], module)
    if not _within(module, ('orient_traj.ros', 'orient_traj.bag')):
        assert not [name for name in imported if _within(name, ROS)], module
    if not _within(module, ('orient_traj.cli',)):
        assert not [name for name in imported if _within(name, ('orient_traj.cli',))], module
    if not _within(module, ('orient_traj.gui', 'orient_traj.cli.gui')):
        assert not [name for name in imported if _within(name, GUI)], module
    if _within(module, tuple(f'orient_traj.{name}' for name in CORE)) or module == 'orient_traj':
        assert not [name for name in imported if _within(name, ABOVE_CORE)], module


def test_every_module_imports_alone():
    """Each module imports first in a fresh interpreter: no cycle hides behind an order."""
    script = ('import importlib, sys\n'
              'module = sys.argv[1]\n'
              'importlib.import_module(module)\n'
              "core = module == 'orient_traj' or module.split('.')[1] in sys.argv[2:]\n"
              "assert not core or 'rclpy' not in sys.modules, 'imported rclpy'\n"
              "assert not core or 'matplotlib' not in sys.modules, 'imported matplotlib'\n")
    failures = []
    for module in sorted(MODULES):
        done = subprocess.run([sys.executable, '-c', script, module, *CORE], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
        if done.returncode:
            failures.append(f'{module}: {done.stderr.strip().splitlines()[-1]}')
    assert not failures, '\n'.join(failures)
