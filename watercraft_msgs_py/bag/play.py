"""Play a rosbag2 bag into the ROS graph: the rclpy glue behind ``watercraft bag play``.

``BagPlayer`` publishes the recorded CDR bytes as they are (rclpy's ``Publisher.publish``
takes serialised bytes), so no message is deserialised on the way. Three pacings:

- recorded timing (``rate=1.0``), or scaled (``rate=2.0`` plays twice as fast);
- as fast as subscribers keep up (``as_fast_as_subscribers=True``): reliable KEEP_ALL
  publishers, playback starts once every topic has a matched subscriber, the middleware's
  reliable flow control holds a message back while earlier ones are unacknowledged, and
  playback ends only when everything is acknowledged (a best-effort subscriber or one with
  a short queue can still drop; ``on_publish`` can pace on an application signal);
- optionally ``/clock`` (rosgraph_msgs/Clock) carrying the bag time, for nodes that run
  with ``use_sim_time``.

QoS: like Jazzy's ``ros2 bag play``, each topic is offered again with the QoS its publishers
offered when recorded (reliable only if they all were, transient local only if they all
were), so a latched topic such as camera_info still reaches a late subscriber.
"""

import threading
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.msgtypes import message_class
from watercraft_msgs_py.bag.reader import BagReader
from watercraft_msgs_py.qos import CLOCK_QOS
from watercraft_msgs_py.qos import republish_qos

CLOCK_TOPIC = '/clock'
# Default publisher QoS when the bag recorded none (rosbag2's default: reliable, depth 10).
DEFAULT_DEPTH = 10


def playback_qos(offered, reliable=False):
    """QoS to offer again for a topic, from its recorded offered profiles (rosbags ``Qos``).

    Parameters
    ----------
    offered : list of rosbags Qos
        Profiles recorded in the bag's metadata (may be empty).
    reliable : bool
        Force reliable (as-fast-as-subscribers pacing).
    """
    depth = max([DEFAULT_DEPTH] + [int(q.depth) for q in offered])
    return republish_qos([q.reliability.name == 'RELIABLE' for q in offered],
                         [q.durability.name == 'TRANSIENT_LOCAL' for q in offered],
                         depth, force_reliable=reliable)


def node_for(node_or_context, node_name):
    """``(node, own)``: the given rclpy Node, or a new one named ``node_name`` in the given
    Context (None: the default one); ``own`` says whether the caller must destroy it."""
    if isinstance(node_or_context, Node):
        return node_or_context, False
    return Node(node_name, context=node_or_context), True


class BagPlayer:
    """Publish a bag's messages on their topics.

    Parameters
    ----------
    node_or_context : rclpy Node, rclpy Context, or None
        A node to publish from (the caller spins it if it needs to), or a context in which
        the player creates its own node (None: the default context).
    path : str or Path
        Bag directory or single ``.mcap`` file.
    rate : float
        Playback speed factor for the recorded timing (> 0).
    topics : iterable of str, optional
        Only these topics.
    clock : bool
        Publish ``/clock`` with the bag time (``clock_hz`` while waiting, and before each
        message).
    loop : bool
        Start again at the end until stopped.
    as_fast_as_subscribers : bool
        Ignore timing: reliable KEEP_ALL publishers, wait for subscribers, end when every
        message is acknowledged.
    wait_for_subscribers : int
        Matched subscribers each topic needs before playback starts (default 1 with
        ``as_fast_as_subscribers``, else 0).
    subscriber_timeout_s : float
        How long to wait for those subscribers (BagError after), and for an acknowledgement.
    remap : dict, optional
        ``{recorded_topic: topic_to_publish_on}``.
    start_delay_s : float
        Wait this long after creating publishers (lets discovery finish) - only used when no
        subscribers are awaited.
    on_publish : callable, optional
        ``on_publish(topic, timestamp_ns, index)`` after each message; may block to pace
        playback (e.g. until a node under test has answered, see ``OutputPacer``); if it
        returns False the same message is published again (``published`` counts each).
    """

    def __init__(self, node_or_context, path, rate=1.0, topics=None, clock=False,
                 clock_hz=40.0, loop=False, as_fast_as_subscribers=False,
                 wait_for_subscribers=None, subscriber_timeout_s=10.0, remap=None,
                 start_delay_s=0.0, on_publish=None, node_name='watercraft_bag_player'):
        if not rate > 0:
            raise ValueError(f'rate must be > 0, got {rate}')
        self.path = path
        self.rate = float(rate)
        self.clock = bool(clock)
        self.clock_period_s = 1.0 / clock_hz if clock_hz and clock_hz > 0 else None
        self.loop = bool(loop)
        self.fast = bool(as_fast_as_subscribers)
        self.wait_for_subscribers = (
            (1 if self.fast else 0) if wait_for_subscribers is None
            else int(wait_for_subscribers))
        self.subscriber_timeout_s = float(subscriber_timeout_s)
        self.remap = dict(remap or {})
        self.start_delay_s = float(start_delay_s)
        self.on_publish = on_publish
        self.published = 0
        self.skipped_topics = {}
        self.error = None
        self._stop = threading.Event()
        self._thread = None
        self.done = threading.Event()

        self.node, self._own_node = node_for(node_or_context, node_name)

        self._bag = BagReader(path).open()
        try:
            self._setup(topics)
        except BaseException:
            self.close()
            raise

    def _setup(self, topics):
        conns = self._bag.connections
        known = {c.topic for c in conns}
        if topics is not None:
            topics = set(topics)
            unknown = topics - known
            if unknown:
                raise BagError(f'{self.path} has no topic {", ".join(sorted(unknown))}; it has '
                               f'{", ".join(sorted(known))}')
        self._publishers = {}
        self._reliable = {}
        offered = {}
        types = {}
        for conn in conns:
            if topics is not None and conn.topic not in topics:
                continue
            if self.clock and conn.topic == CLOCK_TOPIC:
                self.skipped_topics[conn.topic] = 'the player publishes /clock itself'
                continue
            offered.setdefault(conn.topic, []).extend(conn.ext.offered_qos_profiles)
            types.setdefault(conn.topic, conn.msgtype)
        for topic, msgtype in types.items():
            try:
                cls = message_class(msgtype)
            except BagError as exc:
                self.skipped_topics[topic] = str(exc)
                self.node.get_logger().warning(f'not playing {topic}: {exc}')
                continue
            qos = playback_qos(offered[topic], reliable=self.fast)
            self._reliable[topic] = qos.reliability == ReliabilityPolicy.RELIABLE
            self._publishers[topic] = self.node.create_publisher(
                cls, self.remap.get(topic, topic), qos)
        if not self._publishers:
            raise BagError(f'{self.path}: no topic can be played '
                           f'({"; ".join(self.skipped_topics.values()) or "none selected"})')
        self._clock_pub = None
        if self.clock:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = self.node.create_publisher(
                Clock, CLOCK_TOPIC, CLOCK_QOS)
            self._clock_cls = Clock

    @property
    def topics(self):
        """Recorded topic -> published topic, for the topics being played."""
        return {t: self.remap.get(t, t) for t in self._publishers}

    # ------------------------------------------------------------------------------
    def _publish_clock(self, t_ns):
        if self._clock_pub is None:
            return
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
        self._clock_pub.publish(msg)

    def _await_subscribers(self):
        need = self.wait_for_subscribers
        if need <= 0:
            if self.start_delay_s > 0:
                self._stop.wait(self.start_delay_s)
            return
        deadline = time.monotonic() + self.subscriber_timeout_s
        while True:
            missing = [self.remap.get(t, t) for t, p in self._publishers.items()
                       if p.get_subscription_count() < need]
            if not missing:
                return
            if self._stop.is_set():
                return
            if time.monotonic() >= deadline:
                raise BagError(f'no subscriber on {", ".join(sorted(missing))} after '
                               f'{self.subscriber_timeout_s:.1f} s')
            self._stop.wait(0.01)

    def _wait_until(self, target_mono, bag_of_mono):
        """Sleep until ``target_mono``, publishing /clock meanwhile; False if stopped."""
        while True:
            now = time.monotonic()
            remaining = target_mono - now
            if remaining <= 0:
                return not self._stop.is_set()
            if self._clock_pub is not None and self.clock_period_s:
                self._publish_clock(bag_of_mono(now))
                step = min(remaining, self.clock_period_s)
            else:
                step = remaining
            if self._stop.wait(step):
                return False

    def _play_once(self):
        start_ns = None
        wall0 = None
        for index, (topic, _, stamp, data) in enumerate(
                self._bag.messages(list(self._publishers))):
            if self._stop.is_set():
                return False
            if start_ns is None:
                start_ns, wall0 = stamp, time.monotonic()

                def bag_of_mono(mono, start_ns=start_ns, wall0=wall0):
                    return start_ns + int((mono - wall0) * self.rate * 1e9)
            if not self.fast:
                target = wall0 + (stamp - start_ns) / self.rate * 1e-9
                if not self._wait_until(target, bag_of_mono):
                    return False
            self._publish_clock(stamp)
            pub = self._publishers[topic]
            while True:
                if self.fast:
                    self._publish_reliably(pub, topic, bytes(data))
                else:
                    pub.publish(bytes(data))
                self.published += 1
                if self.on_publish is None:
                    break
                # on_publish returning False asks for the same message again (a paced
                # node that never answered it, e.g. lost before discovery settled).
                if self.on_publish(topic, stamp, index) is not False or self._stop.is_set():
                    break
        return True

    def _publish_reliably(self, pub, topic, data):
        # A KEEP_ALL reliable writer refuses a sample while its history is full of
        # unacknowledged ones: retry until the subscribers have caught up (or time out).
        deadline = time.monotonic() + self.subscriber_timeout_s
        while True:
            try:
                pub.publish(data)
                return
            except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError, not exported
                if time.monotonic() >= deadline:
                    raise BagError(f'subscribers on {topic} did not keep up for '
                                   f'{self.subscriber_timeout_s:.1f} s: {exc}') from None
                if self._stop.wait(0.005):
                    return

    def _flush(self):
        """Wait until reliable subscribers have acknowledged everything sent."""
        for topic, pub in self._publishers.items():
            if self._reliable.get(topic) and pub.get_subscription_count() > 0:
                if not pub.wait_for_all_acked(Duration(seconds=self.subscriber_timeout_s)):
                    self.node.get_logger().warning(
                        f'not every message on {topic} was acknowledged')

    def play(self):
        """Play the bag in this thread until it ends (or ``stop()``); return messages sent."""
        try:
            self._await_subscribers()
            while not self._stop.is_set():
                finished = self._play_once()
                if not (finished and self.loop):
                    break
            # Before returning (and perhaps exiting the process), let reliable subscribers
            # receive what is still in flight. Waiting for acknowledgements between
            # messages instead stalls delivery across processes with Fast DDS 2.14.
            self._flush()
        except BaseException as exc:
            self.error = exc
            raise
        finally:
            self.done.set()
        return self.published

    # background use -------------------------------------------------------------------
    def start(self):
        """Play in a background thread; see ``wait()``, ``stop()``, ``done``, ``error``."""
        if self._thread is not None:
            raise RuntimeError('player already started')

        def run():
            try:
                self.play()
            except BaseException:  # noqa: BLE001 - kept in self.error for the caller
                pass

        self._thread = threading.Thread(target=run, name='bag_player', daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout=None):
        """Wait for the end of playback; True if it ended. Re-raises a playback error."""
        finished = self.done.wait(timeout)
        if finished and self.error is not None:
            raise self.error
        return finished

    def stop(self, timeout=5.0):
        """Stop playback (from any thread) and wait for the player thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def close(self):
        """Stop, destroy the publishers (and the player's own node), close the bag."""
        self.stop()
        for pub in getattr(self, '_publishers', {}).values():
            self.node.destroy_publisher(pub)
        self._publishers = {}
        if getattr(self, '_clock_pub', None) is not None:
            self.node.destroy_publisher(self._clock_pub)
            self._clock_pub = None
        if self._own_node:
            self.node.destroy_node()
            self._own_node = False
        self._bag.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class OutputPacer:
    """Pace playback on a node's answers: ``BagPlayer(..., on_publish=OutputPacer(...))``.

    After each message on ``input_topic`` the player waits until one more message has
    arrived on ``output_topic`` (the node under test has answered), or ``timeout_s`` has
    passed (then counted in ``timeouts``, the counts resynchronised, and the message
    published again up to ``retries`` times: a best-effort sample sent just after matching
    can be lost while the subscriber side of discovery settles). This is "as
    fast as the node keeps up" even for best-effort, depth-1 subscribers such as the vision
    nodes', which drop frames that arrive while they are busy.

    Parameters
    ----------
    context : rclpy Context
        The pacer spins its own node on this context in a background thread.
    input_topic : str
        Recorded topic whose messages are paced.
    output_topic : str
        Topic on which the node answers each input once.
    msg_type : str or type
        Output type (``'pkg/msg/Name'`` or class); messages are received raw.
    qos : QoSProfile or int
        Subscription QoS for the output (default reliable depth 10; use best effort for a
        best-effort publisher).
    """

    def __init__(self, context, input_topic, output_topic, msg_type, qos=10, timeout_s=5.0,
                 retries=2):
        from rclpy.executors import SingleThreadedExecutor

        cls = message_class(msg_type) if isinstance(msg_type, str) else msg_type
        self.input_topic = input_topic
        self.output_topic = output_topic
        self.timeout_s = float(timeout_s)
        self.sent = 0
        self.received = 0
        self.timeouts = 0
        self.retries = int(retries)
        self.resent = 0
        self._attempts = 0
        self._cond = threading.Condition()
        self.node = Node(f'watercraft_pacer_{id(self) % 1000000}', context=context)
        self.subscription = self.node.create_subscription(
            cls, output_topic, self._callback, qos, raw=True)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='output_pacer', daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def _callback(self, data):
        with self._cond:
            self.received += 1
            self._cond.notify_all()

    def wait_for_publisher(self, timeout_s=10.0):
        """Wait until the output topic's publisher is matched (before playing)."""
        deadline = time.monotonic() + timeout_s
        while self.subscription.get_publisher_count() < 1:
            if time.monotonic() >= deadline:
                raise BagError(f'no publisher on {self.output_topic} after {timeout_s:.1f} s')
            self._stop.wait(0.01)

    def __call__(self, topic, timestamp_ns, index):
        if topic != self.input_topic:
            return None
        with self._cond:
            self.sent += 1
            if self._cond.wait_for(lambda: self.received >= self.sent, self.timeout_s):
                self._attempts = 0
                return None
            self.timeouts += 1
            self.sent = self.received  # no answer: do not wait for it later
            if self._attempts < self.retries:
                self._attempts += 1
                self.resent += 1
                return False  # the player publishes this message again
            self._attempts = 0
            return None

    def close(self):
        self._stop.set()
        self._thread.join(5.0)
        self._executor.remove_node(self.node)
        self._executor.shutdown()
        self.node.destroy_node()


class PacerGroup:
    """Several ``OutputPacer`` on one input: a message waits until every output answered.

    A frame that one node missed (its subscription matched a moment too late) is published
    again even when another node already answered it; readers count frames by stamp.
    """

    def __init__(self, pacers):
        self.pacers = list(pacers)

    def __call__(self, topic, timestamp_ns, index):
        answers = [pacer(topic, timestamp_ns, index) for pacer in self.pacers]
        return False if False in answers else None

    @property
    def resent(self):
        return max((p.resent for p in self.pacers), default=0)

    @property
    def timeouts(self):
        return sum(p.timeouts for p in self.pacers)

    def wait_for_publisher(self, timeout_s=10.0):
        for pacer in self.pacers:
            pacer.wait_for_publisher(timeout_s)

    def close(self):
        for pacer in self.pacers:
            pacer.close()
