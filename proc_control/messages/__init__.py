"""ROS 1 message types, topic map, in-process bus and clocks. Imports nothing else of the project."""

from proc_control.messages.bus import Bus, BusError, Envelope, Publisher, Subscription
from proc_control.messages.clock import Clock, ClockError, SimClock, Timer, WallClock
from proc_control.messages.convert import (
    header,
    odometry_state,
    quat_from_ros,
    quat_to_ros,
    ros_quat_fields,
    sec_to_stamp,
    stamp_to_sec,
    wxyz_from_ros,
    wxyz_from_xyzw,
    xyzw_from_wxyz,
)
from proc_control.messages.errors import MessageError, UnknownTypeError
from proc_control.messages.executor import Executor
from proc_control.messages.legacy import LEGACY_TYPENAMES, LegacyDefinition, LegacyTypes
from proc_control.messages.topics import TopicMap, TopicSpec, parse_remap_args
from proc_control.messages.types import MessageTypes, default_types, ros1_name, store_name

__all__ = [
    'LEGACY_TYPENAMES',
    'Bus',
    'BusError',
    'Clock',
    'ClockError',
    'Envelope',
    'Executor',
    'LegacyDefinition',
    'LegacyTypes',
    'MessageError',
    'MessageTypes',
    'Publisher',
    'SimClock',
    'Subscription',
    'Timer',
    'TopicMap',
    'TopicSpec',
    'UnknownTypeError',
    'WallClock',
    'default_types',
    'header',
    'odometry_state',
    'parse_remap_args',
    'quat_from_ros',
    'quat_to_ros',
    'ros1_name',
    'ros_quat_fields',
    'sec_to_stamp',
    'stamp_to_sec',
    'store_name',
    'wxyz_from_ros',
    'wxyz_from_xyzw',
    'xyzw_from_wxyz',
]
