"""
Message definitions and type hashes for recorded topics, from the installed interfaces.

The schema text is what rosbag2's ``LocalMessageDefinitionSource::get_full_text``
(rosbag2_cpp, Jazzy) writes into an MCAP ``ros2msg`` schema: the root ``.msg`` file, then
each dependency not yet seen, depth first in sorted order, every one after a line of 80
``=`` and a line ``MSG: pkg/Type``.  The type hash (``RIHS01_...``) is the one that
rosidl generated into ``share/<pkg>/msg/<Type>.json`` and compiled into the type support,
i.e. what the ROS graph reports as ``topic_type_hash`` and rosbag2 records as
``type_description_hash``.

"""
import functools
import json
import os
import re
import sys

from orient_traj.bag.errors import BagError

#: The line rosbag2 puts before each dependency (80 ``=``).
DELIMITER = '=' * 80

# The same patterns as rosbag2_cpp/src/rosbag2_cpp/message_definitions/
# local_message_definition_source.cpp, so the dependency order is rosbag2's.
_TYPE_NAME = re.compile(r'^([a-zA-Z0-9_]+)/(?:msg/)?([a-zA-Z0-9_]+)$')
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string'))


def split_type_name(type_name: str) -> tuple[str, str]:
    """
    Split ``pkg/msg/Type`` (or ``pkg/Type``) into ``(pkg, Type)``.

    Parameters
    ----------
    type_name : str
        A ROS 2 message type name.

    Returns
    -------
    tuple of str
        The package and the message name.

    """
    match = _TYPE_NAME.match(type_name) if isinstance(type_name, str) else None
    if match is None:
        raise BagError(
            f'type: must be a message type pkg/msg/Type, got {type_name!r}')
    return match.group(1), match.group(2)


def _share_dirs():
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    # Without a sourced ROS, the interfaces are pip-installed into this Python's prefix.
    prefixes.append(sys.prefix)
    return [os.path.join(prefix, 'share') for prefix in prefixes if prefix]


def _interface_file(package, name, ext):
    for share in _share_dirs():
        path = os.path.join(share, package, 'msg', name + ext)
        if os.path.isfile(path):
            return path
    raise BagError(
        f'type: no installed definition for {package}/msg/{name} '
        f'(looked for share/{package}/msg/{name}{ext} under AMENT_PREFIX_PATH and the '
        'Python prefix)')


def _dependencies(text, package):
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def _msg_text(package, name):
    with open(_interface_file(package, name, '.msg'), encoding='utf-8') as stream:
        return stream.read()


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """
    Return the full ``ros2msg`` text of a message type, as rosbag2 records it.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``, e.g. ``geometry_msgs/msg/PoseStamped``.

    Returns
    -------
    str
        The root definition followed by every nested definition.

    """
    seen = set()

    def append(package, name):
        text = _msg_text(package, name)
        result = text
        for dep in _dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            dep_package, dep_name = split_type_name(dep)
            result += f'\n{DELIMITER}\nMSG: {dep}\n' + append(dep_package, dep_name)
        return result

    return append(*split_type_name(type_name))


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """
    Return the ``RIHS01_...`` type description hash of a message type.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Type``.

    Returns
    -------
    str
        The hash string, as ``ros2 topic info -v`` prints it.

    """
    package, name = split_type_name(type_name)
    path = _interface_file(package, name, '.json')
    with open(path, encoding='utf-8') as stream:
        description = json.load(stream)
    full_name = f'{package}/msg/{name}'
    for entry in description.get('type_hashes', ()):
        if entry.get('type_name') == full_name:
            return entry['hash_string']
    raise BagError(f'type: {path} holds no type hash for {full_name}')
