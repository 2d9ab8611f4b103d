"""``watercraft replay BAG``: a recorded bag through the real vision node processes.

    watercraft replay bags/turn_crossing                 # -> bags/turn_crossing_replay/
    watercraft replay my_run.mcap --out /tmp/r --rate 0.5

The nodes run as their own processes (their console scripts), in the isolated ROS
environment, in the bag's namespace.  Everything they publish is recorded, with the input,
into a new rosbag2 MCAP bag DIR; then a summary is printed (frames in and out per node,
latency per stage, detections against the ground-truth sidecar <bag>.truth.json where
there is one) and pictures are written to DIR/pictures (overlay frames, a contact sheet,
and Otsu-threshold traces across scale); the nodes' logs go to DIR/logs.

An existing DIR is refused; --force replaces it when it is a previous replay (a bag
directory), never any other folder.  Ctrl-C or SIGTERM stops the replay: the nodes are
stopped, the bag is closed and the summary covers the frames played so far.
"""

import argparse
import json
import math
from pathlib import Path
import shutil
import signal
import sys
import tempfile
import threading
import time

from watercraft_msgs_py import topics as T
from watercraft_msgs_py.cli import plain_text
from watercraft_vision.tools.replay_summary import format_summary
from watercraft_vision.tools.replay_summary import join_topic
from watercraft_vision.tools.replay_summary import STAGES
from watercraft_vision.tools.replay_summary import summarise
from watercraft_vision.tools.replay_summary import write_pictures

# With pacing, how long the overlay waits for a frame's obstacles (within the pacer's 10 s)
PACED_OVERLAY_WAIT_S = 5.0
VISION_PROCESSES = ('psi_node', 'horizon_node', 'water_node', 'obstacle_node', 'overlay_node')
# The vision nodes that read each topic a bag can play.
PLAYED_TOPIC_READERS = {
    T.CAMERA_IMAGE: ('psi_node', 'water_node', 'overlay_node'),
    T.CAMERA_INFO: ('obstacle_node', 'overlay_node'),
    T.HEADING_DEG: ('obstacle_node', 'overlay_node'),
}
SUMMARY_FILE = 'replay_summary.json'


def register(subparsers):
    parser = subparsers.add_parser(
        'replay', help='play a bag through the vision node processes and record the outputs',
        description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', help='rosbag2 directory or .mcap file')
    parser.add_argument('--out', help='output bag directory (default: next to the input, '
                        'suffixed _replay); it must not exist, unless --force')
    parser.add_argument('--force', action='store_true',
                        help='replace the output directory when it holds a previous replay')
    parser.add_argument('--rate', type=float, default=1.0, help='playback rate (default 1)')
    parser.add_argument('--namespace', help="namespace of the nodes (default: the bag's, "
                        'else /watercraft)')
    parser.add_argument('--params-file', help='parameters for the nodes')
    parser.add_argument('--timeout', type=float, default=60.0,
                        help='seconds to wait for the nodes to start and to answer')
    parser.add_argument('--no-pace', action='store_true',
                        help='play at the recorded timing even when the nodes lag (frames '
                        'they drop are then reported); default: wait for each answer')
    parser.add_argument('--max-pictures', type=int, default=24,
                        help='overlay frames written as PNG at most (evenly spaced)')
    parser.set_defaults(handler=replay_command)


def default_out_dir(bag):
    path = Path(bag)
    stem = path.stem if path.suffix == '.mcap' else path.name
    return path.parent / f'{stem}_replay'


def truth_sidecar(bag):
    """The ground-truth sidecar of a bag (``<bag>.truth.json`` beside it), or None."""
    path = Path(bag)
    stem = path.stem if path.suffix == '.mcap' else path.name
    candidates = [path.parent / f'{stem}.truth.json']
    if path.suffix == '.mcap':
        candidates.append(path.parent.parent / f'{path.parent.name}.truth.json')
    for candidate in candidates:
        if candidate.is_file():
            return json.loads(candidate.read_text())
    return None


def _namespace_of(topic_names):
    for name in topic_names:
        suffix = '/' + T.CAMERA_IMAGE
        if name.endswith(suffix):
            return name[:-len(suffix)] or '/'
    return None


def _looks_like_a_replay(path):
    # A replay output is a bag directory (an interrupted one may lack the summary); --force
    # must never remove a folder that is not one, whatever path it is given.
    return any((path / name).exists() for name in (SUMMARY_FILE, 'metadata.yaml', 'pictures'))


def _prepare_out(out, force=False):
    from watercraft_msgs_py.cli import CommandError

    out = Path(out)
    if not out.exists():
        return out
    if not out.is_dir():
        raise CommandError(f'{out} exists and is not a directory; choose another --out')
    if any(out.iterdir()) and not _looks_like_a_replay(out):
        raise CommandError(f'{out} exists and is not a previous replay; choose another --out')
    if any(out.iterdir()) and not force:
        raise CommandError(f'{out} holds a previous replay; add --force to replace it, or '
                           'choose another --out')
    shutil.rmtree(out)
    return out


def check_node_params(params_file, node_names, namespace):
    """Refuse a params file the node processes would refuse, before any is started."""
    from watercraft_msgs_py.cli import CommandError
    from watercraft_msgs_py.params import check_params_files
    from watercraft_msgs_py.params import ParameterError
    from watercraft_msgs_py.paths import find_share_file
    from watercraft_vision.tools.node_table import load_node_class

    path = params_file or str(find_share_file('config', 'watercraft.yaml'))
    try:
        check_params_files([path], [load_node_class(name).PARAMETERS for name in node_names],
                           namespace)
    except ParameterError as exc:
        raise CommandError(str(exc)) from None


def replay_command(args):
    from watercraft_msgs_py.bag import bag_info
    from watercraft_msgs_py.bag import BagError
    from watercraft_msgs_py.cli import CommandError

    try:
        info = bag_info(args.bag)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    if not args.rate > 0:
        raise CommandError(f'--rate must be > 0, got {args.rate}')
    names = [t.name for t in info.topics]
    namespace = args.namespace or _namespace_of(names) or T.DEFAULT_NAMESPACE
    camera_topic = join_topic(namespace, T.CAMERA_IMAGE)
    if camera_topic not in names:
        raise CommandError(f'{args.bag} has no {camera_topic} topic (topics: '
                           f'{", ".join(names) or "none"})')
    check_node_params(args.params_file, VISION_PROCESSES, namespace)
    out = _prepare_out(args.out or default_out_dir(args.bag), force=args.force)
    truth = truth_sidecar(args.bag)
    result = run_replay(args.bag, out, namespace=namespace, rate=args.rate,
                        params_file=args.params_file, timeout_s=args.timeout,
                        extra_params=params_from_truth(truth), pace=not args.no_pace)
    if not (out / 'metadata.yaml').is_file():
        print('replay: interrupted before recording began; nothing written', file=sys.stderr)
        return 0
    summary = summarise(out, namespace, truth)
    summary['run'] = result
    pictures = write_pictures(out, namespace, max_pictures=args.max_pictures)
    summary['pictures'] = [str(p) for p in pictures]
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2, default=_json_default))
    print(format_summary(summary, out))
    if result['interrupted']:
        return 0  # stopped by the user: the partial replay is complete as far as it went
    return 1 if summary.get('problems') else 0


def params_from_truth(truth):
    """Node parameters a bag's sidecar knows (the camera height, for ranges), or {}."""
    if truth and truth.get('camera_height_m'):
        return {'obstacle_node': {'camera_height_m': float(truth['camera_height_m'])}}
    return {}


def _json_default(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, 'tolist'):
        return value.tolist()
    return str(value)


def run_replay(bag, out, namespace, rate=1.0, params_file=None, timeout_s=60.0,
               node_names=VISION_PROCESSES, log=print, extra_params=None, pace=True):
    """Start the node processes, play ``bag`` into them, record everything into ``out``.

    ``extra_params`` (``{node_name: {param: value}}``) go into a second params file after
    ``params_file``, so they win over it.  With ``pace`` each frame waits (at most 10 s)
    for the last stage's answer (the overlay, else the obstacles) before the next is played,
    on top of the recorded timing.  A KeyboardInterrupt (Ctrl-C; SIGTERM is turned into
    one) ends the playing early: the nodes are stopped and the bag is closed either way.
    The nodes' logs end up in ``out/logs`` (nowhere else once this returns).

    Returns
    -------
    dict
        ``published`` (messages played), ``recorded`` (per topic), ``wall_s``, ``logs``
        (stderr log per node), ``exit_codes`` and ``interrupted``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from tqdm import tqdm

    from watercraft_msgs_py.bag import bag_info
    from watercraft_msgs_py.bag.play import BagPlayer
    from watercraft_msgs_py.bag.play import OutputPacer
    from watercraft_msgs_py.bag.play import PacerGroup
    from watercraft_msgs_py.bag.record import BagRecorder
    from watercraft_msgs_py.paths import find_share_file
    from watercraft_msgs_py.procs import NodeProcess
    from watercraft_msgs_py.procs import wait_for_node
    from watercraft_msgs_py.procs import wait_for_subscribers
    from watercraft_msgs_py.ros_env import apply_isolated_ros_env
    from watercraft_msgs_py.testing import wait_for

    apply_isolated_ros_env()
    # the recorder and player announce every topic at INFO: keep the summary readable
    for logger in ('watercraft_bag_recorder', 'watercraft_bag_player'):
        rclpy.logging.set_logger_level(logger, rclpy.logging.LoggingSeverity.WARN)
    info = bag_info(bag)
    frames = next(t.count for t in info.topics if t.name == join_topic(namespace, T.CAMERA_IMAGE))
    params = params_file or str(find_share_file('config', 'watercraft.yaml'))
    # the logs live in a temporary folder until the bag exists, then move into it
    log_dir = Path(tempfile.mkdtemp(prefix='watercraft_replay_logs_'))
    params_args = ['--params-file', params]
    if pace and {'overlay_node', 'obstacle_node'} <= set(node_names):
        # Paced on the overlay: its answer must mean the obstacles of that frame are in, or
        # a slow obstacle_node misses the next frame (the overlay draws without them after
        # its live default of 0.3 s and the pacer sends the next one).
        extra_params = dict(extra_params or {})
        extra_params['overlay_node'] = dict(extra_params.get('overlay_node', {}),
                                            max_wait_s=PACED_OVERLAY_WAIT_S)
    if extra_params:
        import yaml
        log_dir.mkdir(parents=True, exist_ok=True)
        extra = log_dir / 'replay_params.yaml'
        extra.write_text(yaml.safe_dump(
            {f'/**/{node}': {'ros__parameters': values}
             for node, values in extra_params.items()}))
        params_args += ['--params-file', str(extra)]
    processes = [NodeProcess([name, '--ros-args', '-r', f'__ns:={namespace}'] + params_args,
                             name=name, log_dir=log_dir)
                 for name in node_names]
    context = Context()
    rclpy.init(context=context)
    started = time.monotonic()
    recorder = player = node = executor = pacer = progress = None
    exit_codes = {}
    paced = None
    interrupted = False
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous_sigterm = signal.signal(signal.SIGTERM, _raise_interrupt) if in_main_thread \
        else None
    try:
        node = rclpy.create_node('watercraft_replay', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for proc in processes:
            proc.start()
        for proc in processes:
            wait_for_node(node, proc.name, namespace=namespace, timeout_s=timeout_s,
                          processes=processes)
        outputs = sorted({join_topic(namespace, topic) for _, topic, _ in STAGES}
                         | {join_topic(namespace, T.OBSTACLES_ENU)})
        inputs = [t.name for t in info.topics]
        recorder = BagRecorder(out, topics=inputs + outputs, node_or_context=context)
        recorder.start()
        progress = tqdm(total=frames, desc='replay', unit='frame', file=sys.stderr,
                        disable=None)

        pacer = None
        last_stages = [(topic, kind) for node_name, topic, kind in (
            ('overlay_node', T.OVERLAY, 'sensor_msgs/msg/Image'),
            ('obstacle_node', T.OBSTACLES, 'geometry_msgs/msg/PoseArray'),
            ('water_node', T.WATER_EDGE, 'geometry_msgs/msg/PolygonStamped'))
            if node_name in node_names]
        if pace and last_stages:
            # Wait for each last stage's answer to each frame (retrying a frame one of them
            # lost in discovery: obstacle_node may match psi_node a moment after the overlay
            # has), so a slow machine slows the replay down instead of dropping frames (a
            # water_node slower than the overlay on a starved machine dropped 2 of 10).
            pacer = PacerGroup([
                OutputPacer(context, join_topic(namespace, T.CAMERA_IMAGE),
                            join_topic(namespace, topic), kind, timeout_s=min(timeout_s, 10.0))
                for topic, kind in last_stages])

        def on_publish(topic, timestamp_ns, index):
            answer = pacer(topic, timestamp_ns, index) if pacer is not None else None
            if topic == join_topic(namespace, T.CAMERA_IMAGE) and answer is not False:
                progress.update(1)
            return answer

        player = BagPlayer(context, bag, rate=rate, on_publish=on_publish)
        # Every played topic must reach the recorder, and the camera the psi and overlay
        # nodes, before the first message; outputs must be subscribed by the recorder.
        wait_for(lambda: set(inputs + outputs) <= set(recorder.subscribed), timeout_s,
                 description='the recorder subscribed to every topic')
        # Every node reading a played topic must be subscribed before the first message
        # (the recorder is one more): the compass's few best-effort messages of a short
        # bag are gone before a subscription discovered late on a loaded machine.
        for topic, readers in PLAYED_TOPIC_READERS.items():
            topic = join_topic(namespace, topic)
            if topic in inputs:
                wait_for_subscribers(node, topic, timeout_s=timeout_s, processes=processes,
                                     count=1 + sum(n in node_names for n in readers))
        if pacer is not None:
            pacer.wait_for_publisher(timeout_s)
        log(f'replay: playing {frames} camera frames into {out}')
        player.play()
        progress.close()
        if pacer is not None:
            pacer.close()
            paced = {'resent': pacer.resent, 'timeouts': pacer.timeouts}
        # Wait for the answers to the last frames, then a short quiet drain.
        answering = [join_topic(namespace, topic) for _, topic, _ in STAGES]
        try:
            wait_for(lambda: all(recorder.counts.get(t, 0) >= frames for t in answering),
                     timeout_s=max(10.0, 2.0 * frames / max(rate, 1e-3)),
                     description='answers to every frame')
        except TimeoutError as exc:
            log(f'warning: {exc} (some frames were dropped or a node lagged)')
        recorder.drain(timeout_s=0.5)
    except KeyboardInterrupt:
        interrupted = True
        log('replay: interrupted; stopping the nodes and closing the bag')
    finally:
        # A second Ctrl-C must not cut the closing short (a half-written bag, orphan nodes);
        # every step below is bounded by its own timeout.
        previous_sigint = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main_thread \
            else None
        try:
            if progress is not None:
                progress.close()
            if player is not None:
                player.stop()
            if pacer is not None and paced is None:
                pacer.close()
            if recorder is not None:
                recorder.stop()
            if player is not None:
                player.close()
            if recorder is None and Path(out).is_dir():
                shutil.rmtree(out, ignore_errors=True)  # stopped while the bag was created
            for proc in processes:
                exit_codes[proc.name] = proc.stop() if proc.running else proc.poll()
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
            # destroying the context releases the DDS participant (and its shared memory)
            # now, not in the interpreter's teardown, where Fast DDS aborts
            context.destroy()
            logs = _move_logs(log_dir, Path(out), processes)
        finally:
            if in_main_thread:
                signal.signal(signal.SIGINT, previous_sigint)
                signal.signal(signal.SIGTERM, previous_sigterm)
    return {
        'published': getattr(player, 'published', 0),
        'recorded': dict(getattr(recorder, 'counts', {})),
        'wall_s': round(time.monotonic() - started, 2),
        'logs': logs,
        'exit_codes': exit_codes,
        'paced': paced,
        'interrupted': interrupted,
    }


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _move_logs(log_dir, out, processes):
    """Move the nodes' logs into ``out/logs`` (or drop them if no bag was written)."""
    if not out.is_dir():
        shutil.rmtree(log_dir, ignore_errors=True)
        return {}
    target = out / 'logs'
    shutil.rmtree(target, ignore_errors=True)
    shutil.move(str(log_dir), str(target))
    return {p.name: str(target / p.stderr_path.name) for p in processes}
