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

VISION_PROCESSES = ('psi_node', 'horizon_node', 'water_node', 'obstacle_node', 'overlay_node')
# (output topic, input topic it answers) per stage, for counts and latencies
STAGES = (
    ('psi_node', T.PSI, T.CAMERA_IMAGE),
    ('horizon_node', T.HORIZON, T.PSI),
    ('water_node', T.WATER_MASK, T.CAMERA_IMAGE),
    ('water_node', T.WATER_EDGE, T.CAMERA_IMAGE),
    ('obstacle_node', T.OBSTACLES, T.HORIZON),
    ('obstacle_node', T.OBSTACLE_MASK, T.PSI),
    ('obstacle_node', T.OBSTACLE_SCAN, T.PSI),
    ('overlay_node', T.OVERLAY, T.CAMERA_IMAGE),
)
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
    camera_topic = _join(namespace, T.CAMERA_IMAGE)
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


def _join(namespace, name):
    return '/' + '/'.join(p for p in (namespace.strip('/'), name) if p)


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
    frames = next(t.count for t in info.topics if t.name == _join(namespace, T.CAMERA_IMAGE))
    params = params_file or str(find_share_file('config', 'watercraft.yaml'))
    # the logs live in a temporary folder until the bag exists, then move into it
    log_dir = Path(tempfile.mkdtemp(prefix='watercraft_replay_logs_'))
    params_args = ['--params-file', params]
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
        outputs = sorted({_join(namespace, topic) for _, topic, _ in STAGES}
                         | {_join(namespace, T.OBSTACLES_ENU)})
        inputs = [t.name for t in info.topics]
        recorder = BagRecorder(out, topics=inputs + outputs, node_or_context=context)
        recorder.start()
        progress = tqdm(total=frames, desc='replay', unit='frame', file=sys.stderr,
                        disable=None)

        pacer = None
        last_stage = next(((topic, kind) for node_name, topic, kind in (
            ('overlay_node', T.OVERLAY, 'sensor_msgs/msg/Image'),
            ('obstacle_node', T.OBSTACLES, 'geometry_msgs/msg/PoseArray'))
            if node_name in node_names), None)
        if pace and last_stage is not None:
            # Wait for the last stage's answer to each frame (retrying a frame lost in
            # discovery), so a slow machine slows the replay down instead of dropping frames.
            pacer = OutputPacer(context, _join(namespace, T.CAMERA_IMAGE),
                                _join(namespace, last_stage[0]), last_stage[1],
                                timeout_s=min(timeout_s, 10.0))

        def on_publish(topic, timestamp_ns, index):
            answer = pacer(topic, timestamp_ns, index) if pacer is not None else None
            if topic == _join(namespace, T.CAMERA_IMAGE) and answer is not False:
                progress.update(1)
            return answer

        player = BagPlayer(context, bag, rate=rate, on_publish=on_publish)
        # Every played topic must reach the recorder, and the camera the psi and overlay
        # nodes, before the first message; outputs must be subscribed by the recorder.
        wait_for(lambda: set(inputs + outputs) <= set(recorder.subscribed), timeout_s,
                 description='the recorder subscribed to every topic')
        image_readers = 1 + sum(n in node_names
                                for n in ('psi_node', 'water_node', 'overlay_node'))
        wait_for_subscribers(node, _join(namespace, T.CAMERA_IMAGE), count=image_readers,
                             timeout_s=timeout_s, processes=processes)
        if pacer is not None:
            pacer.wait_for_publisher(timeout_s)
        log(f'replay: playing {frames} camera frames into {out}')
        player.play()
        progress.close()
        if pacer is not None:
            pacer.close()
            paced = {'resent': pacer.resent, 'timeouts': pacer.timeouts}
        # Wait for the answers to the last frames, then a short quiet drain.
        answering = [_join(namespace, topic) for _, topic, _ in STAGES]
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


def _stamp_ns(msg):
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _percentile(values, q):
    import numpy as np
    return float(np.percentile(values, q)) if len(values) else None


def summarise(out, namespace, truth=None):
    """Counts, latencies and detections of a recorded replay bag (pure of the graph)."""
    from watercraft_msgs_py.bag import read_messages

    received = {}   # topic -> {stamp_ns: receive_ns}
    messages = {}   # topic -> {stamp_ns: msg} for the ones analysed
    keep = {_join(namespace, t) for t in (T.HORIZON, T.OBSTACLES, T.OBSTACLES_ENU,
                                          T.WATER_EDGE)}
    counts = {}
    for topic, _, t_ns, msg in read_messages(out):
        counts[topic] = counts.get(topic, 0) + 1
        if not hasattr(msg, 'header'):
            continue
        stamp = _stamp_ns(msg)
        received.setdefault(topic, {}).setdefault(stamp, t_ns)
        if topic in keep:
            messages.setdefault(topic, {})[stamp] = msg
    # Frames are counted by stamp: the pacer re-sends a frame that got no answer (a sample
    # lost while discovery settles), so a topic may hold one frame twice.
    frames_in = len(received.get(_join(namespace, T.CAMERA_IMAGE), {}))
    stages = []
    problems = []
    for node, output, source in STAGES:
        out_topic, in_topic = _join(namespace, output), _join(namespace, source)
        lat = [(t_out - received.get(in_topic, {}).get(stamp, t_out)) / 1e6
               for stamp, t_out in received.get(out_topic, {}).items()
               if stamp in received.get(in_topic, {})]
        end_to_end = [(t_out - received[_join(namespace, T.CAMERA_IMAGE)][stamp]) / 1e6
                      for stamp, t_out in received.get(out_topic, {}).items()
                      if stamp in received.get(_join(namespace, T.CAMERA_IMAGE), {})]
        count = len(received.get(out_topic, {}))
        stages.append({
            'node': node, 'topic': output, 'after': source, 'frames_out': count,
            'latency_ms_median': _percentile(lat, 50), 'latency_ms_max': _percentile(lat, 100),
            'end_to_end_ms_median': _percentile(end_to_end, 50),
            'end_to_end_ms_max': _percentile(end_to_end, 100),
        })
        if count < frames_in:
            problems.append(f'{node}: {count} of {frames_in} frames on {output}')
    summary = {'frames_in': frames_in, 'counts': counts, 'stages': stages,
               'problems': problems}
    if truth:
        summary['truth'] = compare_with_truth(
            truth, messages.get(_join(namespace, T.HORIZON), {}),
            messages.get(_join(namespace, T.OBSTACLES), {}),
            messages.get(_join(namespace, T.OBSTACLES_ENU), {}),
            messages.get(_join(namespace, T.WATER_EDGE), {}))
    return summary


def _horizon_row_and_angle(polygon_msg, width):
    import numpy as np
    pts = np.array([[p.x, p.y] for p in polygon_msg.polygon.points], dtype=float)
    if len(pts) < 2:
        return None, None
    centre = (width - 1) / 2.0
    row = float(np.interp(centre, pts[:, 0], pts[:, 1]))
    slope = np.polyfit(pts[:, 0], pts[:, 1], 1)[0]
    return row, float(math.atan(slope))


def _pose_ranges(pose_array_msg):
    """Distance on the water plane of each pose (unit distance = no range estimate)."""
    return [math.hypot(p.position.x, p.position.y) for p in pose_array_msg.poses]


def _pose_bearings(pose_array_msg):
    from watercraft_msgs_py.frames import quaternion_to_yaw
    return [quaternion_to_yaw(p.orientation.x, p.orientation.y, p.orientation.z,
                              p.orientation.w) for p in pose_array_msg.poses]


def _edge_rmse_pct(polygon_msg, truth_edge, height):
    """RMSE (% of height) of a recorded water edge against the sidecar's, at its columns."""
    import numpy as np
    pts = np.array([[p.x, p.y] for p in polygon_msg.polygon.points], dtype=float)
    want = np.asarray(truth_edge, dtype=float).reshape(-1, 2)
    if len(pts) == 0 or len(want) == 0:
        return None
    rows = np.interp(want[:, 0], pts[:, 0], pts[:, 1])
    return float(np.sqrt(np.mean((rows - want[:, 1]) ** 2))) / height * 100.0


def compare_with_truth(truth, horizons, obstacles, obstacles_enu, water_edges=None,
                       bearing_tolerance_deg=2.0):
    """Horizon, water-edge, obstacle and compass figures of a replay against the sidecar.

    The water edge is compared where the sidecar has one (the sea horizon lowered to the
    obstacles' feet: the top of the free water in a rendered scene).
    """
    import numpy as np

    height, width = truth['height'], truth['width']
    row_err, angle_err, found, missed, false, matched, bearing_err = [], [], 0, 0, 0, 0, []
    enu_err, range_err, missed_frames, false_frames = [], [], [], []
    edge_err, edge_found = [], 0
    for frame in truth['frames']:
        stamp = frame['stamp_ns']
        edge_msg = (water_edges or {}).get(stamp)
        if edge_msg is not None and frame.get('water_edge'):
            err = _edge_rmse_pct(edge_msg, frame['water_edge'], height)
            if err is not None:
                edge_found += 1
                edge_err.append(err)
        horizon = horizons.get(stamp)
        if horizon is not None:
            row, angle = _horizon_row_and_angle(horizon, width)
            if row is not None:
                found += 1
                row_err.append(abs(row - frame['horizon_row_center']) / height * 100.0)
                # the sidecar's angle is the image-line angle: atan(d row / d column)
                angle_err.append(abs(math.degrees(angle - frame['horizon_angle_rad'])))
        detected = _pose_bearings(obstacles[stamp]) if stamp in obstacles else []
        ranges = _pose_ranges(obstacles[stamp]) if stamp in obstacles else []
        used = set()
        for obstacle in frame['obstacles']:
            if obstacle.get('visible_fraction', 1.0) < 0.5:
                continue
            errors = [abs(math.degrees(b - obstacle['bearing_rad'])) for b in detected]
            best = int(np.argmin(errors)) if errors else None
            if best is not None and errors[best] <= bearing_tolerance_deg and best not in used:
                used.add(best)
                matched += 1
                bearing_err.append(errors[best])
                if obstacle.get('range_m') and ranges[best] != 1.0:
                    range_err.append(abs(ranges[best] - obstacle['range_m'])
                                     / obstacle['range_m'] * 100.0)
            else:
                missed += 1
                missed_frames.append(frame['index'])
        false += len(detected) - len(used)
        if len(detected) > len(used):
            false_frames.append(frame['index'])
        # bearing from north: only where every detection is a true obstacle, so the
        # figure measures the compass/camera fusion, not false alarms
        if stamp in obstacles_enu and frame['obstacles'] and len(detected) == len(used):
            for yaw in _pose_bearings(obstacles_enu[stamp]):
                want = [math.radians(90.0 - o['bearing_from_north_deg'])
                        for o in frame['obstacles']]
                enu_err.append(min(abs(math.degrees(math.atan2(
                    math.sin(yaw - w), math.cos(yaw - w)))) for w in want))
    n = len(truth['frames'])
    return {
        'frames': n,
        'horizon_found': found,
        'horizon_row_error_pct_median': _percentile(row_err, 50),
        'horizon_row_error_pct_max': _percentile(row_err, 100),
        'horizon_angle_error_deg_median': _percentile(angle_err, 50),
        'horizon_angle_error_deg_max': _percentile(angle_err, 100),
        'water_edge_found': edge_found,
        'water_edge_rmse_pct_median': _percentile(edge_err, 50),
        'water_edge_rmse_pct_max': _percentile(edge_err, 100),
        'obstacles_matched': matched,
        'obstacles_missed': missed,
        'missed_frames': sorted(set(missed_frames)),
        'false_frames': false_frames,
        'false_obstacles': false,
        'bearing_error_deg_max': _percentile(bearing_err, 100),
        'range_error_pct_median': _percentile(range_err, 50),
        'range_error_pct_max': _percentile(range_err, 100),
        'enu_bearing_error_deg_max': _percentile(enu_err, 100),
    }


def _frame_numbers(out, namespace):
    """{stamp_ns: frame number} of the camera frames in a replay bag (0 = the first)."""
    from watercraft_msgs_py.bag import read_messages

    stamps = sorted({_stamp_ns(msg) for _, _, _, msg in read_messages(
        out, topics=[_join(namespace, T.CAMERA_IMAGE)])})
    return {stamp: i for i, stamp in enumerate(stamps)}


def write_pictures(out, namespace, max_pictures=24):
    """Overlay frames (PNG), a contact sheet and Otsu traces from a replay bag."""
    import cv2
    import numpy as np

    from watercraft_msgs_py.bag import read_messages
    from watercraft_msgs_py.image import image_to_array
    from watercraft_vision.drawing.plots import contact_sheet

    pictures_dir = Path(out) / 'pictures'
    pictures_dir.mkdir(parents=True, exist_ok=True)
    frame_of = _frame_numbers(out, namespace)
    overlays = [msg for _, _, _, msg in read_messages(out, topics=[_join(namespace, T.OVERLAY)])]
    written = []
    if overlays:
        picks = np.unique(np.linspace(0, len(overlays) - 1, min(max_pictures, len(overlays)))
                          .round().astype(int))
        thumbs, labels = [], []
        for i in picks:
            frame = np.ascontiguousarray(image_to_array(overlays[i]))
            number = frame_of.get(_stamp_ns(overlays[i]), i)
            path = pictures_dir / f'overlay_{number:04d}.png'
            cv2.imwrite(str(path), frame)
            written.append(path)
            thumbs.append(frame)
            labels.append(f'frame {number}')
        cv2.imwrite(str(pictures_dir / 'contact_sheet.png'), contact_sheet(thumbs, labels))
        written.append(pictures_dir / 'contact_sheet.png')
    written += _otsu_trace_pictures(out, namespace, pictures_dir, frame_of)
    return written


def _otsu_trace_pictures(out, namespace, pictures_dir, frame_of, how_many=3):
    """Re-run the obstacle step on a few recorded PSI frames to plot its Otsu trace."""
    import cv2
    import numpy as np

    from watercraft_msgs_py.bag import bag_info
    from watercraft_msgs_py.bag import read_messages
    from watercraft_msgs_py.image import image_to_array
    from watercraft_vision.core.camera import CameraModel
    from watercraft_vision.core.horizon import horizon_from_points
    from watercraft_vision.core.obstacles import ObstacleDetector
    from watercraft_vision.drawing.plots import plot_otsu_trace

    psi, horizons, camera = {}, {}, None
    present = {t.name for t in bag_info(out, scan=False).topics}
    # camera_info is optional (a camera without calibration): then, as the obstacle node
    # does, an ideal camera of the default field of view
    wanted = [name for name in (_join(namespace, t) for t in (T.PSI, T.HORIZON, T.CAMERA_INFO))
              if name in present]
    for topic, _, _, msg in read_messages(out, topics=wanted):
        if topic.endswith(T.CAMERA_INFO) and camera is None:
            camera = CameraModel.from_camera_info(msg)
        elif topic.endswith(T.PSI):
            psi[_stamp_ns(msg)] = np.ascontiguousarray(image_to_array(msg))
        elif topic.endswith(T.HORIZON):
            horizons[_stamp_ns(msg)] = msg
    stamps = [s for s in sorted(psi) if s in horizons]
    written = []
    for k in np.unique(np.linspace(0, len(stamps) - 1, min(how_many, len(stamps)))
                       .round().astype(int)) if stamps else []:
        grey = psi[stamps[k]]
        h, w = grey.shape
        cam = camera or CameraModel.from_fov(w, h, 60.0)
        points = [(p.x, p.y) for p in horizons[stamps[k]].polygon.points]
        horizon = horizon_from_points(np.array(points, dtype=float).reshape(-1, 2), w, h)
        result = ObstacleDetector().detect(grey, horizon, cam)
        number = frame_of.get(stamps[k], int(k))
        path = pictures_dir / f'otsu_trace_{number:04d}.png'
        cv2.imwrite(str(path), plot_otsu_trace(result, frame=number))
        written.append(path)
    return written


def _fmt(value, unit='', digits=1):
    if value is None:
        return '-'
    return f'{value:.{digits}f}{unit}'


def format_summary(summary, out):
    run = summary.get('run') or {}
    head = f'replay: {summary["frames_in"]} camera frames in; outputs in {out}'
    if run.get('interrupted'):
        head = f'replay: INTERRUPTED after {summary["frames_in"]} camera frames; outputs in {out}'
    lines = [head]
    lines.append(f'  {"node":<14}{"topic":<22}{"frames":>7}  {"after input":<18}'
                 f'{"ms after input":>16}{"ms after camera":>17}')
    for s in summary['stages']:
        lines.append(
            f'  {s["node"]:<14}{s["topic"]:<22}{s["frames_out"]:>7}  {s["after"]:<18}'
            f'{_fmt(s["latency_ms_median"]) + " / " + _fmt(s["latency_ms_max"]):>16}'
            f'{_fmt(s["end_to_end_ms_median"]) + " / " + _fmt(s["end_to_end_ms_max"]):>17}')
    lines.append('  ms: median / max over the frames of the time the output was received less '
                 'the time\n  the same frame was received on the input topic (or the camera)')
    truth = summary.get('truth')
    if truth:
        lines.append('  against the ground truth:')
        lines.append(f'    horizon found in {truth["horizon_found"]} of {truth["frames"]} frames;'
                     f' row error median {_fmt(truth["horizon_row_error_pct_median"], " %", 2)}'
                     f' (max {_fmt(truth["horizon_row_error_pct_max"], " %", 2)}), angle error'
                     f' median {_fmt(truth["horizon_angle_error_deg_median"], " deg", 2)}'
                     f' (max {_fmt(truth["horizon_angle_error_deg_max"], " deg", 2)})')
        if truth.get('water_edge_found'):
            lines.append(f'    water edge in {truth["water_edge_found"]} frames; RMSE median '
                         f'{_fmt(truth["water_edge_rmse_pct_median"], " %", 2)} (max '
                         f'{_fmt(truth["water_edge_rmse_pct_max"], " %", 2)}) of the height')
        lines.append(f'    obstacles: {truth["obstacles_matched"]} found within 2 deg, '
                     f'{truth["obstacles_missed"]} missed, {truth["false_obstacles"]} false; '
                     f'worst bearing error {_fmt(truth["bearing_error_deg_max"], " deg", 2)}; '
                     f'range error median {_fmt(truth["range_error_pct_median"], " %")} '
                     f'(max {_fmt(truth["range_error_pct_max"], " %")}); '
                     f'worst bearing from north error '
                     f'{_fmt(truth["enu_bearing_error_deg_max"], " deg", 2)}')
    for problem in summary.get('problems', []):
        lines.append(f'  problem: {problem}')
    if summary.get('pictures'):
        lines.append(f'  pictures: {len(summary["pictures"])} files in {Path(out) / "pictures"}')
    return '\n'.join(lines)
