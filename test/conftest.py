"""Test set-up shared by every test: an isolated ROS graph per run, a marker per folder."""
import os
import pathlib
import random

from orient_traj.ros import middleware

# Set before any test imports rclpy: nodes of this run must not hear other runs or machines.
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 101)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Every process of the run with the node's Fast DDS profile, as README's Limits advise for a
# robot: a participant that joins then costs the others' sends at most a few tens of ms.
os.environ.setdefault(middleware.VARIABLES[0], middleware.PROFILE)
os.environ.setdefault('MPLBACKEND', 'Agg')

# Each folder of tests is a marker of that name (setup.cfg): `./run test -m core`.
FOLDERS = ('core', 'bag', 'ros', 'cli', 'system')


def pytest_collection_modifyitems(config, items):
    """Mark every test with the folder it lives in."""
    for item in items:
        folder = pathlib.Path(str(item.fspath)).parent.name
        if folder in FOLDERS:
            item.add_marker(folder)
