"""
Read YAML found in a bag (``metadata.yaml``, channel QoS, metadata records) we did not write.

:func:`load` refuses, before composing anything, the YAML that costs more than its text:
aliases (one ``*ref`` may stand for a whole tree, so a few lines expand to gigabytes), text
longer than a limit and nesting deeper than :data:`MAX_DEPTH` (PyYAML composes nodes
recursively).  rosbag2 writes none of these.

"""
from typing import Any

from orient_traj.bag.errors import BagError
import yaml

#: The longest YAML text read, in characters (a ``metadata.yaml`` of thousands of topics and
#: files is well under 1 MiB).
MAX_YAML_CHARS = 4 * 2 ** 20
#: The deepest nesting of mappings and sequences read (rosbag2 writes 7 levels).
MAX_DEPTH = 64

_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
_OPEN = (yaml.MappingStartEvent, yaml.SequenceStartEvent)
_CLOSE = (yaml.MappingEndEvent, yaml.SequenceEndEvent)


class HostileYAML(BagError):
    """YAML refused for what it would cost to read; the message is one line."""


def _at(name, mark):
    return name if mark is None else f'{name}, line {mark.line + 1}'


def check(text: str, name: str, limit: int = MAX_YAML_CHARS) -> None:
    """
    Refuse YAML text that is too long, nested too deep or uses aliases.

    Parameters
    ----------
    text : str
        The YAML text.
    name : str
        What the text is, for the message (``path`` or ``path: channel /x``).
    limit : int, optional
        The longest text accepted, in characters.

    Raises
    ------
    HostileYAML
        ``name: rule, got value`` on one line.
    yaml.YAMLError
        If the text is not YAML.

    """
    if len(text) > limit:
        raise HostileYAML(f'{name}: YAML text must be at most {limit} characters, got '
                          f'{len(text)}')
    try:
        _walk(text, name, _LOADER)
    except yaml.YAMLError:
        # libyaml stops at its own nesting limit before giving an event; PyYAML's parser
        # (iterative, slower) says which rule the text breaks, or raises the syntax error.
        _walk(text, name, yaml.SafeLoader)


def _walk(text, name, loader):
    depth = 0
    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, yaml.AliasEvent):
            raise HostileYAML(f'{_at(name, event.start_mark)}: YAML aliases are not read, got '
                              f'{"*" + str(event.anchor)!r}')
        if isinstance(event, _OPEN):
            depth += 1
            if depth > MAX_DEPTH:
                raise HostileYAML(f'{_at(name, event.start_mark)}: YAML nesting must be at most '
                                  f'{MAX_DEPTH} levels deep, got more')
        elif isinstance(event, _CLOSE):
            depth -= 1


def load(text: str, name: str, limit: int = MAX_YAML_CHARS) -> Any:
    """
    Return the YAML value of `text` once :func:`check` accepts it.

    Parameters
    ----------
    text : str
        The YAML text.
    name : str
        What the text is, for the message.
    limit : int, optional
        The longest text accepted, in characters.

    Returns
    -------
    object
        What ``yaml.safe_load`` gives.

    Raises
    ------
    HostileYAML
        For a text too long, too deep or with aliases.
    yaml.YAMLError
        If the text is not YAML.

    """
    check(text, name, limit)
    return yaml.load(text, Loader=_LOADER)
