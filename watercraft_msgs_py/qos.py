"""QoS profiles of the watercraft graph, chosen on purpose (style.md).

- Camera-rate images: best effort, depth 1, so a slow node drops stale frames instead of
  lagging behind the camera.
- Latched state (kill, relay): reliable, transient local, depth 1, so a late subscriber
  learns the state at once.
- Commands and sensor streams: reliable, depth 10 (small messages, none should be lost
  on loopback).
"""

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

SENSOR_QOS = COMMAND_QOS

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
