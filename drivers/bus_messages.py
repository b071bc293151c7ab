"""Decoded frames -> bus messages, as SONIA's providers publish them; and the thruster command -> RS-485.

- VN-100 -> sensor_msgs/Imu: orientation as ROS (x, y, z, w) from VectorNav's scalar-last quaternion (or from its
  yaw/pitch/roll), angular velocity in rad/s, linear acceleration in m/s² as the sentence carries it (VNQMR/VNYMR
  include gravity; VNYBA is the body's true acceleration; VNYIA the inertial one). A part the frame does not carry
  has covariance[0] = -1 (ROS convention "no estimate"); the others carry the diagonal of :class:`ImuCovariance`.
- PathFinder -> sonia_common/BodyVelocityDVL: bottom velocity (mm/s ÷ 1000) in xVelBtm..eVelBtm, the
  reference-layer velocity in velocity1..4 (as SONIA's provider_dvl does), frame_id from the coordinate system.
  PD0's bottom velocity is the bottom moving past the instrument: its sign is flipped here to the vessel's motion.
  No message when the bottom velocity is invalid (−32768 or status V); invalid error or reference-layer values
  are NaN.
- PathFinder beam ranges and altitude (the velocity message has no field for them), from PD4/PD5 and PD0 with
  bottom track: std_msgs/Float32MultiArray with the four beams' vertical ranges (m, NaN for a beam without bottom
  detection) and std_msgs/Float32 with the altitude (m, mean of the beams that detected the bottom, not corrected
  for pitch and roll). Neither when no beam detected the bottom (altitude unknown).
- ISD4000 -> std_msgs/Float32 depth (m, positive down).
- std_msgs/UInt16MultiArray (8 PWM) -> sonia_common/SendRS485Msg -> RS-485 bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers import pathfinder as pf
from drivers import rs485
from drivers.depth import IsdDepth
from drivers.vn100 import VnAscii, VnBinary, quat_wxyz_from_vn, quat_wxyz_from_ypr
from proc_control.messages import MessageTypes, header, quat_to_ros


@dataclass(frozen=True)
class ImuCovariance:
    """Diagonal variances put on the Imu message (rad², (rad/s)², (m/s²)²).

    Defaults follow the order of the VN-100 datasheet figures: roll/pitch 1° and heading 2° RMS; gyro noise
    0.0035 °/s/√Hz and accelerometer 0.14 mg/√Hz over a 100 Hz bandwidth. Configure them for the vehicle.
    """

    orientation: tuple[float, float, float] = (math.radians(1.0) ** 2, math.radians(1.0) ** 2, math.radians(2.0) ** 2)
    angular_velocity: tuple[float, float, float] = ((math.radians(0.0035) * 10.0) ** 2,) * 3
    linear_acceleration: tuple[float, float, float] = ((0.14e-3 * 9.80665 * 10.0) ** 2,) * 3


def _diag(values: Sequence[float] | None) -> np.ndarray:
    cov = np.zeros(9)
    if values is None:
        cov[0] = -1.0
    else:
        cov[[0, 4, 8]] = values
    return cov


def imu_message(
    types: MessageTypes, frame: Any, t: float, frame_id: str = 'imu', cov: ImuCovariance | None = None
) -> Any | None:
    """sensor_msgs/Imu from a VN-100 output, or None for frames without attitude or rates (errors, replies)."""
    cov = cov or ImuCovariance()
    q: Sequence[float] | None = None
    gyro: Sequence[float] | None = None
    accel: Sequence[float] | None = None
    f: Mapping[str, Any]  # an ASCII frame's floats, or a binary frame's groups (a float or a tuple each)
    if isinstance(frame, VnAscii):
        f = frame.fields
        if 'qw' in f:
            q = quat_wxyz_from_vn((f['qx'], f['qy'], f['qz'], f['qw']))
        elif 'yaw' in f:
            q = _quat_from_ypr((f['yaw'], f['pitch'], f['roll']))
        if 'gyro_x' in f:
            gyro = (f['gyro_x'], f['gyro_y'], f['gyro_z'])
        if 'accel_x' in f:
            accel = (f['accel_x'], f['accel_y'], f['accel_z'])
    elif isinstance(frame, VnBinary):
        f = frame.fields
        if 'common.quaternion' in f or 'attitude.quaternion' in f:
            q = quat_wxyz_from_vn(f.get('common.quaternion') or f['attitude.quaternion'])
        elif 'common.ypr' in f or 'attitude.ypr' in f:
            q = _quat_from_ypr(f.get('common.ypr') or f['attitude.ypr'])
        gyro = f.get('common.angular_rate') or f.get('imu.angular_rate')
        accel = f.get('common.accel') or f.get('imu.accel')
    else:
        return None
    if q is None and gyro is None and accel is None:
        return None
    # A checksum-valid frame can still carry NaN (a sensor fault): no message rather than NaN on the bus.
    if any(v is not None and not all(map(math.isfinite, v)) for v in (q, gyro, accel)):
        return None
    zero3 = types.new('geometry_msgs/Vector3')
    return types.new(
        'sensor_msgs/Imu',
        header=header(types, t, frame_id),
        orientation=quat_to_ros(types, np.asarray(q)) if q is not None else types.new('geometry_msgs/Quaternion'),
        orientation_covariance=_diag(cov.orientation if q is not None else None),
        angular_velocity=_vec3(types, gyro) if gyro is not None else zero3,
        angular_velocity_covariance=_diag(cov.angular_velocity if gyro is not None else None),
        linear_acceleration=_vec3(types, accel) if accel is not None else zero3,
        linear_acceleration_covariance=_diag(cov.linear_acceleration if accel is not None else None),
    )


def _quat_from_ypr(ypr: Sequence[float]) -> tuple[float, ...]:
    """YPR (deg) -> quaternion; a checksum-valid frame can carry inf, and math.cos(inf) raises: NaN instead, which
    the finiteness filter of imu_message then drops."""
    return quat_wxyz_from_ypr(*ypr) if all(map(math.isfinite, ypr)) else (math.nan,) * 4


def _vec3(types: MessageTypes, v: Sequence[float]) -> Any:
    return types.new('geometry_msgs/Vector3', x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _mm(v: int) -> float:
    return math.nan if v == pf.INVALID else v / 1000.0


def dvl_message(types: MessageTypes, frame: Any, t: float) -> Any | None:
    """sonia_common/BodyVelocityDVL from PD4/PD5, PD0 (with bottom track) or a PD6 bottom-velocity line."""
    vel: Sequence[int]  # X, Y, Z, error (mm/s)
    ref: Sequence[int]
    if isinstance(frame, pf.Pd45):
        vel, ref = frame.velocity, frame.ref_velocity
        frame_id = pf.SONIA_FRAME_IDS[frame.system_config >> 6 & 3]
    elif isinstance(frame, pf.Pd0):
        if frame.bottom is None:
            return None
        vel = frame.bottom.vessel_velocity
        ref = tuple(pf.INVALID if r == pf.INVALID else -r for r in frame.bottom.ref_velocity)
        coord = frame.coordinates
        frame_id = pf.SONIA_FRAME_IDS[pf.COORDINATES.index(coord)] if coord else pf.SONIA_FRAME_IDS[0]
    elif isinstance(frame, pf.Pd6Line) and frame.line in ('BI', 'BS', 'BE'):
        if not frame.valid:
            return None
        comps = frame.values[:-1]
        vel = (*comps, pf.INVALID) if len(comps) == 3 else comps
        ref = (pf.INVALID,) * 4
        frame_id = pf.SONIA_FRAME_IDS[pf.COORDINATES.index(pf.PD6_COORDINATES[frame.line])]
    else:
        return None
    if any(v == pf.INVALID for v in vel[:3]):
        return None
    return types.new(
        'sonia_common/BodyVelocityDVL',
        header=header(types, t, frame_id),
        xVelBtm=_mm(vel[0]),
        yVelBtm=_mm(vel[1]),
        zVelBtm=_mm(vel[2]),
        eVelBtm=_mm(vel[3]),
        velocity1=_mm(ref[0]),
        velocity2=_mm(ref[1]),
        velocity3=_mm(ref[2]),
        velocity4=_mm(ref[3]),
    )


def _bottom_ranges(frame: Any) -> pf.Pd45 | pf.Pd0Bottom | None:
    """The part of a PathFinder frame that carries beam ranges (``ranges_m``, ``altitude_m``), if any."""
    if isinstance(frame, pf.Pd45):
        return frame
    if isinstance(frame, pf.Pd0):
        return frame.bottom
    return None


def dvl_ranges_message(types: MessageTypes, frame: Any, t: float = 0.0) -> Any | None:
    """std_msgs/Float32MultiArray: the 4 beam ranges (m, NaN without detection), from PD4/PD5 or PD0 bottom track.

    None when the frame has no ranges or no beam detected the bottom.
    """
    src = _bottom_ranges(frame)
    if src is None or src.altitude_m is None:
        return None
    ranges = src.ranges_m
    dim = types.new('std_msgs/MultiArrayDimension', label='beam', size=len(ranges), stride=len(ranges))
    return types.new(
        'std_msgs/Float32MultiArray',
        layout=types.new('std_msgs/MultiArrayLayout', dim=[dim], data_offset=0),
        data=np.array([math.nan if r is None else r for r in ranges], dtype=np.float32),
    )


def dvl_altitude_message(types: MessageTypes, frame: Any, t: float = 0.0) -> Any | None:
    """std_msgs/Float32: altitude (m), the mean of the beams that detected the bottom; None when none did."""
    src = _bottom_ranges(frame)
    altitude = None if src is None else src.altitude_m
    return None if altitude is None else types.new('std_msgs/Float32', data=float(altitude))


def depth_message(types: MessageTypes, frame: Any, t: float = 0.0) -> Any | None:
    """std_msgs/Float32 with the depth (m, positive down)."""
    if not isinstance(frame, IsdDepth):
        return None
    return types.new('std_msgs/Float32', data=float(frame.depth))


def pwm_message(types: MessageTypes, pwm: Sequence[int]) -> Any:
    """std_msgs/UInt16MultiArray as the node publishes on thruster_pwm (8 values, µs)."""
    return types.new('std_msgs/UInt16MultiArray', data=np.asarray(pwm, dtype=np.uint16))


def rs485_message(types: MessageTypes, pwm_msg: Any, ids: rs485.Rs485Ids, slave: int | None = None) -> Any:
    """SendRS485Msg for a thruster_pwm message: slave (default power management), CMD_PWM, 16 bytes BE."""
    data = rs485.pwm_data([int(v) for v in pwm_msg.data])
    return types.new(
        'sonia_common/SendRS485Msg',
        slave=ids.slave_power if slave is None else slave,
        cmd=ids.cmd_pwm,
        data=np.frombuffer(data, dtype=np.uint8).copy(),
    )


def rs485_bytes(send_msg: Any) -> bytes:
    """The bytes on the RS-485 line for a SendRS485Msg."""
    return rs485.encode_frame(int(send_msg.slave), int(send_msg.cmd), bytes(np.asarray(send_msg.data, np.uint8)))
