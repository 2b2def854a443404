"""
The Design view's case: its fields read and checked, planned per method, written out again.

Pure Python over the core (no viser, no ROS), so that what the page plans, copies and exports
is tested without a browser: :func:`read_case` turns the fields' texts into a :class:`Case`,
:func:`plan_case` plans each of its methods, :func:`command_line` and :func:`params_yaml`
write it as the ``orient-traj plan`` command and the node's params file that do the same.
"""
import dataclasses
import json
import math
import re
import shlex

from orient_traj.errors import fail, OrientationError, shown
from orient_traj.trajectory import METHODS, plan, Trajectory

#: Each field of the case and its label on the page, in the page's order.
LABELS = {'start': 'Start', 'goal': 'Goal', 'waypoints': 'Waypoints', 'methods': 'Methods',
          'profile': 'Profile', 'duration': 'Duration', 'rate': 'Rate',
          'max_velocity': 'Max velocity', 'max_acceleration': 'Max acceleration',
          'max_jerk': 'Max jerk', 'euler_seq': 'Euler sequence'}
#: The paper's Table 1 (the node's config/default.yaml), 2 s at 50 Hz as ``compare`` shows it.
DEFAULTS = {'start': 'euler_WUW(0, 0, 0)', 'goal': 'euler_WUW(0, 2.3562, -pi/2)',
            'waypoints': '', 'profile': 'linear', 'duration': '2', 'rate': '50',
            'max_velocity': '', 'max_acceleration': '', 'max_jerk': '', 'euler_seq': ''}
DEFAULT_METHODS = ('slerp', 'squad')
#: The most samples a plan the page draws may have.
MAX_DRAWN_SAMPLES = 100_000
LIMIT_NAMES = ('max_velocity', 'max_acceleration', 'max_jerk')
# The name a core message starts with (``waypoints[2]: ...``), and the field it belongs to.
_NAMED = re.compile(r'([a-z_]+)(?:\[\d+\])?: ')
_FIELD_OF_NAME = {'samples': 'duration', 'initial_velocity': None, 'initial_acceleration': None,
                  'method': 'methods', 'keys': 'waypoints'}


class FieldError(OrientationError):
    """A bad field: ``field`` is the key of :data:`LABELS` it belongs to (None: the case)."""

    def __init__(self, message, field):
        super().__init__(message)
        self.field = field


@dataclasses.dataclass(frozen=True)
class Case:
    """What the Design view plans: the fields, checked and typed."""

    start: str
    goal: str
    waypoints: tuple
    methods: tuple
    profile: str
    duration: float | None
    rate: float
    max_velocity: float | None = None
    max_acceleration: float | None = None
    max_jerk: float | None = None
    euler_seq: str | None = None

    def plan_kwargs(self, method):
        """Return the keyword arguments of :func:`orient_traj.plan` for `method`."""
        return {'waypoints': list(self.waypoints), 'method': method, 'profile': self.profile,
                'duration': self.duration, 'rate': self.rate, 'euler_seq': self.euler_seq,
                **{name: getattr(self, name) for name in LIMIT_NAMES}}

    def samples(self):
        """Return the samples a plan has, or None for the least time (known once planned)."""
        return None if self.duration is None else round(self.duration * self.rate) + 1


def field_of(message):
    """Return the field a core message names (``goal: ...`` → ``goal``), None if none."""
    named = _NAMED.match(message)
    if named is None:
        return None
    name = named.group(1)
    if name in _FIELD_OF_NAME:
        return _FIELD_OF_NAME[name]
    return name if name in LABELS else None


def _number(field, text, required):
    text = text.strip()
    if not text:
        if required:
            fail(field, 'must be a number', 'empty')
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        fail(field, 'must be a finite number', shown(text))
    return value


def read_case(texts, methods):
    """
    Read the Design view's fields into a :class:`Case`.

    Parameters
    ----------
    texts : dict of str to str
        The text of each field but ``methods``, by the keys of :data:`LABELS`. Numbers may
        be empty: a limit is then unset; ``duration`` 0 asks for the least time (with a
        limit), as ``plan --duration 0`` does.
    methods : sequence of str
        The methods ticked, in any order (drawn in the order of ``METHODS``).

    Raises
    ------
    FieldError
        The first bad field, in one line naming it, the rule and the value.

    """
    field = 'start'
    try:
        for field in ('start', 'goal', 'profile'):
            if not texts[field].strip():
                fail(field, 'must not be empty', 'empty')
        field = 'methods'
        chosen = tuple(m for m in METHODS if m in set(methods))
        unknown = sorted(set(methods) - set(METHODS))
        if unknown:
            fail('methods', f'must be among {", ".join(METHODS)}', shown(unknown[0]))
        if not chosen:
            fail('methods', 'tick at least one', 'none ticked')
        numbers = {}
        for field in ('duration', 'rate', *LIMIT_NAMES):
            numbers[field] = _number(field, texts[field], field in ('duration', 'rate'))
        field = 'duration'
        duration = numbers['duration']
        if duration == 0:
            if all(numbers[name] is None for name in LIMIT_NAMES):
                fail('duration', '0 (least time) needs Max velocity, Max acceleration or '
                     'Max jerk', 'no limit given')
            duration = None
        elif duration > 0 and numbers['rate'] > 0:
            count = round(min(duration * numbers['rate'], 1e18)) + 1
            if count > MAX_DRAWN_SAMPLES:
                fail('duration', f'the page draws at most {MAX_DRAWN_SAMPLES:,} samples a '
                     'plan: shorten it or lower Rate', f'{count:,} samples')
        waypoints = tuple(line.strip() for line in texts['waypoints'].splitlines()
                          if line.strip())
        euler_seq = texts['euler_seq'].strip() or None
    except FieldError:
        raise
    except OrientationError as err:
        raise FieldError(str(err), field) from err
    return Case(texts['start'].strip(), texts['goal'].strip(), waypoints, chosen,
                texts['profile'].strip(), duration, numbers['rate'],
                *(numbers[name] for name in LIMIT_NAMES), euler_seq)


def plan_case(case):
    """
    Plan each method of `case`; return ``{method: Trajectory}`` in the order of ``METHODS``.

    Raises
    ------
    FieldError
        The core's one line for the first method that cannot be planned, on the field it
        names (a message naming no field is the case's: ``field`` None, the method said).

    """
    plans: dict[str, Trajectory] = {}
    for method in case.methods:
        try:
            traj = plan(case.start, case.goal, **case.plan_kwargs(method))
        except OrientationError as err:
            field = field_of(str(err))
            message = str(err) if field is not None and len(case.methods) == 1 else \
                f'{method}: {err}'
            raise FieldError(message, field) from err
        if len(traj) > MAX_DRAWN_SAMPLES:
            raise FieldError(f'{method}: the least time is {len(traj):,} samples at this Rate; '
                             f'the page draws at most {MAX_DRAWN_SAMPLES:,} a plan', 'duration')
        plans[method] = traj
    return plans


def _option(value):
    return repr(float(value))


def command_line(case, method, wrap=False):
    """
    Return the ``orient-traj plan`` command that plans `method` of `case` (csv on stdout).

    With `wrap`, each option starts a line of its own, each line but the last ending in a
    backslash.
    """
    options = [['orient-traj', 'plan'], ['--start', case.start], ['--goal', case.goal]]
    options += [['--via', waypoint] for waypoint in case.waypoints]
    options += [['--method', method], ['--profile', case.profile],
                ['--duration', '0' if case.duration is None else _option(case.duration)],
                ['--rate', _option(case.rate)]]
    options += [['--' + name.replace('_', '-'), _option(getattr(case, name))]
                for name in LIMIT_NAMES if getattr(case, name) is not None]
    if case.euler_seq is not None:
        options.append(['--euler-seq', case.euler_seq])
    return (' \\\n  ' if wrap else ' ').join(shlex.join(words) for words in options)


def _yaml_double(value):
    # A double that every YAML reader types as one: a dot always, a signed exponent.
    text = repr(float(value))
    mantissa, _, exponent = text.partition('e')
    if '.' not in mantissa:
        mantissa += '.0'
    if exponent and exponent[0] not in '+-':
        exponent = '+' + exponent
    return mantissa + ('e' + exponent if exponent else '')


def params_yaml(case, method, node='orient_traj'):
    """
    Return the node's params file that streams `method` of `case`.

    Texts are written as JSON strings (valid YAML, every character escaped); an unset limit
    is 0.0, the least time is ``duration: 0.0``, as the node's parameters say.
    """
    lines = [f'{node}:', '  ros__parameters:', f'    start: {json.dumps(case.start)}',
             f'    goal: {json.dumps(case.goal)}']
    if case.waypoints:
        lines.append('    waypoints:')
        lines += [f'      - {json.dumps(w)}' for w in case.waypoints]
    else:
        lines.append('    waypoints: []')
    lines += [f'    method: {method}', f'    profile: {json.dumps(case.profile)}',
              f'    duration: {_yaml_double(case.duration or 0.0)}',
              f'    rate: {_yaml_double(case.rate)}']
    lines += [f'    {name}: {_yaml_double(getattr(case, name) or 0.0)}' for name in LIMIT_NAMES]
    lines.append(f'    euler_seq: {json.dumps(case.euler_seq or "")}')
    return '\n'.join(lines) + '\n'
