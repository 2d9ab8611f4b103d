"""rosbag2 bags (MCAP storage, metadata version 9, CDR): read, write, check, recover, play, record.

The modules split as rosbags splits its own: ``reader``, ``writer`` (with the flush policy
that bounds a crash's loss), ``metadata``, ``msgtypes`` (type store, rosidl classes),
``scan`` (the CRC-verifying, resynchronising record scan), ``info`` (summary and
``--check``), ``recover``; ``play`` and ``record`` are the rclpy glue; ``cli`` registers
``watercraft bag``. This package imports no rclpy at import time.
"""

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.info import bag_info
from watercraft_msgs_py.bag.info import BagInfo
from watercraft_msgs_py.bag.info import check_bag
from watercraft_msgs_py.bag.info import TopicSummary
from watercraft_msgs_py.bag.metadata import BAG_VERSION
from watercraft_msgs_py.bag.metadata import read_metadata
from watercraft_msgs_py.bag.metadata import to_bag_qos
from watercraft_msgs_py.bag.msgtypes import ensure_type
from watercraft_msgs_py.bag.msgtypes import jazzy_typestore
from watercraft_msgs_py.bag.msgtypes import message_class
from watercraft_msgs_py.bag.msgtypes import msgtype_of
from watercraft_msgs_py.bag.reader import BagReader
from watercraft_msgs_py.bag.reader import read_messages
from watercraft_msgs_py.bag.reader import resolve_bag
from watercraft_msgs_py.bag.recover import recover_bag
from watercraft_msgs_py.bag.recover import RecoveryResult
from watercraft_msgs_py.bag.writer import BagWriter
from watercraft_msgs_py.bag.writer import FlushPolicy

__all__ = [
    'BAG_VERSION', 'BagError', 'BagInfo', 'BagReader', 'BagWriter', 'FlushPolicy',
    'RecoveryResult', 'TopicSummary', 'bag_info', 'check_bag', 'ensure_type',
    'jazzy_typestore', 'message_class', 'msgtype_of', 'read_messages', 'read_metadata',
    'recover_bag', 'resolve_bag', 'to_bag_qos',
]
