"""rosbag2's ``metadata.yaml`` and the QoS profiles it records for each topic."""

from pathlib import Path

from watercraft_msgs_py.bag.errors import BagError

BAG_VERSION = 9  # metadata.yaml version written by Jazzy's rosbag2

# rosbag2 writes infinite QoS durations as this many nanoseconds (RMW_DURATION_INFINITE).
INFINITE_NS = 2**63 - 1


def to_bag_qos(profile):
    """Convert an rclpy ``QoSProfile`` (or a rosbags ``Qos``) to a rosbags ``Qos``.

    Duck-typed on the rclpy attributes so that this module needs no rclpy import.
    """
    from rosbags.interfaces import Qos
    from rosbags.interfaces import QosDurability
    from rosbags.interfaces import QosHistory
    from rosbags.interfaces import QosLiveliness
    from rosbags.interfaces import QosReliability
    from rosbags.interfaces import QosTime

    if isinstance(profile, Qos):
        return profile

    def policy(enum, value):
        name = getattr(value, 'name', None)
        if name is not None and name in enum.__members__:
            return enum[name]
        return enum(int(value))

    def duration(value):
        if value is None:
            return QosTime(0, 0)
        ns = getattr(value, 'nanoseconds', value)
        ns = min(int(ns), INFINITE_NS)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    return Qos(
        history=policy(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=policy(QosReliability, profile.reliability),
        durability=policy(QosDurability, profile.durability),
        deadline=duration(getattr(profile, 'deadline', None)),
        lifespan=duration(getattr(profile, 'lifespan', None)),
        liveliness=policy(QosLiveliness, getattr(profile, 'liveliness', 0)),
        liveliness_lease_duration=duration(getattr(profile, 'liveliness_lease_duration', None)),
        avoid_ros_namespace_conventions=bool(
            getattr(profile, 'avoid_ros_namespace_conventions', False)),
    )


def to_bag_qos_list(qos):
    """A profile, a list of profiles or None -> list of rosbags ``Qos``."""
    if qos is None:
        return []
    if isinstance(qos, (list, tuple)) and not hasattr(qos, 'history'):
        return [to_bag_qos(q) for q in qos]
    return [to_bag_qos(qos)]


def read_metadata(path):
    """Return the parsed ``metadata.yaml`` of a bag directory (``rosbag2_bagfile_information``)."""
    import yaml

    try:
        with open(Path(path) / 'metadata.yaml') as f:
            return yaml.safe_load(f)['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'cannot read the metadata of {path}: {exc}') from None


def metadata_version(bag_dir):
    """The ``version`` of a bag directory's metadata.yaml, None if unreadable."""
    try:
        return int(read_metadata(bag_dir)['version'])
    except (BagError, KeyError, TypeError, ValueError):
        return None


def metadata_storage(bag_dir):
    """The ``storage_identifier`` of a bag directory's metadata.yaml, None if unreadable."""
    try:
        return read_metadata(bag_dir).get('storage_identifier')
    except (BagError, AttributeError):
        return None
