"""The node against hostile texts, requests, arguments and disks: one short line; it runs on."""
import errno
import io
import math
import os
import resource
import signal
import subprocess
import threading
import time
import warnings

from geometry_msgs.msg import PoseStamped
from nav_msgs.srv import GetPlan
from orient_traj import errors
from orient_traj.bag import writer as writer_module
from orient_traj.bag.reader import BagReader
from orient_traj.bag.writer import BagWriter
from orient_traj.ros import arguments, follow as follow_module, messages, parameters
from orient_traj.ros.compat import RCLError
from orient_traj.ros.node import DROPPED_PERIOD_S, OrientTrajNode
from orient_traj.ros.spinning import Spinner
import pytest
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_srvs.srv import Trigger
from support import NODE, parameter_request, wait

NAMESPACE = '/hostile'
DEEP = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
# What a refusal may take: the rule, the name and the first 60 characters of the value.
SHORT = 300
GiB = 1024 ** 3
# The address space the longest run (2,000,000 samples at 10 kHz) is held to. It peaks at
# ~0.85 GB resident and ~1.75 GB of address space (threads' stacks, Fast DDS, numpy); building
# every message and the whole Path up front took 3.1 GB resident.
MAX_RUN_ADDRESS_SPACE = int(2.5 * GiB)
# What a refused launch may use: reading /dev/zero to its end took 3.4 GB.
LAUNCH_ADDRESS_SPACE = 1 * GiB


def one_short_line(text):
    """Assert `text` is one line short enough for a log, whatever was sent; return it."""
    text = text.strip()
    assert '\n' not in text and len(text) < SHORT, text[:2 * SHORT]
    return text


@pytest.fixture(scope='module')
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


class Running:
    """The node in-process at 100 Hz, and a client that hears /rosout."""

    def __init__(self, **overrides):
        values = {'duration': 0.05, 'rate': 100.0, **overrides}
        self.node = OrientTrajNode(namespace=NAMESPACE, parameter_overrides=[
            Parameter(name, value=value) for name, value in values.items()])
        self.client = rclpy.create_node('hostile_client')
        self.logs = []
        self.lock = threading.Lock()
        self.client.create_subscription(Log, '/rosout', self._log, DEEP)
        executors = [MultiThreadedExecutor(num_threads=3), SingleThreadedExecutor()]
        executors[0].add_node(self.node)
        executors[1].add_node(self.client)
        self.spinners = [Spinner(e) for e in executors]

    def _log(self, msg):
        with self.lock:
            self.logs.append(msg)

    def logged(self, part):
        """Wait for the /rosout lines holding `part`; return them."""
        found = []

        def seen():
            with self.lock:
                found[:] = [m.msg for m in self.logs if part in m.msg]
            return found

        wait(seen, f'{part!r} in /rosout')
        return found

    def call(self, srv_type, name, request, prefix=NAMESPACE):
        client = self.client.create_client(srv_type, f'{prefix}/orient_traj/{name}')
        try:
            wait(client.service_is_ready, name)
            future = client.call_async(request)
            wait(future.done, f'the answer of {name}', timeout=120.0)
            return future.result()
        finally:
            self.client.destroy_client(client)

    def start(self):
        return self.call(Trigger, 'start', Trigger.Request())

    def close(self):
        for spinner in self.spinners:
            spinner.stop()
        self.node.destroy_node()
        self.client.destroy_node()


@pytest.fixture(scope='module')
def running(ros):
    harness = Running()
    yield harness
    harness.close()


# ---------------------------------------------------------------- texts of parameters

LONG_TEXTS = [
    ('frame_id', 'f' * 4_000_000, 'must be at most 255 characters'),
    ('frame_id', 'f' * 256, 'must be at most 255 characters'),
    ('frame_id', 'base\0link', 'must not contain NUL characters'),
    ('mode', 'm' * 1_000_000, 'must be at most 32 characters'),
    ('method', 's' * 1_000_000, 'must be at most 32 characters'),
    ('profile', 'p' * 1_000_000, 'must be at most 32 characters'),
    ('euler_seq', 'Z' * 1_000_000, 'must be at most 32 characters'),
    ('record_dir', '/tmp/' + 'd' * 5000, 'must be a path of at most 4095 bytes'),
    ('start', 'quaternion(0, 0, 0, 1)' + ' ' * 2000, 'at most 2000 characters: got 2022'),
    ('waypoints', ['quaternion(0, 0, 0, 1)'] * 10_001, 'at most 10000 waypoints: got 10001'),
    ('waypoints', ['rpy(0, 0, 0)', 'rpy(0, 0, ' + '1' * 3000 + ')'],
     'waypoints[1]: orientation text must be at most 2000 characters: got 3011'),
]


@pytest.mark.parametrize('name, value, rule', LONG_TEXTS,
                         ids=[f'{n}-{len(v)}' for n, v, _ in LONG_TEXTS])
def test_long_texts_are_refused_at_run_time_and_the_node_runs_on(running, name, value, rule):
    """A text parameter past its bound is refused in one short line; the run still starts."""
    before = running.node.values()
    result, = running.node.set_parameters([Parameter(name, value=value)])
    assert not result.successful
    reason = one_short_line(result.reason)
    assert reason.startswith(name) and rule in reason, reason
    if name not in ('start', 'waypoints') and len(value) > errors.SHOWN:
        assert f'… ({len(value)} characters)' in reason, reason
    assert running.node.values() == before
    answer = running.start()
    assert answer.success, answer.message


def test_a_long_frame_id_through_the_parameter_service_is_refused(running):
    """ros2 param set's way in (the node's set_parameters service) refuses it the same."""
    request = SetParameters.Request(
        parameters=[Parameter('frame_id', value='f' * 100_000).to_parameter_msg()])
    result, = running.call(SetParameters, 'set_parameters', request).results
    assert not result.successful
    assert one_short_line(result.reason).startswith(
        "frame_id: must be at most 255 characters: 'ffff")
    assert running.node.get_parameter('frame_id').value == 'world'


def test_a_frame_id_of_255_characters_streams(running):
    """The bound is inclusive: a 255-character frame id is taken and runs."""
    frame = 'f' * 255
    assert all(r.successful for r in running.node.set_parameters(
        [Parameter('frame_id', value=frame)]))
    try:
        answer = running.start()
        assert answer.success, answer.message
    finally:
        running.node.set_parameters([Parameter('frame_id', value='world')])


@pytest.mark.parametrize('name, value, said', [
    ('frame_id', 'f' * 100_000, 'frame_id: must be at most 255 characters'),
    ('mode', 'm' * 100_000, 'mode: must be at most 32 characters'),
])
def test_a_launch_with_a_long_text_is_one_line_and_exit_2(name, value, said):
    """At launch the same bound: one line, exit 2, the value cut to its first characters."""
    done = subprocess.run([NODE, '--ros-args', '-p', f'{name}:={value}'], capture_output=True,
                          text=True, timeout=60, env=os.environ.copy())
    assert done.returncode == 2, done.stderr[-2000:]
    assert 'Traceback' not in done.stderr + done.stdout
    lines = [line for line in done.stderr.splitlines() if said in line]
    assert len(lines) == 1, done.stderr[-2000:]
    assert len(lines[0]) < SHORT + 60 and '(100000 characters)' in lines[0], lines[0]


# ---------------------------------------------------------------- ~/plan and ~/start

def test_plan_requests_with_long_frame_ids_or_a_bad_tolerance_are_refused(running):
    """What a GetPlan request holds is bounded too: an empty Path and one logged line."""
    cases = []
    request = parameter_request()
    request.goal.header.frame_id = 'g' * 100_000
    cases.append((request, 'goal.header.frame_id: must be at most 255 characters'))
    request = parameter_request()
    request.start.header.frame_id = 's' * 256
    cases.append((request, 'start.header.frame_id: must be at most 255 characters'))
    for tolerance in (math.nan, -1.0, math.inf):
        request = parameter_request()
        request.tolerance = tolerance
        cases.append((request, f'tolerance: must be a finite number >= 0 (a plan ends at its '
                               f'goal exactly): {tolerance!r}'))
    for request, said in cases:
        answer = running.call(GetPlan, 'plan', request)
        assert answer.plan.poses == []
        line, = running.logged(said)
        assert one_short_line(line).startswith('~/plan refused: '), line
    good = running.call(GetPlan, 'plan', parameter_request())
    assert len(good.plan.poses) == 6


def test_plan_answers_at_most_its_bound_of_poses(running):
    """A ~/plan answer is a Python message (~1.2 kB a pose): past 200,000 poses it is refused."""
    assert running.node.set_parameters_atomically(
        [Parameter('rate', value=10000.0), Parameter('duration', value=30.0)]).successful
    try:
        answer = running.call(GetPlan, 'plan', parameter_request())
        assert answer.plan.poses == []
        line, = running.logged('~/plan: answers at most 200000 poses')
        assert one_short_line(line).endswith('30 s × 10000 Hz = 300001 samples'), line
    finally:
        running.node.set_parameters_atomically(
            [Parameter('rate', value=100.0), Parameter('duration', value=0.05)])


def test_start_answers_when_the_run_cannot_be_built(running, monkeypatch):
    """Running out of memory building a run is ~/start's answer, not a silence."""
    def no_memory(*args, **kwargs):
        raise MemoryError()

    monkeypatch.setattr(messages, 'stream', no_memory)
    answer = running.start()
    assert not answer.success
    assert one_short_line(answer.message) == (
        'not enough memory to build the run (see README Limits)')
    monkeypatch.undo()
    answer = running.start()
    assert answer.success, answer.message


def _limit_address_space(size):
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (size, size))
    return limit


def test_the_longest_run_streams_within_a_bounded_address_space(running):
    """2,000,000 samples at 10 kHz start, stream and stop under MAX_RUN_ADDRESS_SPACE."""
    process = subprocess.Popen(
        [NODE, '--ros-args', '-p', 'rate:=10000.0', '-p', 'duration:=199.9999'],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=os.environ.copy(),
        preexec_fn=_limit_address_space(MAX_RUN_ADDRESS_SPACE))
    log = []
    reader = threading.Thread(target=lambda: log.extend(process.stderr), daemon=True)
    reader.start()
    try:
        wait(lambda: any('ready' in line for line in log) or process.poll() is not None,
             'the node to be ready', timeout=240.0)
        assert process.poll() is None, ''.join(log)
        answer = running.call(Trigger, 'start', Trigger.Request(), prefix='')
        assert answer.success, answer.message
        assert 'run 1 started: 2000000 samples at 10000 Hz over 200 s' in answer.message
        time.sleep(1.0)
        answer = running.call(Trigger, 'stop', Trigger.Request(), prefix='')
        assert answer.success and answer.message.startswith('run 1 stopped after '), answer
    finally:
        process.send_signal(signal.SIGINT)
        try:
            status = process.wait(timeout=30)
        finally:
            if process.poll() is None:
                process.kill()
        reader.join(10)
    text = ''.join(log)
    assert status == 0, text
    assert 'Traceback' not in text and 'MemoryError' not in text, text


# ---------------------------------------------------------------- launch arguments

def launch(*ros_args, timeout=20):
    """Start the node under LAUNCH_ADDRESS_SPACE; return (status, stderr) once it exits."""
    done = subprocess.run([NODE, '--ros-args', *ros_args], capture_output=True, text=True,
                          timeout=timeout, env=os.environ.copy(),
                          preexec_fn=_limit_address_space(LAUNCH_ADDRESS_SPACE))
    assert 'Traceback' not in done.stderr + done.stdout, done.stderr[-3000:]
    return done.returncode, done.stderr


def deep(depth):
    return '[' * depth + '1' + ']' * depth


def test_unknown_ros_arguments_are_one_line_and_exit_2():
    """An argument rcl does not know (its UnknownROSArgsError) is one line naming it."""
    status, err = launch('--bogus')
    assert status == 2
    assert one_short_line(err) == (
        "orient_traj_node: --ros-args: rcl does not know these arguments: ['--bogus']")


def test_deep_yaml_is_one_line_and_exit_2(tmp_path):
    """Nesting past 32 levels is refused on the event stream, before YAML builds it."""
    status, err = launch('-p', f'waypoints:={deep(3000)}')
    assert status == 2
    assert 'waypoints: YAML nesting must be at most 32 levels' in one_short_line(err)
    params_file = tmp_path / 'deep.yaml'
    params_file.write_text('orient_traj:\n  ros__parameters:\n    waypoints: ' + deep(3000))
    status, err = launch('--params-file', str(params_file))
    assert status == 2
    assert f'params file {params_file}, line 3: YAML nesting must be at most 32' in (
        one_short_line(err))
    params_file.write_text('orient_traj:\n  ros__parameters:\n    ' + '{a: ' * 3000 + '1'
                           + '}' * 3000 + '\n')
    status, err = launch('--params-file', str(params_file))
    assert status == 2 and 'YAML nesting must be at most 32' in one_short_line(err)


def test_many_yaml_values_are_one_line_and_exit_2(tmp_path):
    """A params file of more values than any run needs is refused before YAML builds it."""
    params_file = tmp_path / 'many.yaml'
    params_file.write_text('orient_traj:\n  ros__parameters:\n    waypoints: ['
                           + ', '.join(['a'] * 200_000) + ']\n')
    status, err = launch('--params-file', str(params_file))
    assert status == 2 and 'YAML must hold at most 100000 values' in one_short_line(err)


def test_params_files_that_are_not_small_regular_files_are_refused(tmp_path):
    """/dev/zero, a FIFO without a writer and a file past 4 MiB: one line, exit 2, at once."""
    fifo = tmp_path / 'params.fifo'
    os.mkfifo(fifo)
    big = tmp_path / 'big.yaml'
    big.write_text('# ' + 'x' * arguments.MAX_PARAMS_FILE + '\n')
    regular = 'must be a regular file (not a device, FIFO, socket or directory)'
    for path, said in (('/dev/zero', f'{regular}: a character device'),
                       (str(fifo), f'{regular}: a FIFO'),
                       (str(tmp_path), f'{regular}: a directory'),
                       (str(big), f'must be at most {arguments.MAX_PARAMS_FILE} bytes')):
        began = time.monotonic()
        status, err = launch('--params-file', path)
        assert status == 2 and time.monotonic() - began < 10
        line = one_short_line(err)
        assert line.startswith(f'orient_traj_node: params file {path}: ') and said in line, line


NINES = '9' * 5000


@pytest.mark.parametrize('where, ros_args', [
    ('waypoints', ('-p', f'waypoints:=[{NINES}, 1]')),
    ('rate', ('-p', f'rate:={NINES}')),
    ('line 3: waypoints', ('--params-file', f'waypoints: [{NINES}, 1]')),
])
def test_an_over_long_number_is_one_line_and_exit_2(tmp_path, where, ros_args):
    """A number past 100 characters (int() refuses 4300 digits) is refused naming it."""
    flag, value = ros_args
    if flag == '--params-file':
        params_file = tmp_path / 'big.yaml'
        params_file.write_text(f'orient_traj:\n  ros__parameters:\n    {value}\n')
        value = str(params_file)
    status, err = launch(flag, value)
    assert status == 2
    line = one_short_line(err)
    assert f'{where}: a number must be at most {arguments.MAX_NUMBER} characters' in line, line
    assert line.endswith("'… (5000 characters)"), line


def test_numbers_up_to_the_bound_are_read_as_rcl_reads_them():
    """The bound leaves every number rcl reads alone, however many digits it is written with."""
    exact = '0.1000000000000000055511151231257827021181583404541015625'
    arguments.check_override(f'waypoints:=[{exact}, 2.5]')
    arguments.check_override('rate:=' + '1' * arguments.MAX_NUMBER)
    # Past int64, rcl reads a number as a string: mixed with an integer it is refused.
    with pytest.raises(errors.OrientationError, match='every item must be of one type'):
        arguments.check_override('waypoints:=[' + '9' * 30 + ', 1]')
    with pytest.raises(errors.OrientationError, match='a number must be at most 100'):
        arguments.check_override('rate:=' + '1' * (arguments.MAX_NUMBER + 1))


# A key that would colour the terminal and forge a second line, as YAML's escapes write it.
FORGING = r'"g\e[31mX\nFAKE"'
ESCAPED = r'g\x1b[31mX\nFAKE'


def _no_control_characters(err):
    assert '\x1b' not in err and '\r' not in err, repr(err[-2000:])


def test_control_characters_in_names_are_escaped_in_refusals(tmp_path):
    """Names from a params file or -p reach the terminal escaped: one line, no ESC."""
    params_file = tmp_path / 'esc.yaml'
    params_file.write_text(
        f'orient_traj:\n  ros__parameters:\n    {FORGING}: {{a: 1, b: [1, "x"]}}\n')
    status, err = launch('--params-file', str(params_file))
    assert status == 2
    _no_control_characters(err)
    assert f'line 3: {ESCAPED}.b: every item must be of one type' in one_short_line(err)
    status, err = launch('-p', 'x\x1b[31mRED\nFORGED:=[1, "a"]')
    assert status == 2
    _no_control_characters(err)
    assert one_short_line(err) == ('orient_traj_node: -p: a parameter name must not hold control '
                                   r"characters: 'x\x1b[31mRED\nFORGED'")
    # rcl reads the key; the node refuses it as a name it does not have.
    params_file.write_text(f'orient_traj:\n  ros__parameters:\n    {FORGING}: 1\n')
    status, err = launch('--params-file', str(params_file))
    assert status == 2
    _no_control_characters(err)
    [line] = err.strip().splitlines()
    assert f'invalid parameters: {ESCAPED}: is not a parameter of orient_traj' in line, line
    # A control character in the path the file is named by.
    odd = tmp_path / 'a\x1b[2J\nb.yaml'
    odd.write_text('orient_traj:\n  ros__parameters:\n    waypoints: [1, "a"]\n')
    status, err = launch('--params-file', str(odd))
    assert status == 2
    _no_control_characters(err)
    assert r'a\x1b[2J\nb.yaml, line 3: waypoints: every item' in one_short_line(err)


def _every_node_section(keys):
    """Return a params file whose section for every node holds `keys`, and ours a bad mode."""
    return ('/**:\n  ros__parameters:\n' + ''.join(f'    {key}: 1\n' for key in keys)
            + 'orient_traj:\n  ros__parameters:\n    mode: bogus\n')


def test_control_characters_in_names_for_every_node_are_escaped_in_the_log(tmp_path):
    """A name the node ignores from a section for every node is logged escaped, on one line."""
    params_file = tmp_path / 'wesc.yaml'
    params_file.write_text(_every_node_section([FORGING]))
    status, err = launch('--params-file', str(params_file))
    # The refused mode ends the launch, after the ignored name is logged.
    assert status == 2 and 'invalid parameters: mode: must be one of' in err, err
    _no_control_characters(err)
    ignored = [line for line in err.splitlines() if 'ignored (from a section' in line]
    assert len(ignored) == 1 and f': {ESCAPED}: is not a parameter of' in ignored[0], err


def test_many_names_for_every_node_are_logged_in_a_few_lines(tmp_path):
    """45,000 names for other nodes: the first 10 logged, the rest counted in one line."""
    count = 45_000
    params_file = tmp_path / 'wild.yaml'
    params_file.write_text(_every_node_section(f'k{k}' for k in range(count)))
    status, err = launch('--params-file', str(params_file), timeout=120)
    assert status == 2 and 'invalid parameters: mode: must be one of' in err, err[-2000:]
    ignored = [line for line in err.splitlines() if 'ignored (from a section' in line]
    assert len(ignored) == parameters.MAX_IGNORED_LOGGED + 1, err[-2000:]
    assert ': k0: is not a parameter of orient_traj' in ignored[0]
    assert ignored[-1].endswith(
        f': {count - parameters.MAX_IGNORED_LOGGED} more names that are not parameters of '
        'orient_traj'), ignored[-1]


# ---------------------------------------------------------------- a disk that fills up

class _FillingDisk(io.FileIO):
    """A file on a disk with room for `room` bytes: then ENOSPC, as a full disk does."""

    room = 0

    def write(self, data):
        left = self.room - self.tell()
        if left <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self.name)
        return super().write(bytes(data)[:left])


def _filling_open(room):
    def fake_open(file, mode='r', *args, **kwargs):
        if mode != 'wb':
            return open(file, mode, *args, **kwargs)
        raw = _FillingDisk(file, 'wb')
        raw.room = room
        return raw if kwargs.get('buffering') == 0 else io.BufferedWriter(raw)
    return fake_open


@pytest.mark.parametrize('room', [20_000, 60_000, 150_000])
def test_after_a_write_error_the_count_is_what_the_file_holds(tmp_path, monkeypatch, room):
    """message_count is what reached the file (read back); lost_count the rest handed over."""
    monkeypatch.setattr(writer_module, 'open', _filling_open(room), raising=False)
    errors = []
    writer = BagWriter(str(tmp_path / 'full'), on_error=errors.append, flush_interval=0.01)
    writer.add_topic('/p', 'geometry_msgs/msg/PoseStamped', DEEP)
    data = serialize_message(PoseStamped())
    handed = 3000
    for i in range(handed):
        writer.write('/p', data, 10 ** 18 + i * 1_000_000)
        if i % 100 == 99:
            time.sleep(0.02)  # several flushes, as a stream at 1 kHz gives
    writer.close()
    assert len(errors) == 1 and 'No space left on device' in errors[0], errors
    read = BagReader(str(tmp_path / 'full'))
    assert writer.message_count == read.message_count
    assert writer.message_count + writer.lost_count == handed
    assert writer.lost_count > 0


def test_the_node_reports_what_a_full_disk_kept(running, tmp_path, monkeypatch):
    """The node's 'recorded N messages' is what the bag holds, and it says how many were lost."""
    monkeypatch.setattr(writer_module, 'open', _filling_open(60_000), raising=False)
    assert running.node.set_parameters_atomically(
        [Parameter('record_dir', value=str(tmp_path)), Parameter('rate', value=1000.0),
         Parameter('duration', value=1.0)]).successful
    try:
        answer = running.start()
        assert answer.success, answer.message
        line, = running.logged('recorded')
    finally:
        running.node.set_parameters_atomically(
            [Parameter('record_dir', value=''), Parameter('rate', value=100.0),
             Parameter('duration', value=0.05)])
    bag, = [entry.path for entry in os.scandir(tmp_path)]
    held = BagReader(bag).message_count
    one_short_line(line.replace(bag, 'BAG'))
    assert f'recorded {held} messages in {bag} (recording stopped at the error above; ' in line
    lost = int(line.rsplit('; ', 1)[1].split()[0])
    # 1001 samples on three topics, the path and the markers.
    assert held + lost == 3 * 1001 + 2 and lost > 0, line


# ---------------------------------------------------------------- ~/goal floods and frames

def _goal(x, y, z, w, frame='world'):
    msg = PoseStamped()
    msg.header.frame_id = frame
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = x, y, z, w
    return msg


class _Kept:
    """A stand-in for the /diagnostics publisher: keeps what is published."""

    def __init__(self):
        self.published = []

    def publish(self, msg):
        self.published.append(msg)


def _diagnostic_values(node, monkeypatch):
    kept = _Kept()
    monkeypatch.setattr(node, '_diagnostics', kept)
    node.publish_diagnostics()
    monkeypatch.undo()
    (status,) = kept.published[-1].status
    return {pair.key: pair.value for pair in status.values}


def test_a_flood_of_bad_goals_is_a_few_lines_that_count_the_rest(running, monkeypatch):
    """Bad goals for 2.5 s: a line a second at most, each counting those held back since."""
    node = running.node
    before = int(_diagnostic_values(node, monkeypatch)['goals_dropped'])
    wait(lambda: time.monotonic() - node._dropped_said > DROPPED_PERIOD_S,
         'a line of an earlier drop to be a period old')
    flood = _goal(0.5, 0.0, 0.0, 0.5)
    sent = 0
    began = time.monotonic()
    while time.monotonic() - began < 2.5:
        node.goal_callback(flood)
        sent += 1
    # The period past, the next bad goal is said, with the count of the flood's rest.
    wait(lambda: time.monotonic() - node._dropped_said > DROPPED_PERIOD_S, 'the period to pass')
    node.goal_callback(_goal(0.25, 0.0, 0.0, 0.25))
    sent += 1
    (last,) = running.logged('x=0.25, y=0.0')
    with running.lock:
        lines = [m.msg for m in running.logs if 'goal dropped' in m.msg and 'x=0.5,' in m.msg]
    assert sent > 100
    # One at the flood's start, then one a second at most.
    assert 1 <= len(lines) <= 4, len(lines)
    assert lines[0] == ('goal dropped: ~/goal: pose.orientation must be a unit quaternion '
                        '(|norm - 1| <= 0.01): x=0.5, y=0.0, z=0.0, w=0.5 (norm 0.707107)')
    said = 1
    for line in lines[1:] + [last]:
        one_short_line(line)
        assert line.startswith('goal dropped: ~/goal: pose.orientation must be a unit'), line
        assert line.endswith(' more dropped since the last line)'), line
        said += 1 + int(line.rsplit('(', 1)[1].split()[0])
    assert said == sent
    assert int(_diagnostic_values(node, monkeypatch)['goals_dropped']) - before == sent


def test_a_goal_is_checked_against_the_frame_of_the_run_streaming(running):
    """frame_id set mid-run: the run's frame is the goal's, until a new run takes the new one."""
    node = running.node
    assert node.set_parameters_atomically(
        [Parameter('mode', value='loop'), Parameter('duration', value=2.0)]).successful
    try:
        answer = running.start()
        assert answer.success, answer.message
        number = node._run.number
        assert node.set_parameters([Parameter('frame_id', value='base')])[0].successful
        dropped = node.goals_dropped
        node.goal_callback(_goal(0.0, 0.0, 0.0, 1.0, frame='base'))
        assert node.goals_dropped == dropped + 1
        node.goal_callback(_goal(0.0, 0.0, 0.7071068, 0.7071068, frame='world'))
        (line,) = running.logged(f'run {number} follows quaternion(0, 0, 0.70710678')
        assert node._run.number == number and node._run.values['frame_id'] == 'world'
    finally:
        node.stop_run()
        node.set_parameters_atomically(
            [Parameter('mode', value='once'), Parameter('duration', value=0.05),
             Parameter('frame_id', value='world')])


def test_an_idle_goal_past_24_hours_is_refused_as_one_mid_run_is(running):
    """From rest, a goal the limits reach only after 24 h starts no run: the mid-run bound."""
    node = running.node
    here = node.current()
    if here is None:
        assert running.start().success
        wait(lambda: node._run is None or node._run.end is not None, 'the run to end')
        here = node.current()
    x, y, z, w = map(float, here)
    # Half a turn from where the last run ended: pi / 3e-5 = 104,720 s at max_velocity.
    far = (w, -z, y, -x)
    text = f'quaternion({x!r}, {y!r}, {z!r}, {w!r})'
    before = node._runs
    assert node.set_parameters_atomically(
        [Parameter('start', value=text), Parameter('goal', value=text),
         Parameter('rate', value=10.0), Parameter('duration', value=0.0),
         Parameter('max_velocity', value=3e-5)]).successful
    try:
        node.goal_callback(_goal(*far))
        (line,) = running.logged('goal from ~/goal refused: ')
        assert one_short_line(line).startswith(
            'goal from ~/goal refused: goal: must be reachable within 86400 s (24 h) within '
            'the limits: '), line
        assert node._runs == before
    finally:
        node.set_parameters_atomically(
            [Parameter('start', value=parameters.default('start').value),
             Parameter('goal', value=parameters.default('goal').value),
             Parameter('max_velocity', value=0.0), Parameter('rate', value=100.0),
             Parameter('duration', value=0.05)])


def test_control_characters_in_record_dir_are_escaped_in_the_log_and_answer(running, tmp_path):
    """A record_dir that would colour the terminal and forge a line is said escaped."""
    node = running.node
    odd = tmp_path / 'r\x1b[31mX\nFAKE'
    blocked = tmp_path / 'f\x1b[2J'
    blocked.write_text('a file, not a directory')
    try:
        for record_dir, said, answered in ((odd, 'recorded 20 messages in ', 'recording to '),
                                           (blocked / 'bags', 'recording ', None)):
            assert node.set_parameters(
                [Parameter('record_dir', value=str(record_dir))])[0].successful
            answer = running.start()
            assert answer.success, answer.message
            if answered:
                assert answered + errors.printable(record_dir) in one_short_line(answer.message)
            wait(lambda: node._run is None or node._run.end is not None, 'the run to end')
            (line,) = running.logged(said + errors.printable(record_dir))
            for text in (answer.message, line):
                assert '\x1b' not in text and '\n' not in text, repr(text)
    finally:
        node.set_parameters([Parameter('record_dir', value='')])


def test_a_goal_near_the_float_range_is_refused_without_a_numpy_warning():
    """1e308 components overflow the norm: refused as off unit, numpy says nothing raw."""
    for values in ((1e308, 0.0, 0.0, 1.0), (1e308, 1e308, 1e308, 1e308)):
        with warnings.catch_warnings():
            warnings.simplefilter('error')
            with pytest.raises(errors.OrientationError, match=r'\(norm inf\)$'):
                follow_module.goal_of(_goal(*values), 'world')
    given = {name: parameters.default(name).value for name in parameters.NAMES}
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(errors.OrientationError, match=r'\|RᵀR − I\| = inf'):
            parameters.plan(dict(given, goal='matrix(1e308, 0, 0, 0, 1, 0, 0, 0, 1)'))


def test_the_parameter_check_keeps_its_own_warnings_and_no_other_threads():
    """A plan's notes are its own; another thread's warnings still reach their filters."""
    given = {name: parameters.default(name).value for name in parameters.NAMES}
    given.update(start='matrix(1.01, 0, 0, 0, 1, 0, 0, 0, 1)', orthonormalize=True,
                 rate=2000.0)
    stop = threading.Event()

    def foreign():
        while not stop.is_set():
            warnings.warn('a warning of another thread', UserWarning)
            time.sleep(0.0005)

    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter('always')
        thread = threading.Thread(target=foreign)
        thread.start()
        try:
            notes = [parameters.plan(given)[1] for _ in range(5)]
        finally:
            stop.set()
            thread.join()
    assert all(len(said) == 1 and said[0].startswith('start: matrix projected onto SO(3)')
               for said in notes), notes
    messages_seen = {str(w.message) for w in seen}
    assert 'a warning of another thread' in messages_seen
    assert not any('projected' in text for text in messages_seen), messages_seen


def test_a_shutdown_while_start_builds_the_run_is_one_info_line_and_no_bag(
        running, tmp_path, monkeypatch):
    """SIGINT under ~/start (the path's publisher gone): said as a shutdown, no empty bag."""
    node = running.node

    def gone(data):
        raise RCLError("Failed to publish: publisher's context is invalid")

    assert node.set_parameters([Parameter('record_dir', value=str(tmp_path))])[0].successful
    try:
        monkeypatch.setattr(node._publishers_by_topic['path'], 'publish', gone)
        monkeypatch.setattr(node, '_shutting_down', lambda: True, raising=False)
        answer = node.start_callback(Trigger.Request(), Trigger.Response())
        monkeypatch.undo()
        assert not answer.success and answer.message == 'the node is shutting down'
        (line,) = running.logged('~/start: shut down before the run started')
        with running.lock:
            said = [m for m in running.logs if m.msg == line]
            assert not [m.msg for m in running.logs if 'RCLError' in m.msg]
        assert said[0].level == Log.INFO
        assert list(tmp_path.iterdir()) == []
    finally:
        node.set_parameters([Parameter('record_dir', value='')])
    answer = running.start()
    assert answer.success, answer.message


def test_plans_of_long_runs_hold_up_neither_stop_nor_diagnostics(running, monkeypatch):
    """~/start and a parameter check planning at once: ~/stop answers, /diagnostics goes on."""
    from diagnostic_msgs.msg import DiagnosticArray
    node = running.node
    gate, entered = threading.Event(), []
    plan = parameters.plan

    def slow(*args, **kwargs):
        # A plan of a million samples, as long as the test holds it.
        entered.append(threading.current_thread().name)
        gate.wait(30.0)
        return plan(*args, **kwargs)

    reports = []
    subscription = running.client.create_subscription(
        DiagnosticArray, '/diagnostics', lambda msg: reports.append(time.monotonic()), 10)
    starts = running.client.create_client(Trigger, f'{NAMESPACE}/orient_traj/start')
    sets = running.client.create_client(SetParameters,
                                        f'{NAMESPACE}/orient_traj/set_parameters')
    try:
        wait(lambda: starts.service_is_ready() and sets.service_is_ready(), 'the services')
        wait(lambda: len(reports) >= 1, 'a first report')
        monkeypatch.setattr(parameters, 'plan', slow)
        started = starts.call_async(Trigger.Request())
        wait(lambda: len(entered) == 1, 'the run to be planned')
        checked = sets.call_async(SetParameters.Request(
            parameters=[Parameter('max_jerk', value=1e-9).to_parameter_msg()]))
        wait(lambda: len(entered) == 2, 'the check to be planned')
        held = time.monotonic()
        answer = running.call(Trigger, 'stop', Trigger.Request())
        assert answer.success and time.monotonic() - held < 2.0
        # Both plans held for 2.5 s more: reports still come once a second.
        count = len(reports)
        wait(lambda: time.monotonic() - held > 2.5, 'the plans to be held')
        assert len(reports) - count >= 2, reports
        gate.set()
        wait(started.done, 'the answer of ~/start')
        assert not started.result().success
        assert started.result().message == (
            '~/stop was called while the run was planned: it is not started')
        wait(checked.done, 'the answer of set_parameters')
        assert checked.result().results[0].successful
    finally:
        gate.set()
        monkeypatch.undo()
        running.client.destroy_subscription(subscription)
        running.client.destroy_client(starts)
        running.client.destroy_client(sets)
        node.set_parameters([Parameter('max_jerk', value=0.0)])


def test_limits_lowered_mid_cycle_a_goal_is_followed_from_a_rest_state(running):
    """A pingpong cycle over the new limits but at its ends: the goal follows from one."""
    node = running.node
    assert node.set_parameters_atomically(
        [Parameter('mode', value='pingpong'), Parameter('profile', value='quintic'),
         Parameter('duration', value=1.0)]).successful
    try:
        answer = running.start()
        assert answer.success, answer.message
        number, count = node._run.number, node._run.count
        # Only a state at rest (ω = α = 0) keeps both: the cycle peaks near 5 rad/s.
        assert node.set_parameters_atomically(
            [Parameter('duration', value=0.0), Parameter('max_velocity', value=0.2),
             Parameter('max_acceleration', value=0.5)]).successful
        node.goal_callback(_goal(0.0, 0.0, 0.7071068, 0.7071068))
        (line,) = running.logged(f'run {number} follows quaternion(')
        assert '(|w| 0 rad/s)' in line, line
        sample = int(line.split(' from sample ')[1].split()[0])
        assert sample % count in (0, count - 1), (line, count)
    finally:
        node.stop_run()
        node.set_parameters_atomically(
            [Parameter('mode', value='once'), Parameter('profile', value='linear'),
             Parameter('max_velocity', value=0.0), Parameter('max_acceleration', value=0.0),
             Parameter('duration', value=0.05)])


def test_a_check_of_a_long_run_without_limits_samples_a_few(monkeypatch):
    """2,000,000 samples with no limit set: checked on CHECK_SAMPLES, the count refused alike."""
    from orient_traj import trajectory
    sample = trajectory._Path.sample
    sizes = []

    def counted(path, t, *args):
        sizes.append(len(t))
        return sample(path, t, *args)

    monkeypatch.setattr(trajectory._Path, 'sample', counted)
    given = {name: parameters.default(name).value for name in parameters.NAMES}
    longest = [Parameter('rate', value=10000.0), Parameter('duration', value=199.9999)]
    assert parameters.verdict(given, longest, print).successful
    assert sizes and max(sizes) <= parameters.CHECK_SAMPLES, sizes
    past = parameters.verdict(given, [Parameter('rate', value=10000.0),
                                      Parameter('duration', value=200.0001)], print)
    assert not past.successful and past.reason.startswith(
        'duration: duration·rate + 1 must be at most 2000000 samples'), past.reason
    # With a limit, every sample is checked against it.
    sizes.clear()
    limited = longest + [Parameter('max_velocity', value=100.0)]
    assert parameters.verdict(given, limited, print).successful
    assert max(sizes) == 2_000_000
