"""
QoS profiles as rosbag2 records them, both ways.

``qos_to_dict(qos)`` writes an ``rclpy.qos.QoSProfile`` as rosbag2 writes an offered profile
in version 9 metadata (``offered_qos_profiles``); ``qos_from_dict(entry)`` rebuilds the
profile from such an entry, of any metadata version, refusing a value that rosbag2 would not
have written: the entry comes from a file.

"""
from typing import Any, NoReturn

from orient_traj.bag.errors import BagError
from orient_traj.errors import shown
from rclpy.duration import Duration, Infinite
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

#: Deepest recorded QoS history kept: rclpy hands ``depth`` to rmw as a C ``int``.
MAX_DEPTH = 2 ** 31 - 1
_POLICIES = {
    'history': HistoryPolicy, 'reliability': ReliabilityPolicy,
    'durability': DurabilityPolicy, 'liveliness': LivelinessPolicy,
}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _duration_dict(duration):
    nanoseconds = duration.nanoseconds
    return {'sec': nanoseconds // 10 ** 9, 'nsec': nanoseconds % 10 ** 9}


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """
    Return a QoS profile as rosbag2 writes it in version 9 metadata.

    Parameters
    ----------
    qos : rclpy.qos.QoSProfile
        The offered profile.

    Returns
    -------
    dict
        ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``,
        ``lifespan``, ``liveliness``, ``liveliness_lease_duration`` (``{sec, nsec}``)
        and ``avoid_ros_namespace_conventions``, in rosbag2's order.

    """
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _duration_dict(qos.deadline),
        'lifespan': _duration_dict(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': _duration_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def _refuse(key: str, rule: str, value: object) -> NoReturn:
    raise BagError(f'offered_qos_profiles: {key}: {rule}, got {shown(value)}')


def _integer(key, value, maximum):
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= maximum:
        _refuse(key, f'must be an integer from 0 to {maximum}', value)
    return value


def _policy(key, policy, raw):
    names = [name.lower() for name in policy.__members__]
    value = None
    if isinstance(raw, str):
        value = policy.__members__.get(raw.upper())
    elif isinstance(raw, int) and not isinstance(raw, bool):
        try:
            value = policy(raw)
        except ValueError:
            value = None
    if value is None:
        _refuse(key, f'must be one of {", ".join(names)} or its number', raw)
    # rosbag2 records what the graph reported as unknown, and adapts it to the default.
    return policy.SYSTEM_DEFAULT if value.name == 'UNKNOWN' else value


def _duration(key, entry):
    if not isinstance(entry, dict) or 'sec' not in entry or 'nsec' not in entry:
        _refuse(key, 'must be a mapping of sec and nsec', entry)
    seconds = _integer(f'{key}.sec', entry['sec'], 2 ** 64 - 1)
    nanoseconds = _integer(f'{key}.nsec', entry['nsec'], 2 ** 32 - 1)
    total = seconds * 10 ** 9 + nanoseconds
    # Foxy-era implementations wrote their own "infinite" (2^31-1 s or more).
    if total >= Infinite.nanoseconds or seconds >= 2 ** 31 - 1:
        return Infinite
    return Duration(nanoseconds=total)


def qos_from_dict(profile: object) -> QoSProfile:
    """
    Rebuild an rclpy QoS profile from a rosbag2 metadata entry.

    A key that is missing takes rclpy's default; a value rosbag2 would not have written is
    refused, so a bag never makes a publisher other than the one it asks for.

    Parameters
    ----------
    profile : dict
        ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
        ``liveliness``, ``liveliness_lease_duration``, ``avoid_ros_namespace_conventions``;
        policies as names (version 9) or numbers (version 8 and older), durations as
        mappings of non-negative integer ``sec`` and ``nsec``, ``depth`` an integer from 0
        to :data:`MAX_DEPTH`.

    Returns
    -------
    rclpy.qos.QoSProfile
        The profile; policies the graph reported as ``unknown`` become the defaults
        (keep last 10), as rosbag2 does when it adapts a recorded offer.

    Raises
    ------
    orient_traj.bag.errors.BagError
        ``offered_qos_profiles: KEY: rule, got value`` for the first bad entry.

    """
    if not isinstance(profile, dict):
        _refuse('profile', 'must be a mapping', profile)
    values = {key: _policy(key, policy, profile.get(key, 'system_default'))
              for key, policy in _POLICIES.items()}
    depth = _integer('depth', profile.get('depth', 0), MAX_DEPTH)
    if values['history'] != HistoryPolicy.KEEP_ALL:
        values['history'] = HistoryPolicy.KEEP_LAST
        depth = depth if depth > 0 else 10
    durations = {key: _duration(key, profile.get(key, {'sec': 0, 'nsec': 0}))
                 for key in _DURATIONS}
    avoid = profile.get('avoid_ros_namespace_conventions', False)
    if not isinstance(avoid, bool):
        _refuse('avoid_ros_namespace_conventions', 'must be true or false', avoid)
    return QoSProfile(depth=max(depth, 1), **values, **durations,
                      avoid_ros_namespace_conventions=avoid)
