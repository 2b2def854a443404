"""A recorded bag as Foxglove reads it: the reference TypeScript reader @mcap/core."""
import hashlib
import json
import pathlib
import shutil
import subprocess
import sys

from mcap.reader import make_reader
import pytest
from support import record_with_node

TS_DIR = pathlib.Path(__file__).resolve().parent / 'ts'
RATE = 200.0
DURATION = 0.3
SAMPLES = round(DURATION * RATE) + 1
TOPICS = {'/orient_traj/pose': ('geometry_msgs/msg/PoseStamped', SAMPLES),
          '/orient_traj/orientation': ('geometry_msgs/msg/QuaternionStamped', SAMPLES),
          '/orient_traj/twist': ('geometry_msgs/msg/TwistStamped', SAMPLES),
          '/orient_traj/path': ('nav_msgs/msg/Path', 1),
          '/orient_traj/markers': ('visualization_msgs/msg/MarkerArray', 1)}

pytestmark = pytest.mark.skipif(
    shutil.which('node') is None or shutil.which('npm') is None,
    reason='node and npm are needed to run the TypeScript MCAP reader (CI has them)')


@pytest.fixture(scope='module')
def typescript_reader():
    """Install the pinned @mcap/core from test/bag/ts/package-lock.json when it is missing."""
    if not (TS_DIR / 'node_modules' / '@mcap' / 'core').is_dir():
        done = subprocess.run(['npm', 'ci', '--prefix', str(TS_DIR), '--no-audit', '--no-fund'],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, f'npm ci failed:\n{done.stdout}{done.stderr}'
    return TS_DIR / 'read_bag.mjs'


@pytest.fixture(scope='module')
def recorded(tmp_path_factory):
    """Record one run of the node as a user starts it; return the .mcap file."""
    bag = record_with_node(tmp_path_factory.mktemp('record'), DURATION, RATE)
    (mcap_file,) = bag.glob('*_0.mcap')
    return mcap_file


@pytest.fixture(scope='module')
def seen(typescript_reader, recorded):
    """Return what @mcap/core reports about the bag."""
    answer = subprocess.run(['node', str(typescript_reader), str(recorded)], cwd=TS_DIR,
                            capture_output=True, text=True, timeout=60)
    assert answer.returncode == 0, answer.stderr
    return json.loads(answer.stdout)


@pytest.fixture(scope='module')
def python_side(recorded):
    """Return the same facts from the Python mcap reader."""
    with open(recorded, 'rb') as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        digests, counts, times = {}, {}, {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            digests.setdefault(channel.topic, hashlib.sha256()).update(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            times.setdefault(channel.topic, []).append(message.log_time)
    with open(recorded, 'rb') as stream:
        metadata = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}
    with open(recorded, 'rb') as stream:
        header = make_reader(stream).get_header()
    return {'summary': summary, 'digests': {t: d.hexdigest() for t, d in digests.items()},
            'counts': counts, 'times': times, 'metadata': metadata, 'header': header}


def test_header_is_the_ros2_profile(seen, python_side):
    assert seen['header']['profile'] == 'ros2' == python_side['header'].profile
    assert seen['header']['library'] == python_side['header'].library
    assert seen['header']['library'].startswith('orient_traj ')


def test_schemas_are_ros2msg_with_full_definitions(seen, python_side):
    schemas = python_side['summary'].schemas
    assert {s['name'] for s in seen['schemas']} == {t for t, _ in TOPICS.values()}
    for schema in seen['schemas']:
        theirs = schemas[schema['id']]
        assert schema['encoding'] == 'ros2msg' == theirs.encoding
        assert schema['name'] == theirs.name and schema['data'] == theirs.data.decode()
        msg_file = (pathlib.Path(sys.prefix) / 'share' / schema['name'].split('/')[0] / 'msg'
                    / (schema['name'].split('/')[-1] + '.msg'))
        # The type's own .msg text first, then every dependency after a separator line.
        assert schema['data'].startswith(msg_file.read_text().strip()[:40])
    paths = next(s for s in seen['schemas'] if s['name'] == 'nav_msgs/msg/Path')
    assert 'MSG: geometry_msgs/PoseStamped' in paths['data']
    assert 'MSG: std_msgs/Header' in paths['data']


def test_channels_are_cdr_with_rosbag2_metadata(seen, python_side):
    channels = python_side['summary'].channels
    assert {c['topic'] for c in seen['channels']} == set(TOPICS)
    by_id = {s['id']: s['name'] for s in seen['schemas']}
    for channel in seen['channels']:
        theirs = channels[channel['id']]
        assert channel['messageEncoding'] == 'cdr' == theirs.message_encoding
        assert by_id[channel['schemaId']] == TOPICS[channel['topic']][0]
        assert set(channel['metadata']) == {'offered_qos_profiles', 'topic_type_hash'}
        assert channel['metadata'] == dict(theirs.metadata)
        assert channel['metadata']['topic_type_hash'].startswith('RIHS01_')
        assert 'reliability: reliable' in channel['metadata']['offered_qos_profiles']
        latched = channel['topic'].endswith(('path', 'markers'))
        assert ('durability: transient_local' in channel['metadata']['offered_qos_profiles']) \
            == latched


def test_message_counts_times_and_bytes_agree(seen, python_side):
    stats = seen['statistics']
    topic_of = {c['id']: c['topic'] for c in seen['channels']}
    assert int(stats['messageCount']) == sum(n for _, n in TOPICS.values())
    assert {topic_of[int(i)]: int(n) for i, n in stats['channelMessageCounts'].items()} \
        == {topic: n for topic, (_, n) in TOPICS.items()}
    assert {t: m['count'] for t, m in seen['messages'].items()} == python_side['counts']
    assert {t: m['sha256'] for t, m in seen['messages'].items()} == python_side['digests']
    for topic, times in python_side['times'].items():
        assert seen['messages'][topic]['first'] == str(times[0])
        assert seen['messages'][topic]['last'] == str(times[-1])
    pose_times = python_side['times']['/orient_traj/pose']
    # Stamps exactly 1/rate apart: the schedule, not the wall clock.
    assert {b - a for a, b in zip(pose_times, pose_times[1:])} == {round(1e9 / RATE)}
    assert stats['chunkCount'] == seen['chunkIndexes'] >= 1
    assert seen['streamRecords']['Message'] == int(stats['messageCount'])
    assert seen['streamRecords']['Footer'] == 1


def test_metadata_records_hold_the_run_parameters(seen, python_side, recorded):
    records = {m['name']: m['metadata'] for m in seen['metadata']}
    assert records == python_side['metadata']
    assert set(records) == {'orient_traj', 'rosbag2'}
    run = records['orient_traj']
    assert float(run['rate']) == RATE and float(run['duration']) == DURATION
    assert run['mode'] == 'once' and run['method'] == 'slerp'
    assert run['run_name'] == recorded.parent.name
    assert {'start', 'goal', 'waypoints', 'profile', 'frame_id', 'package_version',
            'run_name'} <= set(run)
    assert 'serialized_metadata' in records['rosbag2']
    serialized = records['rosbag2']['serialized_metadata']
    assert 'storage_identifier: mcap' in serialized
    assert f'message_count: {sum(n for _, n in TOPICS.values())}' in serialized
