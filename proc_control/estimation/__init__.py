"""State estimation from IMU + DVL + depth (complementary filter), or from an odometry topic."""

from proc_control.estimation.estimator import INVALID_DVL_M_S, SensorCounters, StateEstimator, dvl_rotation

__all__ = ['INVALID_DVL_M_S', 'SensorCounters', 'StateEstimator', 'dvl_rotation']
