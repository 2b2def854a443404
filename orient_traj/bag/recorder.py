"""
One recorded run of the node: a bag directory named after the run, its topics and parameters.

``Recorder(record_dir, run_name, topics, parameters, package_version)`` is a
:class:`~orient_traj.bag.writer.BagWriter` on ``record_dir/run_name/`` (made unique with a
``_2``, ``_3``... suffix if that directory exists) with every ``(name, type_name, qos)`` of
``topics`` declared and the metadata record ``orient_traj`` written first: the run's
``parameters`` (strings as they are, other values as JSON, :func:`parameters_record`), plus
``package_version`` and ``run_name``.  Then ``write(topic, data, stamp_ns)`` and ``close()``
as for the writer; ``recorder.path`` is the bag directory and ``recorder.error`` the first
write error (``None`` while all is well).

"""
from collections.abc import Callable, Iterable, Mapping
import json
import os
from typing import Any

from mcap.writer import LIBRARY_IDENTIFIER

from orient_traj.bag.writer import BagWriter, FLUSH_INTERVAL
from rclpy.qos import QoSProfile


def _reserve(record_dir: str, run_name: str) -> str:
    os.makedirs(record_dir, exist_ok=True)
    candidate, suffix = run_name, 1
    while True:
        path = os.path.join(record_dir, candidate)
        try:
            os.mkdir(path)
            return path
        except FileExistsError:
            suffix += 1
            candidate = f'{run_name}_{suffix}'


def parameters_record(parameters: Mapping[Any, Any], package_version: str,
                      run_name: str) -> dict[str, str]:
    """
    Return the ``orient_traj`` metadata record: every value as a string.

    Parameters
    ----------
    parameters : dict
        Parameter name to value; strings are kept, other values written as JSON.
    package_version : str
        The orient_traj version that recorded the run.
    run_name : str
        The run's name (its directory name).

    Returns
    -------
    dict of str to str
        The record's key-value pairs.

    """
    record = {str(key): value if isinstance(value, str) else json.dumps(value)
              for key, value in parameters.items()}
    record['package_version'] = str(package_version)
    record['run_name'] = str(run_name)
    return record


class Recorder(BagWriter):
    """
    One recorded run: ``record_dir/run_name/`` with its topics and parameters.

    Parameters
    ----------
    record_dir : str
        Where run directories go.
    run_name : str
        The run's name (see :func:`orient_traj.bag.naming.run_name`); a suffix is added if
        a directory of that name exists.
    topics : iterable of (str, str, rclpy.qos.QoSProfile)
        Topic name, type name and offered QoS of every published topic.
    parameters : dict
        The run's parameters, written in the ``orient_traj`` metadata record.
    package_version : str
        The orient_traj version.
    on_error : callable, optional
        Called once with a one-line message on the first write error.
    flush_interval : float, optional
        Longest time in seconds a message stays in memory before reaching the file.

    """

    def __init__(self, record_dir: str, run_name: str,
                 topics: Iterable[tuple[str, str, QoSProfile]], parameters: Mapping[Any, Any],
                 package_version: str, *, on_error: Callable[[str], object] | None = None,
                 flush_interval: float = FLUSH_INTERVAL):
        reserve_error: OSError | None
        try:
            bag_dir = _reserve(record_dir, run_name)
        except OSError as err:
            bag_dir = os.path.join(record_dir, run_name)
            reserve_error = err
        else:
            reserve_error = None
        self.run_name = os.path.basename(bag_dir)
        super().__init__(bag_dir, library=f'orient_traj {package_version}; {LIBRARY_IDENTIFIER}',
                         on_error=on_error, flush_interval=flush_interval)
        if reserve_error is not None:
            self._fail(reserve_error)
        self.add_metadata('orient_traj',
                          parameters_record(parameters, package_version, self.run_name))
        for name, type_name, qos in topics:
            self.add_topic(name, type_name, qos)
