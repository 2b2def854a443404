"""
Read rosbag2 MCAP bags (directory or ``.mcap`` file), whole or cut short by a crash.

``BagReader(path)`` opens a bag directory (its ``metadata.yaml`` names the files; without
one, every ``*.mcap`` in it) or a single ``.mcap`` file, and gives the topics (type, QoS
profiles, type hash, count), the MCAP metadata records, the time range and
``messages()``: ``(topic, type, data, log_time_ns)`` in log-time order, ``data`` being the
serialized bytes as recorded.  A file without its summary (the writer was killed) is read
by scanning its records up to the last complete chunk; ``truncated`` then says so.
Anything else raises a one-line :class:`~orient_traj.bag.errors.BagError`.

"""
import collections
import glob
import heapq
import os
import struct

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from orient_traj.bag.errors import BagError
import yaml

MAGIC = b'\x89MCAP0\r\n'

#: One recorded message: topic name, type name, serialized bytes, log time in ns.
RecordedMessage = collections.namedtuple('RecordedMessage', 'topic type data log_time')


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

    def __init__(self, name, type_name, serialization_format, qos, type_hash,
                 schema_encoding, schema_text, channel_metadata):
        self.name = name
        self.channel_metadata = dict(channel_metadata)
        self.type = type_name
        self.serialization_format = serialization_format
        self.offered_qos_profiles = qos
        self.type_hash = type_hash
        self.schema_encoding = schema_encoding
        self.schema_text = schema_text
        self.message_count = 0

    def __repr__(self):
        return f'TopicInfo({self.name!r}, {self.type!r}, count={self.message_count})'


def _parse_qos(path, channel):
    text = channel.metadata.get('offered_qos_profiles', '')
    if not text:
        return []
    try:
        profiles = yaml.safe_load(text)
    except yaml.YAMLError:
        profiles = None
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise BagError(f'{path}: channel {channel.topic}: offered_qos_profiles is not a YAML '
                       f'list of profiles, got {text[:60]!r}')
    return profiles


class _File:
    """One MCAP file: its channels, schemas, metadata records and messages."""

    def __init__(self, path):
        self.path = path
        self.size = os.path.getsize(path)
        self.truncated = False
        self.readable_bytes = self.size
        self.header = None
        self.schemas = {}
        self.channels = {}
        self.metadata = {}
        self.counts = collections.Counter()
        self.start = None
        self.end = None
        self._messages = None
        with open(path, 'rb') as stream:
            magic = stream.read(len(MAGIC))
        if magic != MAGIC:
            found = 'an empty file' if not magic else f'{magic[:8]!r}'
            raise BagError(f'{path}: not an MCAP file: expected the MCAP magic, found {found}')
        if not self._read_summary():
            self._scan()
        if self.header is None:
            raise BagError(f'{path}: truncated beyond use: not even the MCAP header is complete '
                           f'({self.size} bytes)')

    def _read_summary(self):
        stream = open(self.path, 'rb')
        try:
            reader = SeekingReader(stream, record_size_limit=self.size)
            summary = reader.get_summary()
            self.header = reader.get_header()
            if summary is None or summary.statistics is None or (
                    summary.statistics.message_count and not summary.chunk_indexes):
                return False
            self.schemas = dict(summary.schemas)
            self.channels = dict(summary.channels)
            for record in reader.iter_metadata():
                self.metadata[record.name] = dict(record.metadata)
        except (McapError, OSError, ValueError, EOFError, KeyError, IndexError,
                struct.error):
            self.header = None
            return False
        finally:
            stream.close()
        stats = summary.statistics
        for channel_id, count in stats.channel_message_counts.items():
            self.counts[channel_id] = count
        if stats.message_count:
            self.start, self.end = stats.message_start_time, stats.message_end_time
        return True

    def _take(self, record, messages):
        if isinstance(record, Message):
            messages.append(record)
            self.counts[record.channel_id] += 1
            time = record.log_time
            self.start = time if self.start is None else min(self.start, time)
            self.end = time if self.end is None else max(self.end, time)
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata.setdefault(record.name, dict(record.metadata))
        elif isinstance(record, Header):
            self.header = record

    def _scan(self):
        messages = []
        self.truncated = True
        with open(self.path, 'rb') as stream:
            reader = StreamReader(stream, emit_chunks=True, record_size_limit=self.size)
            try:
                for record in reader.records:
                    if isinstance(record, Chunk):
                        inner = breakup_chunk(record, validate_crc=True)
                        for item in inner:
                            self._take(item, messages)
                    else:
                        self._take(record, messages)
                    self.readable_bytes = stream.tell()
                    if isinstance(record, Footer):
                        self.truncated = False
            except (McapError, ValueError, EOFError, UnicodeDecodeError, MemoryError,
                    struct.error):
                pass  # the end of what the crashed writer left complete
        messages.sort(key=lambda message: message.log_time)
        self._messages = messages

    def topic_of(self, channel_id):
        return self.channels[channel_id].topic

    def iter_messages(self, topics):
        wanted = {cid for cid, channel in self.channels.items()
                  if topics is None or channel.topic in topics}
        if self._messages is not None:
            for message in self._messages:
                if message.channel_id in wanted:
                    yield message
            return
        if not wanted:
            return
        with open(self.path, 'rb') as stream:
            reader = SeekingReader(stream, record_size_limit=self.size)
            names = [self.channels[cid].topic for cid in wanted]
            for _, _, message in reader.iter_messages(topics=names, log_time_order=True):
                yield message


class BagReader:
    """
    A bag opened for reading.

    Parameters
    ----------
    path : str
        A bag directory or an ``.mcap`` file.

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

    def __init__(self, path):
        self.path = os.path.abspath(os.fspath(path))
        self.metadata_yaml = None
        self.files = self._resolve()
        self._files = [_File(name) for name in self.files]
        self.truncated = any(item.truncated for item in self._files)
        self.topics = {}
        self.metadata = {}
        for item in self._files:
            for channel_id, channel in sorted(item.channels.items()):
                topic = self.topics.get(channel.topic)
                if topic is None:
                    schema = item.schemas.get(channel.schema_id)
                    topic = TopicInfo(
                        channel.topic, schema.name if schema else '', channel.message_encoding,
                        _parse_qos(item.path, channel),
                        channel.metadata.get('topic_type_hash', ''),
                        schema.encoding if schema else '',
                        schema.data.decode('utf-8', 'replace') if schema else '',
                        channel.metadata)
                    self.topics[channel.topic] = topic
                topic.message_count += item.counts.get(channel_id, 0)
            for name, record in item.metadata.items():
                self.metadata.setdefault(name, record)

    def _resolve(self):
        path = self.path
        if os.path.isfile(path):
            return [path]
        if not os.path.isdir(path):
            raise BagError(f'{path}: no such bag: not a directory or an .mcap file')
        yaml_path = os.path.join(path, 'metadata.yaml')
        if os.path.isfile(yaml_path):
            try:
                with open(yaml_path, encoding='utf-8') as stream:
                    info = yaml.safe_load(stream)['rosbag2_bagfile_information']
                storage = info.get('storage_identifier', '')
                names = list(info['relative_file_paths'])
            except (yaml.YAMLError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
                info = None
            if info is not None:
                if storage != 'mcap':
                    raise BagError(f'{path}: storage {storage!r} is not supported: only mcap bags')
                self.metadata_yaml = info
                files = [os.path.join(path, name) for name in names]
                missing = [name for name in files if not os.path.isfile(name)]
                if not missing:
                    return files
        files = sorted(glob.glob(os.path.join(glob.escape(path), '*.mcap')))
        if not files:
            raise BagError(f'{path}: not a bag: no readable metadata.yaml and no .mcap file')
        return files

    @property
    def message_count(self):
        """Count the readable messages of all topics."""
        return sum(topic.message_count for topic in self.topics.values())

    @property
    def start_ns(self):
        """Return the first log time in ns (int), or None without messages."""
        starts = [item.start for item in self._files if item.start is not None]
        return min(starts) if starts else None

    @property
    def end_ns(self):
        """Return the last log time in ns (int), or None without messages."""
        ends = [item.end for item in self._files if item.end is not None]
        return max(ends) if ends else None

    @property
    def file_details(self):
        """
        Describe every file read, one dict each.

        Keys: ``path``, ``size``, ``readable_bytes``, ``truncated``, ``start``, ``end``
        (ns or None), ``message_count`` and ``header``.

        """
        return [{'path': item.path, 'size': item.size, 'readable_bytes': item.readable_bytes,
                 'truncated': item.truncated, 'start': item.start, 'end': item.end,
                 'message_count': sum(item.counts.values()), 'header': item.header}
                for item in self._files]

    def messages(self, topics=None, file_index=None):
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

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        return None
