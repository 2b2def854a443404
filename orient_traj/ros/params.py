"""The node's parameters: declarations, descriptors, and the plan they describe."""
import array
import math
import threading
import warnings

import orient_traj as ot
from orient_traj.errors import fail
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.parameter import Parameter

MODES = ('once', 'loop', 'pingpong')

# Inclusive limits of the descriptors; the core refuses 0 and too many samples with its reason.
MAX_DURATION = 86400.0
MAX_RATE = 10000.0
MAX_LIMIT = 1e9

_PLANNING = threading.Lock()
_STRING = ParameterType.PARAMETER_STRING
_DOUBLE = ParameterType.PARAMETER_DOUBLE
_BOOL = ParameterType.PARAMETER_BOOL
_STRINGS = ParameterType.PARAMETER_STRING_ARRAY


def _range(high):
    return [FloatingPointRange(from_value=0.0, to_value=high, step=0.0)]


def _words(words):
    return 'one of ' + ', '.join(words)


# name -> (default, type, description, additional constraints, floating point range)
SPECS = {
    'start': ('euler_WUW(0, 0, 0)', _STRING,
              'Start orientation, e.g. euler_ZXZ(0, 3*pi/4, -pi/2); a 4x4 matrix(...) '
              'also gives the start position', 'orientation text (INTERFACE section 1)', None),
    'goal': ('euler_WUW(0, 2.3562, -pi/2)', _STRING,
             'Goal orientation, same syntax as start', 'orientation text (INTERFACE section 1)',
             None),
    'waypoints': ([], _STRINGS,
                  'Orientations passed through between start and goal, in order',
                  'list of orientation texts', None),
    'method': ('slerp', _STRING, 'Interpolation method', _words(ot.METHODS), None),
    'profile': ('linear', _STRING, 'Time scaling of the path parameter',
                _words(ot.PROFILES), None),
    'duration': (3.0, _DOUBLE, 'Run length in seconds: round(duration*rate)+1 samples',
                 'seconds, > 0', _range(MAX_DURATION)),
    'rate': (100.0, _DOUBLE, 'Streaming rate in Hz: sample i at run start + i/rate',
             'Hz, > 0', _range(MAX_RATE)),
    'frame_id': ('world', _STRING, 'header.frame_id of every message (the parent frame)',
                 'non-empty', None),
    'mode': ('once', _STRING, 'What a run does at the goal: stop, restart from the start, '
             'or go back to the start', _words(MODES), None),
    'autostart': (False, _BOOL, 'Start a run at launch (else wait for ~/start)', '', None),
    'euler_seq': ('', _STRING, 'Euler sequence lin_euler interpolates in (empty: the core '
                  'default)', 'empty or 3 axis letters, e.g. ZXZ or xyz', None),
    'orthonormalize': (False, _BOOL, 'Project non-orthonormal matrices (det > 0) onto SO(3) '
                       'instead of refusing them', '', None),
    'max_velocity': (0.0, _DOUBLE, 'Angular speed limit of the trapezoidal profile in rad/s '
                     '(0: unset)', 'rad/s, >= 0', _range(MAX_LIMIT)),
    'max_acceleration': (0.0, _DOUBLE, 'Angular acceleration limit of the trapezoidal profile '
                         'in rad/s^2 (0: unset)', 'rad/s^2, >= 0', _range(MAX_LIMIT)),
    'record_dir': ('', _STRING, 'Directory each run is recorded into as a bag directory '
                   '<record_dir>/<run name>/ (empty: off; ~ is expanded)', 'path or empty',
                   None),
}

NAMES = tuple(SPECS)
ORIENTATIONS = ('start', 'goal')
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
    if isinstance(value, (array.array, tuple)):
        value = list(value)
    return f'{name}: must be {_TYPE_WORDS[SPECS[name][1]]}: {value!r}'


def range_rule(name, value):
    """Return why `value` is outside the descriptor's range of `name`, or ``None``."""
    floats = SPECS[name][4]
    if floats and not floats[0].from_value <= value <= floats[0].to_value:
        return (f'{name}: must be within [{floats[0].from_value:g}, {floats[0].to_value:g}]: '
                f'{value!r}')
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
        hint = f'orientation text is one string in the call form: {head}: {kind}({values})'
    else:
        hint = 'its parameters: ' + ', '.join(NAMES)
    return f'{name}: is not a parameter of orient_traj ({hint}): {value!r}'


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
        descriptor's range.

    """
    spec = SPECS.get(parameter.name)
    if spec is None:
        return None
    if parameter.type_.value != spec[1]:
        return type_rule(parameter.name, parameter.value)
    if spec[1] == _DOUBLE:
        return range_rule(parameter.name, parameter.value)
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
    Check what the core does not: the mode, the frame, finite numbers, the record path.

    Parameters
    ----------
    values : dict
        Every parameter of `NAMES` by name.

    Raises
    ------
    orient_traj.OrientationError
        With the one-line reason.

    """
    if values['mode'] not in MODES:
        fail('mode', 'must be ' + _words(MODES), repr(values['mode']))
    if not values['frame_id'].strip():
        fail('frame_id', 'must not be empty', repr(values['frame_id']))
    for name in ('duration', 'rate', 'max_velocity', 'max_acceleration'):
        if not math.isfinite(values[name]):
            fail(name, 'must be a finite number', repr(values[name]))
    # Whether the directory can be made is only known when a run starts (mounts, permissions
    # and free space change); a run that cannot record logs why and streams on.
    if '\0' in values['record_dir']:
        fail('record_dir', 'must be a path without NUL characters', repr(values['record_dir']))


def plan(values, *, start=None, goal=None):
    """
    Plan the run the parameters describe, with the core.

    Parameters
    ----------
    values : dict
        Every parameter of `NAMES` by name.
    start, goal : array_like, shape (4,), optional
        x, y, z, w quaternions replacing the `start` / `goal` parameters (the plan service).

    Returns
    -------
    traj : orient_traj.Trajectory
        N = round(duration*rate) + 1 samples at t_i = i/rate.
    notes : list of str
        The core's warnings (a projected matrix, a gimbal lock), for the node's log.

    Raises
    ------
    orient_traj.OrientationError
        The core's one-line reason, or that of `check`.

    """
    check(values)
    # catch_warnings swaps process-wide state: one plan at a time across executor threads.
    with _PLANNING, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        traj = ot.plan(
            values['start'] if start is None else start,
            values['goal'] if goal is None else goal,
            waypoints=tuple(values['waypoints']),
            method=values['method'],
            profile=values['profile'],
            duration=values['duration'],
            rate=values['rate'],
            euler_seq=values['euler_seq'] or None,
            orthonormalize=values['orthonormalize'],
            max_velocity=values['max_velocity'] or None,
            max_acceleration=values['max_acceleration'] or None,
        )
    return traj, list(dict.fromkeys(str(w.message) for w in caught))
