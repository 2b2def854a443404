"""
Summarize a bag like ``ros2 bag info``, and rebuild what a killed run did not finish.

``info(path)`` returns the summary text: files, size, storage, distro, duration,
start/end, message counts and types per topic, every MCAP metadata record (the run's
parameters are in ``orient_traj``) but the retargets, which are one table of their own
(time from the bag's first message, sample, source, latency, wait, speed, goal), and a
warning when the file was cut short, ``metadata.yaml`` is missing or disagrees, or a
retarget record is malformed.  ``reindex(path)`` repairs a bag directory:
a file that ends before its summary is rewritten from its readable records (the original
is kept beside it as ``<file>.truncated``), then ``metadata.yaml`` is written again from
what the files hold, as rosbag2 writes it.

Names and values from the bag are shown with their control characters escaped as Python
writes them in a string literal, so that a crafted bag cannot drive the terminal or forge a line;
a metadata record's name and keys are cut to :data:`MAX_NAME_CHARS`, its values to
:data:`MAX_VALUE_CHARS` (before they are escaped: a long value costs no more than that).

"""
import datetime
import math
import os

from mcap.writer import CompressionType, Writer

from orient_traj.bag import safe_yaml
from orient_traj.bag.errors import BagError
from orient_traj.bag.metadata import bag_metadata, dump_yaml, METADATA_FILE, write_metadata_yaml
from orient_traj.bag.reader import BagReader, resolve_bag
from orient_traj.bag.recorder import read_retargets, RETARGET_PREFIX
from orient_traj.bag.writer import CHUNK_SIZE
from orient_traj.errors import clip_printable, printable as _shown
import yaml

# rosbag2's format_bag_meta_data: continuation lines start under the first value.
INDENT = '\n' + ' ' * 19
SERVICE_EVENT_SUFFIX = '/_service_event'
#: The most retargets listed, and malformed retarget records warned about, one line each.
MAX_RETARGET_ROWS = 10_000
MAX_RETARGET_WARNINGS = 10
# The longest goal text shown in the retargets table, in characters.
MAX_GOAL_CHARS = 120
#: The longest metadata record name or key shown, and the longest value, in characters.
MAX_NAME_CHARS = 120
MAX_VALUE_CHARS = 1000
RETARGET_COLUMNS = ('#', 't (s)', 'sample', 'source', 'latency (ms)', 'waited (ms)',
                    '|ω| from (rad/s)', 'goal')


def _size(nbytes):
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if nbytes < 1024 or unit == 'GiB':
            return f'{nbytes:.1f} {unit}' if unit != 'B' else f'{nbytes} B'
        nbytes /= 1024
    return f'{nbytes} B'


def _seconds(ns):
    return f'{ns // 10 ** 9}.{ns % 10 ** 9:09d}'


def _stamp(ns):
    # rosbag2's format_time_point: local time, then the seconds since the epoch.
    moment = datetime.datetime.fromtimestamp(ns // 10 ** 9)
    day = f'{moment:%b} {moment.day:2d} {moment:%Y}'
    return f'{day} {moment:%H:%M:%S}.{ns % 10 ** 9:09d} ({_seconds(ns)})'


def _is_service_event(name, type_name):
    # rosbag2_cpp::is_service_event_topic: service introspection topics are listed apart.
    return (len(name) > len(SERVICE_EVENT_SUFFIX) and name.endswith(SERVICE_EVENT_SUFFIX)
            and '/srv/' in type_name and type_name.endswith('_Event'))


def _declared_counts(info):
    """Return metadata.yaml's message count by topic, or None if it is not such a list."""
    declared = {}
    for entry in info.get('topics_with_message_count') or ():
        topic = entry.get('topic_metadata') if isinstance(entry, dict) else None
        name = topic.get('name') if isinstance(topic, dict) else None
        count = entry.get('message_count') if isinstance(name, str) else None
        if not isinstance(count, int) or isinstance(count, bool):
            return None
        declared[name] = count
    return declared


def _counts_warning(reader):
    entries = reader.metadata_yaml.get('topics_with_message_count')
    declared = _declared_counts(reader.metadata_yaml) if isinstance(
        entries, (list, type(None))) else None
    if declared is None:
        return ('Warning: metadata.yaml topics_with_message_count is not a list of topics '
                'with counts; `orient-traj info --reindex` rewrites it')
    if declared != {name: topic.message_count for name, topic in reader.topics.items()}:
        return ('Warning: metadata.yaml counts differ from the file; '
                '`orient-traj info --reindex` rewrites it')
    return None


def _offset(ns, start):
    """Return ``ns - start`` in seconds, exactly, or ``-`` without a first message."""
    if start is None:
        return '-'
    delta = ns - start
    return ('-' if delta < 0 else '') + _seconds(abs(delta))


def _retarget_lines(reader):
    """Return the retargets table (none without retargets) and a warning per malformed one."""
    retargets, problems = read_retargets(reader.metadata)
    lines = []
    if retargets:
        rows = [RETARGET_COLUMNS] + [
            (str(item.number), _offset(item.stamp_ns, reader.start_ns), str(item.sample),
             item.source, f'{item.latency_ms:.3f}', f'{item.waited_ms:.3f}',
             f'{math.hypot(*item.from_velocity):.6g}',
             clip_printable(item.goal, MAX_GOAL_CHARS))
            for item in retargets[:MAX_RETARGET_ROWS]]
        widths = [max(len(row[k]) for row in rows) for k in range(len(RETARGET_COLUMNS) - 1)]
        lines.append(f'Retargets:         {len(retargets)}')
        lines += ['  ' + '  '.join([cell.ljust(width) for cell, width in zip(row, widths)]
                                   + [row[-1]]) for row in rows]
        if len(retargets) > MAX_RETARGET_ROWS:
            lines.append(f'  ... and {len(retargets) - MAX_RETARGET_ROWS} more')
    lines += [f'Warning: retarget not listed: {problem}'
              for problem in problems[:MAX_RETARGET_WARNINGS]]
    if len(problems) > MAX_RETARGET_WARNINGS:
        lines.append(f'Warning: ... and {len(problems) - MAX_RETARGET_WARNINGS} more '
                     f'malformed {RETARGET_PREFIX}* records')
    return lines


def _recorded_distro(reader):
    # A lone .mcap from rosbag2 (or from us) carries the bag metadata in a record.
    text = reader.metadata.get('rosbag2', {}).get('serialized_metadata', '')
    try:
        recorded = safe_yaml.load(
            text, f'{reader.path}: metadata record rosbag2: serialized_metadata') if text else None
    except yaml.YAMLError:
        recorded = None
    distro = recorded.get('ros_distro', '') if isinstance(recorded, dict) else ''
    return distro if isinstance(distro, str) else ''


def info(path: str | os.PathLike[str]) -> str:
    """
    Return the ``ros2 bag info``-like summary of a bag.

    Parameters
    ----------
    path : str
        A bag directory or an ``.mcap`` file.

    Returns
    -------
    str
        The summary, several lines.

    """
    reader = BagReader(path)
    details = reader.file_details
    distro = (reader.metadata_yaml or {}).get('ros_distro') or _recorded_distro(reader)
    if os.path.isdir(reader.path):
        # rosbag2 counts the whole directory (rcutils_calculate_directory_size).
        size = sum(entry.stat(follow_symlinks=False).st_size
                   for entry in os.scandir(reader.path) if entry.is_file(follow_symlinks=False))
    else:
        size = details[0]['size']
    start, end = reader.start_ns, reader.end_ns
    lines = [
        'Files:             ' + INDENT.join(_shown(
            os.path.relpath(item['path'], reader.path) if item['path'] != reader.path
            else os.path.basename(item['path'])) for item in details),
        f'Bag size:          {_size(size)}',
        'Storage id:        mcap',
        f'ROS Distro:        {_shown(distro or "unknown")}',
    ]
    if start is None or end is None:
        lines += ['Duration:          0.000000000s', 'Start:             (no messages)',
                  'End:               (no messages)']
    else:
        lines += [f'Duration:          {_seconds(end - start)}s',
                  f'Start:             {_stamp(start)}', f'End:               {_stamp(end)}']
    topics = [topic for name, topic in reader.topics.items()
              if not _is_service_event(name, topic.type)]
    services = [topic for name, topic in reader.topics.items()
                if _is_service_event(name, topic.type)]
    lines.append(f'Messages:          {sum(topic.message_count for topic in topics)}')
    lines.append('Topic information: ' + INDENT.join(
        f'Topic: {_shown(topic.name)} | Type: {_shown(topic.type)} | '
        f'Count: {topic.message_count} | '
        f'Serialization Format: {_shown(topic.serialization_format)}' for topic in topics))
    lines.append(f'Service:           {len(services)}')
    lines.append('Service information: ' + (INDENT + '  ').join(
        f'Service: {_shown(topic.name[:-len(SERVICE_EVENT_SUFFIX)])} | '
        f'Type: {_shown(topic.type[:-len("_Event")])} | Event Count: {topic.message_count} | '
        f'Serialization Format: {_shown(topic.serialization_format)}' for topic in services))
    for name, record in reader.metadata.items():
        if name == 'rosbag2' or name.startswith(RETARGET_PREFIX):
            continue  # the bag metadata once more, shown above; the retargets, below
        lines.append(f'Metadata {clip_printable(name, MAX_NAME_CHARS)}:')
        shown = [(clip_printable(key, MAX_NAME_CHARS), clip_printable(value, MAX_VALUE_CHARS))
                 for key, value in record.items()]
        key_width = max((len(key) for key, _ in shown), default=0)
        lines += [f'  {key:<{key_width}} : {value}' for key, value in shown]
    lines += _retarget_lines(reader)
    for item in details:
        if item['truncated']:
            lines.append(
                f'Warning: {_shown(os.path.basename(item["path"]))} was cut short '
                f'(writer killed?): '
                f'read up to its last complete chunk, {item["readable_bytes"]} of '
                f'{item["size"]} bytes; `orient-traj info --reindex` repairs it')
    if reader.metadata_yaml is None and os.path.isdir(reader.path):
        lines.append('Warning: no metadata.yaml; `orient-traj info --reindex` writes it')
    elif reader.metadata_yaml is not None and _counts_warning(reader):
        lines.append(_counts_warning(reader))
    return '\n'.join(lines)


def _unique(path):
    candidate, number = path, 1
    while os.path.lexists(candidate):
        number += 1
        candidate = f'{path}.{number}'
    return candidate


def _repair(reader, index, path, serialized_metadata):
    header = reader.file_details[index]['header']
    temporary = _unique(path + '.reindex.tmp')
    # O_EXCL | O_NOFOLLOW: a link planted under that name in the bag is never written through.
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                         | getattr(os, 'O_NOFOLLOW', 0) | getattr(os, 'O_CLOEXEC', 0), 0o644)
    with os.fdopen(descriptor, 'wb') as stream:
        writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE)
        writer.start(profile=header.profile, library=header.library)
        schema_ids, channel_ids = {}, {}
        for name, topic in reader.topics.items():
            if topic.type not in schema_ids:
                schema_ids[topic.type] = writer.register_schema(
                    topic.type, topic.schema_encoding, topic.schema_text.encode())
            channel_ids[name] = writer.register_channel(
                name, topic.serialization_format, schema_ids[topic.type],
                topic.channel_metadata)
        for name, record in reader.metadata.items():
            if name != 'rosbag2':
                writer.add_metadata(name, record)
        for message in reader.messages(file_index=index):
            writer.add_message(channel_ids[message.topic], message.log_time, message.data,
                               message.log_time, 0)
        writer.add_metadata('rosbag2', {'serialized_metadata': serialized_metadata})
        writer.finish()
    kept = _unique(path + '.truncated')
    os.replace(path, kept)
    os.replace(temporary, path)
    return kept


def _check_alone(path, bag_dir):
    """Refuse to make a bag of one file whose directory's metadata.yaml names other files."""
    if not os.path.lexists(os.path.join(bag_dir, METADATA_FILE)):
        return
    files, info = resolve_bag(bag_dir)
    if info is None:
        return  # an unreadable metadata.yaml: rewriting it is the repair
    real = os.path.realpath(path)
    if [name for _, name in files] != [real]:
        raise BagError(f'{path}: --reindex of a single file must be of a bag of that file '
                       f'alone, got a metadata.yaml listing {len(files)} files: give the bag '
                       f'directory {bag_dir}')


def reindex(path: str | os.PathLike[str]) -> list[str]:
    """
    Repair a bag directory's files if cut short and rewrite its ``metadata.yaml``.

    Parameters
    ----------
    path : str
        The bag directory, or one ``.mcap`` file: its directory becomes a bag of that file
        (refused if the directory's ``metadata.yaml`` lists other files).

    Returns
    -------
    list of str
        One line per thing done.

    """
    reader = BagReader(path)
    # A file given alone makes, with its directory, a bag of that one file.
    bag_dir = reader.path if os.path.isdir(reader.path) else os.path.dirname(reader.path)
    if bag_dir != reader.path:
        _check_alone(reader.path, bag_dir)
    if not reader.topics:
        raise BagError(f'{bag_dir}: truncated beyond use: no channel is readable')
    files = [(os.path.relpath(item['path'], bag_dir), item['start'], item['end'],
              item['message_count']) for item in reader.file_details]
    topics = [{'name': topic.name, 'type': topic.type,
               'serialization_format': topic.serialization_format,
               'offered_qos_profiles': topic.offered_qos_profiles,
               'type_description_hash': topic.type_hash,
               'message_count': topic.message_count} for topic in reader.topics.values()]
    previous = reader.metadata_yaml or {}
    metadata = bag_metadata(files, topics, ros_distro=previous.get('ros_distro'),
                            custom_data=previous.get('custom_data'))
    done = []
    for index, item in enumerate(reader.file_details):
        if item['truncated']:
            kept = _repair(reader, index, item['path'], dump_yaml(metadata))
            done.append(
                f'recovered {item["message_count"]} messages of '
                f'{os.path.basename(item["path"])} (its first {item["readable_bytes"]} of '
                f'{item["size"]} bytes); the cut file is kept as {os.path.basename(kept)}')
    write_metadata_yaml(bag_dir, metadata)
    done.append(f'wrote {os.path.join(bag_dir, METADATA_FILE)}: {len(topics)} topics, '
                f'{metadata["message_count"]} messages')
    return done
