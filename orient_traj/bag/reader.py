"""
Read rosbag2 MCAP bags (directory or ``.mcap`` file), whole or cut short by a crash.

``BagReader(path)`` opens a bag directory (its ``metadata.yaml`` names the files; without
one, every ``*.mcap`` in it) or a single ``.mcap`` file, and gives the topics (type, QoS
profiles, type hash, count), the MCAP metadata records, the time range and
``messages()``: ``(topic, type, data, log_time_ns)`` in log-time order, ``data`` being the
serialized bytes as recorded.  A file without its summary (the writer was killed) is read
by scanning its records up to the last complete chunk; ``truncated`` then says so.
Anything else raises a one-line :class:`~orient_traj.bag.errors.BagError`.

A bag is a file we did not write, so before anything is opened or allocated: the files
``metadata.yaml`` names must be regular files inside the bag directory (symlinks resolved),
each once; its YAML (and the QoS YAML of every channel) has no aliases, bounded size and
depth (:mod:`orient_traj.bag.safe_yaml`); every record must fit in its file and every
chunk in its record; a chunk's declared uncompressed size is checked against
:data:`MAX_CHUNK_BYTES` and :data:`MAX_CHUNK_RATIO` before it is inflated, and inflating
stops at that size.  Messages are read one chunk at a time, in log-time order, never all at
once: the messages held at once count their bytes plus :data:`MESSAGE_OVERHEAD` each against
:data:`MAX_LOADED_BYTES`, and a chunk must hold its messages within the times its chunk index
gives.  The schema, channel and metadata records kept are bounded one by one and together
(:mod:`orient_traj.bag.kept`); a metadata record is read once however many index entries
point at it, and not at all by a reader opened with ``metadata=False``.

"""
import collections
from collections.abc import Iterable, Iterator, Mapping
import errno
import glob
import heapq
import io
import os
import stat
import struct
from typing import Any, NamedTuple
import zlib

import lz4.frame
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, Footer, Header, Message, Metadata,
                          MetadataIndex, Schema, Statistics)
from orient_traj.bag import safe_yaml
from orient_traj.bag.errors import BagError
from orient_traj.bag.kept import check_length, Kept, metadata_cost, RECORD_OVERHEAD
from orient_traj.bag.metadata import (MAX_METADATA_YAML_BYTES, METADATA_FILE,
                                      parse_metadata_yaml)
from orient_traj.errors import printable, shown as shown_value, shown_path
import yaml
import zstandard

MAGIC = b'\x89MCAP0\r\n'
#: The most bytes one chunk may inflate to, whatever its compression.
MAX_CHUNK_BYTES = 512 * 2 ** 20
#: The most a chunk may inflate relative to its stored bytes (beyond :data:`MIN_CHUNK_LIMIT`).
MAX_CHUNK_RATIO = 1000
#: A chunk may always inflate to this many bytes.
MIN_CHUNK_LIMIT = 2 ** 20
#: The most message bytes held at once: chunks that overlap in time are read together.
MAX_LOADED_BYTES = 2 ** 30
#: What one message held costs beyond its bytes (its record object and queue entry, about
#: 400 bytes), so that a chunk of millions of empty messages counts as what it takes.
MESSAGE_OVERHEAD = 512
#: The longest ``offered_qos_profiles`` YAML of a channel, in characters.
MAX_QOS_CHARS = 2 ** 20

_HEAD = struct.Struct('<BQ')  # a record's opcode and length
_FOOTER_LENGTH = 20
# A chunk's start and end time, uncompressed size and CRC, and its compression's length.
_CHUNK_HEAD = struct.Struct('<QQQII')
_LONGEST_COMPRESSION = 64
_MESSAGE_HEAD = 22
_READERS = {Opcode.CHANNEL: Channel.read, Opcode.CHUNK_INDEX: ChunkIndex.read,
            Opcode.FOOTER: Footer.read, Opcode.HEADER: Header.read,
            Opcode.METADATA: Metadata.read, Opcode.METADATA_INDEX: MetadataIndex.read,
            Opcode.SCHEMA: Schema.read, Opcode.STATISTICS: Statistics.read}
_KINDS = ((stat.S_ISDIR, 'a directory'), (stat.S_ISFIFO, 'a FIFO'),
          (stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'),
          (stat.S_ISSOCK, 'a socket'))

#: One recorded message: topic name, type name, serialized bytes, log time in ns.
RecordedMessage = NamedTuple('RecordedMessage', [('topic', str), ('type', str), ('data', bytes),
                                                 ('log_time', int)])


class _Block(NamedTuple):
    """Where messages are: a chunk or a message outside any chunk (loose); its time range."""

    offset: int
    start: int
    end: int
    loose: bool


class _Cut(Exception):
    """The file ends inside a record (a crashed writer), or a record overruns its section."""


class _Garbled(Exception):
    """A complete record does not parse; the message says why."""


class TopicInfo:
    """
    What a bag says about one topic.

    Attributes
    ----------
    name, type : str
        Topic and type name (``pkg/msg/Type``).
    serialization_format : str
        The channel's message encoding (``cdr``).
    offered_qos_profiles : list of dict
        rosbag2's QoS entries (``history``, ``depth``, ``reliability``, ...).
    type_hash : str
        ``RIHS01_...`` or ``''``.
    message_count : int
        Readable messages on the topic.
    schema_encoding, schema_text : str
        The channel's schema (``ros2msg`` and the full definition).
    channel_metadata : dict of str to str
        The MCAP channel's metadata as recorded.

    """

    def __init__(self, name: str, type_name: str, serialization_format: str,
                 qos: list[dict[str, Any]], type_hash: str, schema_encoding: str,
                 schema_text: str, channel_metadata: Mapping[str, str]):
        self.name = name
        self.channel_metadata = dict(channel_metadata)
        self.type = type_name
        self.serialization_format = serialization_format
        self.offered_qos_profiles = qos
        self.type_hash = type_hash
        self.schema_encoding = schema_encoding
        self.schema_text = schema_text
        self.message_count = 0

    def __repr__(self) -> str:
        return f'TopicInfo({self.name!r}, {self.type!r}, count={self.message_count})'


def _parse_qos(path, channel):
    text = channel.metadata.get('offered_qos_profiles', '')
    if not text:
        return []
    name = f'{path}: channel {shown_value(channel.topic)}: offered_qos_profiles'
    try:
        profiles = safe_yaml.load(text, name, MAX_QOS_CHARS)
    except yaml.YAMLError:
        profiles = None
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise BagError(f'{name}: must be a YAML list of profiles, got {text[:60]!r}')
    return profiles


def _kind(mode):
    return next((what for test, what in _KINDS if test(mode)), 'not a regular file')


def open_regular(path: str, shown: str | None = None) -> io.BufferedReader:
    """
    Open `path` for reading in binary if it is a regular file; never block on a FIFO.

    Parameters
    ----------
    path : str
        The file.
    shown : str, optional
        How to name it in the message (default: `path`).

    Returns
    -------
    io.BufferedReader
        The open file.

    Raises
    ------
    BagError
        If it is a directory, a FIFO, a device or a socket.

    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise BagError(f'{shown or path}: must be a regular file, got {_kind(mode)}')
        return os.fdopen(fd, 'rb')
    except BaseException:
        os.close(fd)
        raise


def _check_file(path, shown):
    """Refuse before opening it a bag file that is no regular file (a FIFO would block)."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        what = ('a symlink loop' if os.path.islink(path) and err.errno == errno.ELOOP
                else 'a dangling symlink' if os.path.islink(path) else err.strerror)
        raise BagError(f'{shown}: must be a readable regular file, got {what}') from err
    if not stat.S_ISREG(mode):
        raise BagError(f'{shown}: must be a regular file, got {_kind(mode)}')


def _inside(root, name, where):
    """Return the real path of bag file `name` if it stays inside the bag directory `root`."""
    if not isinstance(name, str) or not name or '\0' in name:
        raise BagError(f'{where}: must be a file name relative to the bag directory, got '
                       f'{name!r}')
    if os.path.isabs(name):
        raise BagError(f'{where}: must be relative to the bag directory, not absolute, got '
                       f'{name!r}')
    real = os.path.realpath(os.path.join(root, name))
    if real == root or os.path.commonpath([root, real]) != root:
        raise BagError(f'{where}: must stay inside the bag directory (symlinks resolved), got '
                       f'{name!r}')
    return real


def _read_metadata_yaml(path, root):
    """Return ``rosbag2_bagfile_information`` of bag `path`, or None if absent or unreadable."""
    yaml_path = os.path.join(path, METADATA_FILE)
    if not os.path.lexists(yaml_path):
        return None
    real = _inside(root, METADATA_FILE, yaml_path)
    _check_file(yaml_path, yaml_path)
    with open_regular(real, yaml_path) as stream:
        raw = stream.read(MAX_METADATA_YAML_BYTES + 1)
    return parse_metadata_yaml(raw, yaml_path, path)


def resolve_bag(path: str) -> tuple[list[tuple[str, str]], dict[str, Any] | None]:
    """
    Return the files of a bag and its ``metadata.yaml``, checking each file but opening none.

    Parameters
    ----------
    path : str
        A bag directory or an ``.mcap`` file (absolute).

    Returns
    -------
    files : list of (str, str)
        Each file as shown (the bag directory joined with its name) and its real path.
    info : dict or None
        ``rosbag2_bagfile_information`` of ``metadata.yaml``, if it is readable.

    Raises
    ------
    BagError
        For a path that is no bag, a file name that leaves the bag or is listed twice, a
        file that is not regular, a hostile or malformed ``metadata.yaml``.

    """
    if os.path.isfile(path):
        return [(path, path)], None
    if not os.path.isdir(path):
        raise BagError(f'{path}: no such bag: not a directory or an .mcap file')
    root = os.path.realpath(path)
    yaml_path = os.path.join(path, METADATA_FILE)
    info = _read_metadata_yaml(path, root)
    if info is not None:
        files: list[tuple[str, str, str]] = []
        seen: dict[str, int] = {}
        for index, name in enumerate(info['relative_file_paths']):
            where = f'{yaml_path}: relative_file_paths[{index}]'
            real = _inside(root, name, where)
            if real in seen:
                raise BagError(f'{where}: must name each file once, got {name!r} again (as '
                               f'relative_file_paths[{seen[real]}])')
            seen[real] = index
            files.append((os.path.join(path, name), real, where))
        if all(os.path.lexists(shown) for shown, _, _ in files):
            for shown, _, where in files:
                _check_file(shown, f'{where} {os.path.basename(shown)!r}')
            return [(shown, real) for shown, real, _ in files], info
    found = []
    for shown in sorted(glob.glob(os.path.join(glob.escape(path), '*.mcap'))):
        where = f'{path}: {os.path.basename(shown)!r}'
        real = _inside(root, os.path.basename(shown), where)
        _check_file(shown, where)
        found.append((shown, real))
    if not found:
        raise BagError(f'{path}: not a bag: no readable metadata.yaml and no .mcap file')
    return found, info


def _read(stream, count):
    data = stream.read(count)
    if len(data) != count:
        raise _Cut
    return data


# The opcode MCAP reserves (no record has it): what zero bytes read as.
_RESERVED = 0


def _heads(stream, start, end):
    """Yield the offset, opcode and length of each record from `start` to `end`."""
    offset = start
    while offset < end:
        stream.seek(offset)
        opcode, length = _HEAD.unpack(_read(stream, _HEAD.size))
        if length > end - offset - _HEAD.size:
            raise _Cut
        yield offset, opcode, length
        offset += _HEAD.size + length


def _views(view):
    """Yield the offset, opcode and length of each record of the chunk data `view`."""
    offset = 0
    while offset < len(view):
        if len(view) - offset < _HEAD.size:
            raise _Cut
        opcode, length = _HEAD.unpack_from(view, offset)
        if length > len(view) - offset - _HEAD.size:
            raise _Cut
        yield offset, opcode, length
        offset += _HEAD.size + length


def _parse(opcode, body):
    """Parse a record body with mcap's record classes; a garbled one raises `_Garbled`."""
    stream = ReadDataStream(io.BytesIO(body))
    try:
        if opcode == Opcode.MESSAGE:
            if len(body) < _MESSAGE_HEAD:
                raise _Garbled(f'a message record of {len(body)} bytes, shorter than its '
                               f'{_MESSAGE_HEAD}-byte header')
            return Message.read(stream, len(body))
        # Bytes after the known fields are allowed: MCAP records may grow new fields.
        return _READERS[opcode](stream)
    except (McapError, struct.error, UnicodeDecodeError, ValueError) as err:
        raise _Garbled(f'a {Opcode(opcode).name.lower()} record that does not parse '
                       f'({type(err).__name__})') from err


def _inflate(compression, data, size):
    """Decompress `data` to `size` bytes at most; return None if it is not exactly that."""
    try:
        if compression == 'zstd':
            # Inflated in place, one byte past `size` to see a lie: never a second copy.
            out = bytearray(size + 1)
            filled = 0
            with memoryview(out) as view, \
                    zstandard.ZstdDecompressor().stream_reader(data) as reader:
                while filled <= size:
                    part = reader.readinto(view[filled:])
                    if not part:
                        break
                    filled += part
            del out[filled:]
        else:
            out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    except (zstandard.ZstdError, RuntimeError, ValueError, EOFError):
        return None
    return out if len(out) == size else None


class _File:
    """One MCAP file: its channels, schemas, metadata records and where its messages are."""

    def __init__(self, path, real=None, kept=None, metadata=True):
        self.path = path
        self._real = real or path
        self._kept = kept or Kept()
        self._with_metadata = metadata
        self._sizes: dict[tuple[int, int], int] = {}
        self._metadata_cost = 0
        self._label = shown_path(path)
        self.truncated = False
        self.header = None
        with open_regular(self._real, self._label) as stream:
            self.size = os.fstat(stream.fileno()).st_size
            self.readable_bytes = self.size
            magic = stream.read(len(MAGIC))
            if magic != MAGIC:
                found = 'an empty file' if not magic else f'{magic[:8]!r}'
                raise BagError(f'{self._label}: not an MCAP file: expected the MCAP magic, '
                               f'found {found}')
            if not self._read_summary(stream):
                self._scan(stream)
        if self.header is None:
            raise BagError(f'{self._label}: truncated beyond use: not even the MCAP header is '
                           f'complete ({self.size} bytes)')

    def _clear(self):
        self._kept.definitions -= sum(self._sizes.values())
        self._kept.metadata -= self._metadata_cost
        self._sizes = {}
        self._metadata_cost = 0
        self.schemas = {}
        self.channels = {}
        self.metadata = {}
        self.counts: collections.Counter[int] = collections.Counter()
        self.start = None
        self.end = None
        self.blocks = []

    def _corrupt(self, offset, why):
        return BagError(f'{self._label}: corrupt MCAP record at byte {offset}: {why}')

    def _overloaded(self, offset):
        return BagError(
            f'{self._label}: chunk at byte {offset}: chunks overlapping in time must hold at '
            f'most {MAX_LOADED_BYTES} bytes of messages at once (each message counted with '
            f'{MESSAGE_OVERHEAD} more), got more')

    def _record_at(self, stream, offset, opcode, end):
        """Read and parse the one record of `opcode` at `offset`, which must end by `end`."""
        if not len(MAGIC) <= offset < end:
            raise _Cut
        _, found, length = next(_heads(stream, offset, end))
        if found != opcode:
            raise _Cut
        check_length(self._label, offset, opcode, length)
        return _parse(opcode, _read(stream, length)), length

    def _read_summary(self, stream):
        """Take the summary section if complete; return False to scan the file instead."""
        self._clear()
        footer_at = self.size - len(MAGIC) - _HEAD.size - _FOOTER_LENGTH
        if footer_at < len(MAGIC):
            return False
        try:
            footer, _ = self._record_at(stream, footer_at, Opcode.FOOTER,
                                        self.size - len(MAGIC))
            if _read(stream, len(MAGIC)) != MAGIC or not (
                    len(MAGIC) < footer.summary_start <= footer_at):
                return False
            statistics, chunks = None, []
            # By offset: a record indexed many times is read once.
            indexes: dict[int, int] = {}
            for offset, opcode, length in _heads(stream, footer.summary_start, footer_at):
                if opcode not in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS,
                                  Opcode.CHUNK_INDEX) and (
                        opcode != Opcode.METADATA_INDEX or not self._with_metadata):
                    continue
                check_length(self._label, offset, opcode, length)
                record = _parse(opcode, _read(stream, length))
                if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._define(record, offset, length)
                elif opcode == Opcode.STATISTICS:
                    statistics = record
                elif opcode == Opcode.CHUNK_INDEX:
                    chunks.append(record)
                elif record.offset not in indexes:
                    # Every record to read costs at least its overhead: refused before then.
                    self._kept.check_metadata(self._label, 'metadata index', offset,
                                              RECORD_OVERHEAD * (len(indexes) + 1))
                    indexes[record.offset] = offset
            if statistics is None or (statistics.message_count and not chunks):
                return False
            self.header, _ = self._record_at(stream, len(MAGIC), Opcode.HEADER,
                                             footer.summary_start)
            for at in indexes:
                record, length = self._record_at(stream, at, Opcode.METADATA,
                                                 footer.summary_start)
                self._keep_metadata(record, length, at)
        except (_Cut, _Garbled):
            self.header = None
            return False
        if not self._take_chunk_indexes(chunks, footer.summary_start):
            self.header = None
            return False
        for channel_id, count in statistics.channel_message_counts.items():
            self.counts[channel_id] = count
        if statistics.message_count:
            self.start, self.end = statistics.message_start_time, statistics.message_end_time
        return True

    def _take_chunk_indexes(self, chunks, end):
        """Keep the chunks of the summary if they lie apart in the data section."""
        reach = len(MAGIC)
        for chunk in sorted(chunks, key=lambda chunk: chunk.chunk_start_offset):
            offset = chunk.chunk_start_offset
            if (offset < reach or chunk.chunk_length > end - offset
                    or chunk.message_start_time > chunk.message_end_time):
                return False
            reach = offset + chunk.chunk_length
            self.blocks.append(_Block(offset, chunk.message_start_time, chunk.message_end_time,
                                      False))
        return True

    def _scan(self, stream):
        """Read the records in file order up to the footer or the first incomplete one."""
        self._clear()
        self.truncated = True
        self.readable_bytes = len(MAGIC)
        try:
            for offset, opcode, length in _heads(stream, len(MAGIC), self.size):
                if opcode == _RESERVED or (offset == len(MAGIC) and opcode != Opcode.HEADER):
                    # Zeros (a file grown before a crash, or a sparse one) or no header:
                    # nothing readable from here, however long the rest.
                    break
                if (opcode in _READERS or opcode in (Opcode.MESSAGE, Opcode.CHUNK)) and (
                        opcode != Opcode.METADATA or self._with_metadata):
                    self._take(stream, offset, opcode, length)
                self.readable_bytes = offset + _HEAD.size + length
                if opcode == Opcode.FOOTER:
                    self.truncated = False
                    break
        except _Cut:
            pass  # the end of what the crashed writer left complete

    def _take(self, stream, offset, opcode, length):
        if opcode == Opcode.CHUNK:
            messages = self._chunk(stream, offset, length, MAX_LOADED_BYTES, scanning=True)
            if messages:
                self.blocks.append(_Block(offset, min(m.log_time for m in messages),
                                          max(m.log_time for m in messages), False))
            for message in messages:
                self._count(message)
            return
        check_length(self._label, offset, opcode, length)
        try:
            record = _parse(opcode, _read(stream, length))
        except _Garbled as err:
            raise self._corrupt(offset, err) from None
        if opcode == Opcode.MESSAGE:
            self._check_channel(offset, record)
            self._count(record)
            self.blocks.append(_Block(offset, record.log_time, record.log_time, True))
        elif opcode == Opcode.METADATA:
            self._keep_metadata(record, length, offset)
        elif opcode == Opcode.HEADER and offset == len(MAGIC):
            self.header = record
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            self._define(record, offset, length)

    def _keep_metadata(self, record, length, offset):
        """Keep a metadata record (the first of its name) if the bag's stay within the bound."""
        cost = metadata_cost(length, len(record.metadata))
        self._kept.read_metadata(self._label, 'metadata', offset, cost)
        self._metadata_cost += cost
        self.metadata.setdefault(record.name, dict(record.metadata))

    def _define(self, record, offset, length, where=''):
        """Keep a schema or channel record if the bag's records stay within the bound."""
        is_schema = isinstance(record, Schema)
        key = (Opcode.SCHEMA if is_schema else Opcode.CHANNEL, record.id)
        cost = length + RECORD_OVERHEAD
        self._kept.define(self._label, 'schema' if is_schema else 'channel', offset,
                          cost - self._sizes.get(key, 0), where)
        self._sizes[key] = cost
        (self.schemas if is_schema else self.channels)[record.id] = record

    def _count(self, message):
        self.counts[message.channel_id] += 1
        time = message.log_time
        self.start = time if self.start is None else min(self.start, time)
        self.end = time if self.end is None else max(self.end, time)

    def _check_channel(self, offset, message):
        if message.channel_id not in self.channels:
            raise self._corrupt(offset, f'a message on channel id {message.channel_id}, which '
                                        f'no channel record defines')

    def _chunk(self, stream, offset, length, budget, scanning=False, block=None):
        """
        Return the messages of the chunk at `offset`, inflated within the limits.

        `budget` is the most bytes it may inflate to now, and the most its messages may cost
        (:data:`MESSAGE_OVERHEAD` each with their bytes); while `scanning`, the chunk's schemas
        and channels are kept; `block` is where the chunk index says the chunk's messages are
        in time.

        """
        stream.seek(offset + _HEAD.size)
        fixed = _CHUNK_HEAD.size + 8
        if length < fixed:
            raise self._corrupt(offset, f'a chunk record of {length} bytes')
        start, end, size, crc, name_length = _CHUNK_HEAD.unpack(_read(stream, _CHUNK_HEAD.size))
        if name_length > min(_LONGEST_COMPRESSION, length - fixed):
            raise self._corrupt(offset, f'a chunk compression name of {name_length} bytes')
        compression = _read(stream, name_length).decode('utf-8', 'replace')
        (stored,) = struct.unpack('<Q', _read(stream, 8))
        if stored > length - fixed - name_length:
            raise self._corrupt(offset, f'chunk data of {stored} bytes overrunning the '
                                        f'{length}-byte record')
        if compression not in ('', 'zstd', 'lz4'):
            raise self._corrupt(offset, f'chunk compression {compression!r} (not supported: '
                                        f"'', 'zstd' or 'lz4')")
        if compression:
            limit = min(MAX_CHUNK_BYTES, max(MIN_CHUNK_LIMIT, MAX_CHUNK_RATIO * stored))
            if size > limit:
                raise BagError(
                    f'{self._label}: chunk at byte {offset}: uncompressed size must be at most '
                    f'{limit} bytes ({MAX_CHUNK_RATIO} times its {stored} stored bytes, at most '
                    f'{MAX_CHUNK_BYTES}), got {size}')
        if (size if compression else stored) > budget:
            raise self._overloaded(offset)
        data = _read(stream, stored)
        if compression:
            data = _inflate(compression, data, size)
            if data is None:
                raise self._corrupt(offset, f'a {compression} chunk that does not inflate to '
                                            f'its {size} bytes')
        if crc and zlib.crc32(data) != crc:
            raise self._corrupt(offset, 'a chunk whose CRC does not match')
        messages = []
        cost = 0
        view = memoryview(data)
        where = f' (in the chunk at byte {offset})'
        try:
            for inner, opcode, inner_length in _views(view):
                definition = opcode in (Opcode.SCHEMA, Opcode.CHANNEL)
                if opcode == Opcode.MESSAGE or scanning and definition:
                    check_length(self._label, inner, opcode, inner_length, where)
                    record = _parse(opcode, view[inner + _HEAD.size:
                                                 inner + _HEAD.size + inner_length])
                else:
                    continue
                if opcode != Opcode.MESSAGE:
                    self._define(record, inner, inner_length, where)
                    continue
                self._check_channel(offset, record)
                if not start <= record.log_time <= end:
                    raise self._corrupt(offset, f'a message at {record.log_time} ns outside '
                                                f'its chunk [{start}, {end}] ns')
                if block is not None and not block.start <= record.log_time <= block.end:
                    raise self._corrupt(offset, f'a message at {record.log_time} ns outside '
                                                f'the [{block.start}, {block.end}] ns its chunk '
                                                f'index gives')
                cost += len(record.data) + MESSAGE_OVERHEAD
                if cost > budget:
                    raise self._overloaded(offset)
                messages.append(record)
        except _Cut:
            raise self._corrupt(offset, 'a record overrunning its chunk') from None
        except _Garbled as err:
            raise self._corrupt(offset, err) from None
        return messages

    def _load(self, stream, block, budget):
        try:
            opcode, length = _HEAD.unpack(self._at(stream, block.offset, _HEAD.size))
            if length > self.size - block.offset - _HEAD.size or opcode != (
                    Opcode.MESSAGE if block.loose else Opcode.CHUNK):
                raise _Cut
            if not block.loose:
                return self._chunk(stream, block.offset, length, budget, block=block)
            message = _parse(opcode, _read(stream, length))
        except _Cut:
            raise self._corrupt(block.offset, 'no complete chunk where the index says one '
                                              'is') from None
        except _Garbled as err:
            raise self._corrupt(block.offset, err) from None
        self._check_channel(block.offset, message)
        return [message]

    @staticmethod
    def _at(stream, offset, count):
        stream.seek(offset)
        return _read(stream, count)

    def topic_of(self, channel_id):
        return self.channels[channel_id].topic

    def iter_messages(self, topics):
        """Yield the messages of `topics` (None: all) in log-time order, a chunk at a time."""
        wanted = {cid for cid, channel in self.channels.items()
                  if topics is None or channel.topic in topics}
        if not wanted or not self.blocks:
            return
        with open_regular(self._real, self._label) as stream:
            # A chunk is read when the time reaches its start; its messages wait in the queue.
            queue: list[tuple[int, int, tuple[int, ...], Any]] = [
                (block.start, 0, (order,), block) for order, block in enumerate(self.blocks)]
            heapq.heapify(queue)
            loaded = 0
            while queue:
                _, is_message, order, item = heapq.heappop(queue)
                if is_message:
                    loaded -= len(item.data) + MESSAGE_OVERHEAD
                    yield item
                    continue
                for index, message in enumerate(
                        self._load(stream, item, MAX_LOADED_BYTES - loaded)):
                    if message.channel_id in wanted:
                        loaded += len(message.data) + MESSAGE_OVERHEAD
                        heapq.heappush(queue, (message.log_time, 1, order + (index,), message))


class BagReader:
    """
    A bag opened for reading.

    Parameters
    ----------
    path : str
        A bag directory or an ``.mcap`` file.
    metadata : bool, optional, keyword-only
        False: the MCAP metadata records are not read (nor bounded); :attr:`metadata` is
        then empty.

    Attributes
    ----------
    path : str
        As given, made absolute.
    files : list of str
        The MCAP files read.
    metadata_yaml : dict or None
        The ``rosbag2_bagfile_information`` of ``metadata.yaml``, if there is one.
    topics : dict of str to TopicInfo
        Every topic, in channel order.
    metadata : dict of str to dict
        The MCAP metadata records by name (the first of each name).
    truncated : bool
        True if some file ends before its summary (read up to its last complete chunk).

    """

    def __init__(self, path: str | os.PathLike[str], *, metadata: bool = True):
        self.path = os.path.abspath(os.fspath(path))
        resolved, self.metadata_yaml = resolve_bag(self.path)
        self.files = [shown for shown, _ in resolved]
        kept = Kept()
        self._files = [_File(shown, real, kept, metadata) for shown, real in resolved]
        self.truncated = any(item.truncated for item in self._files)
        self.topics: dict[str, TopicInfo] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        for item in self._files:
            # Decoded once: thousands of channels may share one long schema.
            texts = {key: schema.data.decode('utf-8', 'replace')
                     for key, schema in item.schemas.items()}
            for channel_id, channel in sorted(item.channels.items()):
                topic = self.topics.get(channel.topic)
                if topic is None:
                    schema = item.schemas.get(channel.schema_id)
                    topic = TopicInfo(
                        channel.topic, schema.name if schema else '', channel.message_encoding,
                        _parse_qos(printable(item.path), channel),
                        channel.metadata.get('topic_type_hash', ''),
                        schema.encoding if schema else '',
                        texts[channel.schema_id] if schema else '',
                        channel.metadata)
                    self.topics[channel.topic] = topic
                topic.message_count += item.counts.get(channel_id, 0)
            for name, record in item.metadata.items():
                self.metadata.setdefault(name, record)

    @property
    def message_count(self) -> int:
        """Count the readable messages of all topics."""
        return sum(topic.message_count for topic in self.topics.values())

    @property
    def start_ns(self) -> int | None:
        """Return the first log time in ns (int), or None without messages."""
        starts = [item.start for item in self._files if item.start is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self) -> int | None:
        """Return the last log time in ns (int), or None without messages."""
        ends = [item.end for item in self._files if item.end is not None]
        return max(ends) if ends else None

    @property
    def file_details(self) -> list[dict[str, Any]]:
        """
        Describe every file read, one dict each.

        Keys: ``path``, ``size``, ``readable_bytes``, ``truncated``, ``start``, ``end``
        (ns or None), ``message_count`` and ``header``.

        """
        return [{'path': item.path, 'size': item.size, 'readable_bytes': item.readable_bytes,
                 'truncated': item.truncated, 'start': item.start, 'end': item.end,
                 'message_count': sum(item.counts.values()), 'header': item.header}
                for item in self._files]

    def messages(self, topics: Iterable[str] | None = None,
                 file_index: int | None = None) -> Iterator[RecordedMessage]:
        """
        Iterate the messages in log-time order.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (default: all).
        file_index : int, optional
            Only the messages of ``files[file_index]`` (default: every file).

        Yields
        ------
        RecordedMessage
            ``(topic, type, data, log_time)``.

        """
        wanted = None if topics is None else set(topics)

        def stream(item):
            for message in item.iter_messages(wanted):
                topic = self.topics[item.topic_of(message.channel_id)]
                yield RecordedMessage(topic.name, topic.type, message.data, message.log_time)

        chosen = self._files if file_index is None else [self._files[file_index]]
        streams = [stream(item) for item in chosen]
        if len(streams) == 1:
            yield from streams[0]
        else:
            yield from heapq.merge(*streams, key=lambda message: message.log_time)

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exc_info: object) -> None:
        return None
