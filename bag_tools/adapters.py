"""Adapters from legacy encodings to what the current node expects (selected by the user or detected).

``auv7-odometry``: AUV7's proc_navigation (2017) published nav_msgs/Odometry on /proc_navigation/odom with
- pose.pose.orientation holding ZYX Euler angles in degrees (x = roll, y = pitch, z = yaw, w = 0);
- a measurement frame rolled over (roll about ±180° with the vehicle upright; angular rates then come as
  (p, −q, −r) of the NED body frame: the recorded yaw rate has the opposite sign of d(yaw)/dt);
- twist.linear as the world-frame (NED) velocity, d(position)/dt.
The adapter rebuilds the current convention (bag_tools.analysis found all three from the numbers, see ``info``):
orientation as a unit quaternion of (roll + 180° when rolled over, pitch, yaw), body-frame linear velocity
ν1 = Rᵀ·v_ned (Fossen eq. 2.18), body rates (p, −q, −r) when rolled over. position is kept as recorded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from bag_tools.analysis import looks_like_euler_degrees
from proc_control.messages import MessageTypes, quat_to_ros
from proc_control.model.quaternion import quat_from_euler, rotation_matrix

ADAPTERS = ('auv7-odometry',)


class AdapterError(ValueError):
    """A message does not have the encoding the adapter was chosen for."""


@dataclass(frozen=True)
class Auv7Odometry:
    """Adapter of AUV7-era odometry (Euler degrees in the quaternion, NED twist) to the current convention."""

    types: MessageTypes
    roll_flipped: bool

    name = 'auv7-odometry'

    def describe(self) -> list[str]:
        out = [
            'orientation read as ZYX Euler angles in degrees (x=roll, y=pitch, z=yaw) and turned into a quaternion',
            'twist.linear read as the NED velocity and rotated into the body frame (nu1 = R^T v)',
        ]
        if self.roll_flipped:
            out.append('measurement frame rolled over: roll + 180 deg, body rates (p, -q, -r)')
        return out

    def __call__(self, msg: Any) -> Any:
        o = msg.pose.pose.orientation
        if not looks_like_euler_degrees(o):
            raise AdapterError(
                f'auv7-odometry: orientation (x={o.x:.4g}, y={o.y:.4g}, z={o.z:.4g}, w={o.w:.4g}) is not Euler degrees'
            )
        roll = math.radians(o.x) + (math.pi if self.roll_flipped else 0.0)
        roll = math.atan2(math.sin(roll), math.cos(roll))
        q = quat_from_euler(roll, math.radians(o.y), math.radians(o.z))
        lin = msg.twist.twist.linear
        nu1 = rotation_matrix(q).T @ np.array([lin.x, lin.y, lin.z])
        ang = msg.twist.twist.angular
        rates = (ang.x, -ang.y, -ang.z) if self.roll_flipped else (ang.x, ang.y, ang.z)
        t = self.types
        return t.new(
            'nav_msgs/Odometry',
            header=msg.header,
            child_frame_id=msg.child_frame_id,
            pose=t.new(
                'geometry_msgs/PoseWithCovariance',
                pose=t.new('geometry_msgs/Pose', position=msg.pose.pose.position, orientation=quat_to_ros(t, q)),
                covariance=msg.pose.covariance,
            ),
            twist=t.new(
                'geometry_msgs/TwistWithCovariance',
                twist=t.new(
                    'geometry_msgs/Twist',
                    linear=t.new('geometry_msgs/Vector3', x=float(nu1[0]), y=float(nu1[1]), z=float(nu1[2])),
                    angular=t.new('geometry_msgs/Vector3', x=rates[0], y=rates[1], z=rates[2]),
                ),
                covariance=msg.twist.covariance,
            ),
        )


def make_adapter(name: str, types: MessageTypes, roll_flipped: bool) -> Callable[[Any], Any]:
    if name == 'auv7-odometry':
        return Auv7Odometry(types, roll_flipped)
    raise AdapterError(f'unknown adapter {name!r} (known: {", ".join(ADAPTERS)})')
