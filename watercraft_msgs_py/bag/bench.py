"""Figures for the bag layer: the loss on a SIGKILL, the cost of the flush policy, the cost of
verification on read. ``watercraft bag bench`` prints them (also ``python -m
watercraft_msgs_py.bag.bench``); ``bench_lines()`` is the function a wider bench calls.

The SIGKILL trials run a pure writer (``write_stream``: what the recorder does with each
message, without the middleware) in a child process, kill it at a random moment with
SIGKILL, recover the file and measure how old the newest recovered message was at the kill.
"""

import argparse
import json
import multiprocessing
import os
from pathlib import Path
import random
import signal
import struct
import tempfile
import time

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.msgtypes import jazzy_typestore
from watercraft_msgs_py.bag.reader import BagReader
from watercraft_msgs_py.bag.recover import recover_bag
from watercraft_msgs_py.bag.scan import scan_mcap
from watercraft_msgs_py.bag.writer import BagWriter
from watercraft_msgs_py.bag.writer import FlushPolicy

STREAM_TOPIC = '/bench/counter'
STREAM_TYPE = 'std_msgs/msg/UInt64'
CDR_HEADER = b'\x00\x01\x00\x00'  # little-endian CDR encapsulation


def counter_cdr(i):
    """CDR bytes of a ``std_msgs/msg/UInt64`` holding ``i``."""
    return CDR_HEADER + struct.pack('<Q', i)


def counter_of(cdr):
    return struct.unpack_from('<Q', cdr, 4)[0]


def write_stream(path, rate_hz, seconds, policy, started=None, stats=None, typestore=None,
                 written=None):
    """Write ``rate_hz`` counter messages per second for ``seconds``, stamped with wall time.

    Parameters
    ----------
    started : multiprocessing Event, optional
        Set once the first message is written.
    written : (multiprocessing Array, multiprocessing Value), optional
        The stamps of the messages whose ``write`` has returned, and their number.
    stats : dict, optional
        Filled with ``flush_s`` (time of each chunk write incl. fsync) and ``cpu_s``.

    Returns
    -------
    int
        Messages written.
    """
    period = 1.0 / rate_hz
    n = int(rate_hz * seconds)
    with BagWriter(path, policy=policy, typestore=typestore) as bag:
        bag.add_topic(STREAM_TOPIC, STREAM_TYPE)
        cpu0 = time.process_time()
        t0 = time.monotonic()
        for i in range(n):
            delay = t0 + i * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # pacing the generated stream, not synchronising
            stamp = time.time_ns()
            bag.write(STREAM_TOPIC, stamp, counter_cdr(i))
            if written is not None and i < len(written[0]):
                written[0][i] = stamp
                written[1].value = i + 1
            if i == 0 and started is not None:
                started.set()
        if stats is not None:
            stats['flush_s'] = bag.chunk_write_s  # the chunks written while recording
            stats['cpu_s'] = time.process_time() - cpu0
    return n


def counter_typestore():
    """A type store with only ``std_msgs/msg/UInt64`` (quick to build, unlike Jazzy's)."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores

    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg('uint64 data', STREAM_TYPE))
    return store


def _stream_child(path, rate_hz, interval_s, started, written):
    write_stream(path, rate_hz, 3600.0, FlushPolicy(max_chunk_interval_s=interval_s),
                 started=started, typestore=counter_typestore(), written=written)


def kill_trial(path, rate_hz=1000.0, interval_s=0.2, kill_after_s=(0.3, 1.0), rng=random):
    """SIGKILL a stream writer at a random moment; return (kill_ns, written, recovered).

    ``written`` holds the stamps of the messages the writer had written (their ``write``
    returned) when it was killed, by counter; ``recovered`` the ``(stamp, counter)`` of the
    messages recovered from the killed file, in order (empty when none could be).
    """
    ctx = multiprocessing.get_context('forkserver')
    # The fork server imports these once; each writer is then forked ready (no rclpy, no
    # middleware threads in it, unlike a fork of the caller).
    ctx.set_forkserver_preload(['watercraft_msgs_py.bag.bench'])
    started = ctx.Event()
    written = (ctx.Array('q', int(rate_hz * (kill_after_s[1] + 60)), lock=False),
               ctx.Value('q', 0, lock=False))
    proc = ctx.Process(target=_stream_child,
                       args=(str(path), rate_hz, interval_s, started, written))
    proc.start()
    try:
        if not started.wait(30):
            raise RuntimeError('the stream writer did not start within 30 s')
        time.sleep(rng.uniform(*kill_after_s))  # the random moment of the kill
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.join(10)
    out = Path(str(path) + '_recovered')
    stamps = list(written[0][:written[1].value])
    try:
        recover_bag(path, out)
    except BagError:
        return kill_ns, stamps, []
    with BagReader(out) as bag:
        got = [(t, counter_of(d)) for _, _, t, d in bag.messages()]
    return kill_ns, stamps, got


def _mb_per_s(nbytes, seconds):
    return nbytes / 1e6 / seconds if seconds > 0 else float('inf')


def read_figures(folder, frames=60):
    """Read throughput of one image bag: unverified, rosbags + CRCs, and the full check."""
    from mcap.reader import make_reader

    path = Path(folder) / 'images'
    frame = bytes(640 * 480 * 3)
    with BagWriter(path, policy=FlushPolicy(fsync=False)) as bag:
        bag.add_topic('/bench/image', 'std_msgs/msg/UInt8MultiArray')
        for i in range(frames):
            bag.write('/bench/image', 1_700_000_000_000_000_000 + i * 33_000_000,
                      CDR_HEADER + struct.pack('<III', 0, 0, len(frame)) + frame)
    mcap = next(path.glob('*.mcap'))
    size = mcap.stat().st_size
    # The same frames written by rosbags' own writer, whose chunks carry no CRC: what
    # BagReader costs without the checks.
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer

    plain_path = Path(folder) / 'images_without_crc'
    store = jazzy_typestore()
    with Writer(plain_path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/bench/image', 'std_msgs/msg/UInt8MultiArray',
                                     typestore=store)
        for i in range(frames):
            writer.write(conn, 1_700_000_000_000_000_000 + i * 33_000_000,
                         CDR_HEADER + struct.pack('<III', 0, 0, len(frame)) + frame)
    t = time.perf_counter()
    with BagReader(plain_path) as bag:
        k = sum(1 for _ in bag.messages())
    unchecked = time.perf_counter() - t
    lines = []
    t = time.perf_counter()
    with open(mcap, 'rb') as f:
        n = sum(1 for _ in make_reader(f, validate_crcs=False).iter_messages())
    plain = time.perf_counter() - t
    t = time.perf_counter()
    with BagReader(path) as bag:
        m = sum(1 for _ in bag.messages())
    verified = time.perf_counter() - t
    t = time.perf_counter()
    result = scan_mcap(mcap)
    check = time.perf_counter() - t
    assert n == m == k == result.messages == frames
    lines.append(f'read {size / 1e6:.0f} MB of 640x480 frames: BagReader without CRCs to '
                 f'check (rosbags-written file) {_mb_per_s(size, unchecked):.0f} MB/s, with '
                 f'them (summary + every chunk) {_mb_per_s(size, verified):.0f} MB/s; mcap '
                 f'library without checks {_mb_per_s(size, plain):.0f} MB/s; bag info '
                 f'--check (every CRC and record) {_mb_per_s(size, check):.0f} MB/s')
    return lines


def flush_figures(folder, seconds):
    """Cost of the flush policies on a 1 kHz stream: chunk writes, their time, CPU."""
    lines = []
    for name, policy in (('size only (rosbag2 default)', FlushPolicy.size_only()),
                         ('1 s chunks, no fsync', FlushPolicy(fsync=False)),
                         ('1 s chunks + fsync (boat)', FlushPolicy.boat()),
                         ('0.2 s chunks + fsync', FlushPolicy(max_chunk_interval_s=0.2))):
        stats = {}
        path = Path(folder) / f'flush_{len(lines)}'
        n = write_stream(path, 1000.0, seconds, policy, stats=stats)
        flushes = stats['flush_s']
        mean_ms = 1e3 * sum(flushes) / len(flushes) if flushes else 0.0
        max_ms = 1e3 * max(flushes) if flushes else 0.0
        lines.append(f'1 kHz x {seconds:.0f} s, {name}: {len(flushes)} chunks written while '
                     f'recording, {mean_ms:.2f} ms mean / {max_ms:.2f} ms max per chunk, '
                     f'writer CPU {100 * stats["cpu_s"] / seconds:.1f} % '
                     f'({n} messages)')
    return lines


def kill_figures(folder, trials=5, interval_s=0.5):
    """Age of the newest recovered message at a SIGKILL, over ``trials`` random kills."""
    ages, oldest = [], []
    for k in range(trials):
        kill_ns, written, got = kill_trial(Path(folder) / f'kill_{k}', interval_s=interval_s,
                                           kill_after_s=(interval_s, 4 * interval_s))
        ages.append((kill_ns - got[-1][0]) * 1e-9 if got else float('inf'))
        lost = written[len(got):]
        oldest.append((written[-1] - lost[0]) * 1e-9 if lost else 0.0)
    return [f'SIGKILL of a 1 kHz writer, chunk interval {interval_s} s, {trials} random '
            f'kills: the newest recovered message was {min(ages):.3f} .. {max(ages):.3f} s '
            f'old at the kill; the oldest message lost was {min(oldest):.3f} .. '
            f'{max(oldest):.3f} s older than the newest written (bound: the interval)']


def bench_lines(seconds=3.0, trials=5):
    """All figures, as printable lines."""
    with tempfile.TemporaryDirectory(prefix='watercraft_bag_bench_') as folder:
        return (flush_figures(folder, seconds) + read_figures(folder)
                + kill_figures(folder, trials))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=3.0)
    parser.add_argument('--trials', type=int, default=5)
    parser.add_argument('--json', metavar='FILE', help='also write the lines as JSON')
    args = parser.parse_args(argv)
    lines = []
    for line in bench_lines(args.seconds, args.trials):
        print(line, flush=True)
        lines.append(line)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump({'lines': lines}, stream, indent=2)


if __name__ == '__main__':
    main()
