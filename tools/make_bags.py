#!/usr/bin/env python3
"""Write the sample bags of bags/ from the synthetic scenes, with ground-truth sidecars.

Each bag is a rosbag2 directory ``bags/<name>/`` (metadata.yaml version 9 and one .mcap
file, MCAP chunks zstd-compressed, CDR, the offered QoS profiles recorded) as Jazzy's
``ros2 bag play`` reads it, holding under the default namespace ``/watercraft``:

- ``camera/image_raw`` (sensor_msgs/Image, rgb8, 640x480, 5 fps) and
  ``camera/camera_info`` (sensor_msgs/CameraInfo, one per image, same stamp);
- ``compass/heading_deg`` (std_msgs/Float64) and ``compass/imu`` (sensor_msgs/Imu), 10 Hz;
- ``cmd_vel`` (geometry_msgs/Twist), 10 Hz: the command that the boat is following.

Beside it, ``bags/<name>.truth.json`` holds the exact ground truth of every frame (see
``watercraft_vision.scenes.make_scene``) keyed by the image stamp, the compass and command
streams, and the topics with their types and counts.

Everything is deterministic: re-running reproduces the same messages (and files).
Usage::

    python tools/make_bags.py                 # all bags into ./bags (replaces them)
    python tools/make_bags.py --only calm_clear --out /tmp/bags
"""

import argparse
import json
import math
from pathlib import Path
import shutil
import sys

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from watercraft_msgs_py import topics  # noqa: E402

NAMESPACE = topics.DEFAULT_NAMESPACE
START_NS = 1_767_225_600 * 10 ** 9        # 2026-01-01T00:00:00Z, fixed for reproducibility
CAMERA_FPS = 5.0
COMPASS_HZ = 10.0
CMD_HZ = 10.0
WIDTH, HEIGHT = 640, 480
CAMERA_HEIGHT_M = 1.5
SIDECAR_VERSION = 1


def _deg(x):
    return math.radians(x)


# name -> recipe.  Scene keyword arguments go to make_sequence / crossing_turn_sequence.
BAGS = {
    'calm_clear': {
        'description': 'Calm sea, scattered clouds, mild sun glint, no obstacle.',
        'seed': 101, 'frames': 5, 'speed_mps': 0.5, 'heading_deg': 75.0,
        'scene': {'water': 'sea', 'sea_state': 'calm', 'clouds': 0.45, 'sun_glint': 0.3,
                  'roll_amp_deg': 1.0, 'pitch_amp_deg': 0.5},
    },
    'rough_clear': {
        'description': 'Rough sea, heavier cloud, the boat rolling and pitching, no obstacle.',
        'seed': 202, 'frames': 5, 'speed_mps': 0.5, 'heading_deg': 190.0,
        'scene': {'water': 'sea', 'sea_state': 'rough', 'clouds': 0.65, 'sun_glint': 0.0,
                  'roll_amp_deg': 3.0, 'pitch_amp_deg': 1.5, 'roll_deg': 1.0},
    },
    'calm_obstacles': {
        'description': 'Calm lake: a buoy, a swimmer and a motor boat at known bearings.',
        'seed': 303, 'frames': 5, 'speed_mps': 0.3, 'heading_deg': 320.0,
        'scene': {'water': 'lake', 'sea_state': 'calm', 'clouds': 0.5, 'sun_glint': 0.2,
                  'roll_amp_deg': 1.0, 'pitch_amp_deg': 0.5},
        'obstacles': [
            {'kind': 'buoy', 'bearing_rad': _deg(14.0), 'range_m': 22.0, 'style': 0},
            {'kind': 'swimmer', 'bearing_rad': _deg(-2.0), 'range_m': 12.0, 'style': 0},
            {'kind': 'boat', 'bearing_rad': _deg(-18.0), 'range_m': 55.0, 'style': 2},
        ],
    },
    'rough_obstacles': {
        'description': 'Rough sea with a buoy and a sailing boat; the boat rolls.',
        'seed': 404, 'frames': 5, 'speed_mps': 0.5, 'heading_deg': 10.0,
        'scene': {'water': 'sea', 'sea_state': 'rough', 'clouds': 0.55, 'sun_glint': 0.25,
                  'roll_amp_deg': 2.5, 'pitch_amp_deg': 1.2},
        'obstacles': [
            {'kind': 'buoy', 'bearing_rad': _deg(-10.0), 'range_m': 20.0, 'style': 1},
            {'kind': 'boat', 'bearing_rad': _deg(16.0), 'range_m': 70.0, 'style': 1},
        ],
    },
    'turn_crossing': {
        'description': 'The boat turns 20 degrees to starboard while a motor boat crosses '
                       'its bow from starboard to port, 45 m ahead.',
        'seed': 505, 'frames': 10, 'speed_mps': 0.6, 'heading_deg': 40.0, 'turn_deg': 20.0,
        'scene': {'water': 'sea', 'sea_state': 'calm', 'clouds': 0.4, 'sun_glint': 0.0,
                  'roll_amp_deg': 1.0, 'pitch_amp_deg': 0.5},
    },
}


def topic(name):
    return f'{NAMESPACE}/{name}'


def _scenes_for(recipe):
    from watercraft_vision import scenes as sc

    common = dict(recipe['scene'])
    common.setdefault('noise_sigma', 0.0)   # keeps the bags small (MCAP zstd chunks)
    if 'turn_deg' in recipe:
        frames, profile = sc.crossing_turn_sequence(
            recipe['seed'], n_frames=recipe['frames'], fps=CAMERA_FPS, width=WIDTH,
            height=HEIGHT, start_heading_deg=recipe['heading_deg'],
            turn_deg=recipe['turn_deg'], speed_mps=recipe['speed_mps'],
            camera_height_m=CAMERA_HEIGHT_M, **common)
    else:
        heading = recipe['heading_deg']

        def profile(t):
            return heading

        frames = sc.make_sequence(
            recipe['seed'], n_frames=recipe['frames'], fps=CAMERA_FPS, width=WIDTH,
            height=HEIGHT, heading_profile=profile, speed_mps=recipe['speed_mps'],
            camera_height_m=CAMERA_HEIGHT_M,
            obstacles=[sc.ObstacleSpec(**o) for o in recipe.get('obstacles', ())], **common)
    return frames, profile


def _yaw_rate(profile, t, dt=1e-3):
    """ENU yaw rate (rad/s, counter-clockwise positive) of a compass heading profile."""
    d = (profile(t + dt) - profile(t - dt) + 180.0) % 360.0 - 180.0
    return -math.radians(d / (2 * dt))


def _stamp(ns):
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // 10 ** 9), nanosec=int(ns % 10 ** 9))


def build_messages(name, recipe=None):
    """All messages of one bag and its sidecar, without writing anything.

    Returns
    -------
    (messages, sidecar)
        ``messages``: list of (topic, msgtype, timestamp_ns, rclpy message) in time order;
        ``sidecar``: the ground-truth dict written as ``<name>.truth.json``.
    """
    from geometry_msgs.msg import Twist
    from sensor_msgs.msg import CameraInfo
    from sensor_msgs.msg import Image
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Float64

    from watercraft_control.core.compass import orientation_covariance
    from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
    from watercraft_msgs_py.frames import yaw_to_quaternion
    from watercraft_msgs_py.image import array_to_image

    recipe = BAGS[name] if recipe is None else recipe
    frames, profile = _scenes_for(recipe)
    messages = []
    truth_frames = []
    camera = frames[0].camera
    for index, scene in enumerate(frames):
        ns = START_NS + int(round(scene.time_s * 1e9))
        image = array_to_image(scene.image_rgb, 'rgb8', msg=Image())
        image.header.stamp = _stamp(ns)
        image.header.frame_id = topics.FRAME_CAMERA_OPTICAL
        info = camera.fill_camera_info(CameraInfo())
        info.header.stamp = _stamp(ns)
        info.header.frame_id = topics.FRAME_CAMERA_OPTICAL
        messages.append((topic(topics.CAMERA_INFO), 'sensor_msgs/msg/CameraInfo', ns, info))
        messages.append((topic(topics.CAMERA_IMAGE), 'sensor_msgs/msg/Image', ns, image))
        frame = {'index': index, 'stamp_ns': ns}
        frame.update({k: v for k, v in scene.truth.items() if k not in ('scene', 'camera')})
        truth_frames.append(frame)
    duration = (len(frames) - 1) / CAMERA_FPS + 0.2
    compass, commands = [], []
    for i in range(int(round(duration * COMPASS_HZ)) + 1):
        t = i / COMPASS_HZ
        ns = START_NS + int(round(t * 1e9))
        heading = float(profile(t)) % 360.0
        messages.append((topic(topics.HEADING_DEG), 'std_msgs/msg/Float64', ns,
                         Float64(data=heading)))
        imu = Imu()
        imu.header.stamp = _stamp(ns)
        imu.header.frame_id = topics.FRAME_COMPASS
        x, y, z, w = yaw_to_quaternion(heading_deg_to_enu_yaw(heading))
        imu.orientation.x, imu.orientation.y, imu.orientation.z, imu.orientation.w = x, y, z, w
        imu.orientation_covariance = orientation_covariance(0.5)
        imu.angular_velocity_covariance[0] = -1.0
        imu.linear_acceleration_covariance[0] = -1.0
        messages.append((topic(topics.COMPASS_IMU), 'sensor_msgs/msg/Imu', ns, imu))
        compass.append({'stamp_ns': ns, 'heading_deg': heading})
    for i in range(int(round(duration * CMD_HZ)) + 1):
        t = i / CMD_HZ
        ns = START_NS + int(round(t * 1e9)) + 5_000_000   # 5 ms after the compass
        cmd = Twist()
        cmd.linear.x = float(recipe['speed_mps'])
        cmd.angular.z = float(round(_yaw_rate(profile, t), 6))
        messages.append((topic(topics.CMD_VEL), 'geometry_msgs/msg/Twist', ns, cmd))
        commands.append({'stamp_ns': ns, 'linear_x': cmd.linear.x,
                         'angular_z': cmd.angular.z})
    order = {topic(topics.CAMERA_INFO): 0, topic(topics.CAMERA_IMAGE): 1}
    messages.sort(key=lambda m: (m[2], order.get(m[0], 2), m[0]))
    counts = {}
    for t_name, msgtype, _, _ in messages:
        counts.setdefault(t_name, {'type': msgtype, 'count': 0})['count'] += 1
    n_obstacles = sorted({len(f['obstacles']) for f in truth_frames})
    sidecar = {
        'sidecar_version': SIDECAR_VERSION,
        'bag': name,
        'description': recipe['description'],
        'generator': {'tool': 'tools/make_bags.py', 'module': 'watercraft_vision.scenes',
                      'seed': recipe['seed'], 'recipe': _jsonable(recipe)},
        'namespace': NAMESPACE,
        'width': WIDTH, 'height': HEIGHT, 'fps': CAMERA_FPS,
        'camera_height_m': CAMERA_HEIGHT_M,
        'camera': frames[0].truth['camera'],
        'has_obstacles': n_obstacles != [0],
        'start_ns': messages[0][2], 'end_ns': messages[-1][2],
        'topics': counts,
        'frames': truth_frames,
        'compass': compass,
        'cmd_vel': commands,
    }
    return messages, sidecar


def _jsonable(obj):
    return json.loads(json.dumps(obj, default=lambda o: list(o) if isinstance(o, tuple)
                                 else str(o)))


def _qos_for(t_name):
    from watercraft_msgs_py import qos

    suffix = t_name[len(NAMESPACE) + 1:]
    return {
        # a camera driver offers reliable: compatible with best-effort and reliable readers
        topics.CAMERA_IMAGE: qos.IMAGE_RELIABLE_QOS,
        topics.CAMERA_INFO: qos.CAMERA_INFO_QOS,
        topics.HEADING_DEG: qos.RELIABLE_SENSOR_QOS,
        topics.COMPASS_IMU: qos.RELIABLE_SENSOR_QOS,
        topics.CMD_VEL: qos.COMMAND_QOS,
    }[suffix]


def _compressed_writer(path):
    """A BagWriter with zstd chunk compression, as Jazzy's `zstd_fast` preset writes.

    Chunks are cut by size only (no wall-clock interval, no fsync), so that the file is the
    same byte for byte on every run.
    """
    from watercraft_msgs_py.bag import BagWriter
    from watercraft_msgs_py.bag import FlushPolicy

    return BagWriter(path, policy=FlushPolicy(max_chunk_interval_s=None, fsync=False,
                                              compression='zstd'))


def canonical_cdr(msg, msgtype):
    """CDR bytes of an rclpy message with zeroed alignment padding.

    rclpy's serialiser leaves the padding bytes between fields uninitialised, so the same
    message can serialise to different bytes; a round trip through the rosbags type store
    writes zeros there, which makes the bag files reproducible byte for byte.
    """
    from rclpy.serialization import serialize_message

    from watercraft_msgs_py.bag import ensure_type

    store = ensure_type(msgtype)
    return bytes(store.serialize_cdr(store.deserialize_cdr(serialize_message(msg), msgtype),
                                     msgtype))


def write_bag(name, out_dir, recipe=None, replace=True):
    """Write ``out_dir/<name>/`` and ``out_dir/<name>.truth.json``; return the sidecar."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    messages, sidecar = build_messages(name, recipe)
    bag_path = out_dir / name
    if bag_path.exists():
        if not replace:
            raise FileExistsError(f'{bag_path} exists')
        shutil.rmtree(bag_path)
    with _compressed_writer(bag_path) as bag:
        for t_name in sidecar['topics']:
            bag.add_topic(t_name, sidecar['topics'][t_name]['type'], qos=_qos_for(t_name))
        for t_name, msgtype, ns, msg in messages:
            bag.write(t_name, ns, canonical_cdr(msg, msgtype))
    with open(out_dir / f'{name}.truth.json', 'w') as f:
        json.dump(sidecar, f, indent=1, sort_keys=True)
        f.write('\n')
    return sidecar


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=str(REPO / 'bags'), help='output folder (bags/)')
    parser.add_argument('--only', nargs='*', choices=sorted(BAGS), help='just these bags')
    args = parser.parse_args(argv)
    from watercraft_msgs_py.ros_env import apply_isolated_ros_env

    apply_isolated_ros_env()   # rclpy message types only; nothing is published
    names = args.only or list(BAGS)
    total = 0
    for name in names:
        sidecar = write_bag(name, args.out)
        size = sum(p.stat().st_size for p in (Path(args.out) / name).iterdir())
        total += size
        n_obs = max(len(f['obstacles']) for f in sidecar['frames'])
        print(f'{name:16s} {len(sidecar["frames"]):3d} frames  {n_obs} obstacle(s)  '
              f'{size / 1e6:6.2f} MB')
    print(f'{"total":16s} {total / 1e6:6.2f} MB in {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
