"""Test set-up shared by every test: an isolated ROS graph per run, a marker per folder."""
import os
import pathlib
import random
import subprocess
import sys

from orient_traj.ros import middleware
import pytest

# Set before any test imports rclpy: nodes of this run must not hear other runs or machines.
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Every process of the run with the node's Fast DDS profile, as README's Limits advise for a
# robot: a participant that joins then costs the others' sends at most a few tens of ms.
os.environ.setdefault(middleware.VARIABLES[0], middleware.PROFILE)
os.environ.setdefault('MPLBACKEND', 'Agg')

# Fast DDS's own tool (`fastdds shm clean`) for the shared memory that killed participants
# leave in /dev/shm, as its wheel installs it.
FASTDDS = os.path.join(sys.prefix, 'tools', 'fastdds', 'fastdds.py')
# The folders whose tests start participants (and kill some on purpose).
PARTICIPANTS = ('ros', 'system', 'gui')

# Each folder of tests is a marker of that name (setup.cfg): `./run test -m core`.
FOLDERS = ('core', 'bag', 'ros', 'cli', 'gui', 'system')


def pytest_collection_modifyitems(config, items):
    """Mark every test with the folder it lives in."""
    for item in items:
        folder = pathlib.Path(str(item.fspath)).parent.name
        if folder in FOLDERS:
            item.add_marker(folder)


def _clean_shared_memory():
    """
    Remove the shared-memory ports and segments of participants that are gone.

    Tests kill nodes on purpose, and a killed participant leaves its files behind, which
    every later participant of the host looks at; Fast DDS has hung on such leftovers
    (eProsima/Fast-DDS#1144). Only files whose owner has died are removed.
    """
    if os.path.exists(FASTDDS):
        try:
            subprocess.run([sys.executable, FASTDDS, 'shm', 'clean'], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=60, check=False)
        except (OSError, subprocess.TimeoutExpired):
            pass  # a tidy-up only: the tests run as well without it


@pytest.fixture(autouse=True, scope='module')
def _no_dead_participants_left(request):
    """Before each module that starts participants: the dead ones' files cleaned away."""
    if pathlib.Path(str(request.fspath)).parent.name in PARTICIPANTS:
        _clean_shared_memory()
    yield


def pytest_sessionfinish(session, exitstatus):
    """Leave /dev/shm without the run's dead participants' files."""
    _clean_shared_memory()
