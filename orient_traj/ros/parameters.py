"""The node's parameters: declarations, descriptors, the gate every set passes, the plan."""
import array
import contextlib
import math

import numpy as np
import orient_traj as ot
from orient_traj.errors import clip, collected_warnings, fail, printable, shown
from orient_traj.ros import compat
from orient_traj.text import MAX_TEXT
from orient_traj.trajectory import LIMITS as PLAN_LIMITS, MAX_WAYPOINTS, sample_times
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter

MODES = ('once', 'loop', 'pingpong')

# Inclusive limits of the descriptors; the core refuses 0 and too many samples with its reason.
MAX_DURATION = 86400.0
MAX_RATE = 10000.0
MAX_LIMIT = 1e9
# Longest text of a string parameter, checked before it is stored or used. frame_id is a
# name: ROS's own names (nodes, topics) stop at 255 characters, and tf2 sets no limit of its
# own; the choices are a few letters; record_dir is a path (PATH_MAX less its NUL, bytes).
MAX_NAME = 255
MAX_WORD = 32
MAX_PATH = 4095
# Names from a section for every node that are not ours are logged one a line up to this
# many, the rest counted in one line: such a section may hold thousands.
MAX_IGNORED_LOGGED = 10
# The most samples a parameter check plans where no limit is set: nothing the core refuses
# then depends on the samples but their count, known from duration and rate (see `checked`).
CHECK_SAMPLES = 1001

_STRING = ParameterType.PARAMETER_STRING
_DOUBLE = ParameterType.PARAMETER_DOUBLE
_BOOL = ParameterType.PARAMETER_BOOL
_STRINGS = ParameterType.PARAMETER_STRING_ARRAY


_ORIENTATION_TEXT = (f'orientation text of at most {MAX_TEXT} characters (README: Orientation '
                     'text)')


class StartupError(Exception):
    """The node cannot start: the message is the one line to log."""


def _range(high):
    return [FloatingPointRange(from_value=0.0, to_value=high, step=0.0)]


def _words(words):
    return 'one of ' + ', '.join(words)


def _limit_text(what, unit):
    return (f'Bound on the norm of {what} in {unit} at every sample, for every method and '
            'profile: a plan that exceeds it is refused (0: unset)')


# name -> (default, type, description, additional constraints, floating point range)
SPECS = {
    'start': ('euler_WUW(0, 0, 0)', _STRING,
              'Start orientation, e.g. euler_ZXZ(0, 3*pi/4, -pi/2); a 4x4 matrix(...) '
              'also gives the start position; current: where the last run ended',
              _ORIENTATION_TEXT + ', or current', None),
    'goal': ('euler_WUW(0, 2.3562, -pi/2)', _STRING,
             'Goal orientation, same syntax as start', _ORIENTATION_TEXT, None),
    'waypoints': ([], _STRINGS,
                  'Orientations passed through between start and goal, in order',
                  f'at most {MAX_WAYPOINTS} orientation texts', None),
    'method': ('slerp', _STRING, 'Interpolation method', _words(ot.METHODS), None),
    'profile': ('linear', _STRING, 'Time scaling of the path parameter',
                _words(ot.PROFILES), None),
    'duration': (3.0, _DOUBLE, 'Run length in seconds: round(duration*rate)+1 samples; 0: the '
                 'least time that keeps max_velocity, max_acceleration and max_jerk',
                 'seconds, > 0, or 0 (least time) with a limit set', _range(MAX_DURATION)),
    'rate': (100.0, _DOUBLE, 'Streaming rate in Hz: sample i at run start + i/rate',
             'Hz, > 0', _range(MAX_RATE)),
    'frame_id': ('world', _STRING, 'header.frame_id of every message (the parent frame)',
                 f'non-empty, at most {MAX_NAME} characters, no NUL', None),
    'mode': ('once', _STRING, 'What a run does at the goal: stop, restart from the start, '
             'or go back to the start', _words(MODES), None),
    'autostart': (False, _BOOL, 'Start a run at launch (else wait for ~/start)', '', None),
    'euler_seq': ('', _STRING, 'Euler sequence lin_euler interpolates in (empty: the core '
                  'default)', 'empty or 3 axis letters, e.g. ZXZ or xyz', None),
    'orthonormalize': (False, _BOOL, 'Project non-orthonormal matrices (det > 0) onto SO(3) '
                       'instead of refusing them', '', None),
    'max_velocity': (0.0, _DOUBLE, _limit_text('the angular velocity', 'rad/s'),
                     'rad/s, >= 0', _range(MAX_LIMIT)),
    'max_acceleration': (0.0, _DOUBLE, _limit_text('the angular acceleration', 'rad/s^2'),
                         'rad/s^2, >= 0', _range(MAX_LIMIT)),
    'max_jerk': (0.0, _DOUBLE, _limit_text('the angular jerk', 'rad/s^3'), 'rad/s^3, >= 0',
                 _range(MAX_LIMIT)),
    'record_dir': ('', _STRING, 'Directory each run is recorded into as a bag directory '
                   '<record_dir>/<run name>/ (empty: off; ~ is expanded)',
                   f'path of at most {MAX_PATH} bytes, or empty', None),
}

NAMES = tuple(SPECS)
# The start text that stands for the last published orientation.
CURRENT = 'current'
ORIENTATIONS = ('start', 'goal')
LIMITS = tuple(name for name, _, _ in PLAN_LIMITS)
_TYPE_WORDS = {_STRING: 'a string', _DOUBLE: 'a double (e.g. 3.0)', _BOOL: 'a bool (true/false)',
               _STRINGS: 'a list of strings'}


def descriptor(name):
    """Return the `ParameterDescriptor` of parameter `name`."""
    _, type_, text, constraints, floats = SPECS[name]
    return ParameterDescriptor(name=name, type=type_, description=text,
                               additional_constraints=constraints,
                               floating_point_range=floats or [])


def default(name):
    """Return the typed default `Parameter` of `name`."""
    value, type_, *_ = SPECS[name]
    return Parameter(name, Parameter.Type(type_), value)


def text_rule(name, value):
    """
    Return why the text of string parameter `name` is too long or holds a NUL, or ``None``.

    Parameters
    ----------
    name : str
        A parameter of `NAMES` whose type is a string or a list of strings.
    value : str or list of str
        The value given.

    Returns
    -------
    str or None
        ``name: rule: value``, the value cut as `shown` cuts it.

    """
    if SPECS[name][1] == _STRINGS:
        if len(value) > MAX_WAYPOINTS:
            return f'{name}: at most {MAX_WAYPOINTS} waypoints: got {len(value)}'
        for k, text in enumerate(value):
            if len(text) > MAX_TEXT:
                return (f'{name}[{k}]: orientation text must be at most {MAX_TEXT} '
                        f'characters: got {len(text)}')
        return None
    if name in ORIENTATIONS:
        if len(value) > MAX_TEXT:
            return (f'{name}: orientation text must be at most {MAX_TEXT} characters: '
                    f'got {len(value)}')
        return None
    if name == 'record_dir':
        size = len(value.encode('utf-8', 'surrogatepass'))
        if size > MAX_PATH:
            return f'{name}: must be a path of at most {MAX_PATH} bytes: {shown(value)}'
        rule = 'must be a path without NUL characters'
    elif name == 'frame_id':
        return frame_rule(name, value)
    else:
        if len(value) > MAX_WORD:
            return f'{name}: must be at most {MAX_WORD} characters: {shown(value)}'
        rule = 'must not contain NUL characters'
    if '\0' in value:
        return f'{name}: {rule}: {shown(value)}'
    return None


def frame_rule(name, value):
    """
    Return why `value` cannot be a frame id, or ``None``: at most `MAX_NAME`, no NUL.

    Parameters
    ----------
    name : str
        What the value is, e.g. ``frame_id`` or ``goal.header.frame_id``.
    value : str
        The frame id given.

    Returns
    -------
    str or None
        ``name: rule: value``, the value cut as `shown` cuts it.

    """
    if len(value) > MAX_NAME:
        return f'{name}: must be at most {MAX_NAME} characters: {shown(value)}'
    if '\0' in value:
        return f'{name}: must not contain NUL characters: {shown(value)}'
    return None


def type_rule(name, value):
    """
    Return the one-line reason a value of the wrong type for `name` is refused.

    Parameters
    ----------
    name : str
        The parameter.
    value : object
        The value given.

    Returns
    -------
    str
        ``name: must be <type>: <value>``.

    """
    return f'{name}: must be {_TYPE_WORDS[SPECS[name][1]]}: {shown(value)}'


def range_rule(name, value):
    """Return why `value` is outside the descriptor's range of `name`, or ``None``."""
    floats = SPECS[name][4]
    if floats and not floats[0].from_value <= value <= floats[0].to_value:
        return (f'{name}: must be within [{floats[0].from_value:g}, {floats[0].to_value:g}]: '
                f'{shown(value)}')
    return None


def unknown_rule(name, value):
    """
    Return the one-line reason an override of a parameter the node does not have is refused.

    Parameters
    ----------
    name : str
        The override's name, e.g. ``goal.quaternion`` (what YAML makes of an unquoted
        ``goal: {quaternion: [...]}``).
    value : object
        Its value.

    Returns
    -------
    str
        ``name: is not a parameter of orient_traj (...): value``.

    """
    if isinstance(value, (array.array, tuple)):
        value = list(value)
    head, _, kind = name.partition('.')
    if head in ORIENTATIONS and kind:
        values = ', '.join(map(str, value)) if isinstance(value, list) else '...'
        hint = (f'orientation text is one string in the call form: {head}: '
                f'{clip(printable(kind))}({clip(printable(values))})')
    else:
        hint = 'its parameters: ' + ', '.join(NAMES)
    return f'{clip(printable(name))}: is not a parameter of orient_traj ({hint}): {shown(value)}'


def refusal(parameter):
    """
    Return why `parameter` cannot be set, in our words, or ``None`` if rclpy may try.

    Parameters
    ----------
    parameter : rclpy.parameter.Parameter
        A parameter of `NAMES` as `coerce` left it; other names are rclpy's to judge.

    Returns
    -------
    str or None
        `type_rule` for a value of the wrong type, `range_rule` for a number outside the
        descriptor's range, `text_rule` for a text too long.

    """
    spec = SPECS.get(parameter.name)
    if spec is None:
        return None
    if parameter.type_.value != spec[1]:
        return type_rule(parameter.name, parameter.value)
    if spec[1] == _DOUBLE:
        return range_rule(parameter.name, parameter.value)
    if spec[1] in (_STRING, _STRINGS):
        return text_rule(parameter.name, parameter.value)
    return None


def coerce(parameter):
    """
    Return `parameter` with the type its declaration needs, if it converts losslessly.

    Integers become doubles (``-p rate:=50``) and empty lists, whose type ROS cannot infer,
    become empty string arrays; anything else is returned unchanged for ROS to refuse.

    Parameters
    ----------
    parameter : rclpy.parameter.Parameter
        A parameter as given at launch or by `set_parameters`.

    Returns
    -------
    rclpy.parameter.Parameter
        The converted parameter, or `parameter` itself.

    """
    spec = SPECS.get(parameter.name)
    if spec is None:
        return parameter
    given = parameter.type_
    if spec[1] == _DOUBLE and given == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    empty = given == Parameter.Type.NOT_SET or (
        given.name.endswith('_ARRAY') and len(parameter.value) == 0)
    if spec[1] == _STRINGS and empty:
        return Parameter(parameter.name, Parameter.Type.STRING_ARRAY, [])
    return parameter


def check(values):
    """
    Check what the core does not: text lengths, the mode, the frame, numbers, the record path.

    Parameters
    ----------
    values : dict
        Every parameter of `NAMES` by name.

    Raises
    ------
    orient_traj.OrientationError
        With the one-line reason.

    """
    # Texts first: no rule below may show, nor the core be handed, a text of any length.
    # Whether record_dir can be made is only known when a run starts (mounts, permissions and
    # free space change); a run that cannot record logs why and streams on.
    for name, (_, type_, *_) in SPECS.items():
        if type_ in (_STRING, _STRINGS):
            reason = text_rule(name, values[name])
            if reason:
                raise ot.OrientationError(reason)
    if values['mode'] not in MODES:
        fail('mode', 'must be ' + _words(MODES), repr(values['mode']))
    if not values['frame_id'].strip():
        fail('frame_id', 'must not be empty', repr(values['frame_id']))
    for name in ('duration', 'rate') + LIMITS:
        if not math.isfinite(values[name]):
            fail(name, 'must be a finite number', repr(values[name]))
    # The core reads no duration with a rate and no limit as 1 s, not as the least time.
    if values['duration'] == 0 and not any(values[name] for name in LIMITS):
        fail('duration', '0 (least time) needs max_velocity, max_acceleration or max_jerk set',
             'all three are 0')


def plan(values, *, start=None, goal=None, current=None):
    """
    Plan the run the parameters describe, with the core.

    Parameters
    ----------
    values : dict
        Every parameter of `NAMES` by name.
    start, goal : array_like, shape (4,), optional
        x, y, z, w quaternions replacing the `start` / `goal` parameters (the plan service).
    current : array_like, shape (4,), optional
        What ``start: current`` stands for: the last published orientation (None: before
        any, the identity).

    Returns
    -------
    traj : orient_traj.Trajectory
        N = round(D*rate) + 1 samples at t_i = i/rate, where D is the `duration` parameter,
        or if it is 0 the least time the limits allow (``traj.duration``).
    notes : list of str
        The core's warnings (a projected matrix, a gimbal lock), for the node's log.

    Raises
    ------
    orient_traj.OrientationError
        The core's one-line reason, or that of `check`.

    """
    check(values)
    if start is None and values['start'].strip() == CURRENT:
        start = np.array([0.0, 0.0, 0.0, 1.0]) if current is None else current
    # The core's warnings of this call only (not another thread's), and numpy's none: its
    # overflows end in values the core refuses, or in a plan checked finite below.
    with collected_warnings() as caught, np.errstate(all='ignore'), _goal_named(goal):
        traj = ot.plan(
            values['start'] if start is None else start,
            values['goal'] if goal is None else goal,
            waypoints=tuple(values['waypoints']),
            method=values['method'],
            profile=values['profile'],
            duration=values['duration'] or None,
            rate=values['rate'],
            euler_seq=values['euler_seq'] or None,
            orthonormalize=values['orthonormalize'],
            max_velocity=values['max_velocity'] or None,
            max_acceleration=values['max_acceleration'] or None,
            max_jerk=values['max_jerk'] or None,
            max_duration=MAX_DURATION,
        )
    made = (('orientation', traj.quaternions), ('angular velocity', traj.angular_velocity),
            ('angular acceleration', traj.angular_acceleration))
    for name, samples in made:
        bad = np.count_nonzero(~np.isfinite(samples).all(axis=1))
        if bad:
            fail('plan', f'its {name} must be finite at every sample', f'{bad} samples are not')
    return traj, list(dict.fromkeys(caught))


@contextlib.contextmanager
def _goal_named(goal):
    """Word a least time past 24 h as a goal followed mid-run is: it is the goal's reach."""
    try:
        yield
    except ot.OrientationError as err:
        name, rule, value = (str(err).split(': ', 2) + ['', ''])[:3]
        if goal is None or name != 'duration' or not rule.startswith('the least time must'):
            raise
        fail('goal', f'must be reachable within {MAX_DURATION:g} s (24 h) within the limits',
             value)


def checked(values, *, current=None):
    """
    Check that `values` plan, as `plan` would refuse them; return the core's notes.

    With no limit set, a run longer than `CHECK_SAMPLES` is planned over its duration on
    that many samples: its count is checked from the duration and rate, and nothing else
    the core refuses depends on the samples (every limit needs them all, and the least
    time its rate's grid).

    Raises
    ------
    orient_traj.OrientationError
        The reason of `plan`.

    """
    check(values)
    duration, rate = values['duration'], values['rate']
    if duration and not any(values[name] for name in LIMITS) and (
            round(duration * rate) + 1 > CHECK_SAMPLES):
        sample_times(None, duration, rate)
        values = dict(values, rate=(CHECK_SAMPLES - 1) / duration)
    return plan(values, current=current)[1]


def declare(node, shared):
    """
    Declare every parameter of `NAMES` on `node`, with its launch value if it has one.

    Launch values are read here rather than by `declare_parameter`, so that an integer
    (``-p rate:=50``) or an empty list, whose type ROS cannot infer, is accepted, and any
    other mismatch becomes one line instead of an exception.

    Parameters
    ----------
    node : rclpy.node.Node
        The node, its parameters gated by `Gate`.
    shared : collection of str
        Override names from params-file sections for every node (``/**``): if they are not
        ours they are for other nodes, and are logged, not refused.

    Raises
    ------
    StartupError
        ``invalid parameters: `` and the reason of the first launch value refused.

    """
    overrides = compat.parameter_overrides(node)
    # ROS ignores overrides nobody declares: a misspelt name, or goal.quaternion from an
    # unquoted `goal: {quaternion: [...]}`, would silently run the default instead.
    ignored = []
    for name in sorted(overrides):
        if name in SPECS or node.has_parameter(name):
            continue
        # goal.quaternion is our goal mistyped even in a section for every node: it would
        # start with the default goal.
        if name not in shared or name.partition('.')[0] in ORIENTATIONS:
            raise StartupError('invalid parameters: ' + unknown_rule(name, overrides[name].value))
        ignored.append(name)
    for name in ignored[:MAX_IGNORED_LOGGED]:
        node.get_logger().warning('ignored (from a section for every node): '
                                  + unknown_rule(name, overrides[name].value))
    if len(ignored) > MAX_IGNORED_LOGGED:
        node.get_logger().warning(
            f'ignored (from a section for every node): {len(ignored) - MAX_IGNORED_LOGGED} more '
            'names that are not parameters of orient_traj')
    for name in NAMES:
        value = default(name)
        if name in overrides:
            value = coerce(overrides[name])
            reason = refusal(value)
            if reason:
                raise StartupError('invalid parameters: ' + reason)
        node.declare_parameter(name, value.type_, descriptor(name), ignore_override=True)
        result = node.set_parameters([value])[0]
        if not result.successful:
            raise StartupError(f'invalid parameters: {name}: {result.reason}')


def values_of(node):
    """Return the current value of every parameter of `NAMES` on `node`, by name."""
    return {name: node.get_parameter(name).value for name in NAMES}


def coerced(parameters):
    """Return `parameters`, each as `coerce` leaves it: a pre-set parameters callback."""
    return [coerce(parameter) for parameter in parameters]


def verdict(values, parameters, note, current=None):
    """
    Judge setting `parameters` over the current `values`: an on-set parameters callback.

    Parameters
    ----------
    values : dict
        Every parameter of `NAMES` by name, as set now.
    parameters : list of rclpy.parameter.Parameter
        The parameters being set (other nodes' names are ignored).
    note : callable
        Called with each of the core's notes on the new plan (a projected matrix, a
        gimbal lock), if it is accepted.
    current : array_like, shape (4,), optional
        What ``start: current`` stands for (see `plan`).

    Returns
    -------
    rcl_interfaces.msg.SetParametersResult
        Refused with the reason of `plan` if the new values do not plan.

    """
    values = dict(values)
    values.update((p.name, p.value) for p in parameters if p.name in values)
    try:
        notes = checked(values, current=current)
    except ot.OrientationError as err:
        return SetParametersResult(successful=False, reason=str(err))
    for line in notes:
        note(line)
    return SetParametersResult(successful=True)


class Gate(compat.SetsThroughAtomically):
    """
    The atomic gate of a node's parameters, mixed in before `rclpy.node.Node`.

    Every set (the node's own, and the parameter services') passes `set_parameters_atomically`
    here: a value of the wrong type or out of its descriptor's range is refused with
    `refusal` (the name, the rule, the value), before rclpy's own check, whose reason names
    neither; the descriptors keep their static types and ranges for ``ros2 param describe``.
    After every accepted set, `parameters_accepted` is called.

    """

    def set_parameters_atomically(self, parameter_list):
        """Set parameters all or none, as `rclpy.node.Node.set_parameters_atomically` does."""
        for parameter in parameter_list:
            if isinstance(parameter, Parameter):
                reason = refusal(coerce(parameter))
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
        result = super().set_parameters_atomically(parameter_list)
        if result.successful:
            self.parameters_accepted()
        return result

    def parameters_accepted(self):
        """Take note of the parameters just accepted; the node overrides it."""
