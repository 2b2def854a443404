"""package.xml declares, by rosdep key, every package the installed code imports."""
import ast
import pathlib
import sys
import xml.etree.ElementTree as ElementTree

ROOT = pathlib.Path(__file__).resolve().parents[2]
# The rosdep key of each third-party import (ros/rosdistro rosdep/python.yaml); ROS packages
# are their own keys. rosdep has no key for mcap, nor for lz4 and zstandard (mcap's own
# dependencies, which the bag reader also calls): mcap-ros2-support's key installs them all.
KEYS = {'numpy': 'python3-numpy', 'yaml': 'python3-yaml', 'matplotlib': 'python3-matplotlib',
        'mcap': 'mcap-ros2-support', 'lz4': 'mcap-ros2-support',
        'zstandard': 'mcap-ros2-support'}


def _imported_top_level():
    names = set()
    for path in (ROOT / 'orient_traj').rglob('*.py'):
        # The GUI is an optional extra installed with pip (.[gui]), not by rosdep: viser has
        # no rosdep key, and the node never imports it.
        if path.is_relative_to(ROOT / 'orient_traj' / 'gui'):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                names.update(alias.name.partition('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.partition('.')[0])
    return names - set(sys.stdlib_module_names) - {'orient_traj'}


def test_every_import_is_an_exec_depend():
    """`rosdep install --from-paths src` brings every module the package imports."""
    tree = ElementTree.parse(ROOT / 'package.xml')
    declared = {element.text for element in tree.getroot().iter('exec_depend')}
    imported = _imported_top_level()
    assert {'numpy', 'rclpy', 'mcap', 'matplotlib'} <= imported
    missing = sorted(name for name in imported if KEYS.get(name, name) not in declared)
    assert not missing, f'imported but not in package.xml: {missing}'
