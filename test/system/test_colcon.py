"""`colcon build` of the package as a ROS workspace does it, and the installed node runs."""
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
COLCON = pathlib.Path(sys.executable).parent / 'colcon'
# What a source checkout holds beside the package that the build must not need.
IGNORED = shutil.ignore_patterns('.git', '.venv', 'build', 'install', 'log', '__pycache__',
                                 'node_modules', '*.egg-info', 'demo_out', 'plots', 'compare')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """Return a workspace whose src/ holds this package, built by `colcon build`."""
    root = tmp_path_factory.mktemp('ws')
    shutil.copytree(ROOT, root / 'src' / 'orient_traj', ignore=IGNORED)
    done = subprocess.run([str(COLCON), 'build', '--event-handlers', 'console_direct-'],
                          cwd=root, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    return root


def test_installed_layout(workspace):
    """The build installs what `ros2 run`, ament and the params files are looked up by."""
    prefix = workspace / 'install' / 'orient_traj'
    for relative in ('lib/orient_traj/orient_traj_node', 'lib/orient_traj/orient-traj'):
        assert os.access(prefix / relative, os.X_OK), relative
    share = prefix / 'share'
    assert (share / 'ament_index/resource_index/packages/orient_traj').is_file()
    assert (share / 'orient_traj/package.xml').read_text() == (ROOT / 'package.xml').read_text()
    assert (share / 'orient_traj/config/default.yaml').is_file()
    assert list(prefix.glob('lib/python3*/site-packages/orient_traj/ros/fastdds.xml'))


def test_installed_node_runs(workspace):
    """Sourcing install/setup.bash, the installed node streams a run from the install."""
    node = workspace / 'install/orient_traj/lib/orient_traj/orient_traj_node'
    script = (f'source {workspace}/install/setup.bash && exec {node} --ros-args '
              '-p duration:=0.2 -p rate:=20.0 -p autostart:=true')
    # Without the tests' profile variable the node names the profile it finds beside its
    # own module: the installed one.
    env = {key: value for key, value in os.environ.items() if 'PROFILES_FILE' not in key}
    process = subprocess.Popen(['bash', '-c', script], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    deadline = time.monotonic() + 60
    try:
        for line in process.stdout:
            lines.append(line)
            if 'completed' in line or time.monotonic() > deadline:
                break
        process.send_signal(signal.SIGINT)
        status = process.wait(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    said = ''.join(lines)
    assert 'run 1 completed: 5 samples published' in said, said
    assert status == 0, said
    assert f'{workspace}/install/orient_traj/lib/' in said, said
