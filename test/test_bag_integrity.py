"""Recorded data that survives: bounded loss on a SIGKILL, every damage detected, recovery that
goes on after a damaged chunk, and no bag command that hangs or tracebacks on a bad file."""

import os
from pathlib import Path
import random
import struct

import pytest

from watercraft_msgs_py.bag import BagError
from watercraft_msgs_py.bag import BagReader
from watercraft_msgs_py.bag import BagWriter
from watercraft_msgs_py.bag import check_bag
from watercraft_msgs_py.bag import FlushPolicy
from watercraft_msgs_py.bag import read_messages
from watercraft_msgs_py.bag import recover_bag
from watercraft_msgs_py.bag.bench import counter_cdr
from watercraft_msgs_py.bag.bench import counter_of
from watercraft_msgs_py.bag.bench import kill_trial
from watercraft_msgs_py.bag.scan import scan_mcap
from watercraft_msgs_py.testing import wait_for
from watercraft_vision.tools.cli import main as watercraft_main

T0 = 1_700_000_000_000_000_000


def write_counter_bag(path, n=600, policy=None):
    """Two topics of numbered messages, 1 ms apart, in many small chunks."""
    policy = policy or FlushPolicy(max_chunk_bytes=2048, max_chunk_interval_s=None,
                                   fsync=False)
    with BagWriter(path, policy=policy) as bag:
        bag.add_topic('/a', 'std_msgs/msg/UInt64')
        bag.add_topic('/b', 'std_msgs/msg/UInt64')
        for i in range(n):
            bag.write('/a' if i % 3 else '/b', T0 + i * 1_000_000, counter_cdr(i))
    return path


def mcap_of(path):
    return next(Path(path).glob('*.mcap'))


def chunks_by_offset(mcap_path):
    """(start, end, set of (topic, log_time, data)) of every chunk, read by the mcap library."""
    from mcap.reader import make_reader
    from mcap.stream_reader import breakup_chunk
    from mcap.stream_reader import StreamReader

    with open(mcap_path, 'rb') as f:
        summary = make_reader(f).get_summary()
        channels = {c.id: c.topic for c in summary.channels.values()}
        indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    with open(mcap_path, 'rb') as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records
                  if type(r).__name__ == 'Chunk']
    out = []
    for index, chunk in zip(indexes, chunks):
        msgs = {(channels[m.channel_id], m.log_time, bytes(m.data))
                for m in breakup_chunk(chunk) if type(m).__name__ == 'Message'}
        end = index.chunk_start_offset + index.chunk_length + index.message_index_length
        out.append((index.chunk_start_offset, end, msgs))
    return out


# -- what the writer writes ---------------------------------------------------------------


def test_writer_writes_chunk_data_and_summary_crcs(tmp_path):
    from mcap.reader import make_reader
    from mcap.records import Chunk
    from mcap.records import DataEnd
    from mcap.stream_reader import StreamReader

    path = write_counter_bag(tmp_path / 'b')
    with open(mcap_of(path), 'rb') as f:
        records = list(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) > 5 and all(c.uncompressed_crc != 0 for c in chunks)
    assert [r for r in records if isinstance(r, DataEnd)][0].data_section_crc != 0
    with open(mcap_of(path), 'rb') as f:
        assert sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages()) == 600
    assert check_bag(path).ok


def test_a_chunk_is_written_once_its_oldest_message_is_interval_old(tmp_path):
    """Without a close, a message is in the file once the chunk interval has passed."""
    bag = BagWriter(tmp_path / 'b', policy=FlushPolicy(max_chunk_interval_s=0.05)).open()
    bag.add_topic('/a', 'std_msgs/msg/UInt64')
    bag.write('/a', T0, counter_cdr(7))
    assert scan_mcap(mcap_of(tmp_path / 'b')).messages == 0  # still in the pending chunk
    wait_for(bag.flush_if_due, 5, description='the chunk interval to pass')
    got = []
    scan_mcap(mcap_of(tmp_path / 'b'), on_message=lambda *m: got.append(counter_of(m[4])))
    assert got == [7]
    bag.close()


# -- SIGKILL ------------------------------------------------------------------------------


def test_sigkill_at_random_moments_loses_only_the_last_chunk_interval(tmp_path):
    """20 SIGKILLs of a 1 kHz writer: every message older than the interval is recovered.

    "Older" is measured from the newest message the writer had written when it was killed
    (its stamps are shared with the test): on a loaded machine the writer may not have run
    in the last moments before the kill, and what it never received it cannot have written
    (the bench reports the age measured from the kill as well).
    """
    interval = 0.2
    slack = 0.005  # the writer times a chunk on the monotonic clock, the stamps are wall time
    rng = random.Random(20)
    for trial in range(20):
        _, written, got = kill_trial(tmp_path / f'kill_{trial}', rate_hz=1000.0,
                                     interval_s=interval, kill_after_s=(0.22, 0.5), rng=rng)
        where = f'trial {trial}'
        assert got, f'{where}: nothing recovered'
        assert [c for _, c in got] == list(range(len(got))), f'{where}: gap or disorder'
        # the kill may fall between a write that flushed and the test's copy of its stamp
        assert len(got) <= len(written) + 1, f'{where}: more messages than were written'
        common = min(len(got), len(written))
        assert [t for t, _ in got[:common]] == written[:common], f'{where}: stamps differ'
        older = [t for t in written if t <= written[-1] - (interval + slack) * 1e9]
        assert len(got) >= len(older), \
            f'{where}: lost {len(older) - len(got)} messages older than {interval} s'


def test_killed_before_any_chunk_recovers_nothing_and_writes_nothing(tmp_path, capsys):
    bag = BagWriter(tmp_path / 'b', policy=FlushPolicy(max_chunk_interval_s=60)).open()
    bag.add_topic('/a', 'std_msgs/msg/UInt64')
    bag.write('/a', T0, counter_cdr(1))  # never closed: as a SIGKILL leaves it
    with pytest.raises(BagError, match='no complete message'):
        recover_bag(tmp_path / 'b', tmp_path / 'out')
    assert not (tmp_path / 'out').exists()
    assert watercraft_main(['bag', 'recover', str(tmp_path / 'b'), str(tmp_path / 'o2')]) == 2
    assert 'no complete message' in capsys.readouterr().err
    assert not (tmp_path / 'o2').exists()
    bag.close()


# -- bit flips ----------------------------------------------------------------------------


def test_100_single_bit_flips_are_each_detected_and_recovery_keeps_the_other_chunks(tmp_path):
    src = write_counter_bag(tmp_path / 'src')
    original_file = mcap_of(src).read_bytes()
    original = [(t, s, d) for t, _, s, d in read_messages(src, deserialize=False)]
    everything = set(original)
    chunks = chunks_by_offset(mcap_of(src))
    assert sum(len(m) for _, _, m in chunks) == len(original) == 600
    rng = random.Random(100)
    for trial in range(100):
        offset = rng.randrange(len(original_file))
        damaged = bytearray(original_file)
        damaged[offset] ^= 1 << rng.randrange(8)
        path = tmp_path / f'flip_{trial}.mcap'
        path.write_bytes(bytes(damaged))
        where = f'trial {trial}: bit flipped at byte {offset}'

        assert not check_bag(path).ok, where  # detected by the check

        try:  # the reader refuses, or returns exactly the recorded data
            got = [(t, s, d) for t, _, s, d in read_messages(path, deserialize=False)]
        except BagError as exc:
            assert '\n' not in str(exc), where
        else:
            assert got == original, where

        result = recover_bag(path, tmp_path / f'rec_{trial}')
        assert result.damage, where  # reported by recover too
        kept = {(t, s, d) for t, _, s, d in
                read_messages(tmp_path / f'rec_{trial}', deserialize=False)}
        assert kept <= everything, f'{where}: a recovered message differs from the recording'
        hit = [m for start, end, m in chunks if start <= offset < end]
        must_keep = everything - (hit[0] if hit else set())
        missing = must_keep - kept
        assert not missing, f'{where}: lost {len(missing)} messages outside the damaged chunk'


def test_damaged_chunk_is_reported_with_offset_time_range_and_counts(tmp_path, capsys):
    src = write_counter_bag(tmp_path / 'src')
    start, end, msgs = chunks_by_offset(mcap_of(src))[3]
    data = bytearray(mcap_of(src).read_bytes())
    data[(start + end) // 2] ^= 0x10  # inside the chunk's records
    mcap_of(src).write_bytes(bytes(data))
    report = check_bag(src)
    (damage,) = [d for d in report.scan.damage if d.lost_messages]
    assert damage.offset == start
    stamps = sorted(s for _, s, _ in msgs)
    assert (damage.start_ns, damage.end_ns) == (stamps[0], stamps[-1])
    per_topic = {report.topics[c]: n for c, n in damage.lost.items()}
    assert per_topic == {t: sum(1 for m in msgs if m[0] == t) for t in ('/a', '/b')}

    assert watercraft_main(['bag', 'info', '--check', str(src)]) == 1
    out = capsys.readouterr().out
    assert f'at byte {start}' in out and 'DAMAGED' in out
    assert watercraft_main(['bag', 'recover', str(src), str(tmp_path / 'fixed')]) == 1
    captured = capsys.readouterr()
    assert f'recovered {600 - len(msgs)} messages' in captured.out
    assert f'{len(msgs)} messages lost' in captured.err and f'byte {start}' in captured.err
    assert 'LOST: ' in captured.err
    with pytest.raises(BagError, match=f'chunk.*at byte {start}'):
        list(read_messages(src))


def test_complete_bag_recovers_with_exit_0(tmp_path, capsys):
    src = write_counter_bag(tmp_path / 'src')
    assert watercraft_main(['bag', 'recover', str(src), str(tmp_path / 'copy')]) == 0
    assert 'every CRC good' in capsys.readouterr().out
    assert watercraft_main(['bag', 'info', '--check', str(src)]) == 0
    assert 'Integrity:    OK' in capsys.readouterr().out


# -- corrupt zstd chunk --------------------------------------------------------------------


@pytest.fixture
def zstd_bag_with_a_bad_chunk(tmp_path):
    path = write_counter_bag(tmp_path / 'zstd', policy=FlushPolicy(
        max_chunk_bytes=2048, max_chunk_interval_s=None, fsync=False, compression='zstd'))
    start, end, msgs = chunks_by_offset(mcap_of(path))[2]
    data = bytearray(mcap_of(path).read_bytes())
    payload = start + 9 + 8 + 8 + 8 + 4 + 4 + 4 + 8  # the compressed bytes
    data[payload:payload + 12] = b'\xff' * 12
    mcap_of(path).write_bytes(bytes(data))
    return path, start, len(msgs)


def test_corrupt_zstd_chunk_is_one_line_everywhere(zstd_bag_with_a_bad_chunk, tmp_path,
                                                   capsys):
    path, start, lost = zstd_bag_with_a_bad_chunk
    with pytest.raises(BagError) as raised:
        list(read_messages(path))
    text = str(raised.value)
    assert str(mcap_of(path)) in text and f'at byte {start}' in text and 'recover' in text
    assert '\n' not in text
    for argv in (['bag', 'info', str(path)], ['bag', 'info', '--json', str(path)]):
        status = watercraft_main(argv)
        err = capsys.readouterr().err
        assert status == 2 and 'Traceback' not in err, argv
        assert err.startswith('watercraft: error: ') and len(err.strip().splitlines()) == 1, err
        assert f'at byte {start}' in err
    assert watercraft_main(['bag', 'info', '--check', str(path)]) == 1
    assert 'zstd' in capsys.readouterr().out
    result = recover_bag(path, tmp_path / 'fixed')
    assert result.message_count == 600 - lost


# -- not a regular file ----------------------------------------------------------------


@pytest.mark.parametrize('argv', [['bag', 'info'], ['bag', 'info', '--check'],
                                  ['bag', 'recover', '{out}']], ids=['info', 'check', 'recover'])
def test_fifo_is_refused_at_once(tmp_path, capsys, argv):
    fifo = tmp_path / 'x.mcap'
    os.mkfifo(fifo)
    args = argv[:2] + [str(fifo)] + [a.format(out=tmp_path / 'out') for a in argv[2:]]
    assert watercraft_main(args) == 2
    assert 'FIFO, not a regular file or a bag folder' in capsys.readouterr().err


def test_fifo_inside_a_bag_folder_is_refused(tmp_path):
    folder = tmp_path / 'bag'
    folder.mkdir()
    os.mkfifo(folder / 'bag.mcap')
    with pytest.raises(BagError, match='FIFO'):
        BagReader(folder).open()
    with pytest.raises(BagError, match='FIFO'):
        list(read_messages(folder))


def test_truncated_summary_keeps_every_message(tmp_path):
    """Killed while writing the summary: the data section is whole; nothing is lost."""
    src = write_counter_bag(tmp_path / 'src')
    data = mcap_of(src).read_bytes()
    with open(mcap_of(src), 'rb') as f:
        from mcap.reader import make_reader

        summary_start = make_reader(f).get_summary()  # noqa: F841 - the file reads
    footer = len(data) - 37
    summary_start = struct.unpack_from('<Q', data, footer + 9)[0]
    mcap_of(src).write_bytes(data[:summary_start + 20])
    result = recover_bag(src, tmp_path / 'fixed')
    assert result.message_count == 600
    assert all(not d.lost_messages for d in result.damage)
