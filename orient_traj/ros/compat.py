"""
Every place orient_traj relies on rclpy or rosidl beyond their public API, and why.

Each hook here is checked by test/ros/test_compat.py to exist and to behave as relied on in the
pinned rclpy (7.1.6, Jazzy): an upgrade that changes one fails there, by name, rather than
somewhere in the node.

"""
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
from rclpy.impl.implementation_singleton import rclpy_implementation
from std_msgs.msg import Header

# rcl's failures reach Python as exceptions of rclpy's C extension, which rclpy exports
# nowhere else: rclpy.init raises UnknownROSArgsError for --ros-args rcl cannot parse, and
# RCLError for any other rcl failure (a params file rcl refuses, a context shut down under a
# call in progress).
RCLError = rclpy_implementation.RCLError
UnknownROSArgsError = rclpy_implementation.UnknownROSArgsError


def parameter_overrides(node):
    """
    Return `node`'s launch values (``-p``, params files, constructor) by parameter name.

    rclpy reads none of them out publicly: `declare_parameter` applies an override, or raises
    at one of the wrong type, before the node can say in one line why it is refused. The
    node's own dict of `rclpy.parameter.Parameter` by name is the only place to read them.

    """
    return node._parameter_overrides


def wait_for_callbacks(executor, timeout):
    """
    Wait at most `timeout` s until none of `executor`'s callbacks runs; return whether so.

    A MultiThreadedExecutor runs callbacks in its pool after spinning has ended, and rclpy
    7.1's ``Executor.shutdown()`` means to wait for them but does not (it tests the flag it
    has just set): the executor's own count of running callbacks is the only place to wait on.

    """
    return executor._work_tracker.wait(timeout)


class SetsThroughAtomically:
    """
    A `rclpy.node.Node` mixin: every parameter set goes through `set_parameters_atomically`.

    The subclass may then override `set_parameters_atomically` to gate them all.

    rclpy's ParameterService answers ``~/set_parameters`` (one parameter at a time) and
    ``~/set_parameters_atomically`` by calling the node's public `set_parameters_atomically`,
    so an override of it sees every set from outside; but ``Node.set_parameters`` goes
    around it (to the private ``_set_parameters_atomically``), so it is routed here.

    """

    def set_parameters(self, parameter_list):
        """
        Set parameters one at a time, as `rclpy.node.Node.set_parameters` does.

        Each goes through `set_parameters_atomically`.

        """
        return [self.set_parameters_atomically([parameter]) for parameter in parameter_list]


# The generated __init__ of a message builds (and throws away) a default for every nested
# field, which makes a Path of 1,000 poses cost ~20 ms; filling rosidl's slots directly,
# inline, takes ~2 ms. Its slots are the fields' names with a leading underscore, plus
# _check_fields, which the generated accessors read (False: no type checks, as in a release
# build).
_new = object.__new__


def point(x, y, z):
    """Return the `geometry_msgs/Point` (x, y, z), made without the generated __init__."""
    made = _new(Point)
    made._check_fields, made._x, made._y, made._z = False, x, y, z
    return made


def pose_stamped(sec, nanosec, frame_id, px, py, pz, qx, qy, qz, qw):
    """
    Return a `geometry_msgs/PoseStamped`, made without the generated __init__s.

    Parameters
    ----------
    sec, nanosec : int
        ``header.stamp``.
    frame_id : str
        ``header.frame_id``.
    px, py, pz : float
        The position, m.
    qx, qy, qz, qw : float
        The orientation quaternion.

    Returns
    -------
    geometry_msgs.msg.PoseStamped

    """
    time = _new(Time)
    time._check_fields, time._sec, time._nanosec = False, sec, nanosec
    header = _new(Header)
    header._check_fields, header._stamp, header._frame_id = False, time, frame_id
    position = _new(Point)
    position._check_fields, position._x, position._y, position._z = False, px, py, pz
    quat = _new(Quaternion)
    quat._check_fields, quat._x, quat._y, quat._z, quat._w = False, qx, qy, qz, qw
    pose = _new(Pose)
    pose._check_fields, pose._position, pose._orientation = False, position, quat
    stamped = _new(PoseStamped)
    stamped._check_fields, stamped._header, stamped._pose = False, header, pose
    return stamped


def is_generated_message(found, package, name):
    """
    Return whether `found` is the Python class rosidl generated for ``package/msg/name``.

    A class of that name is not enough (a bag's type name must never choose other code):
    rosidl_generator_py makes each message class with a metaclass ``Metaclass_<name>``
    holding ``_TYPE_SUPPORT`` (what rclpy's own check, ``rclpy.type_support``, reads), gives
    it ``get_fields_and_field_types``, and defines it in the private module
    ``<package>.msg._<name in snake case>``.

    Parameters
    ----------
    found : object
        What ``<package>.msg`` holds under `name`.
    package, name : str
        The interface package and the message name.

    Returns
    -------
    bool

    """
    metaclass = type(found)
    return (isinstance(found, type) and metaclass.__name__ == f'Metaclass_{name}'
            and hasattr(metaclass, '_TYPE_SUPPORT')
            and callable(getattr(found, 'get_fields_and_field_types', None))
            and found.__module__.rpartition('.')[0] == f'{package}.msg')
