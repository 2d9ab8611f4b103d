"""QoS profiles of the watercraft graph, chosen on purpose.

- Camera-rate images: best effort, depth 1, so a slow node drops stale frames instead of
  lagging behind the camera.
- Latched state (kill, relay): reliable, transient local, depth 1, so a late subscriber
  learns the state at once.
- Commands and sensor streams: reliable, depth 10 (small messages, none should be lost
  on loopback).

Names mean what ROS means: ``SENSOR_QOS`` is best effort as rclpy's
``qos_profile_sensor_data``; our reliable sensor streams are ``RELIABLE_SENSOR_QOS``.  Every
profile a node or tool uses is defined here.
"""

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy
from rclpy.qos import HistoryPolicy
from rclpy.qos import QoSProfile
from rclpy.qos import ReliabilityPolicy

IMAGE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

# Images that must not be lost (replay through the graph, recording): reliable, a few deep.
IMAGE_RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# Compass and joint states: reliable, depth 10 (a reliable publisher also serves best-effort
# subscribers; a best-effort one would not serve a reliable recorder).
RELIABLE_SENSOR_QOS = COMMAND_QOS

# As rclpy's qos_profile_sensor_data: best effort, depth 5, volatile.
SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

# vision/psi: reliable, depth 1: matches best-effort subscribers (the vision nodes) and
# reliable ones (recorders) alike, and never queues stale frames.
PSI_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

# /clock from a bag player: reliable depth 1 matches both best-effort (rclpy's TimeSource)
# and reliable subscribers.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)

# A benchmark's listener on the vision outputs: best effort (matches any publisher), deep
# enough that a burst of answers is not overwritten before it is timed.
BENCH_LISTEN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)

# camera_info: reliable, latched so a late obstacle_node gets the intrinsics at once.
CAMERA_INFO_QOS = LATCHED_QOS

# What the vision nodes publish (horizon, obstacles, mask, scan): reliable, a few deep, so a
# recorder or a planner gets every frame's answer; best-effort subscribers still match.
VISION_OUTPUT_QOS = IMAGE_RELIABLE_QOS

# Subscriptions that must match any publisher of small per-frame messages: best effort
# matches both best-effort and reliable publishers.
TOLERANT_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)

# camera_info subscription: reliable and volatile matches a latched (transient local)
# publisher as well as a plain volatile one (a transient-local subscription refuses those).
CAMERA_INFO_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def heartbeat_qos(deadline_s=None):
    """QoS of ``safety/heartbeat``: reliable, volatile, depth 1, with an optional deadline.

    A subscriber's requested deadline must be at least the publisher's offered one, so the
    shore station offers its own period-based deadline, shorter than the boat's timeout.
    """
    profile = QoSProfile(depth=1, reliability=COMMAND_QOS.reliability,
                         durability=COMMAND_QOS.durability, history=COMMAND_QOS.history)
    if deadline_s:
        profile.deadline = Duration(nanoseconds=int(round(float(deadline_s) * 1e9)))
    return profile


def recording_qos(offered_profiles, depth):
    """Subscription QoS compatible with every offered rclpy profile (Jazzy's adaptation).

    Reliable only when every publisher is, transient local only when every one is.
    """
    profiles = list(offered_profiles)
    reliable = bool(profiles) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    latched = bool(profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def republish_qos(reliable_policies, latched_policies, depth, force_reliable):
    """QoS to offer again for a recorded topic, from its recorded offered profiles.

    ``reliable_policies`` / ``latched_policies`` say for each recorded profile whether it
    was reliable / transient local.  ``force_reliable`` paces as fast as the subscribers
    (KEEP_ALL: nothing is overwritten unacknowledged).
    """
    reliable_policies, latched_policies = list(reliable_policies), list(latched_policies)
    all_reliable = all(reliable_policies)
    all_latched = bool(latched_policies) and all(latched_policies)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if force_reliable else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=(ReliabilityPolicy.RELIABLE if force_reliable or all_reliable
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if all_latched
                    else DurabilityPolicy.VOLATILE))
