"""
Write rosbag2-compatible MCAP bags without ever blocking or failing the caller.

``BagWriter(bag_dir)`` writes a bag directory ``bag_dir/`` holding ``<dir name>_0.mcap``
and, once closed, a rosbag2 ``metadata.yaml`` (version 9, :mod:`orient_traj.bag.metadata`).
``add_topic(name, type_name, qos)`` declares a topic (``qos`` an ``rclpy.qos.QoSProfile``),
``write(topic, data, stamp_ns)`` queues one serialized message, ``add_metadata(name,
{str: str})`` queues an MCAP metadata record, ``flush()`` queues the end of the current
chunk, ``close()`` (alias ``finish()``; safe to call twice; also on leaving a ``with``
block) writes the summary and ``metadata.yaml``.  The node records a run through
:class:`orient_traj.bag.recorder.Recorder`, a ``BagWriter`` with the run's topics and
parameters.

How it stays off the caller's critical path: ``write`` only appends a tuple to a
``queue.SimpleQueue``; one background thread owns the file, puts the messages in MCAP
chunks and, at least every ``flush_interval`` seconds (0.25 s), closes the chunk and hands
it to the operating system, so a SIGKILL loses at most that much.  A write error (full
disk, unwritable directory) is reported once through ``on_error(message)`` (default: the
``orient_traj.bag`` logger) and the writer then drops everything silently; the chunks
already written stay readable (``orient-traj info --reindex`` recovers them).
``message_count`` counts the messages whose chunk reached the operating system (what the
file holds), ``lost_count`` those the error kept from it.

The file follows rosbag2's MCAP storage plugin (``rosbag2_storage_mcap/src/
mcap_storage.cpp``, Jazzy): profile ``ros2``, chunks without compression, channels with
message encoding ``cdr`` and metadata ``offered_qos_profiles`` (the YAML of
``serialize_rclcpp_qos_vector``, version 9 strings) and ``topic_type_hash``, schemas in
``ros2msg`` encoding (see :mod:`orient_traj.bag.schema`), message ``sequence`` 0, and a
final metadata record ``rosbag2`` whose ``serialized_metadata`` is the bag metadata.
``log_time`` and ``publish_time`` are both the given stamp.

"""
import atexit
import logging
import os
import queue
import threading
import time
from typing import Any, BinaryIO, Callable, cast, IO
import weakref

from mcap.opcode import Opcode
from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer

from orient_traj.bag import schema
from orient_traj.bag.errors import BagError
from orient_traj.bag.metadata import bag_metadata, dump_yaml, write_metadata_yaml
from orient_traj.bag.qos import qos_to_dict
from orient_traj.errors import shown_path
from rclpy.qos import QoSProfile

#: Seconds between forced chunk ends: the most a SIGKILL can lose.
FLUSH_INTERVAL = 0.25
# How long the thread lets messages gather before it writes them (seconds).
BATCH_INTERVAL = 0.01
# A backstop on chunk size for bursts (a whole Path or MarkerArray goes in one message).
CHUNK_SIZE = 256 * 1024
# The first byte of an MCAP chunk record.
_CHUNK_OPCODE = bytes([Opcode.CHUNK])

_LOG = logging.getLogger('orient_traj.bag')
_OPEN_WRITERS: 'weakref.WeakSet[BagWriter]' = weakref.WeakSet()


class _Topic:
    # count: messages known to be in the file (their chunk was handed to the operating
    # system); pending: messages in the chunk being built, or written but not yet flushed.
    __slots__ = ('name', 'type', 'qos', 'hash', 'channel_id', 'count', 'pending')

    def __init__(self, name: str, type_name: str, qos: QoSProfile):
        self.name = name
        self.type = type_name
        self.qos = [qos_to_dict(qos)]
        self.hash = schema.type_hash(type_name)
        self.channel_id: int | None = None
        self.count = 0
        self.pending = 0


class _Stream:
    """
    The bag file as the MCAP writer sees it, unbuffered.

    A write that returns has reached the operating system, and one that raises (a full
    disk) reached it only in part.

    ``on_chunk()`` is called once a whole chunk record has been written: the messages it
    holds are in the file from then on (the MCAP writer writes a chunk record alone).

    """

    def __init__(self, file: BinaryIO, on_chunk: Callable[[], None]):
        self.file = file
        self._on_chunk = on_chunk

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            view = view[self.file.write(view):]
        if bytes(data[:1]) == _CHUNK_OPCODE:
            self._on_chunk()
        return len(data)

    def tell(self) -> int:
        return self.file.tell()

    def flush(self) -> None:
        self.file.flush()

    def close(self) -> None:
        self.file.close()

    @property
    def closed(self) -> bool:
        return self.file.closed


def _describe(err: BaseException) -> str:
    if isinstance(err, OSError) and err.strerror:
        where = f' ({shown_path(err.filename)})' if err.filename else ''
        return f'{err.strerror}{where}'
    return f'{type(err).__name__}: {err}'


class BagWriter:
    """
    A rosbag2 MCAP bag directory written by a background thread.

    Parameters
    ----------
    bag_dir : str
        The bag directory; created (with parents) if missing.
    library : str, optional
        The MCAP header's library string.
    on_error : callable, optional
        Called once with a one-line message on the first write error.
    flush_interval : float, optional
        Longest time in seconds a message stays in memory before reaching the file.

    """

    def __init__(self, bag_dir: str, *, library: str | None = None,
                 on_error: Callable[[str], object] | None = None,
                 flush_interval: float = FLUSH_INTERVAL):
        self.path = os.path.abspath(bag_dir)
        self.file_name = os.path.basename(self.path) + '_0.mcap'
        self.error: BaseException | None = None
        self._on_error = on_error or _LOG.error
        self._flush_interval = float(flush_interval)
        self._topics: dict[str, _Topic] = {}
        self._order: list[_Topic] = []
        self._schemas: dict[str, bytes] = {}
        self._schema_ids: dict[str, int] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._closed = False
        self._bad_stamp_reported = False
        self._close_lock = threading.Lock()
        self._queue: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._put = self._queue.put
        self._stream: _Stream | None = None
        self._writer: Writer | None = None
        # Messages that will never reach the file: dropped by write() after the error (the
        # caller's thread), and those of the queue and the chunk the error lost (this one's).
        self._refused = 0
        self._lost = 0
        try:
            os.makedirs(self.path, exist_ok=True)
            self._stream = _Stream(open(os.path.join(self.path, self.file_name), 'wb',
                                        buffering=0), self._commit)
            # The MCAP writer uses only write, tell, flush and close of its stream.
            self._writer = Writer(cast(IO[bytes], self._stream), chunk_size=CHUNK_SIZE,
                                  compression=CompressionType.NONE)
            self._writer.start(profile='ros2',
                               library=library or f'orient_traj; {LIBRARY_IDENTIFIER}')
        except OSError as err:
            self._fail(err)
        self._thread = threading.Thread(target=self._run, name='orient_traj-bag', daemon=True)
        self._thread.start()
        _OPEN_WRITERS.add(self)

    # --- the caller's side: cheap, never raises for I/O -----------------------------------

    def add_topic(self, name: str, type_name: str, qos: QoSProfile) -> None:
        """
        Declare a topic before writing to it.

        Parameters
        ----------
        name : str
            The topic name as published (e.g. ``/orient_traj/pose``).
        type_name : str
            ``pkg/msg/Type``.
        qos : rclpy.qos.QoSProfile
            The publisher's offered QoS, recorded for replay.

        """
        if name in self._topics:
            raise BagError(f'topic: {name} is already recorded')
        topic = _Topic(name, type_name, qos)
        if type_name not in self._schemas:
            self._schemas[type_name] = schema.message_definition(type_name).encode()
        self._topics[name] = topic
        self._order.append(topic)
        self._put((self._register, topic))

    def write(self, topic: str, data: bytes, stamp_ns: int) -> None:
        """
        Queue one serialized message; returns at once.

        Parameters
        ----------
        topic : str
            A declared topic.
        data : bytes
            The CDR bytes (``rclpy.serialization.serialize_message``).
        stamp_ns : int
            Log and publish time in ns (the header stamp).

        """
        if self._closed:
            return
        if self.error is not None:
            self._refused += 1
            return
        try:
            entry = self._topics[topic]
        except KeyError:
            raise BagError(f'topic: {topic} was not declared with add_topic') from None
        if not 0 <= stamp_ns < 2 ** 64:
            # MCAP times are unsigned: drop this message, keep recording, say so once.
            if not self._bad_stamp_reported:
                self._bad_stamp_reported = True
                self._report(f'recording {shown_path(self.path)}: dropped a message on {topic} '
                             f'stamped {stamp_ns} ns: stamps must be in [0, 2^64) ns')
            return
        self._put((self._write_message, entry, data, stamp_ns))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """
        Queue an MCAP metadata record.

        Parameters
        ----------
        name : str
            The record name.
        data : dict of str to str
            Its key-value pairs.

        """
        bad = [key for key, value in data.items()
               if not isinstance(key, str) or not isinstance(value, str)]
        if bad:
            raise BagError(f'metadata {name}: keys and values must be strings, got {bad[0]!r}')
        self._put((self._write_metadata, name, dict(data)))

    def flush(self) -> None:
        """Queue the end of the current chunk: what came before reaches the file next."""
        self._put((self._flush_now,))

    def close(self, timeout: float = 30.0) -> None:
        """
        Write what is queued, the summary and metadata.yaml; safe to call twice.

        Parameters
        ----------
        timeout : float, optional
            Longest wait in seconds for the background thread.

        """
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._put((None,))
        self._thread.join(timeout)
        if self._thread.is_alive():
            self._fail(TimeoutError(f'still writing after {timeout:g} s'))
        _OPEN_WRITERS.discard(self)

    finish = close

    @property
    def message_count(self) -> int:
        """
        Count the messages that reached the file so far.

        A message counts once the chunk holding it has been handed to the operating system
        (at each flush, and whenever a chunk fills up), so after a write error this is what
        the file holds, not what was written to it.

        """
        return sum(topic.count for topic in self._order)

    @property
    def lost_count(self) -> int:
        """Count the messages given to `write` that a write error kept from the file."""
        return self._lost + self._refused

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # --- the background thread's side ------------------------------------------------------

    def _report(self, message):
        try:
            self._on_error(message)
        except Exception:  # noqa: B902 - a broken logger must not stop the writer thread
            _LOG.error(message)

    def _fail(self, err):
        if self.error is not None:
            return
        # What was not flushed is not in the file (at most the chunk being written).
        for topic in self._order:
            self._lost += topic.pending
            topic.pending = 0
        self.error = err
        self._report(f'recording {shown_path(self.path)}: {_describe(err)}; streaming goes on '
                     'without recording')

    @property
    def _mcap(self) -> Writer:
        # The thread runs the queued commands only while there is no error: the file is open.
        assert self._writer is not None
        return self._writer

    def _register(self, topic):
        schema_id = self._schema_ids.get(topic.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                name=topic.type, encoding='ros2msg', data=self._schemas[topic.type])
            self._schema_ids[topic.type] = schema_id
        topic.channel_id = self._mcap.register_channel(
            topic=topic.name, message_encoding='cdr', schema_id=schema_id,
            metadata={'offered_qos_profiles': dump_yaml(topic.qos),
                      'topic_type_hash': topic.hash})

    def _write_message(self, topic, data, stamp_ns):
        # Pending first: the chunk may fill up and be written with this message in it (and if
        # writing it fails, the message is lost with it).
        topic.pending += 1
        self._mcap.add_message(topic.channel_id, stamp_ns, data, stamp_ns, 0)
        if self._start is None or stamp_ns < self._start:
            self._start = stamp_ns
        if self._end is None or stamp_ns > self._end:
            self._end = stamp_ns

    def _commit(self):
        # A chunk record reached the file: every pending message was in it.
        for topic in self._order:
            topic.count += topic.pending
            topic.pending = 0

    def _flush_now(self):
        self._mcap.flush()

    def _write_metadata(self, name, data):
        self._mcap.add_metadata(name, data)

    def _metadata(self):
        # Written only when every message reaches the file: pending ones count.
        counts = [topic.count + topic.pending for topic in self._order]
        return bag_metadata(
            [(self.file_name, self._start, self._end, sum(counts))],
            [{'name': topic.name, 'type': topic.type, 'offered_qos_profiles': topic.qos,
              'type_description_hash': topic.hash, 'message_count': count}
             for topic, count in zip(self._order, counts)])

    def _next_batch(self, deadline):
        try:
            first = self._queue.get(
                timeout=None if deadline is None else max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            return []
        # One wake-up per batch, not per message: at 1 kHz on several topics the thread
        # switches would cost more than the writing.
        time.sleep(min(BATCH_INTERVAL, self._flush_interval))
        batch = [first]
        try:
            while True:
                batch.append(self._queue.get_nowait())
        except queue.Empty:
            return batch

    def _run(self):
        interval = self._flush_interval
        deadline = None
        running = True
        while running:
            batch = self._next_batch(deadline)
            for item in batch:
                if item[0] is None:
                    running = False
                    break
                if self.error is None:
                    try:
                        item[0](*item[1:])
                    except Exception as err:  # noqa: B902 - failures stay in this thread
                        self._fail(err)
                elif item[0] == self._write_message:
                    self._lost += 1
            if self.error is not None:
                deadline = None
                continue
            if batch and deadline is None:
                deadline = time.monotonic() + interval
            if running and deadline is not None and time.monotonic() >= deadline:
                try:
                    self._flush_now()
                except Exception as err:  # noqa: B902 - failures stay in this thread
                    self._fail(err)
                deadline = None
        self._finish()

    def _finish(self):
        stream = self._stream
        if self.error is None and stream is not None:
            try:
                metadata = self._metadata()
                self._mcap.add_metadata('rosbag2', {'serialized_metadata': dump_yaml(metadata)})
                self._mcap.finish()
                stream.close()
                write_metadata_yaml(self.path, metadata)
            except Exception as err:  # noqa: B902 - reported, never raised into the caller
                self._fail(err)
        if stream is not None and not stream.closed:
            try:
                stream.close()
            except OSError:
                pass  # the first error was reported; the complete chunks are on disk


@atexit.register
def close_open_writers() -> None:
    """
    Close every writer still open, each as `BagWriter.close` does.

    Called at exit too: a caller that forgets close() (or exits through an exception)
    still gets a whole file.
    """
    for writer in list(_OPEN_WRITERS):
        writer.close()
