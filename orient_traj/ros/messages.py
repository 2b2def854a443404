"""ROS messages of a trajectory, built in bulk off the streaming path."""
from fractions import Fraction
import functools
import struct

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, QuaternionStamped
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Path
import numpy as np
import orient_traj as ot
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

NS_PER_S = 1_000_000_000

# The fields each streamed type fills from the trajectory's columns, in column order.
POSE_FIELDS = ('pose.position.x', 'pose.position.y', 'pose.position.z', 'pose.orientation.x',
               'pose.orientation.y', 'pose.orientation.z', 'pose.orientation.w')
ORIENTATION_FIELDS = ('quaternion.x', 'quaternion.y', 'quaternion.z', 'quaternion.w')
TWIST_FIELDS = ('twist.angular.x', 'twist.angular.y', 'twist.angular.z')

# Sentinels that mark where a field lands in the serialized bytes; their byte patterns are
# distinct from each other and from any small integer or plain text.
_SEC, _NANOSEC = 0x5EC0_5EC1, 987_654_321
_AXIS_COLORS = ((0.9, 0.1, 0.1), (0.1, 0.8, 0.1), (0.15, 0.35, 1.0))


class Schedule:
    """
    The sample times of a run: sample j at start + j/rate, in integer nanoseconds.

    Parameters
    ----------
    start_ns : int
        The run start on the node's clock.
    rate : float
        Samples per second; taken as the nearest fraction with a denominator up to 10**6,
        so that 29.97 Hz is 2997/100 exactly.

    """

    def __init__(self, start_ns, rate):
        fraction = Fraction(rate).limit_denominator(10**6)
        # period = whole + part/num nanoseconds, so j*period never needs more than 64 bits.
        self.start_ns = int(start_ns)
        self._num, self._den = fraction.numerator, fraction.denominator
        self._whole, self._part = divmod(NS_PER_S * fraction.denominator, fraction.numerator)

    def stamp(self, j):
        """Return the stamp of sample `j` (int or int array), rounded to the nearest ns."""
        return (self.start_ns + j * self._whole
                + (2 * j * self._part + self._num) // (2 * self._num))

    def due(self, now_ns):
        """Return the index of the last sample whose stamp is at or before `now_ns`."""
        j = (now_ns - self.start_ns) * self._num // (NS_PER_S * self._den)
        while j >= 0 and self.stamp(j) > now_ns:
            j -= 1
        while self.stamp(j + 1) <= now_ns:
            j += 1
        return max(j, -1)


def _sentinel(k):
    return 12345.678901 + 0.1234567 * np.pi * (k + 1)


def stamp(ns):
    """Return the `builtin_interfaces/Time` of an integer nanosecond count."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


@functools.lru_cache(maxsize=32)
def _layout(msg_type, frame_id, fields):
    """
    Serialize one message with sentinel values and find where each value lies.

    Returns
    -------
    tuple
        (template bytes, stamp offset, struct byte order, field offsets).

    """
    msg = msg_type()
    msg.header.frame_id = frame_id
    msg.header.stamp = Time(sec=_SEC, nanosec=_NANOSEC)
    for k, path in enumerate(fields):
        *parents, leaf = path.split('.')
        setattr(functools.reduce(getattr, parents, msg), leaf, _sentinel(k))
    data = serialize_message(msg)
    order = '<' if data[1] & 1 else '>'

    def find(pattern):
        at = data.find(pattern)
        if at < 0 or data.find(pattern, at + 1) >= 0:
            raise RuntimeError(f'cannot locate a field of {msg_type.__name__} in its CDR')
        return at

    at_stamp = find(struct.pack(order + 'iI', _SEC, _NANOSEC))
    offsets = tuple(find(struct.pack(order + 'd', _sentinel(k))) for k in range(len(fields)))
    return data, at_stamp, order, offsets


class Serialized:
    """
    N serialized messages of one stamped type; the stamp is written at publish time.

    Parameters
    ----------
    msg_type : type
        A message type whose first field is ``std_msgs/Header header``.
    frame_id : str
        ``header.frame_id`` of every message.
    fields : tuple of str
        Dotted float64 field paths, one per column of `columns`.
    columns : array_like, shape (N, len(fields))
        The values, row i for message i.

    """

    def __init__(self, msg_type, frame_id, fields, columns):
        data, self._at, order, offsets = _layout(msg_type, frame_id, tuple(fields))
        columns = np.asarray(columns, dtype=np.float64).reshape(-1, len(fields))
        rows = np.tile(np.frombuffer(data, np.uint8), (len(columns), 1))
        raw = columns.astype(order + 'f8').view(np.uint8).reshape(len(columns), -1, 8)
        for k, at in enumerate(offsets):
            rows[:, at:at + 8] = raw[:, k]
        self.msg_type = msg_type
        self._head = data[:self._at]
        self._stamp = struct.Struct(order + 'iI')
        self._tails = np.ascontiguousarray(rows[:, self._at + 8:])

    def __len__(self):
        """Return the number of messages."""
        return len(self._tails)

    def stamped(self, i, ns):
        """Return message `i` serialized with ``header.stamp`` = `ns` nanoseconds."""
        return self._head + self._stamp.pack(*divmod(ns, NS_PER_S)) + self._tails[i].tobytes()


def stream(traj, frame_id, *, reverse=False):
    """
    Return the serialized pose, orientation and twist messages of a trajectory.

    Parameters
    ----------
    traj : orient_traj.Trajectory
        The planned run.
    frame_id : str
        The parent frame.
    reverse : bool
        Goal back to start (pingpong's way back): samples in reverse order, ω negated.

    Returns
    -------
    dict
        ``{'pose': Serialized, 'orientation': Serialized, 'twist': Serialized}``.

    """
    step = -1 if reverse else 1
    quats = traj.quaternions[::step]
    omega = traj.angular_velocity[::step] * step
    positions = traj.positions[::step]
    return {
        'pose': Serialized(PoseStamped, frame_id, POSE_FIELDS, np.hstack([positions, quats])),
        'orientation': Serialized(QuaternionStamped, frame_id, ORIENTATION_FIELDS, quats),
        'twist': Serialized(TwistStamped, frame_id, TWIST_FIELDS, omega),
    }


class Restamped:
    """
    A message serialized once whose header stamps are written later, in bulk.

    Build the message with every ``header.stamp`` set to ``sentinel(k)``; `stamped` then
    writes ``stamps_ns[k]`` wherever ``sentinel(k)`` was, without serializing again.

    Parameters
    ----------
    msg : object
        The message, stamps set with `sentinel`.
    count : int
        How many distinct stamps k = 0 .. count-1 it holds.

    """

    def __init__(self, msg, count):
        data = serialize_message(msg)
        self.order = '<' if data[1] & 1 else '>'
        words = np.frombuffer(data, self.order + 'u4', count=len(data) // 4)
        # CDR aligns a stamp (int32, uint32) on 4 bytes after the 4-byte encapsulation header.
        hits = np.flatnonzero((words[:-1] - np.uint32(_SEC) < count)
                              & (words[1:] == _NANOSEC))
        self._data = data
        self._where = hits
        self._which = (words[hits] - np.uint32(_SEC)).astype(np.intp)
        if len(np.unique(self._which)) != count:
            raise RuntimeError(f'cannot locate the {count} stamps of a {type(msg).__name__}')

    @staticmethod
    def sentinel(k):
        """Return the placeholder stamp of index `k`, in nanoseconds."""
        return (_SEC + k) * NS_PER_S + _NANOSEC

    def stamped(self, stamps_ns):
        """Return the serialized message with stamp k = ``stamps_ns[k]`` nanoseconds."""
        data = bytearray(self._data)
        words = np.frombuffer(data, self.order + 'u4', count=len(data) // 4)
        sec, nanosec = np.divmod(np.asarray(stamps_ns, dtype=np.int64)[self._which], NS_PER_S)
        words[self._where] = sec
        words[self._where + 1] = nanosec
        return bytes(data)


# The generated __init__ builds (and throws away) a default for every nested field, which
# makes a Path of 1,000 poses cost ~20 ms; filling the slots directly, inline, takes ~2 ms.
_new = object.__new__


def path(frame_id, stamp_ns, stamps_ns, positions, quaternions):
    """
    Return the `nav_msgs/Path` of a sampled trajectory.

    Parameters
    ----------
    frame_id : str
        The parent frame.
    stamp_ns : int
        ``header.stamp`` of the path, in nanoseconds.
    stamps_ns : array_like of int, shape (N,)
        ``header.stamp`` of each pose, in nanoseconds.
    positions : array_like, shape (N, 3)
        Positions in metres.
    quaternions : array_like, shape (N, 4)
        Orientations, x, y, z, w.

    Returns
    -------
    nav_msgs.msg.Path
        The poses in order.

    """
    secs, nanosecs = np.divmod(np.asarray(stamps_ns, dtype=np.int64), NS_PER_S)
    poses = []
    append = poses.append
    for sec, nanosec, (px, py, pz), (qx, qy, qz, qw) in zip(
            secs.tolist(), nanosecs.tolist(), np.asarray(positions, float).tolist(),
            np.asarray(quaternions, float).tolist()):
        time = _new(Time)
        time._check_fields, time._sec, time._nanosec = False, sec, nanosec
        header = _new(Header)
        header._check_fields, header._stamp, header._frame_id = False, time, frame_id
        point = _new(Point)
        point._check_fields, point._x, point._y, point._z = False, px, py, pz
        quat = _new(Quaternion)
        quat._check_fields, quat._x, quat._y, quat._z, quat._w = False, qx, qy, qz, qw
        pose = _new(Pose)
        pose._check_fields, pose._position, pose._orientation = False, point, quat
        stamped = _new(PoseStamped)
        stamped._check_fields, stamped._header, stamped._pose = False, header, pose
        append(stamped)
    return Path(header=Header(stamp=stamp(stamp_ns), frame_id=frame_id), poses=poses)


def _points(xyz):
    points = []
    for x, y, z in np.asarray(xyz, float).tolist():
        point = _new(Point)
        point._check_fields, point._x, point._y, point._z = False, x, y, z
        points.append(point)
    return points


def _marker(header, ns, marker_id, kind, width, rgba=(1.0, 1.0, 1.0, 1.0)):
    marker = Marker(header=header, ns=ns, id=marker_id, type=kind, action=Marker.ADD,
                    lifetime=Duration(), frame_locked=False)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = width
    marker.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    return marker


def markers(frame_id, stamp_ns, quaternions, *, frames=5, max_points=1000):
    """
    Return the unit-sphere view of a run (the paper's figure 10) as a `MarkerArray`.

    A DELETEALL first (a new run replaces the previous one), a translucent unit sphere, the
    traces of the rotated x, y and z axis tips on it (red, green, blue), and the frames at a
    few evenly spaced samples, start and goal included.

    Parameters
    ----------
    frame_id : str
        The parent frame.
    stamp_ns : int
        ``header.stamp`` of every marker, in nanoseconds.
    quaternions : array_like, shape (N, 4)
        The run's orientations, x, y, z, w.
    frames : int
        How many frames to draw.
    max_points : int
        Traces longer than this are thinned evenly (the last sample kept).

    Returns
    -------
    visualization_msgs.msg.MarkerArray
        Markers in namespaces ``sphere``, ``trace`` (ids 0, 1, 2 = x, y, z) and ``frames``.

    """
    quats = np.asarray(quaternions, dtype=np.float64)
    count = len(quats)
    header = Header(stamp=stamp(stamp_ns), frame_id=frame_id)
    clear = Marker(header=header, action=Marker.DELETEALL)
    sphere = _marker(header, 'sphere', 0, Marker.SPHERE, 2.0, (0.6, 0.6, 0.6, 0.15))
    keep = np.unique(np.r_[np.arange(0, count, max(1, -(-count // max_points))), count - 1])
    # Column k of R is the rotated unit vector e_k: the tip the paper traces.
    rotations = ot.from_quaternion(quats[keep], 'matrix').reshape(-1, 3, 3)
    result = [clear, sphere]
    for axis, rgb in enumerate(_AXIS_COLORS):
        trace = _marker(header, 'trace', axis, Marker.LINE_STRIP, 0.01, rgb + (1.0,))
        trace.points = _points(rotations[:, :, axis])
        result.append(trace)
    picked = np.unique(np.linspace(0, count - 1, max(2, frames)).round().astype(int))
    axes = ot.from_quaternion(quats[picked], 'matrix').reshape(-1, 3, 3).transpose(0, 2, 1)
    lines = np.zeros((len(picked), 3, 2, 3))
    lines[:, :, 1] = axes
    frame_marker = _marker(header, 'frames', 0, Marker.LINE_LIST, 0.02)
    frame_marker.points = _points(lines.reshape(-1, 3))
    frame_marker.colors = [ColorRGBA(r=r, g=g, b=b, a=1.0)
                           for r, g, b in _AXIS_COLORS * len(picked) for _ in range(2)]
    result.append(frame_marker)
    return MarkerArray(markers=result)
