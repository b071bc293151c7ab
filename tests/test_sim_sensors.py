"""Sensor emulation: the messages carry the plant's truth as the real sensors would, and the node's estimator
(proc_control.estimation) recovers it: IMU attitude and rates, DVL frame rotation inverted, depth lever arm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.estimation.estimator import StateEstimator
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types, quat_from_ros
from proc_control.model.quaternion import attitude_error_angle, quat_from_euler, rotation_matrix
from sim.sensors import EmulatedSensors, depth_value, dvl_rotation, dvl_values, imu_values

CFG = load_vehicle('auv8')


def _state(roll: float, pitch: float, yaw: float, pos=(1.0, -2.0, 1.5), nu=(0.4, -0.1, 0.05, 0.02, -0.03, 0.1)):
    x = np.zeros(13)
    x[0:3] = pos
    x[3:7] = quat_from_euler(math.radians(roll), math.radians(pitch), math.radians(yaw))
    x[7:13] = nu
    return x


ATTITUDES = [(0, 0, 0), (10, -5, 90), (-30, 20, 179), (5, 80, -120), (170, 0, 45)]


def _sensors(bus: Bus, noise=None) -> EmulatedSensors:
    return EmulatedSensors(CFG, bus, TopicMap.default(), (1, 5, 5), 0.01, noise)


def _bus() -> Bus:
    return Bus(default_types(), SimClock(0.0))


@pytest.mark.parametrize('att', ATTITUDES)
def test_imu_message_carries_the_plant_attitude_and_rates(att):
    x = _state(*att)
    msg = _sensors(_bus()).imu_message(2.5, x, x)
    q = quat_from_ros(msg.orientation)  # (x, y, z, w) on the message
    assert attitude_error_angle(q, x[3:7]) < 1e-9
    assert np.allclose(q, x[3:7], atol=1e-12)  # same sign as the plant, not only the same attitude
    w = msg.angular_velocity
    assert (w.x, w.y, w.z) == pytest.approx(tuple(x[10:13]), abs=1e-12)
    assert msg.header.stamp.sec == 2 and msg.header.stamp.nanosec == 500_000_000


def test_imu_specific_force_is_minus_gravity_at_rest_and_includes_acceleration():
    x = _state(0, 0, 37, nu=(0, 0, 0, 0, 0, 0))
    _, _, f = imu_values(x, x, 0.01, CFG.physics.g)
    assert f == pytest.approx([0.0, 0.0, -CFG.physics.g], abs=1e-12)
    x1 = x.copy()
    x1[7] = 0.002  # surge 0.2 m/s² over 10 ms
    _, _, f = imu_values(x1, x, 0.01, CFG.physics.g)
    assert f[0] == pytest.approx(0.2, rel=1e-9)
    x2 = _state(0, 30, 0, nu=(0, 0, 0, 0, 0, 0))  # nose up 30°: gravity seen on the body's x axis too
    _, _, f = imu_values(x2, x2, 0.01, CFG.physics.g)
    assert f == pytest.approx([CFG.physics.g * 0.5, 0.0, -CFG.physics.g * math.cos(math.radians(30))], abs=1e-9)


@pytest.mark.parametrize('att', ATTITUDES)
def test_dvl_is_in_the_dvl_frame_and_the_node_estimator_recovers_the_body_velocity(att):
    x = _state(*att)
    msg = _sensors(_bus()).dvl_message(1.0, x)
    v = np.array([msg.xVelBtm, msg.yVelBtm, msg.zVelBtm])
    r_dvl = dvl_rotation(CFG)
    assert np.allclose(r_dvl @ v, x[7:10], atol=1e-12)
    # AUV8's DVL is mounted upside down and turned 90° (dvl_rotation 0, π, π/2): the frames really differ.
    assert not np.allclose(v, x[7:10], atol=1e-3)
    est = StateEstimator(CFG)
    assert est.on_dvl(msg, 1.0)
    assert np.allclose(est.state()[7:10], x[7:10], atol=1e-12)


def test_dvl_rotation_matches_sonia_zyx_angles():
    # dvl_rotation (z 0, y π, x π/2): body x = −x_dvl, body y = −z_dvl, body z = −y_dvl.
    r = dvl_rotation(CFG)
    assert np.allclose(r, [[-1, 0, 0], [0, 0, -1], [0, -1, 0]], atol=1e-10)
    v = dvl_values(_state(0, 0, 0, nu=(0.5, 0.2, -0.1, 0, 0, 0)), r)
    assert np.allclose(v, [-0.5, 0.1, -0.2], atol=1e-10)


@pytest.mark.parametrize('att', ATTITUDES)
def test_depth_is_measured_at_the_lever_arm_and_the_estimator_removes_it(att):
    x = _state(*att)
    arm = np.array(CFG.physics.depth_pose)
    d = depth_value(x, arm)
    assert d == pytest.approx(x[2] + (rotation_matrix(x[3:7]) @ arm)[2], abs=1e-12)
    msg = _sensors(_bus()).depth_message(x)
    assert float(msg.data) == pytest.approx(d, abs=1e-5)  # float32 on the wire
    est = StateEstimator(CFG)
    assert est.on_imu(_sensors(_bus()).imu_message(0.0, x, x), 0.0)
    assert est.on_depth(msg, 0.0)
    assert est.state()[2] == pytest.approx(x[2], abs=1e-5)


def test_depth_lever_arm_changes_with_attitude():
    arm = np.array(CFG.physics.depth_pose)  # 0.178 m below and 0.136 m to port of the origin
    level = depth_value(_state(0, 0, 0), arm)
    rolled = depth_value(_state(30, 0, 0), arm)
    assert level == pytest.approx(1.5 + 0.178)
    assert rolled == pytest.approx(1.5 + 0.178 * math.cos(math.radians(30)) - 0.136 * math.sin(math.radians(30)))


def test_sensors_publish_at_their_rates_on_sonia_topics():
    bus = _bus()
    topics = TopicMap.default()
    sensors = _sensors(bus)
    subs = {k: bus.subscribe(topics.name(k), topics[k].typename) for k in ('imu', 'dvl', 'depth')}
    x = _state(0, 0, 0)
    for k in range(100):  # one second of 100 Hz plant ticks
        sensors.tick(k, k * 0.01, x, x)
    counts = {k: len(s.take()) for k, s in subs.items()}
    assert counts == {'imu': 100, 'dvl': 20, 'depth': 20}
    assert sensors.counts.imu == 100 and sensors.counts.dvl == 20 and sensors.counts.depth == 20
    assert topics.name('imu') == '/provider_imu/imu_info'


class _BiasNoise:
    """Test double of a noise model: a known offset on each channel, to check the noise is applied."""

    def imu(self, q, omega, accel):
        return q, omega + 0.01, accel

    def dvl(self, v):
        return v + np.array([0.1, 0.0, 0.0])

    def depth(self, d):
        return d + 0.05


def test_noise_model_is_applied_to_the_measured_values():
    x = _state(0, 0, 0)
    s = _sensors(_bus(), _BiasNoise())
    assert s.imu_message(0.0, x, x).angular_velocity.x == pytest.approx(x[10] + 0.01)
    clean = dvl_values(x, dvl_rotation(CFG))
    assert s.dvl_message(0.0, x).xVelBtm == pytest.approx(clean[0] + 0.1)
    assert float(s.depth_message(x).data) == pytest.approx(depth_value(x, CFG.physics.depth_pose) + 0.05, abs=1e-5)


def test_sensor_messages_survive_the_wire_and_a_sim_clock_run():
    types = default_types()
    clock = SimClock(0.0)
    bus = Bus(types, clock)
    sensors = _sensors(bus)
    got = []
    bus.subscribe(TopicMap.default().name('dvl'), 'sonia_common/BodyVelocityDVL', got.append)
    x = _state(10, 0, 45)
    k = iter(range(10**6))
    clock.add_timer(0.01, lambda t: sensors.tick(next(k), t, x, x), start=0.0)
    Executor(bus).run_until(0.5)
    assert len(got) == 11  # ticks 0, 5, ..., 50
    back = types.deserialize(types.serialize(got[-1]), 'sonia_common/BodyVelocityDVL')
    assert np.allclose(dvl_rotation(CFG) @ [back.xVelBtm, back.yVelBtm, back.zVelBtm], x[7:10], atol=1e-12)
