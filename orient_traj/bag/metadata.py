"""
rosbag2's bag metadata: built, written as rosbag2 writes it, and read back with care.

``bag_metadata(files, topics)`` builds the ``BagMetadata`` mapping (version 9) that a bag
holds twice, in the MCAP metadata record ``rosbag2`` and in ``metadata.yaml``;
``dump_yaml(value)`` writes YAML as rosbag2's yaml-cpp emitter does, and
``write_metadata_yaml(bag_dir, metadata)`` replaces ``metadata.yaml`` atomically.

``parse_metadata_yaml(raw, yaml_path, bag_path)`` reads the bytes of a ``metadata.yaml``
we did not write: bounded, alias-free YAML (:mod:`orient_traj.bag.safe_yaml`), mcap storage
only, and the values the reader and ``info --reindex`` use checked; a file that is not
(yet) such a document gives None, so the reader falls back to the ``.mcap`` files it finds.

"""
import os
import re
from typing import Any, Sequence

from orient_traj.bag import safe_yaml
from orient_traj.bag.errors import BagError
from orient_traj.files import replace_text
import yaml

#: The rosbag2 metadata version written (rosbag2_storage/bag_metadata.hpp, Jazzy).
METADATA_VERSION = 9
METADATA_FILE = 'metadata.yaml'
# rosbag2 writes this starting time for a bag without messages (time_point::max()).
EMPTY_START = 2 ** 63 - 1
#: The longest ``metadata.yaml`` read, in bytes.
MAX_METADATA_YAML_BYTES = safe_yaml.MAX_YAML_CHARS

#: One storage file of a bag: its path relative to the bag directory, first and last log
#: time in ns (None without messages) and message count.
FileEntry = tuple[str, int | None, int | None, int]

# Strings that YAML would read back as something else (numbers, booleans, null) or that
# hold characters needing quotes; everything else is written plain, as yaml-cpp does.
_PLAIN = re.compile(r'[A-Za-z_/][A-Za-z0-9_./-]*\Z')
_SPECIAL = frozenset(('y', 'n', 'yes', 'no', 'true', 'false', 'on', 'off', 'null', 'nan',
                      'inf'))
# Inside double quotes YAML takes printable characters as they are, except these: the line
# breaks of YAML 1.1 (U+0085, U+2028, U+2029), the quote, the backslash and a byte order mark.
_RAW = re.compile('[\x20-\x7e\xa0-\ud7ff\ue000-\ufefe\uff00-\ufffd\U00010000-\U0010ffff]')
_ESCAPES = {'\0': '\\0', '\a': '\\a', '\b': '\\b', '\t': '\\t', '\n': '\\n', '\v': '\\v',
            '\f': '\\f', '\r': '\\r', '\x1b': '\\e', '"': '\\"', '\\': '\\\\', '\x85': '\\N',
            '\u2028': '\\L', '\u2029': '\\P'}
# YAML reads a key written on its line (``key: value``) up to this many characters long;
# a longer one is written as an explicit key (``? key`` then ``: value``).
_LONGEST_KEY = 1000


def _escape(char: str) -> str:
    if char in _ESCAPES:
        return _ESCAPES[char]
    if _RAW.match(char):
        return char
    code = ord(char)
    return (f'\\x{code:02x}' if code < 0x100 else f'\\u{code:04x}' if code < 0x10000
            else f'\\U{code:08x}')


def _quoted(text: str) -> str:
    """Return `text` double-quoted with escapes: YAML reads back exactly `text`."""
    return '"' + ''.join(_escape(char) for char in text) + '"'


def _scalar(value: object) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (dict, list)) and not value:
        return '{}' if isinstance(value, dict) else '[]'
    text = str(value)
    if _PLAIN.match(text) and text.lower() not in _SPECIAL:
        return text
    return _quoted(text)


def _emit(value: dict[str, Any] | list[Any], indent: int, lines: list[str]) -> None:
    pad = ' ' * indent
    if isinstance(value, dict):
        for key, item in value.items():
            name = _scalar(key)
            if len(name) > _LONGEST_KEY:
                lines.append(f'{pad}? {name}')
                name = ''
            if isinstance(item, (dict, list)) and item:
                lines.append(f'{pad}{name}:')
                _emit(item, indent + 2, lines)
            elif isinstance(item, list):
                lines.append(f'{pad}{name}:')
                lines.append(f'{pad}  []')
            else:
                lines.append(f'{pad}{name}: {_scalar(item)}')
        return
    for item in value:
        if isinstance(item, (dict, list)) and item:
            sub: list[str] = []
            _emit(item, indent + 2, sub)
            lines.append(f'{pad}- {sub[0][indent + 2:]}')
            lines.extend(sub[1:])
        else:
            lines.append(f'{pad}- {_scalar(item)}')


def dump_yaml(value: dict[str, Any] | list[Any]) -> str:
    """
    Write a dict or list as yaml-cpp's emitter does for rosbag2 metadata.

    Block style, two spaces per level, sequences indented under their key, ``~`` for
    null, ``""`` for an empty string and no newline at the end.  A string (key or value)
    that is not plain-safe is double-quoted with escapes, so that YAML reads back the same
    string whatever it holds (line breaks, control characters, ``: `` or ``#``).

    Parameters
    ----------
    value : dict or list
        Nested dicts, lists, strings, ints, bools and None.

    Returns
    -------
    str
        The YAML text.

    """
    lines: list[str] = []
    _emit(value, 0, lines)
    return '\n'.join(lines)


def _span(start: int | None, end: int | None) -> tuple[int, int]:
    """Return a starting time and duration in ns as rosbag2 writes them (no messages: none)."""
    if start is None or end is None:
        return EMPTY_START, 0
    return start, end - start


def bag_metadata(files: Sequence[FileEntry], topics: Sequence[dict[str, Any]], *,
                 ros_distro: str | None = None,
                 custom_data: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    Build the rosbag2 ``BagMetadata`` mapping (version 9).

    Parameters
    ----------
    files : list of (str, int or None, int or None, int)
        Per storage file: its path relative to the bag directory, first and last log time
        in ns (None without messages) and message count.
    topics : list of dict
        Per topic: ``name``, ``type``, ``offered_qos_profiles`` (list of dicts as
        :func:`orient_traj.bag.qos.qos_to_dict` gives), ``type_description_hash`` and
        ``message_count``.
    ros_distro : str, optional
        Defaults to ``$ROS_DISTRO`` or ``jazzy``.
    custom_data : dict of str, optional
        rosbag2's free ``custom_data`` map.

    Returns
    -------
    dict
        Keys in rosbag2's order (rosbag2_storage/include/rosbag2_storage/yaml.hpp); an
        empty bag gets rosbag2's starting time ``time_point::max()`` and duration 0.

    """
    starts = [start for _, start, _, _ in files if start is not None]
    ends = [end for _, _, end, _ in files if end is not None]
    start, duration = _span(min(starts) if starts else None, max(ends) if ends else None)
    entries = []
    for name, file_start, file_end, file_count in files:
        entry_start, entry_duration = _span(file_start, file_end)
        entries.append({
            'path': name,
            'starting_time': {'nanoseconds_since_epoch': entry_start},
            'duration': {'nanoseconds': entry_duration},
            'message_count': file_count,
        })
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(topic['message_count'] for topic in topics),
        'topics_with_message_count': [{
            'topic_metadata': {
                'name': topic['name'],
                'type': topic['type'],
                'serialization_format': topic.get('serialization_format', 'cdr'),
                'offered_qos_profiles': topic['offered_qos_profiles'],
                'type_description_hash': topic['type_description_hash'],
            },
            'message_count': topic['message_count'],
        } for topic in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [name for name, _, _, _ in files],
        'files': entries,
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ros_distro or os.environ.get('ROS_DISTRO') or 'jazzy',
    }


def write_metadata_yaml(bag_dir: str, metadata: dict[str, Any]) -> None:
    """
    Write ``bag_dir/metadata.yaml`` atomically (a crash leaves the old one or the new).

    Parameters
    ----------
    bag_dir : str
        The bag directory.
    metadata : dict
        As :func:`bag_metadata` returns.

    """
    replace_text(os.path.join(bag_dir, METADATA_FILE),
                 dump_yaml({'rosbag2_bagfile_information': metadata}), 0o644)


def _check_values(info: dict[str, Any], yaml_path: str) -> None:
    """Refuse the values of ``metadata.yaml`` that the reader and ``--reindex`` use."""
    names = info['relative_file_paths']
    if not isinstance(names, list):
        raise BagError(f'{yaml_path}: relative_file_paths must be a list of file names, got '
                       f'{str(names)[:60]!r}')
    distro = info.get('ros_distro')
    if distro is not None and not isinstance(distro, str):
        raise BagError(f'{yaml_path}: ros_distro must be a name, got {str(distro)[:60]!r}')
    custom = info.get('custom_data')
    scalar = (str, int, float, bool)
    if custom is not None and not (isinstance(custom, dict) and all(
            isinstance(key, scalar) and (value is None or isinstance(value, scalar))
            for key, value in custom.items())):
        raise BagError(f'{yaml_path}: custom_data must map names to strings, got '
                       f'{str(custom)[:60]!r}')


def parse_metadata_yaml(raw: bytes, yaml_path: str, bag_path: str) -> dict[str, Any] | None:
    """
    Return ``rosbag2_bagfile_information`` of a ``metadata.yaml``'s bytes, checked.

    Parameters
    ----------
    raw : bytes
        The file's bytes (read up to one past :data:`MAX_METADATA_YAML_BYTES`).
    yaml_path : str
        The file, as messages name it.
    bag_path : str
        The bag directory, as messages name it.

    Returns
    -------
    dict or None
        The bag information; None for a file that is no YAML (half-written) or holds no
        ``rosbag2_bagfile_information`` with ``relative_file_paths``.

    Raises
    ------
    BagError
        For a file too long, hostile YAML (:mod:`orient_traj.bag.safe_yaml`), a storage
        other than mcap, or a malformed ``relative_file_paths``, ``ros_distro`` or
        ``custom_data``.

    """
    if len(raw) > MAX_METADATA_YAML_BYTES:
        raise BagError(f'{yaml_path}: must be at most {MAX_METADATA_YAML_BYTES} bytes, got '
                       f'more')
    try:
        document = safe_yaml.load(raw.decode('utf-8'), yaml_path)
    except (yaml.YAMLError, UnicodeDecodeError):
        return None  # a half-written file: the reader looks for the files instead
    info = document.get('rosbag2_bagfile_information') if isinstance(document, dict) else None
    if not isinstance(info, dict) or 'relative_file_paths' not in info:
        return None
    storage = info.get('storage_identifier', '')
    if storage != 'mcap':
        raise BagError(f'{bag_path}: storage {storage!r} is not supported: only mcap bags')
    _check_values(info, yaml_path)
    return info
