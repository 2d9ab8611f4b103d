"""What a replay found: counts and latencies per stage, detections against the ground
truth, the pictures, and the printed summary (``watercraft replay``).

Reads the recorded replay bag only; no ROS node runs here.
"""

import math
from pathlib import Path

from watercraft_msgs_py import topics as T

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


def join_topic(namespace, name):
    return '/' + '/'.join(p for p in (namespace.strip('/'), name) if p)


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
    keep = {join_topic(namespace, t) for t in (T.HORIZON, T.OBSTACLES, T.OBSTACLES_ENU,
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
    frames_in = len(received.get(join_topic(namespace, T.CAMERA_IMAGE), {}))
    stages = []
    problems = []
    for node, output, source in STAGES:
        out_topic, in_topic = join_topic(namespace, output), join_topic(namespace, source)
        lat = [(t_out - received.get(in_topic, {}).get(stamp, t_out)) / 1e6
               for stamp, t_out in received.get(out_topic, {}).items()
               if stamp in received.get(in_topic, {})]
        end_to_end = [(t_out - received[join_topic(namespace, T.CAMERA_IMAGE)][stamp]) / 1e6
                      for stamp, t_out in received.get(out_topic, {}).items()
                      if stamp in received.get(join_topic(namespace, T.CAMERA_IMAGE), {})]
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
            truth, messages.get(join_topic(namespace, T.HORIZON), {}),
            messages.get(join_topic(namespace, T.OBSTACLES), {}),
            messages.get(join_topic(namespace, T.OBSTACLES_ENU), {}),
            messages.get(join_topic(namespace, T.WATER_EDGE), {}))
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
        out, topics=[join_topic(namespace, T.CAMERA_IMAGE)])})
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
    overlay_topic = join_topic(namespace, T.OVERLAY)
    overlays = [msg for _, _, _, msg in read_messages(out, topics=[overlay_topic])]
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
    wanted = [name for name in (join_topic(namespace, t)
                                for t in (T.PSI, T.HORIZON, T.CAMERA_INFO))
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
