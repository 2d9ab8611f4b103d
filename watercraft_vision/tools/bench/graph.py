"""The vision graph over DDS: nodes as processes fed with camera frames at a fixed rate.

psi_node, horizon_node, obstacle_node and overlay_node run as processes (their console
scripts, the isolated environment of ``ros_env``), fed with rgb8 images at 30 Hz; the
figures are the frames in and out of each node (drops between nodes), the latency of each
output after the image's stamp, per-stage latency, each node's CPU share and peak memory
(``VmHWM``).  The nodes are stopped by PID with SIGINT.
"""

from pathlib import Path
import tempfile
import threading
import time

from builtin_interfaces.msg import Time
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from sensor_msgs.msg import Image

from watercraft_msgs_py import qos
from watercraft_msgs_py import topics
from watercraft_msgs_py.bag import message_class
from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.paths import find_share_file
from watercraft_msgs_py.procs import NodeProcess
from watercraft_msgs_py.procs import wait_for_matched
from watercraft_msgs_py.spin_thread import start_spin_thread
from watercraft_vision.scenes import make_scene
from watercraft_vision.tools.bench.memory import peak_rss_mb
from watercraft_vision.tools.bench.memory import proc_cpu_s
from watercraft_vision.tools.bench.stages import CAMERA_HEIGHT_M
from watercraft_vision.tools.bench.stages import median
from watercraft_vision.tools.node_table import VISION_NODES

GRAPH_NODES = VISION_NODES
NAMESPACE = '/watercraft'


def _percentile(values, q):
    return float(np.percentile(values, q)) if values else None


class _GraphDriver:
    """The camera side and the listener of the graph benchmark (one rclpy context)."""

    def __init__(self, context, topics_out, width, height, frames):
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
        ``available`` (True), ``frames_sent``,
        ``rate_hz``, ``topics`` {topic: {received, latency_ms median/p95/max}},
        ``drops`` between nodes, ``stage_latency_ms`` (median per stage),
        ``end_to_end_ms`` (median and p95 from the image stamp to ``vision/obstacles``),
        ``nodes`` {name: {pid, peak_rss_mb, cpu_percent}}.
    """
    available = list(nodes)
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
    driver = spinner = None
    result = {'available': True, 'width': width, 'height': height, 'rate_hz': rate_hz}
    try:
        driver = _GraphDriver(context, [absolute[t] for t in outputs], width, height, frames)
        executor.add_node(driver.node)
        spinner = start_spin_thread(executor, context, 'bench')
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
        cpu0 = {p.name: proc_cpu_s(p.pid) for p in procs}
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
        cpu1 = {p.name: proc_cpu_s(p.pid) for p in procs}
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
                'median': median(lat), 'p95': _percentile(lat, 95),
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
                stage[name] = median([(b[s] - a[s]) / 1e6 for s in b if s in a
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
        if spinner is not None and spinner.is_alive():
            spinner.join(timeout=2.0)
        if stop_errors:
            result['stop_errors'] = stop_errors
    result['log_dir'] = str(log_dir)
    return result
