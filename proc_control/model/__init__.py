"""Fossen 6-DOF vehicle model (seed §4): quaternion and Euler forms, thruster matrix, Jacobians, linear analysis."""

from proc_control.model.dynamics import C_A, C_RB, C, D, f, g, generalized_force, kinetic_energy, rk4_step
from proc_control.model.euler import euler_state_to_quat, f_euler, jacobians_euler, quat_state_to_euler
from proc_control.model.jacobians import jacobians
from proc_control.model.quaternion import (
    KinematicsError,
    attitude_error_angle,
    euler_from_quat,
    quat_angle,
    quat_conj,
    quat_error,
    quat_from_euler,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    rotation_matrix,
)
from proc_control.model.vehicle import M_A, M_RB, ModelError, VehicleModel, thruster_column, thruster_matrix

__all__ = [
    'C_A',
    'C_RB',
    'M_A',
    'M_RB',
    'C',
    'D',
    'KinematicsError',
    'ModelError',
    'VehicleModel',
    'attitude_error_angle',
    'euler_from_quat',
    'euler_state_to_quat',
    'f',
    'f_euler',
    'g',
    'generalized_force',
    'jacobians',
    'jacobians_euler',
    'kinetic_energy',
    'quat_angle',
    'quat_conj',
    'quat_error',
    'quat_from_euler',
    'quat_from_rotvec',
    'quat_mul',
    'quat_normalize',
    'quat_state_to_euler',
    'rk4_step',
    'rotation_matrix',
    'thruster_column',
    'thruster_matrix',
]
