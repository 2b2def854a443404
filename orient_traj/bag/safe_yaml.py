"""
Read YAML found in a bag (``metadata.yaml``, channel QoS, metadata records) we did not write.

:func:`load` refuses, before composing anything, the YAML that costs more than its text:
aliases (one ``*ref`` may stand for a whole tree, so a few lines expand to gigabytes), text
longer than a limit, nesting deeper than :data:`MAX_DEPTH` (PyYAML composes nodes
recursively) and integers longer than :data:`MAX_INT_CHARS` (Python refuses to convert ints
of thousands of digits, and each costs time quadratic in its length).  A value that does not
construct (a date of month 13) is refused too.  rosbag2 writes none of these.

"""
from typing import Any

from orient_traj.bag.errors import BagError
from orient_traj.errors import clip, printable
import yaml
import yaml.resolver

#: The longest YAML text read, in characters (a ``metadata.yaml`` of thousands of topics and
#: files is well under 1 MiB).
MAX_YAML_CHARS = 4 * 2 ** 20
#: The deepest nesting of mappings and sequences read (rosbag2 writes 7 levels).
MAX_DEPTH = 64
#: The longest integer read, in characters (a uint64 has 20 digits).
MAX_INT_CHARS = 100

_INT_TAG = 'tag:yaml.org,2002:int'
_RESOLVER = yaml.resolver.Resolver()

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


def _field(stack):
    """Name the node being read: ``key.sub[2].name``, from the enclosing mappings and lists."""
    parts = []
    for mapping, count, key in stack:
        if not mapping:
            parts.append(f'[{count - 1}]')
        elif count % 2:
            parts.append('.(a key)' if parts else '(a key)')
        else:
            text = clip(printable(key), 40) if isinstance(key, str) else '?'
            parts.append(f'.{text}' if parts else text)
    return ''.join(parts) or '(the document)'


def _is_int(event):
    if event.tag == _INT_TAG:
        return True
    return event.tag is None and event.implicit[0] and _RESOLVER.resolve(
        yaml.ScalarNode, event.value, (True, False)) == _INT_TAG


def _walk(text, name, loader):
    # Each open mapping or list: is it a mapping, how many nodes it has begun, its last key.
    stack: list[list[Any]] = []
    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, yaml.NodeEvent) and stack:
            parent = stack[-1]
            if parent[0] and not parent[1] % 2:
                parent[2] = event.value if isinstance(event, yaml.ScalarEvent) else None
            parent[1] += 1
        if isinstance(event, yaml.AliasEvent):
            raise HostileYAML(f'{_at(name, event.start_mark)}: YAML aliases are not read, got '
                              f'{"*" + str(event.anchor)!r}')
        if isinstance(event, yaml.ScalarEvent):
            if len(event.value) > MAX_INT_CHARS and _is_int(event):
                raise HostileYAML(
                    f'{_at(name, event.start_mark)}: {_field(stack)}: YAML integers must be at '
                    f'most {MAX_INT_CHARS} characters long, got {len(event.value)}')
        elif isinstance(event, _OPEN):
            stack.append([isinstance(event, yaml.MappingStartEvent), 0, None])
            if len(stack) > MAX_DEPTH:
                raise HostileYAML(f'{_at(name, event.start_mark)}: YAML nesting must be at most '
                                  f'{MAX_DEPTH} levels deep, got more')
        elif isinstance(event, _CLOSE):
            stack.pop()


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
        For a text too long, too deep, with aliases, over-long integers or values that do
        not construct.
    yaml.YAMLError
        If the text is not YAML.

    """
    check(text, name, limit)
    try:
        return yaml.load(text, Loader=_LOADER)
    except (ValueError, OverflowError) as err:
        raise HostileYAML(f'{name}: YAML values must be what their tags say, got '
                          f'{type(err).__name__}: {clip(printable(err))}') from None
