"""Vehicle configuration files (auv8.yaml, auv7.yaml, profiles/) and their loader."""

from proc_control.config.loader import (
    ConfigError,
    Estimation,
    Gains,
    Mode,
    MpcConfig,
    Physics,
    Power,
    Safety,
    SpeedProfile,
    TargetReached,
    Thruster,
    TrajectoryConfig,
    VehicleConfig,
    build_config,
    load_vehicle,
    parse_array,
)

__all__ = [
    'ConfigError',
    'Estimation',
    'Gains',
    'Mode',
    'MpcConfig',
    'Physics',
    'Power',
    'Safety',
    'SpeedProfile',
    'TargetReached',
    'Thruster',
    'TrajectoryConfig',
    'VehicleConfig',
    'build_config',
    'load_vehicle',
    'parse_array',
]
