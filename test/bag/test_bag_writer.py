"""Tests of orient_traj.bag.writer, schema and naming: bags every reader opens."""
import array
import dataclasses
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
import types

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, QuaternionStamped, TwistStamped
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from nav_msgs.msg import Path
import numpy as np
from orient_traj.bag import naming, schema
from orient_traj.bag.errors import BagError
from orient_traj.bag.info import reindex
from orient_traj.bag.metadata import dump_yaml
from orient_traj.bag.qos import qos_to_dict
from orient_traj.bag.reader import BagReader
from orient_traj.bag.recorder import Recorder
from orient_traj.bag.writer import BagWriter
import pytest
import rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from visualization_msgs.msg import Marker, MarkerArray
import yaml

STREAM_QOS = QoSProfile(depth=10)
LATCHED_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPICS = [
    ('/orient_traj/pose', 'geometry_msgs/msg/PoseStamped', STREAM_QOS),
    ('/orient_traj/orientation', 'geometry_msgs/msg/QuaternionStamped', STREAM_QOS),
    ('/orient_traj/twist', 'geometry_msgs/msg/TwistStamped', STREAM_QOS),
    ('/orient_traj/path', 'nav_msgs/msg/Path', LATCHED_QOS),
    ('/orient_traj/markers', 'visualization_msgs/msg/MarkerArray', LATCHED_QOS),
]
T0 = 1_765_533_600_123_456_789
PARAMETERS = {'start': 'rpy(0, 0, 0)', 'goal': 'euler_WUW(0, 2.3562, -pi/2)',
              'waypoints': ['rpy_deg(0, 0, 45)'], 'rate': 1000.0, 'autostart': True}


def _stamp(ns):
    return Time(sec=ns // 10 ** 9, nanosec=ns % 10 ** 9)


def sample_messages(count, seed=4):
    """Return ``[(topic, message, stamp_ns)]``: a 1 kHz stream plus a Path and markers."""
    rng = np.random.default_rng(seed)
    quats = rng.normal(size=(count, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    omegas = rng.normal(size=(count, 3))
    out = []
    path = Path()
    path.header.frame_id = 'world'
    path.header.stamp = _stamp(T0)
    for i in range(count):
        ns = T0 + i * 1_000_000
        pose = PoseStamped()
        pose.header.stamp = _stamp(ns)
        pose.header.frame_id = 'world'
        pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z, \
            pose.pose.orientation.w = (float(v) for v in quats[i])
        pose.pose.position.x = float(i)
        orientation = QuaternionStamped(header=pose.header, quaternion=pose.pose.orientation)
        twist = TwistStamped()
        twist.header = pose.header
        twist.twist.angular.x, twist.twist.angular.y, twist.twist.angular.z = (
            float(v) for v in omegas[i])
        out += [('/orient_traj/pose', pose, ns), ('/orient_traj/orientation', orientation, ns),
                ('/orient_traj/twist', twist, ns)]
        path.poses.append(pose)
    markers = MarkerArray()
    for i in range(3):
        marker = Marker(ns='orient_traj', id=i, type=Marker.LINE_STRIP, frame_locked=True)
        marker.header = path.header
        marker.points = [p.pose.position for p in path.poses[::50]]
        marker.color.r, marker.color.a = 0.5, 1.0
        marker.scale.x = 0.01
        markers.markers.append(marker)
    out.insert(0, ('/orient_traj/markers', markers, T0))
    out.insert(0, ('/orient_traj/path', path, T0))
    return out


def tree(value):
    """Turn an rclpy, rosbags or mcap_ros2 message into plain nested Python values."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {key: tree(getattr(value, key)) for key in value.get_fields_and_field_types()}
    if dataclasses.is_dataclass(value):
        # rosbags lists the message constants (UPPER_CASE) among the fields.
        return {field.name: tree(getattr(value, field.name))
                for field in dataclasses.fields(value)
                if not field.name.startswith('_') and not field.name.isupper()}
    if isinstance(value, types.SimpleNamespace):
        # mcap_ros2's decoded classes keep their fields in __slots__.
        keys = getattr(type(value), '__slots__', None) or list(vars(value))
        return {key: tree(getattr(value, key)) for key in keys if not key.startswith('_')}
    if isinstance(value, (list, tuple, array.array, np.ndarray, bytes)):
        return [tree(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


def write_bag(record_dir, count=600, run_name='run'):
    samples = sample_messages(count)
    with Recorder(record_dir, run_name, TOPICS, PARAMETERS, '0.1.0') as recorder:
        for topic, message, ns in samples:
            recorder.write(topic, serialize_message(message), ns)
    assert recorder.error is None
    return recorder.path, samples


def test_schema_text_has_rosbag2_layout_and_order():
    # rosbag2 (Jazzy) wrote rcl_interfaces/msg/ParameterEvent with exactly these sections,
    # in this order, in rosbag2_cpp/test/rosbag2_cpp/bags/only_topics.mcap.
    text = schema.message_definition('rcl_interfaces/msg/ParameterEvent')
    headers = [line for line in text.split('\n') if line.startswith('MSG: ')]
    assert headers == ['MSG: builtin_interfaces/Time', 'MSG: rcl_interfaces/Parameter',
                       'MSG: rcl_interfaces/ParameterValue']
    blocks = text.split('\n' + '=' * 80 + '\n')
    share = os.path.join(sys.prefix, 'share')
    with open(os.path.join(share, 'rcl_interfaces', 'msg', 'ParameterEvent.msg')) as stream:
        assert blocks[0] == stream.read()
    for header, block in zip(headers, blocks[1:]):
        package, name = header[5:].split('/')
        first, rest = block.split('\n', 1)
        assert first == header
        with open(os.path.join(share, package, 'msg', name + '.msg')) as stream:
            assert rest == stream.read()
    assert [line for line in schema.message_definition(
        'geometry_msgs/msg/PoseStamped').split('\n') if line.startswith('MSG: ')] == [
        'MSG: geometry_msgs/Pose', 'MSG: geometry_msgs/Point', 'MSG: geometry_msgs/Quaternion',
        'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']


def test_schema_refuses_unknown_types():
    with pytest.raises(BagError, match='type: '):
        schema.message_definition('geometry_msgs/msg/NoSuchType')
    with pytest.raises(BagError, match='pkg/msg/Type'):
        schema.type_hash('not a type')


def test_type_hash_is_what_the_graph_reports():
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('type_hash_probe', context=context)
        for name, type_name, qos in TOPICS:
            package, _, cls = type_name.split('/')
            module = __import__(f'{package}.msg', fromlist=[cls])
            node.create_publisher(getattr(module, cls), name, qos)
            infos = node.get_publishers_info_by_topic(name)
            assert [str(info.topic_type_hash) for info in infos] == [schema.type_hash(type_name)]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


# rosbag2 wrote this 'rosbag2' metadata record and this channel metadata (yaml-cpp's
# emitter) into rosbag2_cpp/test/rosbag2_cpp/bags/only_topics.mcap (Jazzy branch).
ROSBAG2_QOS_TEXT = (
    '- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n'
    '    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 10\n    nsec: 0\n'
    '  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n'
    '    nsec: 854775807\n  avoid_ros_namespace_conventions: false')
ROSBAG2_RECORD = textwrap.dedent("""\
    version: 8
    storage_identifier: mcap
    duration:
      nanoseconds: 6537925
    starting_time:
      nanoseconds_since_epoch: 1697521620031724098
    message_count: 7
    topics_with_message_count:
      - topic_metadata:
          name: /rosout
          type: rcl_interfaces/msg/Log
          serialization_format: cdr
          offered_qos_profiles: "- history: 3\\n  depth: 0\\n  reliability: 1"
          type_description_hash: {hash}
        message_count: 0
    compression_format: ""
    compression_mode: ""
    relative_file_paths:
      - abc_0.mcap
    files:
      - path: abc_0.mcap
        starting_time:
          nanoseconds_since_epoch: 1697521620031724098
        duration:
          nanoseconds: 6537925
        message_count: 7
    custom_data: ~
    ros_distro: rolling""").format(
    hash='RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac')


def test_yaml_is_written_as_yaml_cpp_writes_it():
    assert dump_yaml(yaml.safe_load(ROSBAG2_QOS_TEXT)) == ROSBAG2_QOS_TEXT
    assert dump_yaml(yaml.safe_load(ROSBAG2_RECORD)) == ROSBAG2_RECORD
    empty = {'topics_with_message_count': [],
             'custom_data': {'a': '1.5', 'b': 'yes', 'c': 'x: y', 'd': ''}}
    text = dump_yaml(empty)
    assert text.startswith('topics_with_message_count:\n  []\n')
    assert yaml.safe_load(text) == empty


def test_qos_is_recorded_with_rosbag2_version_9_names():
    assert qos_to_dict(LATCHED_QOS) == {
        'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
        'durability': 'transient_local', 'deadline': {'sec': 0, 'nsec': 0},
        'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'system_default',
        'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
        'avoid_ros_namespace_conventions': False}


def test_bag_reads_back_in_rosbags_and_mcap_ros2(tmp_path):
    path, samples = write_bag(str(tmp_path))
    assert sorted(os.listdir(path)) == ['metadata.yaml', 'run_0.mcap']
    expected = {}
    for topic, message, ns in samples:
        expected.setdefault(topic, []).append((ns, tree(message)))

    with open(os.path.join(path, 'metadata.yaml')) as stream:
        meta = yaml.safe_load(stream)['rosbag2_bagfile_information']
    assert list(meta) == ['version', 'storage_identifier', 'duration', 'starting_time',
                          'message_count', 'topics_with_message_count', 'compression_format',
                          'compression_mode', 'relative_file_paths', 'files', 'custom_data',
                          'ros_distro']
    assert (meta['version'], meta['storage_identifier'], meta['ros_distro']) == (
        9, 'mcap', 'jazzy')
    assert meta['message_count'] == len(samples)
    assert meta['starting_time']['nanoseconds_since_epoch'] == T0
    assert meta['duration']['nanoseconds'] == samples[-1][2] - T0
    assert meta['relative_file_paths'] == ['run_0.mcap']
    assert meta['files'][0]['message_count'] == len(samples)
    counts = {entry['topic_metadata']['name']: entry['message_count']
              for entry in meta['topics_with_message_count']}
    assert counts == {topic: len(items) for topic, items in expected.items()}
    for entry in meta['topics_with_message_count']:
        topic = entry['topic_metadata']
        assert topic['type_description_hash'] == schema.type_hash(topic['type'])
        assert topic['offered_qos_profiles'][0]['reliability'] == 'reliable'

    # rosbags: its rosbag2 Reader on the directory, its own typestore from the bag's text.
    typestore = get_typestore(Stores.EMPTY)
    got = {}
    with RosbagsReader(path) as reader:
        assert reader.message_count == len(samples)
        for connection in reader.connections:
            assert connection.msgdef.format.name == 'MSG'
            typestore.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
            assert connection.digest == schema.type_hash(connection.msgtype)
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert qos['/orient_traj/path'].durability.name == 'TRANSIENT_LOCAL'
        assert qos['/orient_traj/pose'].depth == 10
        for connection, ns, raw in reader.messages():
            message = typestore.deserialize_cdr(raw, connection.msgtype)
            got.setdefault(connection.topic, []).append((ns, tree(message)))
    assert got == expected

    # mcap_ros2: the MCAP file alone, decoded from its ros2msg schemas.
    got = {}
    for item in read_ros2_messages(os.path.join(path, 'run_0.mcap')):
        assert item.log_time_ns == item.publish_time_ns
        got.setdefault(item.channel.topic, []).append((item.log_time_ns, tree(item.ros_msg)))
    assert got == expected

    with open(os.path.join(path, 'run_0.mcap'), 'rb') as stream:
        reader = make_reader(stream, validate_crcs=True)
        assert sum(1 for _ in reader.iter_messages()) == len(samples)
        header = reader.get_header()
        assert header.profile == 'ros2' and header.library.startswith('orient_traj 0.1.0')
        summary = reader.get_summary()
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert set(channel.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
        records = {record.name: record.metadata for record in reader.iter_metadata()}
    assert records['orient_traj']['goal'] == PARAMETERS['goal']
    assert records['orient_traj']['waypoints'] == '["rpy_deg(0, 0, 45)"]'
    assert records['orient_traj']['autostart'] == 'true'
    assert records['orient_traj']['package_version'] == '0.1.0'
    assert yaml.safe_load(records['rosbag2']['serialized_metadata']) == meta


def test_close_twice_and_empty_bag(tmp_path):
    writer = BagWriter(str(tmp_path / 'empty'))
    writer.add_topic('/a', 'geometry_msgs/msg/PoseStamped', STREAM_QOS)
    writer.close()
    writer.finish()
    writer.write('/a', b'ignored after close', 1)
    with open(tmp_path / 'empty' / 'metadata.yaml') as stream:
        meta = yaml.safe_load(stream)['rosbag2_bagfile_information']
    assert meta['message_count'] == 0
    assert meta['starting_time']['nanoseconds_since_epoch'] == 2 ** 63 - 1
    assert BagReader(str(tmp_path / 'empty')).topics['/a'].message_count == 0
    with pytest.raises(BagError, match='/b was not declared'):
        BagWriter(str(tmp_path / 'other')).write('/b', b'', 0)


def test_run_names_are_utc_and_unique_within_a_second(tmp_path):
    names = [naming.run_name() for _ in range(50)]
    assert len(set(names)) == 50 and names == sorted(names)
    assert all(re.fullmatch(r'orient_traj_\d{4}_\d\d_\d\d-\d\d_\d\d_\d\d_\d{6}', n)
               for n in names)
    first = Recorder(str(tmp_path), 'same', TOPICS[:1], {}, '0.1.0')
    second = Recorder(str(tmp_path), 'same', TOPICS[:1], {}, '0.1.0')
    first.close()
    second.close()
    assert (first.run_name, second.run_name) == ('same', 'same_2')
    assert os.path.isfile(os.path.join(second.path, 'same_2_0.mcap'))


def test_unwritable_directory_is_reported_once_and_never_raises(tmp_path):
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory')
    errors = []
    recorder = Recorder(str(blocker / 'runs'), 'run', TOPICS, PARAMETERS, '0.1.0',
                        on_error=errors.append)
    for topic, message, ns in sample_messages(20):
        recorder.write(topic, serialize_message(message), ns)
    recorder.close()
    assert len(errors) == 1 and 'Not a directory' in errors[0]
    assert '\n' not in errors[0] and recorder.error is not None


@pytest.mark.skipif(not os.path.exists('/dev/full'), reason='needs /dev/full')
def test_full_disk_is_reported_once_and_never_raises(tmp_path):
    bag = tmp_path / 'full'
    bag.mkdir()
    os.symlink('/dev/full', bag / 'full_0.mcap')
    errors = []
    writer = BagWriter(str(bag), on_error=errors.append, flush_interval=0.01)
    writer.add_topic('/orient_traj/pose', 'geometry_msgs/msg/PoseStamped', STREAM_QOS)
    data = serialize_message(PoseStamped())
    for i in range(2000):
        writer.write('/orient_traj/pose', data, T0 + i)
    writer.close()
    assert len(errors) == 1 and 'No space left on device' in errors[0]


# A child that records a 1 kHz stream of three topics and reports what it handed over.
CHILD = textwrap.dedent("""\
    import signal, sys, time
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile
    from rclpy.serialization import serialize_message
    from orient_traj.bag.recorder import Recorder
    topics = [('/p', 'geometry_msgs/msg/PoseStamped', QoSProfile(depth=10)),
              ('/q', 'geometry_msgs/msg/QuaternionStamped', QoSProfile(depth=10)),
              ('/t', 'geometry_msgs/msg/TwistStamped', QoSProfile(depth=10))]
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    recorder = Recorder(sys.argv[1], 'run', topics, {'rate': 1000.0}, '0.1.0')
    data = serialize_message(PoseStamped())
    start = time.monotonic_ns()
    i = 0
    while not stop:
        due = start + i * 1_000_000
        while time.monotonic_ns() < due:
            time.sleep(0.0002)
        for name, _, _ in topics:
            recorder.write(name, data, 10 ** 18 + due - start)
        i += 1
        if i % 50 == 0:
            print(i * 3, 10 ** 18 + due - start, flush=True)
    recorder.close()
    print('closed', i * 3, flush=True)
""")


def _start_child(tmp_path):
    child = subprocess.Popen([sys.executable, '-c', CHILD, str(tmp_path)],
                             stdout=subprocess.PIPE, text=True)
    lines = []
    started = None
    for line in child.stdout:
        lines.append(line.split())
        started = started or time.monotonic()
        if time.monotonic() - started > 1.2:
            break
    return child, lines


def test_sigkill_keeps_all_but_the_last_half_second_and_reindex_recovers(tmp_path):
    child, lines = _start_child(tmp_path)
    child.kill()
    child.wait(10)
    handed, last_stamp = int(lines[-1][0]), int(lines[-1][1])
    bag = os.path.join(str(tmp_path), 'run')
    reader = BagReader(bag)
    assert reader.truncated and reader.metadata['orient_traj']['rate'] == '1000.0'
    assert reader.end_ns >= last_stamp - 500_000_000
    assert reader.message_count >= handed - 3 * 500
    stamps = [message.log_time for message in reader.messages()]
    assert stamps == sorted(stamps) and len(stamps) == reader.message_count

    done = reindex(bag)
    assert 'recovered' in done[0]
    with open(os.path.join(bag, 'metadata.yaml')) as stream:
        meta = yaml.safe_load(stream)['rosbag2_bagfile_information']
    assert meta['message_count'] == len(stamps)
    with RosbagsReader(bag) as rosbags_reader:
        assert [ns for _, ns, _ in rosbags_reader.messages()] == stamps
    assert sum(1 for _ in read_ros2_messages(os.path.join(bag, 'run_0.mcap'))) == len(stamps)
    assert not BagReader(bag).truncated


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_finish_the_file(tmp_path, signum):
    child, lines = _start_child(tmp_path)
    child.send_signal(signum)
    rest = child.stdout.read().split('\n')
    assert child.wait(10) == 0
    total = int([line for line in rest if line.startswith('closed')][0].split()[1])
    bag = os.path.join(str(tmp_path), 'run')
    reader = BagReader(bag)
    assert not reader.truncated and reader.message_count == total
    with open(os.path.join(bag, 'metadata.yaml')) as stream:
        meta = yaml.safe_load(stream)['rosbag2_bagfile_information']
    assert meta['message_count'] == total
    assert [entry['message_count'] for entry in meta['topics_with_message_count']] == [
        total // 3] * 3


def test_a_slow_disk_never_slows_the_caller(tmp_path):
    writer = BagWriter(str(tmp_path / 'slow'))
    writer.add_topic('/orient_traj/pose', 'geometry_msgs/msg/PoseStamped', STREAM_QOS)
    add_message = writer._writer.add_message

    def slow_add_message(*args):
        time.sleep(0.005)  # a disk that takes 5 ms per message
        add_message(*args)

    writer._writer.add_message = slow_add_message
    data = serialize_message(PoseStamped())
    began = time.monotonic()
    for i in range(300):
        writer.write('/orient_traj/pose', data, T0 + i * 1_000_000)
    caller = time.monotonic() - began
    writer.close()
    total = time.monotonic() - began
    assert total >= 300 * 0.005 and caller < 0.3 * total
    assert BagReader(writer.path).message_count == 300


def test_a_negative_stamp_drops_that_message_only(tmp_path):
    errors = []
    writer = BagWriter(str(tmp_path / 'stamps'), on_error=errors.append)
    writer.add_topic('/orient_traj/pose', 'geometry_msgs/msg/PoseStamped', STREAM_QOS)
    data = serialize_message(PoseStamped())
    for stamp in (T0, -5, T0 + 1, -6):
        writer.write('/orient_traj/pose', data, stamp)
    writer.close()
    assert len(errors) == 1 and 'stamped -5 ns' in errors[0] and writer.error is None
    assert [m.log_time for m in BagReader(writer.path).messages()] == [T0, T0 + 1]
