"""The GUI's tests: the page served by `orient-traj gui`, driven in Debian's Chromium."""
import os
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest

CHROMIUM = '/usr/bin/chromium'
# Software WebGL (SwiftShader): the machines here have no GPU.
CHROMIUM_ARGS = ['--use-angle=swiftshader', '--enable-unsafe-swiftshader',
                 '--ignore-gpu-blocklist', '--no-sandbox']
CLI = str(pathlib.Path(sys.executable).parent / 'orient-traj')
MISSING = ("the GUI tests need Debian's chromium: apt-get install chromium (./run test "
           'installs it as root)')


@pytest.fixture(scope='session')
def browser():
    """One headless Chromium for the session; skipped (failed in CI) without it."""
    if not os.path.exists(CHROMIUM):
        if os.environ.get('CI'):
            pytest.fail(MISSING)
        pytest.skip(MISSING)
    from playwright.sync_api import sync_playwright
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield chromium
        chromium.close()


class Gui:
    """An `orient-traj gui` process on a free port; `url` is what it printed."""

    def __init__(self, *args, env=None):
        self.process = subprocess.Popen(
            [CLI, 'gui', '--port', '0', *args], stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True, env=env or os.environ.copy())
        line = self.process.stdout.readline()
        found = re.search(r'open (http://\S+)', line)
        if found is None:
            self.process.kill()
            raise AssertionError(f'orient-traj gui printed {line!r}; stderr: '
                                 f'{self.process.stderr.read()}')
        self.url = found.group(1)
        self.port = int(re.search(r':(\d+)/', self.url).group(1))

    def stop(self, timeout=10.0):
        """SIGINT it; return its exit status and stderr."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            _, err = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            _, err = self.process.communicate()
            raise AssertionError(f'orient-traj gui did not end {timeout:g} s after SIGINT')
        return self.process.returncode, err


def wait_until(condition, what, timeout=30.0, poll=0.1):
    """Poll `condition` until it returns something true; return it; fail after `timeout`."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        assert time.monotonic() < deadline, f'timed out after {timeout:g} s waiting for {what}'
        time.sleep(poll)


@pytest.fixture
def scratch(tmp_path):
    """Give a directory, removed after the test (bags, params files)."""
    yield tmp_path
    shutil.rmtree(tmp_path, ignore_errors=True)
