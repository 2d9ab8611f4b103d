"""Message types of a bag: the rosbags type store and the rosidl (rclpy) classes.

Nothing here imports rclpy at import time: it is imported only to serialise an rclpy
message, and a message class is looked up only when a caller asks for one.
"""

import functools
import importlib
import os
from pathlib import Path
import sys

from watercraft_msgs_py.bag.errors import BagError

# The interface kinds rosidl generates Python modules for (``<package>.<kind>``).
INTERFACE_KINDS = ('msg', 'srv', 'action')


@functools.lru_cache(maxsize=1)
def jazzy_typestore():
    """Return the rosbags type store for ROS 2 Jazzy (common_interfaces and more).

    Types it lacks (a package's own messages) are added from the ``.msg`` files installed
    under ``share/<package>/msg`` of the ament prefixes when first needed, see
    ``ensure_type``.
    """
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores

    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes]


def split_type_name(msgtype):
    """``'pkg/msg/Name'`` -> ``('pkg', 'msg', 'Name')``; BagError for anything else."""
    parts = msgtype.split('/') if isinstance(msgtype, str) else []
    if len(parts) != 3 or parts[1] not in INTERFACE_KINDS \
            or not all(p.isidentifier() for p in parts):
        raise BagError(f'bad message type name {msgtype!r} (expected package/msg/Name)')
    return tuple(parts)


def ensure_type(msgtype, typestore=None):
    """Make sure ``msgtype`` (e.g. ``'sensor_msgs/msg/Image'``) is in the type store.

    Parameters
    ----------
    msgtype : str
        Full ROS 2 type name ``package/msg/Name``.
    typestore : rosbags Typestore, optional
        Default: ``jazzy_typestore()``.

    Returns
    -------
    Typestore
        The type store, now knowing ``msgtype`` and its dependencies.

    Raises
    ------
    BagError
        The type is neither in the store nor installed as a ``.msg`` file.
    """
    store = jazzy_typestore() if typestore is None else typestore
    if msgtype in store.fielddefs:
        return store
    from rosbags.typesys import get_types_from_msg

    # Parse the missing type and every missing type it refers to, then register them at once.
    found = {}
    pending = [msgtype]
    while pending:
        name = pending.pop()
        if name in store.fielddefs or name in found:
            continue
        pkg, kind, short = split_type_name(name)
        for share in _share_dirs():
            path = share / pkg / kind / f'{short}.msg'
            if path.is_file():
                break
        else:
            raise BagError(f'message type {name} is unknown: it is not in the Jazzy type '
                           f'store and no {pkg}/{kind}/{short}.msg is installed')
        found.update(get_types_from_msg(path.read_text(), name))
        pending.extend(sorted(_referenced_types(found) - set(found) - set(store.fielddefs)))
    store.register(found)
    return store


def _referenced_types(types):
    names = set()
    for _, fields in types.values():
        for _, desc in fields:
            names.update(_names_in_desc(desc))
    return names


def _names_in_desc(desc):
    # A rosbags field description is a nested tuple; message references are 'pkg/msg/X'.
    if isinstance(desc, str):
        return {desc} if desc.count('/') == 2 else set()
    if isinstance(desc, (tuple, list)):
        out = set()
        for item in desc:
            out |= _names_in_desc(item)
        return out
    return set()


@functools.lru_cache(maxsize=None)
def message_class(msgtype):
    """Return the rclpy (rosidl) Python class of ``msgtype`` (``'pkg/msg/Name'``).

    The class is found the way rosidl lays out its generated Python code (and
    ``rosidl_runtime_py.utilities.get_message`` finds it): module ``<pkg>.<kind>``,
    attribute ``<Name>``. Only ROS interface packages are looked up, never our own modules.

    Raises
    ------
    BagError
        Not a ``package/msg/Name`` type, or the package or type is not installed in this
        Python environment.
    """
    pkg, kind, name = split_type_name(msgtype)
    try:
        module = importlib.import_module(f'{pkg}.{kind}')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {msgtype} is not installed in this Python '
                       f'environment (no {pkg}.{kind}.{name})') from None


def msgtype_of(msg):
    """Return the ``pkg/msg/Name`` type of an rclpy or rosbags message object."""
    rosbags_type = getattr(msg, '__msgtype__', None)
    if rosbags_type:
        return rosbags_type
    cls = type(msg)
    module = cls.__module__.split('.')
    if len(module) >= 2 and module[1] in INTERFACE_KINDS:
        return f'{module[0]}/{module[1]}/{cls.__name__}'
    raise BagError(f'cannot tell the ROS type of a {cls.__module__}.{cls.__name__}')


def serialize(msg, typestore=None):
    """Return the CDR bytes of an rclpy message, a rosbags message, or bytes unchanged."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return bytes(msg)
    if getattr(msg, '__msgtype__', None):
        store = ensure_type(msg.__msgtype__, typestore)
        return bytes(store.serialize_cdr(msg, msg.__msgtype__))
    from rclpy.serialization import serialize_message

    return serialize_message(msg)
