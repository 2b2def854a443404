"""Names of recorded runs: ``orient_traj_`` + a UTC timestamp, unique within a process."""
import datetime
import threading

PREFIX = 'orient_traj_'

_lock = threading.Lock()
_last: list[datetime.datetime | None] = [None]


def run_name(now: datetime.datetime | None = None) -> str:
    """
    Return a new run name such as ``orient_traj_2026_12_12-10_15_03_123456``.

    The timestamp is UTC to the microsecond (rosbag2's ``YYYY_MM_DD-HH_MM_SS`` followed by
    the microseconds), so two runs in the same second differ; two calls in the same
    microsecond, or with the clock stepped back, get the last name plus one microsecond.
    Across processes, :class:`orient_traj.bag.recorder.Recorder` adds a suffix if the
    directory exists already.

    Parameters
    ----------
    now : datetime.datetime, optional
        The time to name (timezone-aware; default: the current UTC time).

    Returns
    -------
    str
        The run name, which sorts in time order.

    """
    stamp = (now or datetime.datetime.now(datetime.timezone.utc)).astimezone(
        datetime.timezone.utc)
    with _lock:
        if _last[0] is not None and stamp <= _last[0]:
            stamp = _last[0] + datetime.timedelta(microseconds=1)
        _last[0] = stamp
    return PREFIX + stamp.strftime('%Y_%m_%d-%H_%M_%S_%f')
