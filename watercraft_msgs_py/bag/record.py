"""Record topics into a rosbag2 MCAP bag: the rclpy glue behind ``watercraft bag record``.

Subscriptions are raw (``raw=True``): the CDR bytes go into the bag as received, for any
message type installed in this environment. Topics are discovered through rclpy's graph API
(every ``discovery_period_s``), so the recorder may start before the publishers. As Jazzy's
recorder does, each subscription asks for what the publishers offer (reliable only if they
all are, transient local only if they all are) and the offered profiles go into the
metadata, so ``ros2 bag play`` offers them again.

A message counts as recorded ("acknowledged") once it is handed to the bag writer; ``stop()``
first takes what the middleware has already delivered, then closes the bag properly, so
every acknowledged message is in the file. Without a ``stop()`` (SIGKILL, power cut) the
file holds every chunk written: the writer completes a chunk once its oldest message is
``policy.max_chunk_interval_s`` old, checked on every message and by a timer at a tenth of
that interval, so at most that interval (plus a tenth) of messages is lost.
"""

import re
import threading
import time

from rclpy.executors import SingleThreadedExecutor

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.msgtypes import message_class
from watercraft_msgs_py.bag.play import node_for
from watercraft_msgs_py.bag.writer import BagWriter
from watercraft_msgs_py.bag.writer import FlushPolicy
from watercraft_msgs_py.qos import recording_qos

RECORD_DEPTH = 100  # subscription queue: generous so a burst is not overwritten


def subscription_qos(offered_profiles, depth=RECORD_DEPTH):
    """Subscription QoS compatible with every offered rclpy profile (Jazzy's adaptation)."""
    return recording_qos(offered_profiles, depth)


def absolute_topic(name):
    """Resolve a topic given on the command line against the root namespace."""
    name = name.strip()
    return name if name.startswith('/') else '/' + name


class BagRecorder:
    """Record topics into a new bag.

    Parameters
    ----------
    out_path : str or Path
        Bag directory to create (must not exist).
    topics : iterable of str
        Topics to record (relative names are taken from the root namespace).
    all_topics : bool
        Record every topic that appears (except hidden ones and those matching ``exclude``).
    node_or_context : rclpy Node, rclpy Context, or None
        Record through this node (the caller spins it), or create a node in this context
        (None: the default context) and spin it in a background thread.
    exclude : str, optional
        Regular expression of topics not to record.
    discovery_period_s : float
        How often the graph is looked at for new topics.
    on_message : callable, optional
        ``on_message(topic, timestamp_ns, data)`` after each recorded message.
    policy : FlushPolicy, optional
        Chunk interval and size cap, fsync, compression (default ``FlushPolicy.boat()``).

    Notes
    -----
    Timestamps are the receive time on the node's clock in nanoseconds (system time, or
    /clock when the node uses sim time), as rosbag2 stores them.
    """

    def __init__(self, out_path, topics=(), all_topics=False, node_or_context=None,
                 exclude=None, discovery_period_s=0.2, on_message=None,
                 node_name='watercraft_bag_recorder', policy=None):
        self.topics = [absolute_topic(t) for t in topics]
        self.all_topics = bool(all_topics)
        if not self.topics and not self.all_topics:
            raise BagError('nothing to record: give topics or all_topics=True')
        self.exclude = re.compile(exclude) if exclude else None
        self.on_message = on_message
        self.count = 0
        self.counts = {}
        self.types = {}
        self._lock = threading.Lock()
        self._subs = {}
        self._warned = set()
        self.policy = FlushPolicy.boat() if policy is None else policy
        self._writer = BagWriter(out_path, policy=self.policy).open()
        self.path = self._writer.path
        self.node, self._own_node = node_for(node_or_context, node_name)
        self._executor = None
        self._thread = None
        self._stop = threading.Event()
        self._closed = False
        self._timer = self.node.create_timer(discovery_period_s, self.discover)
        self._flush_timer = None
        if self.policy.max_chunk_interval_s is not None:
            # Messages stop coming, or come slowly: the chunk still goes out in time.
            self._flush_timer = self.node.create_timer(
                self.policy.max_chunk_interval_s / 10, self._flush_if_due)
        self.discover()

    def _flush_if_due(self):
        with self._lock:
            if not self._closed:
                self._writer.flush_if_due()

    # discovery -----------------------------------------------------------------------
    def _wanted(self, topic):
        if topic in self._subs:
            return False
        if self.all_topics:
            if any(part.startswith('_') for part in topic.split('/')):
                return False  # hidden topics, as ros2 bag record -a
            if self.exclude is not None and self.exclude.search(topic):
                return False
            return True
        return topic in self.topics

    def discover(self):
        """Subscribe to wanted topics that have appeared in the graph (timer callback)."""
        if self._closed:
            return
        for topic, types in self.node.get_topic_names_and_types():
            if not self._wanted(topic) or not types:
                continue
            msgtype = types[0]
            if len(types) > 1 and topic not in self._warned:
                self._warned.add(topic)
                self.node.get_logger().warning(
                    f'{topic} has several types {types}; recording {msgtype}')
            try:
                cls = message_class(msgtype)
            except BagError as exc:
                if topic not in self._warned:
                    self._warned.add(topic)
                    self.node.get_logger().warning(f'not recording {topic}: {exc}')
                continue
            infos = [i for i in self.node.get_publishers_info_by_topic(topic)
                     if i.topic_type == msgtype]
            if not infos:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            offered = [i.qos_profile for i in infos]
            with self._lock:
                self._writer.add_topic(topic, msgtype, qos=offered)
                self.counts[topic] = 0
                self.types[topic] = msgtype
            self._subs[topic] = self.node.create_subscription(
                cls, topic, self._make_callback(topic), subscription_qos(offered), raw=True)
            self.node.get_logger().info(f'recording {topic} ({msgtype})')

    def _make_callback(self, topic):
        clock = self.node.get_clock()

        def callback(data):
            stamp = clock.now().nanoseconds
            with self._lock:
                if self._closed:
                    return
                self._writer.write(topic, stamp, data)
                self.count += 1
                self.counts[topic] += 1
            if self.on_message is not None:
                self.on_message(topic, stamp, data)

        return callback

    @property
    def subscribed(self):
        """Topics with a live subscription."""
        return sorted(self._subs)

    # running ---------------------------------------------------------------------------
    def start(self):
        """Spin the recorder's own node in a background thread (not needed for a given node)."""
        if not self._own_node:
            raise RuntimeError('the recorder was given a node: spin that node instead')
        if self._thread is not None:
            return self
        self._executor = SingleThreadedExecutor(context=self.node.context)
        self._executor.add_node(self.node)

        def run():
            while not self._stop.is_set():
                self._executor.spin_once(timeout_sec=0.05)

        self._thread = threading.Thread(target=run, name='bag_recorder', daemon=True)
        self._thread.start()
        return self

    def spin_until_stopped(self, stop_event, duration_s=None, max_messages=None):
        """Spin the recorder's own node in this thread until ``stop_event`` is set."""
        executor = SingleThreadedExecutor(context=self.node.context)
        executor.add_node(self.node)
        self._executor = executor
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not stop_event.is_set():
            executor.spin_once(timeout_sec=0.05)
            if deadline is not None and time.monotonic() >= deadline:
                break
            if max_messages is not None and self.count >= max_messages:
                break

    def drain(self, timeout_s=1.0):
        """Take the messages the middleware already holds (before closing).

        Returns once no message has come in for a few spin cycles, or after ``timeout_s``.
        Safe while the background thread of ``start()`` runs (it then waits for that
        thread to go quiet instead of spinning the node from a second thread).
        """
        deadline = time.monotonic() + timeout_s
        if self._thread is not None and self._thread.is_alive():
            last, quiet_since = self.count, time.monotonic()
            while time.monotonic() < deadline:
                self._stop.wait(0.02)
                if self.count != last:
                    last, quiet_since = self.count, time.monotonic()
                elif time.monotonic() - quiet_since >= 0.15:
                    return
            return
        executor = self._executor
        if executor is None:
            executor = SingleThreadedExecutor(context=self.node.context)
            executor.add_node(self.node)
            self._executor = executor
        idle = 0
        while idle < 3 and time.monotonic() < deadline:
            before = self.count
            executor.spin_once(timeout_sec=0.01)
            idle = idle + 1 if self.count == before else 0

    def stop(self):
        """Stop recording: drain, close the bag (summary and metadata.yaml), return the count.

        Safe to call twice; after it, the bag at ``path`` is complete and readable.
        """
        if self._closed:
            return self.count
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        if self._timer is not None:
            self.node.destroy_timer(self._timer)  # no new subscriptions while closing
            self._timer = None
        if self._flush_timer is not None:
            self.node.destroy_timer(self._flush_timer)
            self._flush_timer = None
        try:
            if self._own_node and self.node.context.ok():
                self.drain()
        finally:
            with self._lock:
                self._closed = True
                self._writer.close()
            for sub in self._subs.values():
                self.node.destroy_subscription(sub)
            self._subs = {}
            if self._timer is not None:
                self.node.destroy_timer(self._timer)
                self._timer = None
            if self._executor is not None:
                self._executor.remove_node(self.node)
                self._executor.shutdown()
                self._executor = None
            if self._own_node:
                self.node.destroy_node()
        return self.count

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
