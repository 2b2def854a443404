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
import re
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
from orient_traj.bag.metadata import (bag_metadata, dump_yaml, parse_metadata_yaml,
                                      write_metadata_yaml)
from orient_traj.bag.reader import BagReader
from orient_traj.cli import main
import pytest
from rclpy.serialization import serialize_message
from support import run_cli_batch
import yaml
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


# ---------------------------------------------------------------- what messages and records cost

def _padded_zstd(blocks, size):
    """
    Compress `blocks` (`size` bytes in all) as one zstd frame, without making them at once.

    A skippable frame pads the result to a thousandth of `size`, so that the chunk keeps
    within the reader's inflation ratio: only the other bounds can refuse it.

    """
    compressor = zstandard.ZstdCompressor(level=1).compressobj()
    data = b''.join([compressor.compress(block) for block in blocks] + [compressor.flush()])
    pad = max(0, size // 1000 + 1 - len(data))
    return data + struct.pack('<II', 0x184D2A50, pad) + bytes(pad)


def _zstd_chunk(blocks, size):
    return Chunk(compression='zstd', data=_padded_zstd(blocks, size), message_start_time=T0,
                 message_end_time=T0, uncompressed_crc=0, uncompressed_size=size)


def _empty_messages(count):
    one = _bytes(Message(channel_id=1, sequence=0, log_time=T0, publish_time=T0, data=b''))
    return one, count * len(one)


def test_each_message_held_counts_beyond_its_bytes(tmp_path, monkeypatch):
    """Empty messages are not free: 3000 of them (93 KB) break a bound of 1 MiB held at once."""
    monkeypatch.setattr(bag_reader, 'MAX_LOADED_BYTES', MiB)
    for count, refused in ((1000, False), (3000, True)):
        one, size = _empty_messages(count)
        chunk = _chunk([], inner=one * count)
        scanned = _mcap(tmp_path / f'scan{count}.mcap', [chunk], summary=False)
        indexed = _mcap(tmp_path / f'indexed{count}.mcap', [chunk], count=count)
        if not refused:
            assert BagReader(str(scanned)).message_count == count
            assert len(list(BagReader(str(indexed)).messages())) == count
            continue
        fragment = (f'chunk at byte 197: chunks overlapping in time must hold at most {MiB} '
                    'bytes of messages at once (each message counted with 512 more), got more')
        with pytest.raises(BagError, match=re.escape(fragment)):
            BagReader(str(scanned))
        with pytest.raises(BagError, match='each message counted with 512 more'):
            list(BagReader(str(indexed)).messages())


def test_a_chunk_of_millions_of_empty_messages_is_refused_within_bounded_memory(tmp_path):
    """A 0.5 MB chunk inflating to 17 million empty messages: one line under 1.5 GiB."""
    one, size = _empty_messages(500 * MiB // 31)
    count = size // len(one)
    per = 2 ** 21
    chunk = _zstd_chunk((one * min(per, count - start) for start in range(0, count, per)), size)
    _mcap(tmp_path / 'scan' / 'bag_0.mcap', [chunk], summary=False)
    _mcap(tmp_path / 'indexed' / 'bag_0.mcap', [chunk], count=count)
    argvs = [['info', str(tmp_path / 'scan')],
             ['plot', str(tmp_path / 'indexed'), '-o', str(tmp_path / 'out')]]
    for argv, result in zip(argvs, _in_child(argvs, headroom=1536 * MiB, timeout=240)):
        _one_line(result, argv[0], 'bag_0.mcap: chunk at byte 197: chunks overlapping in time '
                  f'must hold at most {2 ** 30} bytes of messages at once (each message '
                  'counted with 512 more)')


def _schema_head(schema_id, size):
    """Return the bytes of a schema record of `size` bytes of data, up to that data."""
    name, encoding = b'x', b'ros2msg'
    length = 2 + 4 + len(name) + 4 + len(encoding) + 4 + size
    return (struct.pack('<BQHI', 0x03, length, schema_id, len(name)) + name
            + struct.pack('<I', len(encoding)) + encoding + struct.pack('<I', size))


def _schema_chunk(schema_id, size):
    """Return a zstd chunk holding one schema record of `size` zero bytes of data."""
    head = _schema_head(schema_id, size)
    block = 64 * MiB
    blocks = [head] + [bytes(min(block, size - start)) for start in range(0, size, block)]
    return _zstd_chunk(blocks, len(head) + size)


def test_schemas_in_chunks_are_refused_before_they_are_kept_within_bounded_memory(tmp_path):
    """Eight 0.5 MB chunks of a 500 MiB schema each: the first is refused in one line."""
    _mcap(tmp_path / 'huge' / 'bag_0.mcap', [_schema_chunk(10 + i, 500 * MiB) for i in range(8)],
          summary=False)
    argvs = [['info', str(tmp_path / 'huge')],
             ['plot', str(tmp_path / 'huge'), '-o', str(tmp_path / 'out')]]
    for argv, result in zip(argvs, _in_child(argvs, headroom=1024 * MiB, timeout=120)):
        _one_line(result, argv[0], 'schema record at byte 0 (in the chunk at byte 197): must be '
                  f'at most {4 * MiB} bytes, got {500 * MiB + 22}')


def test_schema_and_channel_records_kept_are_bounded_one_by_one_and_in_all(tmp_path, capsys):
    """A long schema or channel anywhere in the file, or 70 MiB of schemas in chunks: one line."""
    long_schema = Schema(id=1, name=TYPE, encoding='ros2msg', data=bytes(5 * MiB))
    wide = Channel(id=1, topic='/orientation', message_encoding='cdr', schema_id=1,
                   metadata={'x': 'y' * (5 * MiB)})
    cases = []
    for name, options, length in (
            ('schema', {'schemas': (long_schema,)}, 5 * MiB + 14 + len(TYPE) + 7),
            ('channel', {'channels': (wide,)}, 5 * MiB + 28 + len('/orientation'))):
        for summary in (True, False):  # in the summary, or before the chunks when scanning
            bag = tmp_path / f'{name}{summary}'
            _mcap(bag / 'bag_0.mcap', [_chunk([_message(0)])], summary=summary, **options)
            cases.append((bag, (f'bag_0.mcap: {name} record at byte ',
                                f': must be at most {4 * MiB} bytes, got {length}')))
    many = _mcap(tmp_path / 'many' / 'bag_0.mcap',
                 [_schema_chunk(10 + i, 3 * MiB + MiB // 2) for i in range(20)], summary=False)
    cases.append((many.parent, (
        'schema record at byte 0 (in the chunk at byte', 'the schema and channel records of a '
        f'bag must hold at most {64 * MiB} bytes in all (each counted with 512 more), got more')))
    for bag, fragments in cases:
        for argv in (['info', str(bag)], ['plot', str(bag), '-o', str(tmp_path / 'out')]):
            _refused(capsys, argv, *fragments)


def test_channels_sharing_a_long_schema_hold_its_text_once(tmp_path):
    """2000 channels of one 3 MiB schema read within 512 MiB (a text each would take 6 GB)."""
    schema = Schema(id=1, name=TYPE, encoding='ros2msg', data=b'#' * (3 * MiB))
    channels = [Channel(id=i, topic=f'/t{i}', message_encoding='cdr', metadata={}, schema_id=1)
                for i in range(1, 2001)]
    inner = _bytes(schema, *channels)
    chunk = _zstd_chunk([inner], len(inner))
    bag = tmp_path / 'shared'
    _mcap(bag / 'bag_0.mcap', [chunk], summary=False, channels=(), schemas=())
    (result,) = _in_child([['info', str(bag)]], timeout=120)
    status, out, err = result
    assert status == 0 and 'Traceback' not in err, err
    assert out.count(f'| Type: {TYPE} |') == 2000, out[-2000:]


# ---------------------------------------------------------------- integers and values in YAML

def test_over_long_integers_in_bag_yaml_give_one_line_naming_the_file_and_field(
        tmp_path, capsys):
    """5000-digit, hex and base-60 integers and a 13th month: one line, never a ValueError."""
    big = '9' * 5000
    rule = 'YAML integers must be at most 100 characters long, got'
    top = _metadata_yaml(tmp_path / 'top', ['bag_0.mcap'], f'  message_count: {big}\n')
    _good(top / 'bag_0.mcap')
    base60 = _metadata_yaml(tmp_path / 'base60', ['bag_0.mcap'],
                            '  message_count: ' + ':'.join(['59'] * 3000) + '\n')
    _good(base60 / 'bag_0.mcap')
    date = _metadata_yaml(tmp_path / 'date', ['bag_0.mcap'], '  custom_data: {a: 2001-13-01}\n')
    _good(date / 'bag_0.mcap')
    for bag, fragment in ((top, f'message_count: {rule} 5000'),
                          (base60, f'message_count: {rule} 8999'),
                          (date, 'YAML values must be what their tags say, got ValueError: '
                                 'month must be in 1..12')):
        for argv in (['info', str(bag)], ['info', str(bag), '--reindex'],
                     ['plot', str(bag), '-o', str(tmp_path / 'out')]):
            line = _refused(capsys, argv, f'{bag}/metadata.yaml', fragment)
            assert len(line) < 300, line
        if bag != date:
            assert 'line 5: rosbag2_bagfile_information.message_count' in line, line
    for name, qos, length in (('decimal', f'- depth: {big}\n', 5000),
                              ('hex', '- history: 1\n  depth: 0x' + 'f' * 300 + '\n', 302)):
        channel = Channel(id=1, topic='/orientation', message_encoding='cdr', schema_id=1,
                          metadata={'offered_qos_profiles': qos})
        _good(tmp_path / name / 'bag_0.mcap', channels=(channel,))
        for argv in (['info', str(tmp_path / name)], ['info', str(tmp_path / name), '--reindex'],
                     ['plot', str(tmp_path / name), '-o', str(tmp_path / 'out')]):
            _refused(capsys, argv, "bag_0.mcap: channel '/orientation': offered_qos_profiles, "
                     f'line {qos.count(chr(10))}: [0].depth: {rule} {length}')
    _good(tmp_path / 'record.mcap', metadata=[('rosbag2', {
        'serialized_metadata': f'rosbag2_bagfile_information:\n  ros_distro: {big}\n'})])
    _refused(capsys, ['info', str(tmp_path / 'record.mcap')],
             'record.mcap: metadata record rosbag2: serialized_metadata, line 2: '
             f'rosbag2_bagfile_information.ros_distro: {rule} 5000')


# ---------------------------------------------------------------- metadata.yaml written back

HOSTILE_STRINGS = ['a\nb', 'x: 1\n  storage_identifier: sqlite3\n  zz:\n    - q', '/a\x85b',
                   '/a\x7fb', 'x: y', 'x #y', '#x', ' lead', 'trail ', '\tx', 'ünï € 😀',
                   '\u2028\u2029', '\ufeffx', '\x00\x1b[2J\r\x9f', '"\'\\', '', 'yes', '~',
                   '1.5', '12', '- a', '{a: 1}', '[1]', '&a', '*a', '!x', '%x', '@x', '`x',
                   '|', '>', '?', ':', '-', ',', 'k' * 2000]


def test_metadata_yaml_reads_back_every_string_it_writes(tmp_path):
    """Keys and values with line breaks, U+0085, DEL, ': ', '#', spaces or unicode round-trip."""
    value = {'keys': {text: text for text in HOSTILE_STRINGS}, 'values': HOSTILE_STRINGS,
             'nested': [[1, ['a\nb']], {}, [], [{'x\n': {'y: 1': ['z']}}]]}
    assert yaml.safe_load(dump_yaml(value)) == value
    topics = [{'name': text, 'type': text, 'offered_qos_profiles': [{text: text}],
               'type_description_hash': text, 'message_count': 1} for text in HOSTILE_STRINGS]
    metadata = bag_metadata([('bag_0.mcap', T0, T0, 1)], topics, ros_distro='x: y\nz',
                            custom_data={text: text for text in HOSTILE_STRINGS})
    write_metadata_yaml(str(tmp_path), metadata)
    raw = (tmp_path / 'metadata.yaml').read_bytes()
    assert parse_metadata_yaml(raw, 'metadata.yaml', str(tmp_path)) == metadata


def test_reindex_of_hostile_names_reads_back_the_same_names(tmp_path, capsys):
    """--reindex of topics and QoS keys that break YAML lines writes what reads back the same."""
    topics = ['/a\x85b', '/a\x7fb', '/x\n  storage_identifier: sqlite3', '/ünï #x', '/y: z']
    injected = 'x: 1\n  storage_identifier: sqlite3\n  zz:\n    - topic_metadata:\n        q'
    qos = '- ' + json.dumps({'history': 'keep_last', 'depth': 10, injected: 1})
    channels = [Channel(id=i + 1, topic=topic, message_encoding='cdr', schema_id=1,
                        metadata={'offered_qos_profiles': qos}) for i, topic in enumerate(topics)]
    bag = tmp_path / 'bag'
    _good(bag / 'bag_0.mcap', channels=tuple(channels))
    status, out, err = _run(capsys, ['info', str(bag), '--reindex'])
    assert status == 0 and not err, err
    reader = BagReader(str(bag))
    written = reader.metadata_yaml
    assert written['storage_identifier'] == 'mcap' and 'zz' not in written
    assert [entry['topic_metadata']['name'] for entry in written['topics_with_message_count']
            ] == topics == list(reader.topics)
    assert all(entry['topic_metadata']['offered_qos_profiles'] == [
        {'history': 'keep_last', 'depth': 10, injected: 1}]
        for entry in written['topics_with_message_count'])
    status, out, err = _run(capsys, ['info', str(bag)])
    assert status == 0 and not err and 'Warning' not in out, out


# ---------------------------------------------------------------- chunk indexes that lie

def test_a_chunk_index_that_lies_about_times_is_refused_not_read_out_of_order(tmp_path,
                                                                              capsys):
    """An index placing a chunk 1 s after its messages would reorder them: one line instead."""
    first = _chunk([_message(i) for i in range(5)])
    second = _chunk([_message(i) for i in range(5, 10)])
    out = bytearray(MAGIC + _bytes(Header(profile='ros2', library='test'), SCHEMA, CHANNEL))
    indexes = []
    for chunk, lie in ((first, 10 ** 9), (second, 0)):
        offset = len(out)
        out += _bytes(chunk)
        indexes.append(ChunkIndex(
            chunk_length=len(out) - offset, chunk_start_offset=offset, compression='',
            compressed_size=len(chunk.data), message_end_time=chunk.message_end_time + lie,
            message_index_length=0, message_index_offsets={},
            message_start_time=chunk.message_start_time + lie,
            uncompressed_size=chunk.uncompressed_size))
    out += _bytes(DataEnd(data_section_crc=0))
    start = len(out)
    out += _bytes(SCHEMA, CHANNEL, Statistics(
        attachment_count=0, channel_count=1, channel_message_counts={1: 10}, chunk_count=2,
        message_count=10, message_end_time=T0, message_start_time=T0, metadata_count=0,
        schema_count=1), *indexes)
    out += _bytes(Footer(summary_start=start, summary_offset_start=0, summary_crc=0)) + MAGIC
    bag = tmp_path / 'lying'
    bag.mkdir()
    (bag / 'bag_0.mcap').write_bytes(bytes(out))
    fragment = (f'corrupt MCAP record at byte 197: a message at {T0} ns outside the '
                f'[{T0 + 10 ** 9}, {T0 + 10 ** 9 + 4_000_000}] ns its chunk index gives')
    with pytest.raises(BagError, match=re.escape(fragment)):
        list(BagReader(str(bag)).messages())
    argvs = [['plot', str(bag), '-o', str(tmp_path / 'out')],
             ['replay', str(bag), '--wait', '0', '--report']]
    for argv, result in zip(argvs, run_cli_batch(argvs)):
        _one_line(result, argv[0], fragment)
