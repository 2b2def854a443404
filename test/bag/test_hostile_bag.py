"""
Hostile bags read through ``info``, ``info --reindex``, ``plot`` and BagReader.

Every bag here is crafted in the test (MCAP records written one by one, ``metadata.yaml`` as
text) to attack the reader: file names leaving the bag, YAML that expands or nests without
end, chunks that inflate to gigabytes or do not parse, files that are not files, split bags,
control characters.  Each gets one line and exit status 2 (or a reading that says how far it
got), never a traceback, a hang or a write outside the bag; memory bounds run in a child under
an address-space limit.
"""
import json
import os
import pathlib
import random
import struct
import subprocess
import sys
import zlib

from geometry_msgs.msg import QuaternionStamped
import lz4.frame
from mcap.data_stream import RecordBuilder
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message,
                          Metadata, MetadataIndex, Schema, Statistics)
from orient_traj.bag import reader as bag_reader
from orient_traj.bag.errors import BagError
from orient_traj.bag.info import info
from orient_traj.bag.reader import BagReader
from orient_traj.cli import main
import pytest
from rclpy.serialization import serialize_message
from support import run_cli_batch
import zstandard

MiB = 2 ** 20
MAGIC = b'\x89MCAP0\r\n'
T0 = 1_765_533_600_000_000_000
TYPE = 'geometry_msgs/msg/QuaternionStamped'
SCHEMA = Schema(id=1, name=TYPE, encoding='ros2msg',
                data=b'std_msgs/Header header\ngeometry_msgs/Quaternion quaternion\n')
CHANNEL = Channel(id=1, topic='/orientation', message_encoding='cdr', metadata={}, schema_id=1)
# The 2.6 GB of zeros the reviewer's bomb inflated to: 40 times 64 MiB.
BOMB_BYTES = 40 * 64 * MiB
# Room above the child's size after its imports: far below any bomb, enough for the work.
HEADROOM = 512 * MiB

_CHILD = r"""
import contextlib, io, json, resource, sys, traceback
import geometry_msgs.msg, rclpy.serialization  # plot imports these on use
import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot
from orient_traj.bag.reader import BagReader
from orient_traj.cli import main

with open('/proc/self/status') as status:
    size = next(int(line.split()[1]) * 1024 for line in status if line.startswith('VmSize'))
limit = size + int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
results = []
for argv in json.loads(sys.argv[2]):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            if argv[0] == 'read':
                messages = list(m.log_time for m in BagReader(argv[1]).messages())
                print(len(messages), messages == sorted(messages))
                status = 0
            else:
                status = main(argv)
        except SystemExit as done:
            status = done.code
        except BaseException:
            traceback.print_exc()
            status = 1
    results.append([status, out.getvalue(), err.getvalue()])
print(json.dumps(results))
"""


def _in_child(argvs, headroom=HEADROOM, timeout=120):
    """Run each argv (``orient-traj`` arguments, or ``['read', BAG]``) in a limited child."""
    done = subprocess.run([sys.executable, '-c', _CHILD, str(headroom), json.dumps(argvs)],
                          capture_output=True, text=True, timeout=timeout, env=os.environ.copy())
    assert done.returncode == 0, done.stderr[-2000:]
    return [tuple(result) for result in json.loads(done.stdout)]


def _one_line(result, command, *fragments):
    """Assert `result` is exit 2 with one line ``orient-traj COMMAND: error: ...``."""
    status, out, err = result
    assert 'Traceback' not in out + err, err
    assert status == 2, (status, out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'orient-traj {command}: error: '), err
    assert not out.strip(), out
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def _run(capsys, argv):
    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _refused(capsys, argv, *fragments):
    return _one_line(_run(capsys, argv), argv[0], *fragments)


# ---------------------------------------------------------------- crafting bags

def _bytes(*records):
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


def _message(index, channel_id=1, data=None):
    ns = T0 + index * 1_000_000
    if data is None:
        msg = QuaternionStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10 ** 9)
        msg.quaternion.z, msg.quaternion.w = 0.01 * index, 1.0
        data = serialize_message(msg)
    return Message(channel_id=channel_id, sequence=index, log_time=ns, publish_time=ns,
                   data=data)


def _chunk(messages, compression='', inner=None, **override):
    """Return a chunk of `messages` (or of the bytes `inner`), its fields overridable."""
    inner = _bytes(*messages) if inner is None else inner
    data = {'': inner, 'zstd': zstandard.ZstdCompressor().compress(inner),
            'lz4': lz4.frame.compress(inner)}[compression]
    times = [message.log_time for message in messages] or [T0]
    fields = {'compression': compression, 'data': data, 'message_start_time': min(times),
              'message_end_time': max(times), 'uncompressed_crc': zlib.crc32(inner),
              'uncompressed_size': len(inner)}
    fields.update(override)
    return Chunk(**fields)


def _mcap(path, chunks, *, summary=True, cut=False, channels=(CHANNEL,), schemas=(SCHEMA,),
          metadata=(), count=None):
    """
    Write an MCAP file of `chunks` (records or raw record bytes) and return its path.

    With `summary`, the summary section indexes the chunks; without, the footer says there is
    none; `cut` leaves the file as a killed writer does, without data end or footer.  The
    statistics say `count` messages (default: one a chunk).

    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = bytearray(MAGIC + _bytes(Header(profile='ros2', library='test'), *schemas,
                                   *channels))
    indexes = []
    for chunk in chunks:
        offset = len(out)
        out += chunk if isinstance(chunk, bytes) else _bytes(chunk)
        if not isinstance(chunk, bytes):
            indexes.append(ChunkIndex(
                chunk_length=len(out) - offset, chunk_start_offset=offset,
                compression=chunk.compression, compressed_size=len(chunk.data),
                message_end_time=chunk.message_end_time, message_index_length=0,
                message_index_offsets={}, message_start_time=chunk.message_start_time,
                uncompressed_size=chunk.uncompressed_size))
    metadata_indexes = []
    for name, values in metadata:
        offset = len(out)
        out += _bytes(Metadata(name=name, metadata=values))
        metadata_indexes.append(MetadataIndex(offset=offset, length=len(out) - offset,
                                              name=name))
    if not cut:
        out += _bytes(DataEnd(data_section_crc=0))
        start = len(out) if summary else 0
        if summary:
            count = len(chunks) if count is None else count
            out += _bytes(*schemas, *channels, Statistics(
                attachment_count=0, channel_count=len(channels),
                channel_message_counts={1: count}, chunk_count=len(chunks),
                message_count=count, message_end_time=T0, message_start_time=T0,
                metadata_count=len(metadata), schema_count=len(schemas)),
                *indexes, *metadata_indexes)
        out += _bytes(Footer(summary_start=start, summary_offset_start=0, summary_crc=0))
        out += MAGIC
    path.write_bytes(bytes(out))
    return path


def _good(path, count=5, **options):
    """Write a readable file: `count` orientations in one uncompressed chunk."""
    return _mcap(path, [_chunk([_message(i) for i in range(count)])], count=count, **options)


def _metadata_yaml(bag, files, extra=''):
    bag = pathlib.Path(bag)
    bag.mkdir(parents=True, exist_ok=True)
    (bag / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n'
        f'  relative_file_paths: {json.dumps(files)}\n' + extra)
    return bag


def _laughs(levels=9):
    """Return the billion laughs: each level nine aliases of the one before, in flow style."""
    parts = ['l0: &l0 [' + ', '.join(['lol'] * 9) + ']']
    parts += [f'l{i}: &l{i} [' + ', '.join([f'*l{i - 1}'] * 9) + ']'
              for i in range(1, levels + 1)]
    return '{' + ', '.join(parts) + '}'


def _deep(levels=3000):
    return '[' * levels + ']' * levels


@pytest.fixture(scope='module')
def bomb():
    """One zstd frame of 2.6 GB of zeros, about 80 KB, without its size in the frame."""
    compressor = zstandard.ZstdCompressor(level=1).compressobj()
    block = bytes(64 * MiB)
    return b''.join([compressor.compress(block) for _ in range(BOMB_BYTES // len(block))]
                    + [compressor.flush()])


# ---------------------------------------------------------------- paths leaving the bag

def test_file_names_in_metadata_yaml_never_leave_the_bag(tmp_path, capsys):
    """A relative_file_paths entry that is absolute or resolves outside the bag is refused."""
    victim = tmp_path / 'victim'
    cut = _good(victim / 'x.mcap', cut=True)
    before = cut.read_bytes()
    _metadata_yaml(tmp_path / 'up', ['../victim/x.mcap'])
    for argv in (['info', str(tmp_path / 'up')], ['info', str(tmp_path / 'up'), '--reindex'],
                 ['plot', str(tmp_path / 'up'), '-o', str(tmp_path / 'out')]):
        _refused(capsys, argv, 'relative_file_paths[0]', 'must stay inside the bag directory',
                 "'../victim/x.mcap'")
    assert sorted(os.listdir(victim)) == ['x.mcap'] and cut.read_bytes() == before

    secret = tmp_path / 'secret.mcap'
    secret.write_bytes(b'TOPSECRET-' * 10)
    _metadata_yaml(tmp_path / 'absolute', [str(secret)])
    line = _refused(capsys, ['info', str(tmp_path / 'absolute')], 'relative_file_paths[0]',
                    'not absolute')
    assert 'TOPSECRET' not in line

    linked = _metadata_yaml(tmp_path / 'linked', ['x.mcap'])
    (linked / 'x.mcap').symlink_to(cut)
    _refused(capsys, ['info', str(linked), '--reindex'], 'symlinks resolved')
    (linked / 'metadata.yaml').unlink()  # the *.mcap glob follows the same rule
    _refused(capsys, ['info', str(linked), '--reindex'], "'x.mcap'", 'symlinks resolved')
    (linked / 'metadata.yaml').symlink_to(tmp_path / 'up' / 'metadata.yaml')
    _refused(capsys, ['info', str(linked)], 'metadata.yaml', 'must stay inside')
    assert sorted(os.listdir(victim)) == ['x.mcap'] and cut.read_bytes() == before


def test_reindex_never_writes_through_a_link_planted_in_the_bag(tmp_path, capsys):
    """--reindex writes its temporary files anew, not through symlinks of those names."""
    bag = tmp_path / 'bag'
    _good(bag / 'bag_0.mcap', cut=True)
    target = tmp_path / 'precious.txt'
    target.write_text('keep me\n')
    (bag / 'bag_0.mcap.reindex.tmp').symlink_to(target)
    (bag / 'metadata.yaml.tmp').symlink_to(target)
    status, out, err = _run(capsys, ['info', str(bag), '--reindex'])
    assert status == 0, err
    assert 'recovered 5 messages' in out and target.read_text() == 'keep me\n'
    assert (bag / 'metadata.yaml').is_file() and not (bag / 'metadata.yaml').is_symlink()
    assert [m.log_time for m in BagReader(str(bag)).messages()] == [
        T0 + i * 1_000_000 for i in range(5)]


# ---------------------------------------------------------------- YAML

def test_yaml_aliases_are_refused_in_every_bag_yaml_within_bounded_memory(tmp_path):
    """Aliases in metadata.yaml, custom_data, a channel's QoS or the rosbag2 record: one line."""
    bags = []
    top = _metadata_yaml(tmp_path / 'top', ['top_0.mcap'], f'  extra: {_laughs()}\n')
    _good(top / 'top_0.mcap')
    custom = _metadata_yaml(tmp_path / 'custom', ['custom_0.mcap'],
                            f'  custom_data: {_laughs()}\n')
    _good(custom / 'custom_0.mcap')
    qos = Channel(id=1, topic='/orientation', message_encoding='cdr', schema_id=1,
                  metadata={'offered_qos_profiles': _laughs()})
    _good(tmp_path / 'qos' / 'qos_0.mcap', channels=(qos,))
    _good(tmp_path / 'record' / 'record_0.mcap',
          metadata=[('rosbag2', {'serialized_metadata': _laughs()})])
    bags = [top, custom, tmp_path / 'qos', tmp_path / 'record']
    # --reindex of the last rewrites metadata.yaml without reading the record: not listed.
    argvs = [['info', str(bag)] for bag in bags] + [['info', str(bag), '--reindex']
                                                    for bag in bags[:3]]
    argvs.append(['info', str(tmp_path / 'record' / 'record_0.mcap')])
    argvs += [['plot', str(bag), '-o', str(tmp_path / 'out')] for bag in bags[:3]]
    for argv, result in zip(argvs, _in_child(argvs, timeout=60)):
        _one_line(result, argv[0], 'YAML aliases are not read', "'*l")


def test_deep_or_long_yaml_is_refused_before_it_is_composed(tmp_path, capsys):
    """3000-deep nesting and over-long YAML in each bag YAML give one line, no RecursionError."""
    deep = _metadata_yaml(tmp_path / 'deep', ['deep_0.mcap'], f'  extra: {_deep()}\n')
    _good(deep / 'deep_0.mcap')
    qos = Channel(id=1, topic='/orientation', message_encoding='cdr', schema_id=1,
                  metadata={'offered_qos_profiles': _deep()})
    _good(tmp_path / 'qos' / 'qos_0.mcap', channels=(qos,))
    _good(tmp_path / 'record' / 'record_0.mcap',
          metadata=[('rosbag2', {'serialized_metadata': _deep()})])
    # --reindex rewrites metadata.yaml without reading the rosbag2 record.
    for argv in (['info', str(deep)], ['info', str(deep), '--reindex'],
                 ['info', str(tmp_path / 'qos')], ['info', str(tmp_path / 'qos'), '--reindex'],
                 ['info', str(tmp_path / 'record')],
                 ['info', str(tmp_path / 'record' / 'record_0.mcap')]):
        _refused(capsys, argv, 'YAML nesting must be at most 64 levels deep')
    with pytest.raises(BagError, match='YAML nesting'):
        BagReader(str(tmp_path / 'qos'))

    long = _metadata_yaml(tmp_path / 'long', ['long_0.mcap'],
                          '  # ' + 'x' * (5 * MiB) + '\n')
    _good(long / 'long_0.mcap')
    _refused(capsys, ['info', str(long)], 'metadata.yaml', f'at most {4 * MiB} bytes')
    wide = Channel(id=1, topic='/orientation', message_encoding='cdr', schema_id=1,
                   metadata={'offered_qos_profiles': '- {history: ' + 'x' * (2 * MiB) + '}'})
    _good(tmp_path / 'wide' / 'wide_0.mcap', channels=(wide,))
    _refused(capsys, ['info', str(tmp_path / 'wide')], "channel '/orientation'",
             f'YAML text must be at most {MiB} characters, got {2 * MiB + 13}')


# ---------------------------------------------------------------- compression bombs

def test_compression_bombs_are_refused_before_they_inflate(tmp_path, bomb):
    """A chunk of 2.6 GB of zeros in 80 KB: refused in one line under a 512 MiB limit."""
    declared = _chunk([], 'zstd', data=bomb, uncompressed_size=BOMB_BYTES,
                      uncompressed_crc=0)
    noise = random.Random(5).randbytes(600_000)
    absolute = _chunk([], 'zstd', data=noise, uncompressed_size=BOMB_BYTES, uncompressed_crc=0)
    ratio = _chunk([], 'zstd', data=bomb, uncompressed_size=256 * MiB, uncompressed_crc=0)
    lying = _chunk([], 'zstd', data=bomb, uncompressed_size=1000, uncompressed_crc=0)
    lz4_lying = _chunk([], 'lz4', inner=bytes(64 * MiB), uncompressed_size=1000,
                       uncompressed_crc=0)
    good = _chunk([_message(i) for i in range(5)])
    cases = {'declared': (declared, f'at most {1000 * len(bomb)} bytes (1000 times its '
                                    f'{len(bomb)} stored bytes, at most {512 * MiB}), got '
                                    f'{BOMB_BYTES}'),
             'absolute': (absolute, f'uncompressed size must be at most {512 * MiB} bytes'),
             'ratio': (ratio, f'1000 times its {len(bomb)} stored bytes'),
             'lying': (lying, 'zstd chunk that does not inflate to its 1000 bytes'),
             'lz4': (lz4_lying, 'lz4 chunk that does not inflate to its 1000 bytes')}
    argvs, expected = [], []
    for name, (chunk, fragment) in cases.items():
        # Without a summary (a killed run) info scans the chunks; with one, plot reads them.
        _mcap(tmp_path / f'{name}_scan' / 'bag_0.mcap', [good, chunk], summary=False)
        _mcap(tmp_path / f'{name}_indexed' / 'bag_0.mcap', [good, chunk])
        for argv in (['info', str(tmp_path / f'{name}_scan')],
                     ['plot', str(tmp_path / f'{name}_scan'), '-o', str(tmp_path / 'out')],
                     ['plot', str(tmp_path / f'{name}_indexed'), '-o', str(tmp_path / 'out')]):
            argvs.append(argv)
            expected.append(fragment)
    for argv, fragment, result in zip(argvs, expected, _in_child(argvs, timeout=90)):
        line = _one_line(result, argv[0], 'at byte', fragment)
        assert 'end of file' not in line and 'cut short' not in line


def test_messages_stream_a_chunk_at_a_time_from_a_cut_file(tmp_path):
    """700 chunks of 1 MB each read within 512 MiB: the reader never lists them all."""
    data = bytes(1_000_000)
    chunks = [_chunk([Message(channel_id=1, sequence=i, log_time=T0 + i, publish_time=T0 + i,
                              data=data)], 'zstd') for i in range(700)]
    bag = tmp_path / 'big'
    _mcap(bag / 'big_0.mcap', chunks, cut=True)
    (read, shown) = _in_child([['read', str(bag)], ['info', str(bag)]])
    assert read[:2] == (0, '700 True\n'), read
    assert shown[0] == 0 and 'Messages:          700\n' in shown[1], shown


def test_chunks_overlapping_in_time_are_held_within_a_bound(tmp_path, monkeypatch):
    """Chunks read together because they overlap in time may not hold more than the bound."""
    chunks = [_chunk([Message(channel_id=1, sequence=i, log_time=T0 + (0 if j == 0 else 10),
                              publish_time=T0, data=bytes(MiB // 2)) for j in range(2)])
              for i in range(6)]
    _mcap(tmp_path / 'overlap.mcap', chunks)
    assert len(list(BagReader(str(tmp_path / 'overlap.mcap')).messages())) == 12
    monkeypatch.setattr(bag_reader, 'MAX_LOADED_BYTES', 3 * MiB)
    with pytest.raises(BagError, match='chunks overlapping in time must hold at most'):
        list(BagReader(str(tmp_path / 'overlap.mcap')).messages())


# ---------------------------------------------------------------- corrupt chunks

def _raw_chunk(data_length, data=b'\0' * 16):
    """Return a chunk record whose data length field says `data_length`."""
    body = struct.pack('<QQQII', T0, T0, len(data), 0, 0) + struct.pack('<Q', data_length) + data
    return struct.pack('<BQ', 0x06, len(body)) + body


def test_corrupt_chunks_give_one_line_in_info_and_plot(tmp_path, capsys):
    """Cut, overflowing, garbled chunks and undefined channels: one line, never a traceback."""
    rng = random.Random(20261212)
    messages = [_message(i) for i in range(5)]
    inner = _bytes(*messages)
    garbage = bytes(rng.randrange(256) for _ in range(4000))
    cut_zstd = zstandard.ZstdCompressor().compress(inner)
    cut_lz4 = lz4.frame.compress(inner)
    cases = {
        'cut_zstd': (_chunk(messages, 'zstd', data=cut_zstd[:len(cut_zstd) // 2]),
                     'zstd chunk that does not inflate'),
        'cut_lz4': (_chunk(messages, 'lz4', data=cut_lz4[:len(cut_lz4) // 2]),
                    'lz4 chunk that does not inflate'),
        'huge_size': (_chunk(messages, 'zstd', uncompressed_size=2 ** 64 - 1),
                      'uncompressed size must be at most'),
        'huge_data': (_raw_chunk(2 ** 64 - 1), 'overrunning the'),
        'garbage': (_chunk(messages, inner=garbage), 'corrupt MCAP record at byte'),
        'crc': (_chunk(messages, uncompressed_crc=1), 'CRC does not match'),
        'channel': (_chunk([_message(0, channel_id=7)]),
                    'a message on channel id 7, which no channel record defines'),
        'compression': (Chunk(compression='brotli', data=inner, message_start_time=T0,
                              message_end_time=T0 + 4_000_000, uncompressed_crc=0,
                              uncompressed_size=len(inner)), "chunk compression 'brotli'"),
    }
    argvs, expected = [], []
    for name, (chunk, fragment) in cases.items():
        _mcap(tmp_path / f'{name}_scan' / 'bag_0.mcap', [chunk], summary=False)
        argvs += [['info', str(tmp_path / f'{name}_scan')],
                  ['plot', str(tmp_path / f'{name}_scan'), '-o', str(tmp_path / 'out')]]
        expected += [fragment, fragment]
        if not isinstance(chunk, bytes):
            _mcap(tmp_path / f'{name}_indexed' / 'bag_0.mcap', [chunk])
            argvs.append(['plot', str(tmp_path / f'{name}_indexed'), '-o',
                          str(tmp_path / 'out')])
            expected.append(fragment)
    for argv, fragment, result in zip(argvs, expected, run_cli_batch(argvs)):
        _one_line(result, argv[0], fragment)
    with pytest.raises(BagError, match='channel id 7'):
        list(BagReader(str(tmp_path / 'channel_indexed')).messages())


def test_a_record_claiming_the_whole_address_space_ends_the_readable_part(tmp_path, capsys):
    """A chunk record of length 2**64 - 1 after a good chunk: read up to it, say where."""
    good = _chunk([_message(i) for i in range(5)])
    path = _mcap(tmp_path / 'bag' / 'bag_0.mcap', [good, struct.pack('<BQ', 0x06, 2 ** 64 - 1)
                                                   + b'\0' * 64], summary=False)
    status, out, err = _run(capsys, ['info', str(tmp_path / 'bag')])
    assert status == 0 and not err, err
    end = len(MAGIC) + len(_bytes(Header(profile='ros2', library='test'), SCHEMA, CHANNEL,
                                  good))
    assert 'Messages:          5\n' in out
    assert f'read up to its last complete chunk, {end} of {path.stat().st_size} bytes' in out


# ---------------------------------------------------------------- metadata.yaml values

def test_malformed_metadata_yaml_values_give_one_line(tmp_path, capsys):
    """Explicit bad values in metadata.yaml are refused in one line or flagged, never a crash."""
    def bag(name, files, extra=''):
        path = _metadata_yaml(tmp_path / name, files, extra)
        _good(path / 'good.mcap')
        return str(path)

    _refused(capsys, ['info', bag('number', [1])], 'relative_file_paths[0]',
             'must be a file name relative to the bag directory, got 1')
    scalar = bag('scalar', ['good.mcap'])
    text = (pathlib.Path(scalar) / 'metadata.yaml').read_text()
    (pathlib.Path(scalar) / 'metadata.yaml').write_text(
        text.replace('["good.mcap"]', '5'))
    _refused(capsys, ['info', scalar], 'relative_file_paths must be a list of file names')
    _refused(capsys, ['info', bag('deep', [], f'  relative_file_paths_x: {_deep()}\n'),
                      '--reindex'], 'YAML nesting must be at most 64')
    for argv in (['info', bag('custom', ['good.mcap'], '  custom_data: 5\n')],
                 ['info', bag('custom2', ['good.mcap'], '  custom_data: 5\n'), '--reindex']):
        _refused(capsys, argv, "custom_data must map names to strings, got '5'")
    _refused(capsys, ['info', bag('distro', ['good.mcap'], '  ros_distro: [a, b]\n')],
             'ros_distro must be a name')
    _refused(capsys, ['info', bag('loop', ['good.mcap'], '  custom_data: &a {x: *a}\n'),
                      '--reindex'], 'YAML aliases are not read', "'*a'")

    counts = bag('counts', ['good.mcap'], '  topics_with_message_count: [1]\n')
    status, out, err = _run(capsys, ['info', counts])
    assert status == 0 and not err
    assert 'Warning: metadata.yaml topics_with_message_count is not a list of topics' in out
    status, out, err = _run(capsys, ['info', counts, '--reindex'])
    assert status == 0 and not err and 'Warning' not in out and 'Messages:          5' in out


# ---------------------------------------------------------------- files that are not files

def test_entries_that_are_not_regular_files_are_refused_without_blocking(tmp_path):
    """A dangling link, a link loop, a directory or a FIFO named *.mcap: one line, no hang."""
    bags = {}
    for kind in ('dangling', 'loop', 'directory', 'fifo', 'listed_fifo', 'fifo_yaml'):
        bag = tmp_path / kind
        _good(bag / 'a.mcap')
        bags[kind] = bag
    (bags['dangling'] / 'x.mcap').symlink_to(bags['dangling'] / 'gone.mcap')
    (bags['loop'] / 'x.mcap').symlink_to(bags['loop'] / 'y.mcap')
    (bags['loop'] / 'y.mcap').symlink_to(bags['loop'] / 'x.mcap')
    (bags['directory'] / 'x.mcap').mkdir()
    os.mkfifo(bags['fifo'] / 'x.mcap')
    os.mkfifo(bags['listed_fifo'] / 'x.bin')
    _metadata_yaml(bags['listed_fifo'], ['a.mcap', 'x.bin'])
    os.mkfifo(bags['fifo_yaml'] / 'metadata.yaml')
    expected = {'dangling': 'got a dangling symlink', 'loop': 'got a symlink loop',
                'directory': 'must be a regular file, got a directory',
                'fifo': 'must be a regular file, got a FIFO',
                'listed_fifo': "relative_file_paths[1] 'x.bin': must be a regular file, got a "
                               'FIFO',
                'fifo_yaml': 'metadata.yaml: must be a regular file, got a FIFO'}
    argvs, fragments = [], []
    for kind, bag in bags.items():
        for argv in (['info', str(bag)], ['info', str(bag), '--reindex'],
                     ['plot', str(bag), '-o', str(tmp_path / 'out')]):
            argvs.append(argv)
            fragments.append(expected[kind])
    for argv, fragment, result in zip(argvs, fragments, run_cli_batch(argvs, timeout=60)):
        _one_line(result, argv[0], fragment)


# ---------------------------------------------------------------- split bags

def test_reindex_of_one_file_of_a_split_bag_is_refused(tmp_path, capsys):
    """--reindex FILE keeps the metadata.yaml of a bag of several files; a lone file is fine."""
    split = _metadata_yaml(tmp_path / 'split', ['a.mcap', 'b.mcap'])
    _good(split / 'a.mcap')
    _good(split / 'b.mcap')
    before = (split / 'metadata.yaml').read_text()
    _refused(capsys, ['info', str(split / 'a.mcap'), '--reindex'],
             'must be of a bag of that file alone, got a metadata.yaml listing 2 files')
    assert (split / 'metadata.yaml').read_text() == before
    assert BagReader(str(split)).message_count == 10

    lone = _metadata_yaml(tmp_path / 'lone', ['a.mcap'])
    _good(lone / 'a.mcap')
    status, out, err = _run(capsys, ['info', str(lone / 'a.mcap'), '--reindex'])
    assert status == 0 and 'wrote' in out, err


def test_a_file_listed_twice_is_refused(tmp_path, capsys):
    """The same file named twice (after resolving) would count its messages twice."""
    for name, files in (('twice', ['a.mcap', 'a.mcap']), ('dotted', ['a.mcap', './a.mcap']),
                        ('linked', ['a.mcap', 'b.mcap'])):
        bag = _metadata_yaml(tmp_path / name, files)
        _good(bag / 'a.mcap')
        if name == 'linked':
            (bag / 'b.mcap').symlink_to('a.mcap')
        for argv in (['info', str(bag)], ['info', str(bag), '--reindex'],
                     ['plot', str(bag), '-o', str(tmp_path / 'out')]):
            _refused(capsys, argv, 'relative_file_paths[1]', 'must name each file once',
                     '(as relative_file_paths[0])')


# ---------------------------------------------------------------- terminal control

def test_info_escapes_control_characters_from_the_bag(tmp_path):
    """Topic, type and metadata record text cannot clear the terminal or forge a line."""
    topic = '/evil\x1b[2J\nForged: line/orientation'
    schema = Schema(id=1, name='pkg/msg/T\x07ype\r', encoding='ros2msg', data=b'')
    channel = Channel(id=1, topic=topic, message_encoding='cdr\x1b]0;x\x07', metadata={},
                      schema_id=1)
    path = _mcap(tmp_path / 'evil\x1b.mcap', [_chunk([_message(0)])], channels=(channel,),
                 schemas=(schema,),
                 metadata=[('run\x1bc', {'key\n': 'value\x1b[31m\nForged: too', 'ok': 'ünï'})])
    text = info(str(path))
    assert not any(char in text for char in '\x1b\x07\r')
    assert not any(line.startswith('Forged') for line in text.split('\n'))
    assert ('Topic: /evil\\x1b[2J\\nForged: line/orientation | Type: pkg/msg/T\\x07ype\\r'
            in text)
    assert 'Metadata run\\x1bc:' in text and 'value\\x1b[31m\\nForged: too' in text
    assert 'ok    : ünï' in text and 'evil\\x1b.mcap' in text
    assert BagReader(str(path)).topics[topic].type == 'pkg/msg/T\x07ype\r'
