"""
Hostile MCAP metadata records read through ``info``, ``plot``, ``replay`` and BagReader.

Every file is crafted in the test: a record indexed thousands of times, records too long or
too many to keep, values of escape bytes, retarget numbers no run holds.  A repeated index is
read once, the records kept are bounded one by one and in all (one line past a bound),
replay never reads them, and ``info`` shows every value cut before it is escaped.
"""
import pathlib
import tracemalloc

from mcap.opcode import Opcode
from mcap.records import (ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Statistics)
from orient_traj.bag import kept, reader as bag_reader
from orient_traj.bag.errors import BagError
from orient_traj.bag.info import info, MAX_VALUE_CHARS
from orient_traj.bag.reader import BagReader
from orient_traj.bag.recorder import MAX_MS, MAX_SAMPLE, retarget_record
from orient_traj.errors import clip_printable, OrientationError, printable
import pytest
from support import run_cli_batch
from test_hostile_bag import (_bytes, _chunk, _good, _message, _one_line, _refused, _run,
                              CHANNEL, MAGIC, SCHEMA, T0)

MiB = 2 ** 20
ESC = '\\x1b'  # how an escape byte is shown
IN_ALL = (f'the metadata records of a bag must hold at most {64 * MiB} bytes in all (each '
          'counted with 512 more and 96 more a key), got more')


def _indexed(path, metadata, repeat=1):
    """Write an MCAP file of 5 messages and `metadata`, each record indexed `repeat` times."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    chunk = _chunk([_message(i) for i in range(5)])
    out = bytearray(MAGIC + _bytes(Header(profile='ros2', library='test'), SCHEMA, CHANNEL))
    chunk_at = len(out)
    out += _bytes(chunk)
    chunk_index = ChunkIndex(
        chunk_length=len(out) - chunk_at, chunk_start_offset=chunk_at, compression='',
        compressed_size=len(chunk.data), message_end_time=chunk.message_end_time,
        message_index_length=0, message_index_offsets={},
        message_start_time=chunk.message_start_time, uncompressed_size=chunk.uncompressed_size)
    indexes = []
    for name, values in metadata:
        offset = len(out)
        out += _bytes(Metadata(name=name, metadata=values))
        indexes.append(MetadataIndex(offset=offset, length=len(out) - offset, name=name))
    out += _bytes(DataEnd(data_section_crc=0))
    start = len(out)
    out += _bytes(SCHEMA, CHANNEL, Statistics(
        attachment_count=0, channel_count=1, channel_message_counts={1: 5}, chunk_count=1,
        message_count=5, message_end_time=chunk.message_end_time, message_start_time=T0,
        metadata_count=len(indexes) * repeat, schema_count=1), chunk_index)
    out += _bytes(*indexes) * repeat
    out += _bytes(Footer(summary_start=start, summary_offset_start=0, summary_crc=0)) + MAGIC
    path.write_bytes(bytes(out))
    return path


def _counting(monkeypatch):
    """Count the metadata records BagReader parses."""
    calls = []
    parse = bag_reader._READERS[Opcode.METADATA]

    def counted(stream):
        calls.append(1)
        return parse(stream)

    monkeypatch.setitem(bag_reader._READERS, Opcode.METADATA, counted)
    return calls


def _retarget(number=1, **override):
    name, record = retarget_record(
        number, source='goal', received_ns=T0, stamp_ns=T0 + 2_000_000, sample=2,
        latency_ms=0.25, orientation=[0, 0, 0, 1], velocity=[0, 0, 0.5],
        acceleration=[0, 0, 0], goal='rpy(0, 0, 1)', duration=2.0, samples=201)
    record.update(override)
    return name, record


# ---------------------------------------------------------------- a record indexed many times

def test_a_metadata_record_indexed_thousands_of_times_is_read_once(
        tmp_path, monkeypatch, capsys):
    """3000 index entries at one 3 MiB record: it is parsed once, listed once, shown cut."""
    path = _indexed(tmp_path / 'repeat' / 'bag_0.mcap', [('big', {'v': 'x' * (3 * MiB)})],
                    repeat=3000)
    calls = _counting(monkeypatch)
    reader = BagReader(str(path))
    assert len(calls) == 1 and list(reader.metadata) == ['big']
    assert reader.metadata['big']['v'] == 'x' * (3 * MiB) and reader.message_count == 5
    status, out, err = _run(capsys, ['info', str(path)])
    assert status == 0 and not err, err
    assert out.count('Metadata big:') == 1 and len(calls) == 2
    assert f"  v : {'x' * MAX_VALUE_CHARS}… ({3 * MiB} characters)\n" in out


def test_metadata_index_entries_are_bounded_before_their_records_are_read(
        tmp_path, monkeypatch):
    """Index entries at more records than the bound can keep: refused before any is read."""
    monkeypatch.setattr(kept, 'MAX_METADATA_BYTES', 100 * 512)
    many = [(f'm{i}', {}) for i in range(101)]
    path = _indexed(tmp_path / 'many.mcap', many)
    calls = _counting(monkeypatch)
    with pytest.raises(BagError, match='metadata index record at byte [0-9]+: the metadata '
                                       f'records of a bag must hold at most {100 * 512} bytes'):
        BagReader(str(path))
    assert not calls
    assert len(BagReader(str(_indexed(tmp_path / 'fewer.mcap', many[:60]))).metadata) == 60


# ---------------------------------------------------------------- records too long or too many

def test_metadata_records_are_bounded_one_by_one_and_in_all(tmp_path, capsys):
    """A 5 MiB record, or 20 of 3.5 MiB (70 MiB), indexed or scanned: one line naming it."""
    long = [('run', {'v': 'y' * (5 * MiB)})]
    many = [(f'r{i}', {'v': 'y' * (7 * MiB // 2)}) for i in range(20)]
    length = 5 * MiB + 4 + 3 + 4 + 4 + 1 + 4
    cases = []
    for summary in (True, False):
        for name, metadata, fragments in (
                ('long', long, ('metadata record at byte ',
                                f': must be at most {4 * MiB} bytes, got {length}')),
                ('many', many, ('metadata record at byte ', IN_ALL))):
            bag = tmp_path / f'{name}{summary}'
            if summary:
                _indexed(bag / 'bag_0.mcap', metadata)
            else:
                _good(bag / 'bag_0.mcap', summary=False, metadata=metadata)
            cases.append((bag, fragments))
    for bag, fragments in cases:
        for argv in (['info', str(bag)], ['plot', str(bag), '-o', str(tmp_path / 'out')]):
            _refused(capsys, argv, 'bag_0.mcap: ', *fragments)
    # The bound holds across the files of a bag: two of 10 records each.
    split = tmp_path / 'split'
    for index in range(2):
        _good(split / f'bag_{index}.mcap', metadata=many[10 * index:10 * index + 10])
    _refused(capsys, ['info', str(split)], 'bag_1.mcap: metadata record at byte ', IN_ALL)


def test_each_metadata_record_and_key_counts_beyond_its_bytes(tmp_path, monkeypatch):
    """Empty records are not free: each counts 512 more, each key 96 more, scanned or indexed."""
    monkeypatch.setattr(kept, 'MAX_METADATA_BYTES', 64 * 1024)
    one = len(_bytes(Metadata(name='m000', metadata={}))) - 9
    keyed = len(_bytes(Metadata(name='m000', metadata={'k': ''}))) - 9
    fits = 64 * 1024 // (one + 512)
    for count, values, refused in ((fits, {}, False), (fits + 1, {}, True),
                                   (64 * 1024 // (keyed + 512 + 96), {'k': ''}, False),
                                   (64 * 1024 // (keyed + 512), {'k': ''}, True)):
        metadata = [(f'm{i:03d}', values) for i in range(count)]
        for path in (_indexed(tmp_path / f'indexed{count}.mcap', metadata),
                     _good(tmp_path / f'scan{count}.mcap', summary=False, metadata=metadata)):
            if refused:
                with pytest.raises(BagError, match='metadata record at byte'):
                    BagReader(str(path))
            else:
                assert len(BagReader(str(path)).metadata) == count


def test_replay_never_reads_the_metadata_records(tmp_path, monkeypatch):
    """A bag of 70 MiB of metadata records: BagReader(metadata=False) and replay skip them."""
    many = [(f'r{i}', {'v': 'y' * (7 * MiB // 2)}) for i in range(20)]
    indexed = _indexed(tmp_path / 'indexed' / 'bag_0.mcap', many)
    scanned = _good(tmp_path / 'scanned' / 'bag_0.mcap', summary=False, metadata=many)
    calls = _counting(monkeypatch)
    for path in (indexed, scanned):
        reader = BagReader(str(path), metadata=False)
        assert reader.metadata == {} and reader.message_count == 5
        assert len(list(reader.messages())) == 5
    assert not calls
    argvs = [['replay', str(path.parent), '--wait', '0', '--report'] for path in (indexed,
                                                                                  scanned)]
    for status, out, err in run_cli_batch(argvs):
        assert status == 0 and out.startswith('sent 5 of 5 messages on 1 topics'), (
            status, out, err)


# ---------------------------------------------------------------- what info shows

def test_info_cuts_metadata_names_keys_and_values_before_escaping_them(tmp_path):
    """A 3 MiB value of escape bytes, a long key and name: short lines, memory not 80x it."""
    escapes = '\x1b' * (3 * MiB)
    name, record = _retarget(goal=escapes)
    path = _indexed(tmp_path / 'esc.mcap', [
        (name, record), ('run\x1b' * 1000, {'k\x1b' * 1000: escapes, 'ok': 'short'})])
    BagReader(str(path))  # the imports and caches of a first read, out of the measure
    tracemalloc.start()
    try:
        text = info(str(path))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # The file's bytes and the values read hold 2 x 6 MiB; escaping all would add 100 MiB.
    assert peak < 40 * MiB, peak
    assert max(len(line) for line in text.split('\n')) < 1300 and '\x1b' not in text
    assert 'rpy(0, 0, 1)' not in text and f'{ESC * 30}… ({3 * MiB} characters)' in text
    assert f"Metadata {('run' + ESC) * 17}r… (4000 characters):" in text
    assert f"  {('k' + ESC) * 24}… (2000 characters) : {ESC * 250}… ({3 * MiB} characters)" \
        in text
    assert '  ok' in text and ': short' in text


def test_printable_escapes_in_bulk_and_clip_printable_cuts_first():
    """Escaping 1 MB of escape bytes holds its 4 MB result, not a string per character."""
    escapes = '\x1b' * 10 ** 6
    tracemalloc.start()
    try:
        whole = printable(escapes)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.reset_peak()
        cut = clip_printable(escapes, 120)
        cut_peak = tracemalloc.get_traced_memory()[1] - len(whole) - 100
    finally:
        tracemalloc.stop()
    assert whole == '\\x1b' * 10 ** 6 and peak < 6 * 10 ** 6, peak
    assert cut == '\\x1b' * 30 + '… (1000000 characters)' and cut_peak < 10 ** 5, cut_peak
    assert printable('a\nb\u2028\U000e0001é\x7f') == 'a\\nb\\u2028\\U000e0001é\\x7f'
    assert clip_printable('ab\x1b', 3) == 'ab\\… (3 characters)'
    assert clip_printable('abc', 3) == 'abc' and clip_printable(5) == '5'


def test_retarget_numbers_past_what_a_run_holds_are_not_listed(tmp_path):
    """latency_ms 1e308, a 30-digit sample or samples: one warning each, no 300-character cell."""
    # The text recorded, the rule, the number read (shown as a number, as one below its
    # least value is).
    cases = {'latency_ms': ('1e308', f'must be a finite number from {-MAX_MS:g} to '
                                     f'{MAX_MS:g}', '1e+308'),
             'waited_ms': ('1e300', f'must be a finite number from 0 to {MAX_MS:g}', '1e+300'),
             'sample': ('9' * 30, f'must be an integer from 0 to {MAX_SAMPLE}', '9' * 30),
             'samples': ('9' * 30, 'must be an integer from 1 to 2000000', '9' * 30),
             'stamp_ns': ('9' * 30, f'must be an integer from 0 to {2 ** 64 - 1}', '9' * 30),
             'duration': ('1e300', 'must be a finite number from 0 to 1e+06', '1e+300')}
    metadata = [_retarget(1)] + [_retarget(number, **{key: value})
                                 for number, (key, (value, _, _)) in enumerate(cases.items(), 2)]
    text = info(str(_indexed(tmp_path / 'numbers.mcap', metadata)))
    lines = text.split('\n')
    assert max(len(line) for line in lines) < 200, max(lines, key=len)
    assert 'Retargets:         1' in lines
    for number, (key, (_, rule, shown)) in enumerate(cases.items(), 2):
        assert (f'Warning: retarget not listed: metadata orient_traj.retarget.{number}: {key}: '
                f'{rule}: {shown}') in lines, (key, text)
    for key, value in (('latency_ms', 1e14), ('sample', 2 ** 63), ('samples', 2_000_001),
                       ('duration', 2e6)):
        arguments = {'sample': 2, 'latency_ms': 0.25, 'duration': 2.0, 'samples': 201,
                     key: value}
        with pytest.raises(OrientationError, match=f'^{key}: must be'):
            retarget_record(1, source='goal', received_ns=T0, stamp_ns=T0,
                            orientation=[0, 0, 0, 1], velocity=[0, 0, 0],
                            acceleration=[0, 0, 0], goal='rpy(0, 0, 1)', **arguments)


def test_refused_lines_stay_one_line(tmp_path, capsys):
    """The bounds' lines come out of the CLI as one line and exit 2, never a traceback."""
    path = _indexed(tmp_path / 'long' / 'bag_0.mcap', [('r\x1b\n', {'v': 'y' * (5 * MiB)})])
    for argv in (['info', str(path)], ['plot', str(path), '-o', str(tmp_path / 'out')]):
        _one_line(_run(capsys, argv), argv[0], f'must be at most {4 * MiB} bytes')
