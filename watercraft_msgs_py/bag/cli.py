"""``watercraft bag info | play | record | recover | bench``: rosbag2 MCAP bags.

The bags are Jazzy rosbag2 bags (metadata version 9, MCAP, CDR): on a ROS install
``ros2 bag info`` and ``ros2 bag play`` take them too, and this command takes theirs.
Registration stays cheap: rclpy is imported inside the handlers only.

Exit status: 0 done; 1 ``info --check`` found damage, or ``recover`` lost something (a
damaged region, an unfinished file, a topic it could not copy); 2 an error (one line).
"""

import json
import signal
import sys
import threading

from watercraft_msgs_py.bag.bench import bench_lines
from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.info import bag_info
from watercraft_msgs_py.bag.info import check_bag
from watercraft_msgs_py.bag.recover import recover_bag
from watercraft_msgs_py.bag.writer import FlushPolicy
from watercraft_msgs_py.cli import CommandError


def register(subparsers):
    bag = subparsers.add_parser(
        'bag', help='inspect, play and record rosbag2 (MCAP) bags',
        description='Inspect, play and record rosbag2 bags with MCAP storage (what Jazzy '
                    'records; ros2 bag play accepts what this writes).')
    sub = bag.add_subparsers(dest='bag_command', metavar='SUBCOMMAND')
    bag.set_defaults(handler=lambda args: bag.print_help() or 2)

    info = sub.add_parser('info', help='topics, types, counts, duration and rates of a bag')
    info.add_argument('bag', metavar='BAG', help='bag directory or single .mcap file')
    info.add_argument('--json', action='store_true', help='print the summary as JSON')
    info.add_argument('--no-scan', action='store_true',
                      help='use the index only (faster; topic rates over the whole bag)')
    info.add_argument('--check', action='store_true',
                      help='verify every chunk, the data section and the index by their '
                           'CRCs; report each damaged chunk (offset, time range, messages '
                           'lost); exit status 1 when anything is damaged')
    info.set_defaults(handler=info_command)

    play = sub.add_parser(
        'play', help='publish a bag on its topics',
        description='Publish the recorded messages (raw CDR) with the recorded timing, at a '
                    'chosen rate, or as fast as the subscribers keep up.')
    play.add_argument('bag', metavar='BAG', help='bag directory or single .mcap file')
    play.add_argument('--rate', '-r', type=float, default=1.0,
                      help='speed factor for the recorded timing (default 1.0)')
    play.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    play.add_argument('--clock', nargs='?', type=float, const=40.0, default=None,
                      metavar='HZ', help='publish /clock with the bag time (default 40 Hz)')
    play.add_argument('--loop', '-l', action='store_true', help='play again at the end')
    play.add_argument('--as-fast-as-subscribers', action='store_true',
                      help='ignore timing: reliable publishers, wait for a subscriber on '
                           'every topic, send each message once the last is acknowledged')
    play.add_argument('--wait-for-subscribers', type=int, default=None, metavar='N',
                      help='matched subscribers every topic needs before playback starts')
    play.add_argument('--subscriber-timeout', type=float, default=10.0, metavar='S',
                      help='seconds to wait for subscribers / acknowledgements (default 10)')
    play.add_argument('--delay', type=float, default=0.5, metavar='S',
                      help='seconds between creating publishers and the first message, for '
                           'discovery, when no subscribers are awaited (default 0.5)')
    play.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO',
                      help='publish a recorded topic under another name')
    play.set_defaults(handler=play_command)

    record = sub.add_parser(
        'record', help='record topics into a new bag (Ctrl-C or SIGTERM closes it properly)',
        description='Record topics into a new rosbag2 MCAP bag. Ctrl-C or SIGTERM stops '
                    'recording and closes the bag properly; the count printed is the number '
                    'of messages in the file.')
    record.add_argument('out', metavar='OUT', help='bag directory to create')
    record.add_argument('topics', nargs='*', metavar='TOPIC', help='topics to record')
    record.add_argument('--all', '-a', action='store_true', dest='all_topics',
                        help='record every topic (except hidden ones)')
    record.add_argument('--exclude', '-x', metavar='REGEX',
                        help='with --all: topics not to record')
    record.add_argument('--duration', type=float, metavar='S', help='stop after S seconds')
    record.add_argument('--max-messages', type=int, metavar='N',
                        help='stop after N messages')
    record.add_argument('--max-chunk-interval', type=float, default=1.0, metavar='S',
                        help='write a chunk once its oldest message is S seconds old: what '
                             'a SIGKILL or power cut loses at most (default 1.0)')
    record.add_argument('--max-chunk-size', type=float, default=1.0, metavar='MIB',
                        help='write a chunk once it holds MIB mebibytes (default 1)')
    record.add_argument('--no-fsync', action='store_true',
                        help='do not fsync after each chunk (faster; a power cut may then '
                             'lose what the OS had not yet written)')
    record.add_argument('--compression', choices=('none', 'zstd', 'lz4'), default='none',
                        help='chunk compression (default none, as Jazzy records)')
    record.set_defaults(handler=record_command)

    recover = sub.add_parser(
        'recover', help='copy every good message of a damaged or unfinished bag into a new bag',
        description='A recorder killed without closing (power loss, SIGKILL) leaves an MCAP '
                    'file without its index, and a flipped bit damages a chunk. This verifies '
                    'every chunk by its CRC, skips damaged ones and goes on with the next '
                    'valid one, copies every good message into a new, properly closed bag, '
                    'and reports what was lost (time ranges, messages per topic). Exit '
                    'status 1 when anything was lost, 2 when nothing could be recovered.')
    recover.add_argument('bag', metavar='BAG', help='damaged bag directory or .mcap file')
    recover.add_argument('out', metavar='OUT', help='bag directory to create')
    recover.set_defaults(handler=recover_command)

    bench = sub.add_parser(
        'bench', help='read throughput with and without verification; cost of the flush policy')
    bench.add_argument('--seconds', type=float, default=3.0, metavar='S',
                       help='length of each measured stream (default 3)')
    bench.set_defaults(handler=bench_command)


def info_command(args):
    try:
        report = check_bag(args.bag) if args.check else None
        if report is not None and not report.ok:
            # The summary may be what is damaged: print the check only.
            if args.json:
                print(json.dumps({'path': str(args.bag), 'integrity': 'damaged',
                                  'report': report.lines()}, indent=2))
            else:
                print('\n'.join(report.lines()))
            return 1
        info = bag_info(args.bag, scan=not args.no_scan)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        out = {
            'path': str(info.path), 'storage': info.storage, 'version': info.version,
            'message_count': info.message_count, 'start_ns': info.start_ns,
            'end_ns': info.end_ns, 'duration_s': info.duration_s, 'rate_hz': info.rate_hz,
            'topics': [{'name': t.name, 'type': t.msgtype, 'count': t.count,
                        'rate_hz': t.rate_hz} for t in info.topics]}
        if report is not None:
            out['integrity'] = 'ok'
        print(json.dumps(out, indent=2))
    else:
        print(info.format())
        if report is not None:
            print('\n'.join(report.lines()))
    return 0


def recover_command(args):
    try:
        result = recover_bag(args.bag, args.out)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    for topic, n in result.counts.items():
        print(f'  {topic}: {n}')
    for topic, why in result.skipped_topics.items():
        print(f'  skipped {topic}: {why}', file=sys.stderr)
    for line in result.loss_lines():
        print(f'  {line}', file=sys.stderr)
    end = ('with losses (above)' if result.lost_anything
           else 'every message kept, but the file was damaged (above)' if result.damage
           else 'the file was complete and every CRC good')
    print(f'recovered {result.message_count} messages into {result.path}; {end}')
    return 1 if result.lost_anything else 0


def bench_command(args):
    for line in bench_lines(seconds=args.seconds):
        print(line, flush=True)
    return 0


class _StopOnSignal:
    """SIGINT and SIGTERM set an event (the loop then closes things in order)."""

    def __init__(self):
        self.event = threading.Event()
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        return self.event

    def _handler(self, signum, frame):
        self.event.set()

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


def _init_rclpy():
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    # Our own handlers: rclpy's would shut the context down before the bag is closed.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return rclpy


def _parse_remaps(items):
    remap = {}
    for item in items:
        if ':=' not in item:
            raise CommandError(f'--remap takes FROM:=TO, got {item!r}')
        src, dst = item.split(':=', 1)
        remap[src] = dst
    return remap


def play_command(args):
    remap = _parse_remaps(args.remap)
    if not args.rate > 0:
        raise CommandError(f'--rate must be > 0, got {args.rate}')
    rclpy = _init_rclpy()
    player = None
    try:
        with _StopOnSignal() as stop:
            from watercraft_msgs_py.bag.play import BagPlayer

            try:
                player = BagPlayer(
                    None, args.bag, rate=args.rate, topics=args.topics,
                    clock=args.clock is not None, clock_hz=args.clock or 40.0, loop=args.loop,
                    as_fast_as_subscribers=args.as_fast_as_subscribers,
                    wait_for_subscribers=args.wait_for_subscribers,
                    subscriber_timeout_s=args.subscriber_timeout, remap=remap,
                    start_delay_s=args.delay)
            except BagError as exc:
                raise CommandError(str(exc)) from None
            for topic, why in player.skipped_topics.items():
                print(f'skipping {topic}: {why}', file=sys.stderr)
            player.start()
            while not player.done.wait(0.1):
                if stop.is_set():
                    player.stop()
            try:
                player.wait(0)
            except BagError as exc:
                raise CommandError(str(exc)) from None
            print(f'played {player.published} messages from {args.bag}')
    finally:
        if player is not None:
            player.close()
        rclpy.try_shutdown()
    return 0


def record_command(args):
    if not args.topics and not args.all_topics:
        raise CommandError('give the topics to record, or --all')
    try:
        policy = FlushPolicy(max_chunk_bytes=int(args.max_chunk_size * (1 << 20)),
                             max_chunk_interval_s=args.max_chunk_interval,
                             fsync=not args.no_fsync, compression=args.compression)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    rclpy = _init_rclpy()
    recorder = None
    try:
        with _StopOnSignal() as stop:
            from watercraft_msgs_py.bag.record import BagRecorder

            try:
                recorder = BagRecorder(args.out, args.topics, all_topics=args.all_topics,
                                       exclude=args.exclude, policy=policy)
            except BagError as exc:
                raise CommandError(str(exc)) from None
            print(f'recording into {recorder.path} (Ctrl-C to stop)', file=sys.stderr,
                  flush=True)
            recorder.spin_until_stopped(stop, duration_s=args.duration,
                                        max_messages=args.max_messages)
            count = recorder.stop()
            counts = dict(recorder.counts)
            never = [t for t in recorder.topics if t not in counts]
        for topic, n in counts.items():
            print(f'  {topic}: {n}')
        for topic in never:
            print(f'  {topic}: never published', file=sys.stderr)
        print(f'recorded {count} messages into {recorder.path}', flush=True)
    finally:
        if recorder is not None:
            recorder.stop()
        rclpy.try_shutdown()
    return 0
