"""``watercraft bench``: stage timings against baselines, the graph over DDS, memory, kill latency.

Three parts, each reported as a table and in one JSON document:

1. **Stages on one core** (``cv2.setNumThreads(1)``) at 640x480 and 1280x720, on synthetic
   scenes (``watercraft_vision.scenes``): the PSI, the horizon (improved and faithful
   ellipse detectors) against OpenCV Canny + HoughLines (``baselines.hough_horizon``), the
   obstacle step against plain Otsu (``obstacle_baselines.plain_otsu_obstacles``), and the
   fast scale sweep against the straightforward one (``scalespace.reference_sweep``).  Each
   comparison is a ratio ``baseline_ms / ours_ms`` (above 1: ours is faster), measured in
   the same run on the same frames.  The horizon's error against the scenes' truth is shown
   beside the times, so a fast wrong answer does not look good.
2. **The vision graph over DDS**: psi_node, horizon_node, obstacle_node and overlay_node as
   processes (their console scripts, the isolated environment of ``ros_env``), fed with
   640x480 rgb8 images at 30 Hz; frames in and out of each node (drops between nodes), the
   latency of each output after the image's stamp, per-stage latency, each node's CPU share
   and peak memory (``VmHWM``).  The nodes are stopped by PID with SIGINT.
3. **Kill latency**, from ``watercraft_control.tools.kill_bench`` (few trials with ``--quick``).

Timings are printed, never asserted: the targets live in the issue (30 Hz with no frame
dropped, median end-to-end latency <= 50 ms).
"""

import importlib
import importlib.util
import json
import math
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import tempfile
import textwrap
import threading
import time

import numpy as np

from watercraft_vision.core.horizon import detect_horizon
from watercraft_vision.core.horizon import HorizonParams

SIZES = ((640, 480), (1280, 720))
GRAPH_NODES = ('psi_node', 'horizon_node', 'obstacle_node', 'overlay_node')
CAMERA_HEIGHT_M = 1.5
NAMESPACE = '/watercraft'


# --------------------------------------------------------------------------------------
# Small helpers


def _median(values):
    return float(statistics.median(values)) if values else None


def _percentile(values, q):
    return float(np.percentile(values, q)) if values else None


def _timed(fn, *args, repeats=3, warmup=True, **kwargs):
    """Wall times of ``fn(*args)`` in ms over ``repeats`` calls, and the last result.

    One untimed call first (``warmup``) keeps first-call costs (imports, caches, page
    faults) out of the figures.
    """
    times = []
    result = fn(*args, **kwargs) if warmup else None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn(*args, **kwargs)
        times.append((time.perf_counter() - t0) * 1e3)
    return times, result


def _optional(module, name):
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None


def _horizon_function(variant):
    """Horizon detector of a variant as a function of the grey image (no temporal state)."""
    params = HorizonParams.preset(variant)
    return lambda grey: detect_horizon(grey, params)


# --------------------------------------------------------------------------------------
# 1. Stages on one core


def _scenes(width, height, count):
    from watercraft_vision.scenes import make_scene

    states = ('calm', 'rough')
    return [make_scene(1000 + i, width, height, obstacles=2, sea_state=states[i % 2],
                       camera_height_m=CAMERA_HEIGHT_M) for i in range(count)]


def _horizon_error_px(result, scene):
    if not result.found:
        return None
    cols = np.array([p[0] for p in scene.truth['horizon']], float)
    rows = np.array([p[1] for p in scene.truth['horizon']], float)
    return float(np.max(np.abs(result.row_at(cols) - rows)))


def stage_timings(sizes=SIZES, n_scenes=3, repeats=3, include_faithful=True, progress=None):
    """Per-stage times (ms, median) on one core against the baselines, at each size.

    Parameters
    ----------
    sizes : sequence of (width, height)
    n_scenes : int
        Synthetic scenes per size (each with two obstacles, calm and rough in turn).
    repeats : int
        Timed calls per scene and stage.
    include_faithful : bool
        Also time the thesis-faithful variants (the faithful obstacle step sweeps 120
        scales at full resolution: slow).

    Returns
    -------
    dict
        ``{'WxH': {'stages': {name: {'ms': median, 'n': count}}, 'ratios': {name:
        {'ours', 'baseline', 'ratio'}}, 'accuracy': {...}}}``; a stage whose module is
        missing is reported with ``'ms': None`` and ``'missing'``.
    """
    import cv2

    from watercraft_vision.core.psi import grey_for_vision
    from watercraft_vision.core.water import WaterModel
    from watercraft_vision.core.water import WaterParams

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out = {}
        ObstacleDetector = _optional('watercraft_vision.core.obstacles', 'ObstacleDetector')
        hough = _optional('watercraft_vision.evaluation.baselines', 'hough_horizon')
        plain = _optional('watercraft_vision.evaluation.baselines', 'plain_otsu_obstacles')
        reference = _optional('watercraft_vision.core.scalespace', 'reference_sweep')
        fast = _optional('watercraft_vision.core.scalespace', 'fast_sweep')
        sobel = _optional('watercraft_vision.core.scalespace', 'sobel_magnitude')
        horizon_fns = {'horizon': _horizon_function('improved'),
                       'horizon_faithful': _horizon_function('faithful')
                       if include_faithful else None,
                       'horizon_hough': hough}
        for width, height in sizes:
            key = f'{width}x{height}'
            if progress:
                progress(f'stages {key}: rendering {n_scenes} scene(s)')
            scenes = _scenes(width, height, n_scenes)
            times = {}
            errors = {}
            found = {'obstacles': [0, 0, 0], 'obstacles_plain_otsu': [0, 0, 0]}

            def add(name, ms_list):
                times.setdefault(name, []).extend(ms_list)

            for scene in scenes:
                camera = scene.camera
                rgb = scene.image_rgb
                ms, grey = _timed(grey_for_vision, rgb, 'rgb8', repeats=repeats)
                add('psi', ms)
                horizon = None
                for name, fn in horizon_fns.items():
                    if fn is None:
                        continue
                    ms, result = _timed(fn, grey, repeats=repeats)
                    add(name, ms)
                    errors.setdefault(name, []).append(_horizon_error_px(result, scene))
                    if name == 'horizon':
                        horizon = result
                if horizon is None or not horizon.found:
                    from watercraft_vision.core.horizon import horizon_from_points
                    horizon = horizon_from_points(scene.truth['horizon'], width, height)
                for name, preset in (('water', 'improved'), ('water_faithful', 'faithful')):
                    # Warm (the previous frame's start), as in a sequence.
                    model = WaterModel(WaterParams.preset(preset))
                    ms, _ = _timed(model.segment, rgb, encoding='rgb8', psi=grey,
                                   horizon=horizon, repeats=repeats)
                    add(name, ms)
                truth_bearings = [o['bearing_rad'] for o in scene.truth['obstacles']]
                if ObstacleDetector is not None:
                    variants = ['improved'] + (['faithful'] if include_faithful else [])
                    for variant in variants:
                        detector = ObstacleDetector(variant)
                        improved = variant == 'improved'
                        ms, result = _timed(detector.detect, grey, horizon, camera,
                                            CAMERA_HEIGHT_M, repeats=repeats if improved
                                            else 1, warmup=improved)
                        name = 'obstacles' if variant == 'improved' else 'obstacles_faithful'
                        add(name, ms)
                        if name == 'obstacles':
                            _count_hits(found[name], result.obstacles, truth_bearings)
                if plain is not None:
                    ms, result = _timed(plain, grey, horizon, camera, CAMERA_HEIGHT_M,
                                        repeats=repeats)
                    add('obstacles_plain_otsu', ms)
                    _count_hits(found['obstacles_plain_otsu'], result.obstacles,
                                truth_bearings)
                if reference is not None and fast is not None and sobel is not None:
                    grad = sobel(grey)
                    rows = np.arange(height)[:, None]
                    below = rows > horizon.row_at(np.arange(width))[None, :] + 3
                    grad = np.where(below, grad, 0).astype(np.float32)
                    ms, _ = _timed(fast, grad, below, repeats=repeats)
                    add('sweep_fast', ms)
                    ms, _ = _timed(reference, grad, below, repeats=1, warmup=False)
                    add('sweep_reference', ms)
            stages = {name: {'ms': _median(v), 'n': len(v)} for name, v in times.items()}
            for name in ('horizon', 'horizon_hough', 'obstacles', 'obstacles_plain_otsu',
                         'sweep_fast', 'sweep_reference'):
                if name not in stages:
                    stages[name] = {'ms': None, 'n': 0, 'missing': True}
            ratios = {}
            for label, ours, base in (('horizon_vs_hough', 'horizon', 'horizon_hough'),
                                      ('obstacles_vs_plain_otsu', 'obstacles',
                                       'obstacles_plain_otsu'),
                                      ('sweep_fast_vs_reference', 'sweep_fast',
                                       'sweep_reference')):
                a, b = stages[ours]['ms'], stages[base]['ms']
                ratios[label] = {'ours': ours, 'baseline': base,
                                 'ratio': (b / a) if a and b else None}
            accuracy = {f'{name}_max_error_px': _median([e for e in errs if e is not None])
                        for name, errs in errors.items()}
            accuracy.update({f'{name}_not_found': sum(e is None for e in errs)
                             for name, errs in errors.items()})
            for name, (hit, total, extra) in found.items():
                if total:
                    accuracy[f'{name}_found'] = f'{hit}/{total}'
                    accuracy[f'{name}_false'] = extra
            out[key] = {'stages': stages, 'ratios': ratios, 'accuracy': accuracy,
                        'scenes': len(scenes)}
        return out
    finally:
        cv2.setNumThreads(threads)


def _count_hits(counter, detected, truth_bearings, tol_rad=math.radians(2.0)):
    """Add to ``[hits, total, extra]`` the truth obstacles matched by a detection within
    2 degrees of bearing, and the detections that match no truth obstacle."""
    for b in truth_bearings:
        counter[1] += 1
        if any(abs(o.bearing_rad - b) <= tol_rad for o in detected):
            counter[0] += 1
    counter[2] += sum(all(abs(o.bearing_rad - b) > tol_rad for b in truth_bearings)
                      for o in detected)


# --------------------------------------------------------------------------------------
# 2. The graph over DDS


def _proc_stat_cpu_s(pid):
    """User + system CPU seconds of a process (and its live descendants)."""
    total = 0.0
    tick = os.sysconf('SC_CLK_TCK')
    for p in [pid] + _descendants(pid):
        try:
            with open(f'/proc/{p}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, IndexError, ValueError):
            continue
    return total


def _descendants(pid):
    children = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                ppid = int(f.read().rsplit(')', 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def peak_rss_mb(pid):
    """Peak resident set size (VmHWM) of a process and its descendants, MB; None if gone."""
    total, seen = 0, False
    for p in [pid] + _descendants(pid):
        try:
            with open(f'/proc/{p}/status') as f:
                for line in f:
                    if line.startswith('VmHWM:'):
                        total += int(line.split()[1])
                        seen = True
        except OSError:
            continue
    return total / 1024.0 if seen else None


def _available_nodes(names):
    from watercraft_vision.tools.node_table import node_module

    ok, missing = [], []
    for name in names:
        module = node_module(name)
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        (ok if found else missing).append(name)
    return ok, missing


class _GraphDriver:
    """The camera side and the listener of the graph benchmark (one rclpy context)."""

    def __init__(self, context, topics_out, width, height, frames):
        from rclpy.node import Node
        from sensor_msgs.msg import CameraInfo
        from sensor_msgs.msg import Image

        from watercraft_msgs_py import qos
        from watercraft_msgs_py import topics
        from watercraft_msgs_py.bag import message_class
        from watercraft_msgs_py.image import array_to_image

        self.node = Node('bench_driver', namespace=NAMESPACE, context=context)
        self.image_pub = self.node.create_publisher(Image, topics.CAMERA_IMAGE,
                                                    qos.IMAGE_RELIABLE_QOS)
        self.info_pub = self.node.create_publisher(CameraInfo, topics.CAMERA_INFO,
                                                   qos.CAMERA_INFO_QOS)
        self.info = frames[0].camera.fill_camera_info(CameraInfo())
        self.images = [array_to_image(s.image_rgb, 'rgb8', msg=Image()) for s in frames]
        self.lock = threading.Lock()
        self.received = {t: {} for t in topics_out}     # topic -> stamp -> recv ns
        self.sent = {}                                   # stamp -> send ns
        listen = qos.BENCH_LISTEN_QOS
        for t in topics_out:
            cls = message_class(topics.TOPIC_TYPES[t])
            self.node.create_subscription(cls, t, self._callback_for(t), listen)

    def _callback_for(self, topic_name):
        def callback(msg):
            now = time.time_ns()
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            with self.lock:
                self.received[topic_name].setdefault(stamp, now)
        return callback

    def publish_frame(self, index):
        from builtin_interfaces.msg import Time

        msg = self.images[index % len(self.images)]
        now = time.time_ns()
        msg.header.stamp = Time(sec=now // 1_000_000_000, nanosec=now % 1_000_000_000)
        msg.header.frame_id = 'camera_optical'
        self.info.header = msg.header
        self.info_pub.publish(self.info)
        self.image_pub.publish(msg)
        with self.lock:
            self.sent[now] = now
        return now

    def reset(self):
        with self.lock:
            for t in self.received:
                self.received[t].clear()
            self.sent.clear()


def graph_benchmark(n_frames=300, rate_hz=30.0, width=640, height=480, nodes=GRAPH_NODES,
                    startup_timeout_s=60.0, progress=None, log_dir=None):
    """Run the vision graph as processes with ``rate_hz`` camera input; return the figures.

    Returns
    -------
    dict
        ``available`` (False with ``reason`` when a node is missing), ``frames_sent``,
        ``rate_hz``, ``topics`` {topic: {received, latency_ms median/p95/max}},
        ``drops`` between nodes, ``stage_latency_ms`` (median per stage),
        ``end_to_end_ms`` (median and p95 from the image stamp to ``vision/obstacles``),
        ``nodes`` {name: {pid, peak_rss_mb, cpu_percent}}.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from watercraft_msgs_py import topics
    from watercraft_msgs_py.paths import find_share_file
    from watercraft_msgs_py.procs import NodeProcess
    from watercraft_msgs_py.procs import wait_for_matched
    from watercraft_vision.scenes import make_scene

    available, missing = _available_nodes(nodes)
    core = {'psi_node', 'horizon_node', 'obstacle_node'}
    if core - set(available):
        return {'available': False,
                'reason': 'node module(s) missing: ' + ', '.join(sorted(core - set(available)))}
    outputs = [topics.PSI, topics.HORIZON, topics.OBSTACLES]
    if 'overlay_node' in available:
        outputs.append(topics.OVERLAY)
    # the driver node lives in NAMESPACE too, so relative names resolve as the nodes' do
    absolute = {t: t for t in outputs}
    if progress:
        progress('graph: rendering input frames')
    frames = [make_scene(2000 + i, width, height, obstacles=1 + i % 2,
                         camera_height_m=CAMERA_HEIGHT_M, sea_state=('calm', 'rough')[i % 2])
              for i in range(4)]
    try:
        params = str(find_share_file('config', 'watercraft.yaml'))
        extra = ['--params-file', params]
    except FileNotFoundError:
        extra = []
    log_dir = Path(log_dir or tempfile.mkdtemp(prefix='watercraft_bench_'))
    procs = [NodeProcess([name, '--ros-args', '-r', f'__ns:={NAMESPACE}'] + extra, name=name,
                         log_dir=log_dir) for name in available]
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    driver = None
    spinner = threading.Thread(target=executor.spin, daemon=True)
    result = {'available': True, 'nodes_missing': missing, 'width': width, 'height': height,
              'rate_hz': rate_hz}
    try:
        driver = _GraphDriver(context, [absolute[t] for t in outputs], width, height, frames)
        executor.add_node(driver.node)
        spinner.start()
        for proc in procs:
            proc.start()
        if progress:
            progress(f'graph: started {", ".join(available)}; waiting for the graph')
        wait_for_matched(driver.image_pub, 2 if 'overlay_node' in available else 1,
                         startup_timeout_s, processes=procs)
        # warm up: until every output has come back once (imports, first allocations)
        deadline = time.monotonic() + startup_timeout_s
        i = 0
        while not all(driver.received[absolute[t]] for t in outputs):
            for proc in procs:
                proc.check_running()
            if time.monotonic() > deadline:
                raise TimeoutError('the graph gave no output of ' + ', '.join(
                    t for t in outputs if not driver.received[absolute[t]]))
            driver.publish_frame(i)
            i += 1
            time.sleep(0.2)
        time.sleep(0.5)
        driver.reset()
        cpu0 = {p.name: _proc_stat_cpu_s(p.pid) for p in procs}
        if progress:
            progress(f'graph: {n_frames} frames at {rate_hz:g} Hz')
        period = 1.0 / rate_hz
        t_start = time.perf_counter()
        for k in range(n_frames):
            target = t_start + k * period
            delay = target - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            driver.publish_frame(k)
        wall = time.perf_counter() - t_start
        cpu1 = {p.name: _proc_stat_cpu_s(p.pid) for p in procs}
        # let the last frames through the graph
        settle = time.monotonic() + 3.0
        last = obstacle_count = -1
        while time.monotonic() < settle:
            obstacle_count = len(driver.received[absolute[topics.OBSTACLES]])
            if obstacle_count >= n_frames:
                break
            if obstacle_count == last and time.monotonic() > settle - 2.0:
                break
            last = obstacle_count
            time.sleep(0.2)
        with driver.lock:
            sent = sorted(driver.sent)
            received = {t: dict(v) for t, v in driver.received.items()}
        result['frames_sent'] = len(sent)
        result['input_rate_hz'] = (len(sent) - 1) / wall if wall > 0 else None
        per_topic = {}
        for t in outputs:
            rec = received[absolute[t]]
            lat = [(rec[s] - s) / 1e6 for s in sent if s in rec]
            per_topic[t] = {'received': len(lat), 'latency_ms': {
                'median': _median(lat), 'p95': _percentile(lat, 95),
                'max': max(lat) if lat else None}}
        result['topics'] = per_topic
        chain = [('psi_node', topics.PSI), ('horizon_node', topics.HORIZON),
                 ('obstacle_node', topics.OBSTACLES)]
        sent_set = set(sent)
        # A frame reached a node's output if that output or any later one carries its
        # stamp: a message the bench's own (best-effort) listener missed is not a drop.
        reached = {}
        downstream = set()
        for name, t in reversed(chain):
            downstream |= set(received[absolute[t]]) & sent_set
            reached[name] = set(downstream)
        drops, stage, missed = {}, {}, {}
        prev_set, prev_topic = sent_set, None
        for name, t in chain:
            drops[name] = len(prev_set - reached[name])
            missed[t] = len(reached[name] - set(received[absolute[t]]))
            if prev_topic is None:
                stage[name] = per_topic[t]['latency_ms']['median']
            else:
                a, b = received[absolute[prev_topic]], received[absolute[t]]
                stage[name] = _median([(b[s] - a[s]) / 1e6 for s in b if s in a
                                       and s in sent_set])
            prev_set, prev_topic = reached[name], t
        result['listener_missed'] = missed
        result['drops'] = drops
        result['frames_dropped_total'] = len(sent) - per_topic[topics.OBSTACLES]['received']
        result['stage_latency_ms'] = stage
        result['end_to_end_ms'] = per_topic[topics.OBSTACLES]['latency_ms']
        result['nodes'] = {p.name: {'pid': p.pid, 'peak_rss_mb': peak_rss_mb(p.pid),
                                    'cpu_percent': 100.0 * (cpu1[p.name] - cpu0[p.name]) / wall
                                    if wall > 0 else None} for p in procs}
    finally:
        stop_errors = []
        for proc in reversed(procs):
            try:
                proc.stop()
            except Exception as exc:  # noqa: BLE001 - report, go on stopping the others
                stop_errors.append(f'{proc.name}: {exc}')
        executor.shutdown()
        if driver is not None:
            driver.node.destroy_node()
        rclpy.try_shutdown(context=context)
        if spinner.is_alive():
            spinner.join(timeout=2.0)
        if stop_errors:
            result['stop_errors'] = stop_errors
    result['log_dir'] = str(log_dir)
    return result


# --------------------------------------------------------------------------------------
# 3. Kill latency (engineer E's benchmark)


def kill_latency(trials=3, timeout_s=300.0):
    """``watercraft_control.tools.kill_bench`` in a child process; its JSON, or why not."""
    if importlib.util.find_spec('watercraft_control.tools.kill_bench') is None:
        return {'available': False, 'reason': 'watercraft_control.tools.kill_bench not present'}
    with tempfile.TemporaryDirectory(prefix='watercraft_kill_') as tmp:
        path = Path(tmp) / 'kill.json'
        cmd = [sys.executable, '-m', 'watercraft_control.tools.kill_bench', '--trials',
               str(int(trials)), '--json', str(path)]
        from watercraft_msgs_py.ros_env import isolated_ros_env

        try:
            proc = subprocess.run(cmd, env=isolated_ros_env(), capture_output=True, text=True,
                                  timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return {'available': False, 'reason': f'kill_bench did not finish in {timeout_s} s'}
        if not path.exists():
            tail = '\n'.join((proc.stderr or '').splitlines()[-5:])
            return {'available': False, 'reason': f'kill_bench exited {proc.returncode}: {tail}'}
        data = json.loads(path.read_text())
        data['available'] = True
        data['exit_status'] = proc.returncode
        return data


# --------------------------------------------------------------------------------------
# Everything, and the table


def real_frame_timings(n_frames=12, size=(640, 480), data_dir=None):
    """The pipeline's stage times on real frames resized to ``size`` (one core).

    Frames of ../shared/data's water sets (evenly spread over each set, resized with area
    averaging), through ``Pipeline`` with every stage on, processed as one sequence per set.

    Returns
    -------
    dict
        ``available``; ``frames``, ``stages`` ({name: median ms}) and ``total_ms``
        (median of the per-frame sum of PSI, horizon, water and obstacles) when the data
        is there.
    """
    import cv2

    from watercraft_msgs_py.paths import shared_data_dir
    from watercraft_vision.core.pipeline import Pipeline

    base = Path(data_dir) if data_dir else shared_data_dir()
    folders = [base / 'water' / name for name in ('intcatch_lake', 'usvinland_river',
                                                  'oasis_onboard')] if base else []
    folders = [f for f in folders if (f / 'labels.jsonl').is_file()]
    if not folders:
        return {'available': False, 'reason': 'no ../shared/data water sets'}
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        per_stage, totals = {}, []
        per_set = max(1, n_frames // len(folders))
        for folder in folders:
            labels = [json.loads(line) for line in
                      (folder / 'labels.jsonl').read_text().splitlines() if line.strip()]
            pipeline = Pipeline()
            picks = np.unique(np.linspace(0, len(labels) - 1, per_set).round().astype(int))
            for i in picks:
                bgr = cv2.imread(str(folder / labels[i]['image']), cv2.IMREAD_COLOR)
                if bgr is None:
                    continue
                bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
                pipeline.process(bgr, 'bgr8')          # untimed: first-call costs
                ms = pipeline.process(bgr, 'bgr8').ms
                for name, value in ms.items():
                    per_stage.setdefault(name, []).append(value)
                totals.append(sum(ms.values()))
        return {'available': True, 'frames': len(totals), 'size': f'{size[0]}x{size[1]}',
                'stages': {k: _median(v) for k, v in per_stage.items()},
                'total_ms': _median(totals)}
    finally:
        cv2.setNumThreads(threads)


def run_bench(quick=False, graph=True, kill=True, sizes=SIZES, graph_frames=None,
              progress=None):
    """Run the benchmark; return one JSON-serialisable dict (see the module docstring)."""
    result = {
        'machine': {'python': platform.python_version(), 'cpus': os.cpu_count(),
                    'platform': platform.platform()},
        'quick': bool(quick),
    }
    result['stages'] = stage_timings(sizes=sizes, n_scenes=1 if quick else 3,
                                     repeats=1 if quick else 5, include_faithful=not quick,
                                     progress=progress)
    if progress:
        progress('real frames: the pipeline on the water sets at 640x480')
    result['real_frames'] = real_frame_timings(n_frames=6 if quick else 24)
    if graph:
        n = graph_frames or (60 if quick else 300)
        try:
            result['graph'] = graph_benchmark(n_frames=n, progress=progress)
        except (TimeoutError, RuntimeError, OSError) as exc:
            result['graph'] = {'available': False, 'reason': f'{type(exc).__name__}: {exc}'}
    if kill:
        result['kill'] = kill_latency(trials=3 if quick else 20)
    return result


def _fmt(value, spec='.2f'):
    return '-' if value is None else format(value, spec)


def format_table(result):
    """The benchmark as text tables."""
    lines = []
    for size, part in result.get('stages', {}).items():
        lines.append(f'stages at {size}, one core (median ms over {part["scenes"]} scene(s))')
        lines.append(f'  {"stage":<22} {"ms":>9}')
        for name, s in part['stages'].items():
            lines.append(f'  {name:<22} {_fmt(s["ms"]):>9}' + ('  (missing)' if s.get(
                'missing') else ''))
        lines.append(f'  {"ratio baseline/ours (> 1: ours faster)":<58} {"x":>7}')
        for label, r in part['ratios'].items():
            lines.append(f'  {label + " (" + r["baseline"] + " / " + r["ours"] + ")":<58} '
                         f'{_fmt(r["ratio"]):>7}')
        acc = ', '.join(f'{k} {_fmt(v) if isinstance(v, float) else v}'
                        for k, v in part['accuracy'].items())
        lines.extend(textwrap.wrap(f'accuracy against the scene truth: {acc}', 96,
                                   initial_indent='  ', subsequent_indent='    '))
    real = result.get('real_frames')
    if real is not None:
        if not real.get('available'):
            lines.append(f'real frames: not run ({real.get("reason")})')
        else:
            lines.append(f'real frames at {real["size"]}, one core (median ms over '
                         f'{real["frames"]} water-set frames, through Pipeline): ' + ', '.join(
                             f'{k} {_fmt(v)}' for k, v in real['stages'].items())
                         + f'; whole vision step {_fmt(real["total_ms"])}')
    graph = result.get('graph')
    if graph is not None:
        if not graph.get('available'):
            lines.append(f'graph over DDS: not run ({graph.get("reason")})')
        else:
            lines.append(f'graph over DDS: {graph["frames_sent"]} frames '
                         f'{graph["width"]}x{graph["height"]} at '
                         f'{_fmt(graph["input_rate_hz"], ".1f")} Hz')
            lines.append(f'  {"topic":<18} {"received":>9} {"median ms":>10} {"p95 ms":>8} '
                         f'{"max ms":>8}')
            for t, s in graph['topics'].items():
                lat = s['latency_ms']
                lines.append(f'  {t:<18} {s["received"]:>9} {_fmt(lat["median"]):>10} '
                             f'{_fmt(lat["p95"]):>8} {_fmt(lat["max"]):>8}')
            lines.append('  frames into but not out of each node: ' + ', '.join(
                f'{k} {v}' for k, v in graph['drops'].items()))
            lines.append('  (outputs the bench listener missed though later stages had them: '
                         + ', '.join(f'{k} {v}' for k, v in graph.get('listener_missed',
                                                                       {}).items()) + ')')
            lines.append('  stage latency (median ms): ' + ', '.join(
                f'{k} {_fmt(v)}' for k, v in graph['stage_latency_ms'].items()))
            e2e = graph['end_to_end_ms']
            lines.append(f'  end to end (image stamp -> vision/obstacles): median '
                         f'{_fmt(e2e["median"])} ms, p95 {_fmt(e2e["p95"])} ms')
            lines.append(f'  {"node":<16} {"peak RSS MB":>12} {"CPU %":>7}')
            for name, s in graph['nodes'].items():
                lines.append(f'  {name:<16} {_fmt(s["peak_rss_mb"], ".1f"):>12} '
                             f'{_fmt(s["cpu_percent"], ".0f"):>7}')
    kill = result.get('kill')
    if kill is not None:
        if not kill.get('available'):
            lines.append(f'kill latency: not run ({kill.get("reason")})')
        else:
            fmt = _optional('watercraft_control.tools.kill_bench', 'format_table')
            if fmt is not None:
                lines.append(fmt(kill))
            else:
                lines.append('kill latency: ' + json.dumps(kill.get('kill_latency')))
    return '\n'.join(lines)


def bench_command(args):
    """Handler of ``watercraft bench``."""
    from watercraft_msgs_py.cli import CommandError
    from watercraft_msgs_py.ros_env import apply_isolated_ros_env

    sizes = []
    for item in args.sizes.split(','):
        try:
            w, h = (int(v) for v in item.lower().split('x'))
        except ValueError:
            raise CommandError(f'bad --sizes entry {item!r} (expected WxH, e.g. 640x480)')
        if w < 64 or h < 48:
            raise CommandError(f'size {item} is too small (at least 64x48)')
        sizes.append((w, h))
    apply_isolated_ros_env()

    def progress(text):
        print(f'bench: {text}', file=sys.stderr, flush=True)

    result = run_bench(quick=args.quick, graph=not args.no_graph, kill=not args.no_kill,
                       sizes=sizes, graph_frames=args.frames, progress=progress)
    print(format_table(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
            f.write('\n')
        print(f'wrote {args.json}')
    return 0
