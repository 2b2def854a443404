"""The Bags and Live views in a real browser: recorded runs read back, a running node driven."""
import math
import os
import signal
import subprocess
import sys

from conftest import Gui, wait_until
from geometry_msgs.msg import QuaternionStamped, TwistStamped
import numpy as np
from orient_traj.bag.reader import MAGIC
from orient_traj.bag.recorder import Recorder, retarget_record
from orient_traj.text import parse_orientation
import page as ui
import pytest
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

NODE = os.path.join(os.path.dirname(sys.executable), 'orient_traj_node')
T0 = 1_765_533_600_000_000_000
PERIOD_NS = 10_000_000
RETARGET_SAMPLES = (50, 120, 200)
NAMESPACE = '/gui_live'


def _record(record_dir):
    """Record 300 samples of a turn about z with three retargets; return the bag's name."""
    topics = [('/orient_traj/orientation', 'geometry_msgs/msg/QuaternionStamped',
               QoSProfile(depth=10)),
              ('/orient_traj/twist', 'geometry_msgs/msg/TwistStamped', QoSProfile(depth=10))]
    with Recorder(str(record_dir), 'run', topics, {'method': 'slerp'}, '0.1.0') as recorder:
        for i in range(300):
            ns = T0 + i * PERIOD_NS
            orientation, twist = QuaternionStamped(), TwistStamped()
            for msg in (orientation, twist):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10 ** 9)
            orientation.quaternion.z = math.sin(0.25 * i * 0.01)
            orientation.quaternion.w = math.cos(0.25 * i * 0.01)
            twist.twist.angular.z = 0.5
            recorder.write('/orient_traj/orientation', serialize_message(orientation), ns)
            recorder.write('/orient_traj/twist', serialize_message(twist), ns)
            if i in RETARGET_SAMPLES:
                number = RETARGET_SAMPLES.index(i) + 1
                recorder.add_metadata(*retarget_record(
                    number, source='goal', received_ns=ns - 1000, stamp_ns=ns, sample=i,
                    latency_ms=1.0, waited_ms=0.0, orientation=[0, 0, 0, 1],
                    velocity=[0, 0, 0.5], acceleration=[0, 0, 0], goal=[0, 0, 1, 0],
                    duration=1.0, samples=100))
    assert recorder.error is None
    return os.path.relpath(recorder.path, record_dir)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Make a directory with a recorded run (three retargets) and a hostile .mcap file."""
    directory = tmp_path_factory.mktemp('bags')
    good = _record(directory)
    (directory / 'hostile.mcap').write_bytes(MAGIC + b'\xff' * 64 + os.urandom(256))
    (directory.parent / 'outside.mcap').write_bytes(MAGIC)
    return directory, good


@pytest.fixture(scope='module')
def gui(bags):
    """Run one `orient-traj gui` over the bags, driving the node in NAMESPACE."""
    running = Gui('--bags', str(bags[0]), '--node', f'{NAMESPACE}/orient_traj')
    yield running
    status, err = running.stop()
    assert status == 0, err


@pytest.fixture
def page(browser, gui):
    """Open the page afresh."""
    opened = ui.open_page(browser, gui.url)
    yield opened
    opened.close()


def _open(page, name):
    ui.type_into(page, 'Bag', name)
    ui.button(page, 'Open').click()


def test_a_recorded_run_opens_with_its_retargets_and_a_hostile_one_gets_its_line(page, bags):
    """The run: its samples, rate and three retargets; hostile, `..`: one line; page lives."""
    directory, good = bags
    ui.view(page, 'Bags')
    ui.button(page, 'Refresh').click()
    _open(page, good)
    summary = page.get_by_text('retargets marked').first
    summary.wait_for(timeout=30_000)
    assert '300 samples over 2.990 s' in summary.inner_text()
    assert '100.00 Hz' in summary.inner_text()
    assert '3 retargets marked' in summary.inner_text()
    info = ui.code_blocks(page, 'text')[0]
    assert 'Retargets: 3' in info or 'retargets' in info.lower()

    _open(page, 'hostile.mcap')
    error = page.locator('.orient-traj-error').filter(visible=True).first
    error.wait_for(timeout=30_000)
    assert 'hostile.mcap' in error.inner_text() and '\n' not in error.inner_text()
    for name in ('../outside.mcap', str(directory.parent / 'outside.mcap')):
        _open(page, name)
        wait_until(lambda: f'bag: must be a path inside {directory}' in
                   error.inner_text() and name in error.inner_text(), f'{name} refused')
    _open(page, good)
    wait_until(lambda: not error.is_visible(), 'the good bag to open again')


class _Listener:
    """A subscriber to the node's orientation stream, in this process."""

    def __init__(self):
        import rclpy
        from rclpy.qos import ReliabilityPolicy
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('gui_test_listener', context=self.context)
        self.received = []
        self.node.create_subscription(
            QuaternionStamped, f'{NAMESPACE}/orient_traj/orientation', self.received.append,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition, what, timeout=30.0):
        def spun():
            self.executor.spin_once(timeout_sec=0.02)
            return condition()
        return wait_until(spun, what, timeout, poll=0.0)

    def settled(self, quiet=0.5):
        """Wait until no sample has come for `quiet` s; return the last."""
        def still():
            before = len(self.received)
            for _ in range(int(quiet / 0.02)):
                self.executor.spin_once(timeout_sec=0.02)
            return self.received and before == len(self.received)
        self.spin_until(still, 'the stream to end')
        q = self.received[-1].quaternion
        return np.array([q.x, q.y, q.z, q.w])

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def node():
    """Run the node in NAMESPACE (0.5 s runs at 100 Hz); give a listener of its stream."""
    process = subprocess.Popen(
        [NODE, '--ros-args', '-r', f'__ns:={NAMESPACE}', '-p', 'duration:=0.5', '-p',
         'rate:=100.0'], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    listener = _Listener()
    yield listener
    listener.close()
    process.send_signal(signal.SIGINT)
    log = process.communicate(timeout=20)[0]
    assert process.returncode == 0, log


def _answer(page, text):
    """Wait for the Live view's answer line to contain `text`; return it."""
    answer = page.locator('.orient-traj-answer, .orient-traj-error').filter(visible=True)
    return wait_until(lambda: answer.count() and text in answer.first.inner_text() and
                      answer.first.inner_text(), f'an answer with {text!r}')


def _same(q, p):
    return abs(abs(float(np.dot(q, p))) - 1.0) < 1e-9


def test_live_start_goal_gizmo_and_a_refused_parameter(page, node):
    """Start streams; a typed goal and a gizmo drag end the stream on them; a refusal shown."""
    ui.view(page, 'Live')
    wait_until(lambda: 'Connected to' in page.get_by_text('Connected to').first.inner_text()
               if page.get_by_text('Connected to').count() else False, 'the node found', 60)
    # The listener must have found the node's publisher first, or the short run is missed.
    topic = f'{NAMESPACE}/orient_traj/orientation'
    node.spin_until(lambda: node.node.count_publishers(topic) > 0, 'the stream discovered', 60)
    ui.button(page, 'Start').click()
    _answer(page, '~/start')
    node.spin_until(lambda: len(node.received) >= 51, 'a whole run')
    page.get_by_text('samples received').first.wait_for(timeout=20_000)

    goal = 'rpy_deg(10, 20, 30)'
    ui.type_into(page, 'Goal', goal)
    ui.button(page, 'Send goal').click()
    _answer(page, 'Send goal: sent')
    assert _same(node.settled(), parse_orientation(goal))

    before = node.settled()
    canvas = page.locator('canvas').first
    box = canvas.bounding_box()
    _drag_gizmo(page, box)
    answer = _answer(page, 'gizmo')
    assert 'gizmo: sent' in answer
    sent = parse_orientation(answer.split('sent ')[1].split(' in frame')[0])
    last = node.settled()
    assert _same(last, sent) and not _same(last, before)

    ui.field(page, 'max_velocity').fill('0.001')
    ui.button(page, 'Set parameters').click()
    refusal = _answer(page, 'set_parameters')
    assert 'max_velocity' in refusal and 'rad/s' in refusal


def _drag_gizmo(page, box):
    """Drag the gizmo's x rotation ring a part of the way round (the goal is sent on release)."""
    from io import BytesIO

    from matplotlib import image
    pixels = image.imread(BytesIO(page.locator('canvas').first.screenshot()), format='png')
    # The ring about x is drawn in the gizmo's own red (#ff2060), unlike the frame's axes.
    ring = (pixels[..., 0] > 0.9) & (pixels[..., 1] < 0.3) & (pixels[..., 2] > 0.25) & \
        (pixels[..., 2] < 0.55)
    ys, xs = np.nonzero(ring)
    assert len(xs) > 20, 'the gizmo is not on screen'
    cx, cy = xs.mean(), ys.mean()
    pick = int(np.argmax(np.hypot(xs - cx, ys - cy)))
    px, py = xs[pick], ys[pick]
    # Along the ring: perpendicular to the line from its centre.
    tx, ty = -(py - cy), px - cx
    norm = np.hypot(tx, ty)
    tx, ty = tx / norm, ty / norm
    scale_x, scale_y = box['width'] / pixels.shape[1], box['height'] / pixels.shape[0]
    x, y = box['x'] + px * scale_x, box['y'] + py * scale_y
    page.mouse.move(x, y)
    page.mouse.down()
    for step in range(1, 13):
        page.mouse.move(x + step * 5 * tx, y + step * 5 * ty)
        page.wait_for_timeout(40)
    page.mouse.up()
