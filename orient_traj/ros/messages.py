"""ROS messages of a trajectory, serialized from templates with numpy."""
from fractions import Fraction
import functools
import struct

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped, QuaternionStamped
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Path
import numpy as np
import orient_traj as ot
from orient_traj.ros import compat
from rclpy.serialization import serialize_message
from rosidl_parser import definition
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
# Messages a `Serialized` makes at once: a few hundred kB, made in well under a ms.
CHUNK = 1024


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
    data = _serialized(msg)
    order = _byte_order(data)

    def find(pattern):
        at = data.find(pattern)
        if at < 0 or data.find(pattern, at + 1) >= 0:
            raise RuntimeError(f'cannot locate a field of {msg_type.__name__} in its CDR')
        return at

    at_stamp = find(struct.pack(order + 'iI', _SEC, _NANOSEC))
    offsets = tuple(find(struct.pack(order + 'd', _sentinel(k))) for k in range(len(fields)))
    return data, at_stamp, order, offsets


def _serialized(msg):
    """Return `msg` serialized as a template: its alignment bytes zero (`_zeroed_alignment`)."""
    return _zeroed_alignment(msg, serialize_message(msg))


def _byte_order(data):
    """Return the struct byte order of CDR `data`: its encapsulation header says."""
    return '<' if data[1] & 1 else '>'


# Bytes of each CDR primitive (rosidl BasicType names).
_PRIMITIVE_BYTES = {'boolean': 1, 'octet': 1, 'char': 1, 'wchar': 2, 'float': 4, 'double': 8,
                    'int8': 1, 'uint8': 1, 'int16': 2, 'uint16': 2, 'int32': 4, 'uint32': 4,
                    'int64': 8, 'uint64': 8}


def _flat(kind, sample):
    """Return (primitive size, element size) of elements all of one primitive size, or None."""
    if isinstance(kind, definition.BasicType):
        size = _PRIMITIVE_BYTES[kind.typename]
        return size, size
    if sample is None or not isinstance(kind, definition.NamespacedType):
        return None
    sizes = [_PRIMITIVE_BYTES[inner.typename] if isinstance(inner, definition.BasicType)
             else None for inner in sample.SLOT_TYPES]
    if not sizes or sizes[0] is None or any(size != sizes[0] for size in sizes):
        return None
    return sizes[0], sizes[0] * len(sizes)


def _zeroed_alignment(msg, data):
    """
    Return serialized `msg` (`data`) with every alignment byte zero.

    rclpy's serializer leaves the bytes that align a member as its buffer held them (heap
    bytes of this process), and a template copied into every message would repeat them.
    They are found by walking `msg`'s members as CDR lays them out (plain CDR: a primitive
    aligned to its size, XCDR2: to at most 4; a struct of no members one byte); where the
    walk does not end with the data, or does not agree with `msg` (a type it does not
    know), `data` is returned as it is.
    """
    order = _byte_order(data)
    widest = 8 if data[1] in (0, 1) else 4
    padding = []
    at = 4
    # rmw sizes an empty sequence of 8-byte primitives with 4 bytes it never writes.
    slack = 4

    def align(size):
        nonlocal at
        boundary = 4 + -(-(at - 4) // min(size, widest)) * min(size, widest)
        padding.append((at, boundary))
        at = boundary

    def count():
        nonlocal at
        align(4)
        (n,) = struct.unpack_from(order + 'I', data, at)
        at += 4
        return n

    def member(value, kind):
        nonlocal at, slack
        if isinstance(kind, definition.BasicType):
            size = _PRIMITIVE_BYTES[kind.typename]
            align(size)
            at += size
        elif isinstance(kind, definition.AbstractString):
            length = count()
            at += length
        elif isinstance(kind, definition.NamespacedType):
            if not value.SLOT_TYPES:
                # A struct of no members is one byte (structure_needs_at_least_one_member).
                at += 1
            for name, inner in zip(value.__slots__, value.SLOT_TYPES):
                member(getattr(value, name), inner)
        elif isinstance(kind, (definition.Array, definition.AbstractSequence)):
            n = len(value) if isinstance(kind, definition.Array) else count()
            if n != len(value):
                raise KeyError("a count that is not the sequence's")
            inner = kind.value_type
            flat = _flat(inner, value[0] if n else None)
            if flat is not None:
                # Elements of primitives of one size (a Point, a ColorRGBA) need no padding
                # between them: one alignment.
                size, each = flat
                if n:
                    align(size)
                elif size == 8:
                    slack += 4
                at += n * each
            else:
                for item in value:
                    member(item, inner)
        else:
            raise KeyError(type(kind).__name__)

    try:
        for name, kind in zip(msg.__slots__, msg.SLOT_TYPES):
            member(getattr(msg, name), kind)
    except (KeyError, IndexError, TypeError, AttributeError, struct.error):
        return data
    # What the middleware adds at the end: to a multiple of 4 (said in the header's options),
    # and the slack above.
    if not 0 <= len(data) - at < slack:
        return data
    out = bytearray(data)
    for begin, end in padding + [(at, len(data))]:
        out[begin:end] = bytes(end - begin)
    return bytes(out)


class Serialized:
    """
    N serialized messages of one stamped type, made a chunk at a time as they are published.

    Only the value columns are kept (views of the trajectory's arrays where they can be); a
    message's bytes are written from a template when its chunk of rows (`CHUNK`, or see
    `chunk`) is first asked for, so a run of millions of samples holds no bytes per sample
    beyond its arrays.
    The stamp is written at publish time.

    Parameters
    ----------
    msg_type : type
        A message type whose first field is ``std_msgs/Header header``.
    frame_id : str
        ``header.frame_id`` of every message.
    fields : tuple of str
        Dotted float64 field paths, one per column of `columns`, in order.
    *columns : array_like, shape (N, k)
        The values, row i for message i; the columns of several arrays follow each other.
        Or objects that are sliced as such arrays are (``shape``, ``ndim``, ``part[a:b]``),
        sampled as their rows are asked for (see `orient_traj.ros.follow`).
    scale : float
        Every value is multiplied by this (-1 for pingpong's way back).
    chunk : int
        Messages made at once at first (fewer: the first are ready sooner), >= 1; each
        later chunk holds twice as many as the one before, until one holds `most` or more
        (`chunk`·2^k, the first at least `most`): all later chunks hold that many.
    most : int
        Where the chunks stop growing (see `chunk`).

    """

    def __init__(self, msg_type, frame_id, fields, *columns, scale=1.0, chunk=CHUNK,
                 most=CHUNK):
        data, at, order, offsets = _layout(msg_type, frame_id, tuple(fields))
        self._chunk_size = int(chunk)
        self._most = int(most)
        if self._chunk_size < 1:
            raise ValueError(f'{msg_type.__name__}: chunk must be >= 1, not {chunk!r}')
        self._parts = [part if hasattr(part, 'shape') and not isinstance(part, np.ndarray)
                       else np.asarray(part, dtype=np.float64) for part in columns]
        if (any(part.ndim != 2 for part in self._parts)
                or sum(part.shape[1] for part in self._parts) != len(fields)
                or len({len(part) for part in self._parts}) != 1):
            raise ValueError(f'{msg_type.__name__}: {len(fields)} columns of one length needed')
        self.msg_type = msg_type
        self._count = len(self._parts[0])
        self._scale = float(scale)
        self._order = order
        self._head = data[:at]
        self._stamp = struct.Struct(order + 'iI')
        self._template = np.frombuffer(data[at + 8:], np.uint8)
        self._offsets = [offset - at - 8 for offset in offsets]
        # (first row, rows): the chunk the streaming thread is in.
        self._chunk = (0, self._rows(0, self._chunk_size))

    def _bounds(self, i):
        """Return (first row, length) of the chunk of message `i`."""
        first, size = 0, self._chunk_size
        while size < self._most and i >= first + size:
            first, size = first + size, 2 * size
        if i >= first + size:
            first += (i - first) // size * size
        return first, size

    def _rows(self, first, size):
        stop = min(first + size, self._count)
        rows = np.tile(self._template, (stop - first, 1))
        parts = [part[first:stop] for part in self._parts]
        if self._scale != 1.0:
            parts = [part * self._scale for part in parts]
        _fill(rows, self._offsets, self._order, *parts)
        return rows

    def __len__(self):
        """Return the number of messages."""
        return self._count

    def stamped(self, i, ns):
        """Return message `i` serialized with ``header.stamp`` = `ns` nanoseconds."""
        first, rows = self._chunk
        if not first <= i < first + len(rows):
            if not 0 <= i < self._count:
                raise IndexError(f'message {i} of {self._count}')
            first, size = self._bounds(i)
            rows = self._rows(first, size)
            self._chunk = (first, rows)
        return (self._head + self._stamp.pack(*divmod(ns, NS_PER_S))
                + rows[i - first].tobytes())


def _fill(rows, offsets, order, *parts):
    """Write the float64 columns of `parts`, in order, at `offsets` of every row of bytes."""
    offsets = iter(offsets)
    for part in parts:
        raw = part.astype(order + 'f8').view(np.uint8).reshape(part.shape + (8,))
        for k in range(raw.shape[1]):
            at = next(offsets)
            rows[:, at:at + 8] = raw[:, k]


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
        ``{'pose': Serialized, 'orientation': Serialized, 'twist': Serialized, 'state': f}``,
        ``f(i)`` sample i's (position, q, ω, α).

    """
    step = -1 if reverse else 1
    # Views, not copies: the messages are made from them a chunk at a time.
    quats = traj.quaternions[::step]
    omega = traj.angular_velocity[::step]
    alpha = traj.angular_acceleration[::step]
    positions = traj.positions[::step]

    def state(i):
        # Backward in time ω changes sign and α does not.
        return positions[i], quats[i], omega[i] * step, alpha[i].copy()

    return {
        'pose': Serialized(PoseStamped, frame_id, POSE_FIELDS, positions, quats),
        'orientation': Serialized(QuaternionStamped, frame_id, ORIENTATION_FIELDS, quats),
        'twist': Serialized(TwistStamped, frame_id, TWIST_FIELDS, omega, scale=step),
        'state': state,
    }


class SerializedPath:
    """
    The `nav_msgs/Path` of a sampled trajectory serialized with numpy, stamped later.

    The same bytes as ``serialize_message(path(...))`` without making a Python message of
    every pose (about 1 kB each): one buffer of the CDR, whose stamps `stamped` writes.

    Parameters
    ----------
    frame_id : str
        The parent frame of the path and of every pose.
    positions : array_like, shape (N, 3)
        Positions in metres, N >= 1.
    quaternions : array_like, shape (N, 4)
        Orientations, x, y, z, w.

    """

    def __init__(self, frame_id, positions, quaternions):
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        quaternions = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
        count = len(positions)
        if count < 1 or len(quaternions) != count:
            raise ValueError(f'a path needs N >= 1 positions and quaternions, got {count} and '
                             f'{len(quaternions)}')
        sentinel = Restamped.sentinel
        values = _sentinel(np.arange(14, dtype=np.float64)).reshape(2, 7)
        template = path(frame_id, sentinel(0), sentinel(np.arange(1, 3)), values[:, :3],
                        values[:, 3:])
        data = _serialized(template)
        order = self.order = _byte_order(data)

        def find(pattern):
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise RuntimeError('cannot locate a field of a Path in its CDR')
            return at

        stamps = [find(struct.pack(order + 'iI', _SEC + k, _NANOSEC)) for k in range(3)]
        fields = [find(struct.pack(order + 'd', value)) for value in values.ravel().tolist()]
        head, first, rest = stamps
        if data[first - 4:first] != struct.pack(order + 'I', 2):
            raise RuntimeError('cannot locate the pose count of a Path in its CDR')
        size = len(data) - rest
        buffer = np.empty(rest + (count - 1) * size, np.uint8)
        buffer[:rest] = np.frombuffer(data[:rest], np.uint8)
        buffer[first - 4:first] = np.frombuffer(struct.pack(order + 'I', count), np.uint8)
        # Pose 0 lies at its own alignment after the count; poses 1.. repeat pose 1's layout.
        pose_rows = [buffer[first:rest].reshape(1, -1), buffer[rest:].reshape(count - 1, size)]
        pose_rows[1][:] = np.frombuffer(data[rest:], np.uint8)
        _fill(pose_rows[0], [at - first for at in fields[:7]], order,
              positions[:1], quaternions[:1])
        _fill(pose_rows[1], [at - rest for at in fields[7:]], order,
              positions[1:], quaternions[1:])
        self._buffer = buffer
        self._stamp_at = (head, first, rest)
        self._rows = pose_rows
        self._count = count

    def __len__(self):
        """Return the number of poses."""
        return self._count

    def stamped(self, stamp_ns, stamps_ns):
        """
        Return the serialized path with these stamps.

        Parameters
        ----------
        stamp_ns : int
            ``header.stamp`` of the path, ns.
        stamps_ns : array_like of int, shape (N,)
            ``header.stamp`` of each pose, ns.

        Returns
        -------
        bytes
            The CDR of the path.

        """
        head = self._stamp_at[0]
        self._buffer[head:head + 8] = np.frombuffer(
            struct.pack(self.order + 'iI', *divmod(int(stamp_ns), NS_PER_S)), np.uint8)
        pairs = np.empty(self._count, [('sec', self.order + 'i4'),
                                       ('nanosec', self.order + 'u4')])
        pairs['sec'], pairs['nanosec'] = np.divmod(np.asarray(stamps_ns, dtype=np.int64),
                                                   NS_PER_S)
        raw = pairs.view(np.uint8).reshape(self._count, 8)
        self._rows[0][:, :8] = raw[:1]
        self._rows[1][:, :8] = raw[1:]
        return self._buffer.tobytes()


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
        data = _serialized(msg)
        self.order = _byte_order(data)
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


class SphereView:
    """
    :func:`markers` of plans of the same layout, serialized once and then only written over.

    Every view holds ``points`` samples a trace and the same frames, so the bytes of the
    first hold every later one's but for the tips, the frames' lines and the stamps: those
    are written in place (a MarkerArray of a few hundred points takes milliseconds to
    serialize, and a goal may come at 10 Hz).

    Parameters
    ----------
    frame_id : str
        The parent frame.
    points : int
        Quaternions of each view, >= 2: every one is a point of the traces.
    frames : int
        As for :func:`markers`.

    """

    # Written into the first point of each trace and of the frames' lines: found in the
    # CDR, where each of those runs of doubles begins (on 8 bytes after its 4-byte header
    # in XCDR1, on 4 in XCDR2: both are looked at).
    _MARKS = (1.1e300, 1.2e300, 1.3e300, 1.4e300)

    def __init__(self, frame_id, points, frames=5):  # noqa: D107
        self.points, self.frames = points, frames
        msg = markers(frame_id, Restamped.sentinel(0), np.tile([0.0, 0.0, 0.0, 1.0], (points, 1)),
                      frames=frames, max_points=points)
        runs = msg.markers[2:6]
        for mark, marker in zip(self._MARKS, runs):
            marker.points[0].x = mark
        self._template = Restamped(msg, 1)
        data = self._template._data
        phases = [(phase, np.frombuffer(data, self._template.order + 'f8', offset=phase,
                                        count=(len(data) - phase) // 8)) for phase in (0, 4)]
        self._at = []
        for mark, marker in zip(self._MARKS, runs):
            hits = [phase + 8 * int(i) for phase, doubles in phases
                    for i in np.flatnonzero(doubles == mark)]
            if len(hits) != 1:
                raise RuntimeError('cannot locate the points of a sphere view')
            self._at.append((hits[0], 3 * len(marker.points)))

    def stamped(self, quaternions, stamp_ns):
        """Return the serialized view of `quaternions` (``points``, 4), stamped `stamp_ns`."""
        quats = np.asarray(quaternions, dtype=np.float64)
        rotations = ot.from_quaternion(quats, 'matrix').reshape(-1, 3, 3)
        lines = _frame_lines(rotations[_frame_samples(len(quats), self.frames)])
        data = bytearray(self._template.stamped([stamp_ns]))
        order = self._template.order + 'f8'
        values = [rotations[:, :, axis] for axis in range(3)] + [lines]
        for (at, count), value in zip(self._at, values):
            np.frombuffer(data, order, count=count, offset=at)[:] = value.ravel()
        return bytes(data)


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
    made = compat.pose_stamped
    for sec, nanosec, (px, py, pz), (qx, qy, qz, qw) in zip(
            secs.tolist(), nanosecs.tolist(), np.asarray(positions, float).tolist(),
            np.asarray(quaternions, float).tolist()):
        # Without the generated __init__s (see compat.pose_stamped): ten times faster.
        append(made(sec, nanosec, frame_id, px, py, pz, qx, qy, qz, qw))
    return Path(header=Header(stamp=stamp(stamp_ns), frame_id=frame_id), poses=poses)


def _points(xyz):
    point = compat.point
    return [point(x, y, z) for x, y, z in np.asarray(xyz, float).tolist()]


def _marker(header, ns, marker_id, kind, width, rgba=(1.0, 1.0, 1.0, 1.0)):
    marker = Marker(header=header, ns=ns, id=marker_id, type=kind, action=Marker.ADD,
                    lifetime=Duration(), frame_locked=False)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = width
    marker.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    return marker


def _frame_samples(count, frames):
    """Index the samples of `count` drawn as frames: `frames` evenly spaced, both ends in."""
    return np.unique(np.linspace(0, count - 1, max(2, frames)).round().astype(int))


def _frame_lines(rotations):
    """Return the LINE_LIST points (6·F, 3) of F frames (F, 3, 3): origin to each axis tip."""
    lines = np.zeros((len(rotations), 3, 2, 3))
    lines[:, :, 1] = rotations.transpose(0, 2, 1)
    return lines.reshape(-1, 3)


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
    picked = _frame_samples(count, frames)
    frame_marker = _marker(header, 'frames', 0, Marker.LINE_LIST, 0.02)
    frame_marker.points = _points(_frame_lines(
        ot.from_quaternion(quats[picked], 'matrix').reshape(-1, 3, 3)))
    frame_marker.colors = [ColorRGBA(r=r, g=g, b=b, a=1.0)
                           for r, g, b in _AXIS_COLORS * len(picked) for _ in range(2)]
    result.append(frame_marker)
    return MarkerArray(markers=result)
