"""Tests of orient_traj.bag.reader, info and the info command: whole, cut and foreign files."""
import os
import random
import time

from geometry_msgs.msg import PoseStamped, QuaternionStamped
from mcap.reader import make_reader
from nav_msgs.msg import Path
from orient_traj.bag.errors import BagError
from orient_traj.bag.info import info
from orient_traj.bag.reader import BagReader
from orient_traj.bag.recorder import Recorder
from orient_traj.bag.writer import BagWriter
from orient_traj.cli.bag import info_main
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
import yaml

T0 = 1_765_533_600_000_000_000
QOS = QoSProfile(depth=10)
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TOPICS = [('/orient_traj/pose', 'geometry_msgs/msg/PoseStamped', QOS),
          ('/orient_traj/orientation', 'geometry_msgs/msg/QuaternionStamped', QOS),
          ('/orient_traj/path', 'nav_msgs/msg/Path', LATCHED)]


def _messages(count):
    """Two streams at 1 kHz and, written last, a Path stamped at the start."""
    rng = random.Random(7)
    out = []
    path = Path()
    for i in range(count):
        ns = T0 + i * 1_000_000
        pose = PoseStamped()
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(ns, 10 ** 9)
        pose.pose.orientation.z = rng.uniform(-1, 1)
        out.append(('/orient_traj/pose', serialize_message(pose), ns))
        orientation = QuaternionStamped(header=pose.header, quaternion=pose.pose.orientation)
        out.append(('/orient_traj/orientation', serialize_message(orientation), ns))
        path.poses.append(pose)
    out.append(('/orient_traj/path', serialize_message(path), T0))
    return out


def _write(bag_dir, messages, chunk_per_message=False):
    writer = BagWriter(bag_dir)
    for name, type_name, qos in TOPICS:
        writer.add_topic(name, type_name, qos)
    writer.add_metadata('orient_traj', {'goal': 'rpy(0, 0, 1)', 'package_version': '0.1.0'})
    for topic, data, ns in messages:
        writer.write(topic, data, ns)
        if chunk_per_message:
            writer.flush()
    writer.close()
    assert writer.error is None


@pytest.fixture(scope='module')
def chunked(tmp_path_factory):
    """Write a bag of one chunk per message, so that every cut lands near a chunk end."""
    bag = str(tmp_path_factory.mktemp('bags') / 'chunked')
    messages = _messages(150)
    _write(bag, messages, chunk_per_message=True)
    return bag, messages


def _in_time_order(messages):
    return sorted(messages, key=lambda item: item[2])


def test_reads_every_message_in_time_order_with_its_topic_facts(chunked):
    bag, messages = chunked
    reader = BagReader(bag)
    assert not reader.truncated and reader.files == [os.path.join(bag, 'chunked_0.mcap')]
    got = [(m.topic, m.data, m.log_time) for m in reader.messages()]
    assert got == _in_time_order(messages)
    assert [m.type for m in reader.messages(['/orient_traj/path'])] == ['nav_msgs/msg/Path']
    assert reader.topics['/orient_traj/pose'].message_count == 150
    assert reader.topics['/orient_traj/path'].offered_qos_profiles[0]['durability'] == (
        'transient_local')
    assert reader.topics['/orient_traj/pose'].type_hash.startswith('RIHS01_')
    assert (reader.start_ns, reader.end_ns) == (T0, T0 + 149 * 1_000_000)
    assert reader.metadata['orient_traj'] == {'goal': 'rpy(0, 0, 1)',
                                              'package_version': '0.1.0'}
    single = BagReader(reader.files[0])
    assert [m.data for m in single.messages()] == [m.data for m in reader.messages()]


def _chunk_ends(bag):
    """Return the bytes of the bag's one file and where each of its chunks ends, in order."""
    with open(os.path.join(bag, 'chunked_0.mcap'), 'rb') as stream:
        data = stream.read()
        stream.seek(0)
        summary = make_reader(stream).get_summary()
    return data, sorted(index.chunk_start_offset + index.chunk_length
                        for index in summary.chunk_indexes)


def test_a_cut_file_reads_up_to_its_last_complete_chunk(chunked, tmp_path):
    bag, messages = chunked
    data, ends = _chunk_ends(bag)
    ordered = [(m.topic, m.data, m.log_time) for m in BagReader(bag).messages()]
    rng = random.Random(11)
    cuts = sorted(rng.sample(range(ends[0] - 50, len(data) - 1), 25)) + [ends[5], ends[5] - 1]
    for cut in cuts:
        target = tmp_path / 'cut.mcap'
        target.write_bytes(data[:cut])
        reader = BagReader(str(target))
        assert reader.truncated
        complete = sum(1 for end in ends if end <= cut)
        got = [(m.topic, m.data, m.log_time) for m in reader.messages()]
        # The writer wrote the stream in order, one message per chunk: the readable part is
        # the first `complete` messages written, returned in time order.
        assert sorted(got, key=lambda m: m[2]) == got
        assert sorted(got) == sorted(messages[:complete])
        assert reader.message_count == complete
        assert set(got) <= set(ordered)


def test_zeros_after_a_cut_are_the_end_of_what_is_readable(chunked, tmp_path):
    # A file grown before a crash (or a sparse one) reads as zeros: records of the
    # reserved opcode 0, 9 bytes each. They end what is readable at once, however many.
    bag, messages = chunked
    data, ends = _chunk_ends(bag)
    end = ends[9]
    target = tmp_path / 'zeros.mcap'
    target.write_bytes(data[:end])
    with open(target, 'r+b') as stream:
        stream.truncate(end + 2 * 1024 ** 3)  # 2 GiB more, as a hole: no disk used
    started = time.monotonic()
    reader = BagReader(str(target))
    assert time.monotonic() - started < 5.0
    assert reader.truncated and reader.message_count == 10
    assert sorted(m.data for m in reader.messages()) == sorted(m[1] for m in messages[:10])


def test_a_file_of_the_magic_and_zeros_is_refused_at_once(tmp_path):
    target = tmp_path / 'sparse.mcap'
    target.write_bytes(b'\x89MCAP0\r\n')
    with open(target, 'r+b') as stream:
        stream.truncate(2 * 1024 ** 3)
    started = time.monotonic()
    with pytest.raises(BagError, match='truncated beyond use: not even the MCAP header'):
        BagReader(str(target))
    assert time.monotonic() - started < 5.0


def test_info_shows_counts_types_times_and_the_parameters(chunked):
    bag, _ = chunked
    text = info(bag)
    assert 'Storage id:        mcap' in text and 'ROS Distro:        jazzy' in text
    assert 'Duration:          0.149000000s' in text
    assert 'Messages:          301' in text
    lines = text.split('\n')
    # The layout of rosbag2_py/src/rosbag2_py/format_bag_metadata.cpp (Jazzy).
    assert lines[lines.index('Topic information: Topic: /orient_traj/pose | Type: '
                             'geometry_msgs/msg/PoseStamped | Count: 150 | '
                             'Serialization Format: cdr') + 2] == (
        '                   Topic: /orient_traj/path | Type: nav_msgs/msg/Path | Count: 1 | '
        'Serialization Format: cdr')
    assert 'Service:           0' in lines
    assert 'Metadata orient_traj:' in text and 'goal            : rpy(0, 0, 1)' in text
    assert '(1765533600.000000000)' in text and 'Warning' not in text


def test_info_reindex_recovers_a_killed_run(chunked, tmp_path, capsys):
    bag, messages = chunked
    with open(os.path.join(bag, 'chunked_0.mcap'), 'rb') as stream:
        data = stream.read()
    killed = tmp_path / 'killed'
    killed.mkdir()
    cut = data[:len(data) * 2 // 3]
    (killed / 'killed_0.mcap').write_bytes(cut)
    before = BagReader(str(killed))
    readable = [(m.topic, m.data, m.log_time) for m in before.messages()]
    assert before.truncated and before.metadata_yaml is None and readable
    assert 'was cut short' in info(str(killed)) and 'no metadata.yaml' in info(str(killed))

    assert info_main([str(killed), '--reindex']) == 0
    out = capsys.readouterr().out
    assert 'recovered' in out and 'Messages:          %d' % len(readable) in out
    assert (killed / 'killed_0.mcap.truncated').read_bytes() == cut
    after = BagReader(str(killed))
    assert not after.truncated
    assert [(m.topic, m.data, m.log_time) for m in after.messages()] == readable
    assert after.metadata['orient_traj']['goal'] == 'rpy(0, 0, 1)'
    meta = yaml.safe_load((killed / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == len(readable)
    assert {e['topic_metadata']['name']: e['message_count']
            for e in meta['topics_with_message_count']} == {
        name: topic.message_count for name, topic in after.topics.items()}
    with RosbagsReader(str(killed)) as rosbags_reader:
        assert [(c.topic, bytes(raw), ns) for c, ns, raw in rosbags_reader.messages()] == (
            readable)
    assert info_main([str(killed), '--reindex']) == 0
    assert 'recovered' not in capsys.readouterr().out


def test_recorded_messages_decode_to_what_was_sent(tmp_path):
    messages = _messages(5)
    with Recorder(str(tmp_path), 'run', TOPICS, {'rate': 1000.0}, '0.1.0') as recorder:
        for topic, data, ns in messages:
            recorder.write(topic, data, ns)
    reader = BagReader(recorder.path)
    poses = [deserialize_message(m.data, PoseStamped)
             for m in reader.messages(['/orient_traj/pose'])]
    assert [p.header.stamp.sec * 10 ** 9 + p.header.stamp.nanosec for p in poses] == [
        T0 + i * 1_000_000 for i in range(5)]


def _one_line_error(capsys, argv, *fragments):
    assert info_main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('orient-traj info: ')
    assert 'Traceback' not in captured.err
    for fragment in fragments:
        assert fragment in lines[0]


def test_non_bags_and_unusable_files_get_one_clear_line_and_exit_2(chunked, tmp_path, capsys):
    bag, _ = chunked
    text = tmp_path / 'notes.txt'
    text.write_text('hello, not a bag\n')
    _one_line_error(capsys, [str(text)], 'not an MCAP file', 'notes.txt')
    empty = tmp_path / 'empty.mcap'
    empty.write_bytes(b'')
    _one_line_error(capsys, [str(empty)], 'not an MCAP file', 'an empty file')
    with open(os.path.join(bag, 'chunked_0.mcap'), 'rb') as stream:
        head = stream.read(20)
    cut = tmp_path / 'header_cut.mcap'
    cut.write_bytes(head)
    _one_line_error(capsys, [str(cut)], 'truncated beyond use')
    _one_line_error(capsys, [str(tmp_path / 'missing')], 'no such bag')
    (tmp_path / 'emptydir').mkdir()
    _one_line_error(capsys, [str(tmp_path / 'emptydir')], 'not a bag')
    sqlite = tmp_path / 'sqlite'
    sqlite.mkdir()
    (sqlite / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n'
        '  relative_file_paths:\n    - a_0.db3\n')
    _one_line_error(capsys, [str(sqlite)], "storage 'sqlite3' is not supported")
    _one_line_error(capsys, [str(cut), '--reindex'], 'truncated beyond use')
    assert info_main(['--no-such-option']) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith('orient-traj info: ')
    with pytest.raises(BagError):
        BagReader(str(text))
