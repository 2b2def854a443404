"""Launch arguments read as rcl will read them, so that what it cannot read is one line of ours."""
import math
import os
import re
import stat

from orient_traj.errors import clip, fail, printable, shown as shown_value
from orient_traj.ros.parameters import MAX_PATH
import yaml

# Flags of a --ros-args section whose value is the next argument.
_PARAM_FLAGS = ('-p', '--param')
_FILE_FLAG = '--params-file'
_OTHER_VALUED = ('-r', '--remap', '-e', '--enclave', '--log-level', '--log-config-file',
                 '--log-file-name')
_PARAMS_KEY = 'ros__parameters'
CALL_FORM = 'orientation text is written in the call form, e.g. quaternion(0, 0, 0, 1)'
ONE_TYPE = ('every item must be of one type (rcl reads 1 as an integer, 1.0 as a double, '
            'true as a bool, anything else as a string)')
# rcl's own reading of a plain scalar (rcl_yaml_param_parser get_value): these words are
# bools, then what strtol (base 0) reads whole is an integer, then what strtod reads whole.
_BOOLS = frozenset('y Y yes Yes YES true True TRUE on On ON '
                   'n N no No NO false False FALSE off Off OFF'.split())
_INTEGER = re.compile(r'[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_SPECIAL_DOUBLE = re.compile(r'[+-]?\.(inf|Inf|INF)|\.(nan|NaN|NAN)')
# A params file is read whole before rcl reads it again: a regular file of at most this many
# bytes (the paper's scenario takes a few hundred; 10,000 waypoints of 400 characters fit).
MAX_PARAMS_FILE = 4 * 1024 * 1024
# Nesting of YAML mappings and lists, checked on each event before the node it starts is built
# (PyYAML builds nested nodes recursively): node namespaces, ros__parameters and dotted
# names need a handful of levels. And the values (scalars, mappings and lists), likewise
# counted as they come: PyYAML's nodes take ~1 kB each; 10,000 waypoints and every other
# parameter need far fewer.
MAX_YAML_DEPTH = 32
MAX_YAML_VALUES = 100_000
# Longest number read: an int64 takes 20 characters and a double's shortest repr 24; Python's
# int() refuses more than 4300 decimal digits, and rcl reads what strtol and strtod cannot
# take (1e5000 overflows) as a string, which no parameter of ours expects unquoted.
MAX_NUMBER = 100


def check(argv):
    """
    Refuse what rcl could not read in the ``-p`` overrides and ``--params-file`` files.

    rcl prints a line of its own before it fails and words some mistakes vaguely (an empty
    ``-p goal:=`` is "error not set"); this reads the same arguments first, with the rules
    of rcl's YAML parser, and says what is wrong in one line.

    Parameters
    ----------
    argv : list of str
        The command line, program name first, as `rclpy.init` takes it.

    Returns
    -------
    frozenset of str
        The parameter names given only in params-file sections for every node (a node path
        with a wildcard, e.g. ``/**``), where names for other nodes are to be expected.

    Raises
    ------
    orient_traj.OrientationError
        Naming the parameter (or the file and line), the rule and the value.

    """
    shared, own = set(), set()
    for flag, value in _ros_arguments(argv):
        if flag == _FILE_FLAG:
            for name, wildcard in check_params_file(value):
                (shared if wildcard else own).add(name)
        else:
            own.add(check_override(value).rpartition(':')[2])
    return frozenset(shared - own)


def _ros_arguments(argv):
    """Yield (flag, value) of every -p and --params-file inside argv's --ros-args sections."""
    inside = False
    args = iter(argv[1:])
    for arg in args:
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg in _PARAM_FLAGS + (_FILE_FLAG,):
            value = next(args, None)
            if value is None:
                fail(arg, 'must be followed by '
                     + ('a file' if arg == _FILE_FLAG else 'name:=value'), 'nothing')
            yield arg, value
        elif inside and arg in _OTHER_VALUED:
            next(args, None)


def check_override(rule):
    """
    Refuse a ``-p [node:]name:=value`` override rcl could not read.

    Parameters
    ----------
    rule : str
        The argument after ``-p``.

    Returns
    -------
    str
        What stands before ``:=``.

    Raises
    ------
    orient_traj.OrientationError
        Naming the parameter, the rule and the value.

    """
    name, assign, text = rule.partition(':=')
    if not assign:
        fail('-p', 'must be followed by name:=value', shown_value(rule))
    if not name.isprintable():
        # rcl's lexer refuses it too, quoting the rule raw in its message.
        fail('-p', 'a parameter name must not hold control characters', shown_value(name))
    documents = _compose(text, _named(name), by_line=False)
    _check_value(_named(name), documents[0] if documents else None, text)
    return name


def check_params_file(path):
    """
    Refuse a ``--params-file`` that rcl could not read.

    Parameters
    ----------
    path : str
        The file.

    Returns
    -------
    list of (str, bool)
        Every parameter name the file gives, and whether its node path has a wildcard.

    Raises
    ------
    orient_traj.OrientationError
        Naming the file, the line and the parameter, the rule and the value.

    """
    where = f'params file {_named(path, MAX_PATH)}'
    text = _read_params_file(path, where)
    names = []
    for root in _compose(text, where, by_line=True):
        if isinstance(root, yaml.MappingNode):
            _check_nodes(root, where, text, names, wildcard=False)
        elif isinstance(root, yaml.SequenceNode) or _empty(root):
            fail(f'{where}, line {root.start_mark.line + 1}',
                 f'must map node names to {_PARAMS_KEY}', shown_value(_shown(root, text)))
    return names


def _named(text, limit=None):
    """Return a name from outside as a message shows it: escaped, then cut."""
    text = printable(text)
    return clip(text) if limit is None else text if len(text) <= limit else clip(text)


def _read_params_file(path, where):
    """Return the text of a regular file of at most `MAX_PARAMS_FILE` bytes, UTF-8."""
    try:
        # O_NONBLOCK: opening a FIFO must not wait for a writer; it is refused below.
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    except (OSError, ValueError) as err:
        fail(where, 'must be a readable YAML file', str(err))
    mode = os.fstat(descriptor).st_mode
    if not stat.S_ISREG(mode):
        os.close(descriptor)
        fail(where, 'must be a regular file (not a device, FIFO, socket or directory)',
             _file_kind(mode))
    with open(descriptor, 'rb') as file:
        try:
            data = file.read(MAX_PARAMS_FILE + 1)
        except OSError as err:
            fail(where, 'must be a readable YAML file', str(err))
    if len(data) > MAX_PARAMS_FILE:
        fail(where, f'must be at most {MAX_PARAMS_FILE} bytes', f'more than {MAX_PARAMS_FILE}')
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError as err:
        fail(where, 'must be a readable YAML file', str(err))


def _file_kind(mode):
    for test, kind in ((stat.S_ISDIR, 'a directory'), (stat.S_ISCHR, 'a character device'),
                       (stat.S_ISBLK, 'a block device'), (stat.S_ISFIFO, 'a FIFO'),
                       (stat.S_ISSOCK, 'a socket')):
        if test(mode):
            return kind
    return f'mode {stat.filemode(mode)}'


def _compose(text, name, *, by_line):
    """Return the YAML documents of `text`, refusing what rcl's event parser would not take."""
    lines = text.splitlines()

    def at(mark):
        return name if mark is None or not by_line else f'{name}, line {mark.line + 1}'

    loader = None
    try:
        # Its reader may refuse the text already: a control character.
        loader = _BoundedLoader(text, at)
        documents = []
        while loader.check_node():
            documents.append(loader.get_node())
        return documents
    except yaml.MarkedYAMLError as err:
        problem = printable(err.problem or str(err).splitlines()[0])
        if 'mapping values' in problem:
            problem += '; ' + CALL_FORM
        # At the end of the text (an unclosed quote) the line where it began says more.
        mark = err.problem_mark
        if mark is None or mark.line >= len(lines):
            mark = err.context_mark
        shown = lines[mark.line].strip() if mark is not None and mark.line < len(lines) else text
        fail(at(mark), f'YAML cannot read it ({problem})', shown_value(shown))
    except yaml.YAMLError as err:
        fail(name, 'YAML cannot read it', _named(str(err).splitlines()[0]))
    finally:
        if loader is not None:
            loader.dispose()


class _BoundedLoader(yaml.SafeLoader):
    """
    PyYAML's safe composer, its events bounded as they come, before the nodes they make.

    Aliases, nesting past `MAX_YAML_DEPTH` and more than `MAX_YAML_VALUES` nodes are refused
    in one pass: the composer builds nested nodes recursively, one level per event read.

    """

    def __init__(self, text, at):
        super().__init__(text)
        self._at = at
        self._depth = self._values = 0

    def get_event(self):
        """Return the next event of the stream, refusing it if it breaks a bound."""
        event = super().get_event()
        if isinstance(event, yaml.AliasEvent):
            fail(self._at(event.start_mark), 'rcl does not read YAML aliases',
                 shown_value('*' + event.anchor))
        if isinstance(event, yaml.CollectionStartEvent):
            self._depth += 1
            if self._depth > MAX_YAML_DEPTH:
                fail(self._at(event.start_mark), f'YAML nesting must be at most '
                     f'{MAX_YAML_DEPTH} levels of mappings and lists',
                     f'more than {MAX_YAML_DEPTH}')
        elif isinstance(event, yaml.CollectionEndEvent):
            self._depth -= 1
        if isinstance(event, (yaml.ScalarEvent, yaml.CollectionStartEvent)):
            self._values += 1
            if self._values > MAX_YAML_VALUES:
                fail(self._at(event.start_mark), f'YAML must hold at most {MAX_YAML_VALUES} '
                     'values', f'more than {MAX_YAML_VALUES}')
        return event


def _check_nodes(mapping, where, text, names, *, wildcard):
    """Check the node-name levels of a params file down to each ``ros__parameters``."""
    for key, value in mapping.value:
        line = f'{where}, line {key.start_mark.line + 1}'
        _check_key(key, line, text)
        if key.value == _PARAMS_KEY:
            if not isinstance(value, yaml.MappingNode):
                fail(f'{line}: {_PARAMS_KEY}', 'must map parameter names to values',
                     shown_value(_shown(value, text)))
            names.extend((name, wildcard) for name in _check_parameters(value, '', where, text))
        elif isinstance(value, yaml.MappingNode):
            _check_nodes(value, where, text, names, wildcard=wildcard or '*' in key.value)
        else:
            fail(f'{line}: {_named(key.value)}', f'must be a node name holding {_PARAMS_KEY}',
                 shown_value(_shown(value, text)))


def _check_parameters(mapping, prefix, where, text):
    """Check the parameters of one node and yield their names, dotted as rcl makes them."""
    for key, value in mapping.value:
        line = f'{where}, line {key.start_mark.line + 1}'
        _check_key(key, line, text)
        name = prefix + key.value
        if isinstance(value, yaml.MappingNode) and value.value:
            yield from _check_parameters(value, name + '.', where, text)
        else:
            # rcl reads {} as a parameter without a value.
            if not isinstance(value, yaml.MappingNode):
                _check_value(f'{line}: {_named(name)}', value, _shown(value, text))
            yield name


def _check_key(key, line, text):
    if not isinstance(key, yaml.ScalarNode):
        fail(line, 'a key must be a name', shown_value(_shown(key, text)))


def _check_value(name, node, shown):
    """Refuse a parameter value rcl would not read: nothing, a mapping, a list of mixed types."""
    # rcl reads an override of blanks or a comment as unset, but nothing at all as an error.
    if node is None:
        if not shown:
            fail(name, 'must have a value', shown_value(shown))
        return
    if _empty(node):
        fail(name, 'must have a value', shown_value(shown))
    if isinstance(node, yaml.MappingNode):
        fail(name, f'must be one value or a [list], not a YAML mapping ({CALL_FORM})',
             shown_value(shown))
    if isinstance(node, yaml.ScalarNode):
        _kind(node, name)
        return
    kinds = set()
    for item in _items(node):
        if isinstance(item, yaml.MappingNode):
            fail(name, f'must be a list of values, not of YAML mappings ({CALL_FORM})',
                 shown_value(shown))
        if _empty(item):
            fail(name, 'every item must have a value', shown_value(shown))
        kinds.add(_kind(item, name))
    if len(kinds) > 1:
        split = any('(' in item.value and ')' not in item.value for item in _items(node))
        fail(name, ONE_TYPE + ('; a comma in [..] splits an unquoted orientation: quote each one'
                               if split else ''), shown_value(shown))


def _items(sequence):
    # rcl reads a list of lists as one flat list.
    for item in sequence.value:
        if isinstance(item, yaml.SequenceNode):
            yield from _items(item)
        else:
            yield item


def _empty(node):
    return isinstance(node, yaml.ScalarNode) and node.style is None and node.value == ''


def _shown(node, text):
    """Return how `node` is written, on one line."""
    source = text[node.start_mark.index:node.end_mark.index].strip()
    if '\n' not in source:
        return source
    if isinstance(node, yaml.SequenceNode):
        return '[' + ', '.join(_shown(item, text) for item in node.value) + ']'
    return node.value if isinstance(node, yaml.ScalarNode) else source.splitlines()[0]


def _kind(scalar, name):
    """Return the type rcl gives a scalar: bool, integer, double or string; no long number."""
    text = scalar.value
    if scalar.style in ("'", '"'):
        return 'string'
    if text in _BOOLS:
        return 'bool'
    if len(text) > MAX_NUMBER and (_INTEGER.fullmatch(text) or _is_float(text)):
        fail(name, f'a number must be at most {MAX_NUMBER} characters (quote a text)',
             shown_value(text))
    if _INTEGER.fullmatch(text):
        digits = text.lstrip('+-')
        base = 16 if digits[1:2] in ('x', 'X') else 8 if digits.startswith('0') else 10
        if -2**63 <= int(text, base) < 2**63:
            return 'integer'
    if _SPECIAL_DOUBLE.fullmatch(text):
        return 'double'
    if not _is_float(text):
        return 'string'
    value = float(text)
    # strtod stops at an underscore, and refuses (ERANGE) what overflows.
    if '_' in text or (math.isinf(value) and 'inf' not in text.lower()):
        return 'string'
    return 'double'


def _is_float(text):
    try:
        float(text)
    except ValueError:
        return False
    return True
