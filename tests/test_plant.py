"""Simulation plant: bounded buoyancy floating equilibrium, disturbances τ_E, current, sensor noise."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from proc_control.model import VehicleModel, attitude_error_angle, quat_from_euler, quat_state_to_euler
from proc_control.model.analysis import floating_equilibrium
from sim.disturbances import DEFAULTS, DisturbanceError, Disturbances, disturbances_from_settings
from sim.noise import NoiseError, SensorNoiseModel, noise_from_settings
from sim.plant import Plant, PlantError


def at_rest(z, roll=0.0, pitch=0.0, yaw=0.0):
    return np.concatenate([[0.0, 0.0, z], quat_from_euler(roll, pitch, yaw), np.zeros(6)])


# --- bounded buoyancy ------------------------------------------------------------------------------------------


def test_positive_buoyancy_rises_and_settles_at_floating_equilibrium(cfg, model):
    plant = Plant(model, cfg.physics, at_rest(2.0))
    zs = []
    for _ in range(4000):  # 200 s
        zs.append(plant.step(np.zeros(8), 0.05)[2])
    zs = np.array(zs)
    assert zs[20] < 2.0 and zs[100] < zs[20]  # rises (z decreases)
    assert np.min(zs) > 0.0  # never leaves the water
    fe = floating_equilibrium(model)
    xe = quat_state_to_euler(plant.state)
    np.testing.assert_allclose(xe[2:5], fe[2:5], atol=1e-6)  # z, φ, θ of the analysis
    np.testing.assert_allclose(xe[6:], 0.0, atol=1e-6)  # at rest
    assert abs(plant.buoyancy() - model.W) < 1e-3
    assert plant.t == pytest.approx(200.0)


def test_constant_volume_plant_leaves_the_water(cfg, model):
    plant = Plant(model, cfg.physics, at_rest(1.0), bounded_buoyancy=False)
    for _ in range(1000):
        x = plant.step(np.zeros(8), 0.05)
    assert x[2] < -1.0  # the controller's model would fly out: why the plant bounds the buoyancy
    assert plant.buoyancy() == model.B


# --- disturbances ----------------------------------------------------------------------------------------------


def test_disturbances_reproducible_and_order_independent(cfg):
    times = np.arange(0.0, 120.0, 0.37)
    a = disturbances_from_settings({'enabled': True}, cfg.physics, np.random.SeedSequence(42))
    b = disturbances_from_settings({'enabled': True}, cfg.physics, np.random.SeedSequence(42))
    c = disturbances_from_settings({'enabled': True}, cfg.physics, np.random.SeedSequence(43))
    ta = np.array([a.tau(t) for t in times])
    tb = np.array([b.tau(t) for t in times[::-1]])[::-1]  # other call order
    np.testing.assert_array_equal(ta, tb)
    assert not np.allclose(ta, np.array([c.tau(t) for t in times]))
    assert disturbances_from_settings({'enabled': False}, cfg.physics, 1) is None


def test_disturbance_structure(cfg):
    d = Disturbances.random(np.random.default_rng(5), drift_period=2.0)
    assert np.all(d.amplitude[:3] <= DEFAULTS['force_amplitude']) and np.all(d.amplitude[3:] <= 0.1)
    assert np.all((d.frequency >= 0.05) & (d.frequency <= 0.5))
    assert np.all(d.drift_low <= 0) and np.all(d.drift_high >= 0)
    times = np.arange(0.0, 400.0, 0.1)
    tau = np.array([d.tau(t) for t in times])
    waves = d.amplitude * np.sin(2 * math.pi * np.outer(times, d.frequency) + d.phase)
    np.testing.assert_allclose(tau[:, 2:], waves[:, 2:], atol=1e-12)  # sines only on z, K, M, N
    drift = tau[:, :2] - waves[:, :2]
    assert np.all(drift >= d.drift_low - 1e-12) and np.all(drift <= d.drift_high + 1e-12)  # saturated
    # held for drift_period: constant within each 2 s window, and it does change
    k = (times // 2.0).astype(int)
    for i in range(3):
        np.testing.assert_allclose(drift[k == i] - drift[k == i][0], 0.0, atol=1e-12)
    assert len(np.unique(np.round(drift[:, 0], 9))) > 10


def test_disturbance_settings_errors(cfg):
    with pytest.raises(DisturbanceError, match='unknown'):
        disturbances_from_settings({'enabled': True, 'wave_height': 1.0}, cfg.physics, 1)
    with pytest.raises(DisturbanceError, match='force_amplitude'):
        disturbances_from_settings({'force_amplitude': -1.0}, cfg.physics, 1)
    with pytest.raises(DisturbanceError, match='frequency'):
        disturbances_from_settings({'frequency_min': 1.0, 'frequency_max': 0.5}, cfg.physics, 1)
    with pytest.raises(DisturbanceError, match='number'):
        disturbances_from_settings({'force_amplitude': 'big'}, cfg.physics, 1)


def test_plant_with_disturbances_is_reproducible_and_moves(cfg, model):
    fe = floating_equilibrium(model)
    x0 = at_rest(fe[2], fe[3], fe[4])

    def run(seed):
        d = disturbances_from_settings({}, cfg.physics, np.random.SeedSequence(seed))
        plant = Plant(model, cfg.physics, x0, disturbances=d)
        for _ in range(1000):
            plant.step(np.zeros(8), 0.01)
        return plant.state, plant.last_disturbance

    (xa, ta), (xb, _), (xc, _) = run(1), run(1), run(2)
    np.testing.assert_array_equal(xa, xb)
    assert np.linalg.norm(xa[:3] - x0[:3]) > 1e-3 and not np.allclose(xa, xc)
    assert np.any(ta != 0)


# --- current ---------------------------------------------------------------------------------------------------


def test_current_carries_the_vehicle(cfg):
    physics = dataclasses.replace(cfg.physics, volume=cfg.physics.mass / cfg.physics.rho, rb=cfg.physics.rg)
    model = VehicleModel.from_physics(physics)  # neutral, no restoring moment
    current = np.array([0.1, -0.05, 0.0])
    plant = Plant(model, physics, at_rest(2.0, yaw=0.8), current_ned=current, bounded_buoyancy=False)
    for _ in range(1200):  # 60 s
        plant.step(np.zeros(8), 0.05)
    p1 = plant.state[:3]
    plant.step(np.zeros(8), 1.0)
    np.testing.assert_allclose(plant.state[:3] - p1, current, atol=1e-4)  # moving with the water
    assert p1 @ current > 0


# --- plant contract ----------------------------------------------------------------------------------------------


def test_plant_keeps_its_own_state_and_rejects_bad_input(cfg, model):
    x0 = at_rest(1.0)
    x0.setflags(write=False)
    plant = Plant(model, cfg.physics, x0)
    s = plant.state
    s[:] = 99.0
    assert plant.state[2] == 1.0
    out = plant.step(np.zeros(8), 0.01)
    out[:] = 0.0
    assert plant.state[3] != 0.0 and plant.t == 0.01
    with pytest.raises(PlantError, match='finite thrusts'):
        plant.step([np.nan] + [0.0] * 7, 0.01)
    with pytest.raises(PlantError, match='8 finite'):
        plant.step(np.zeros(6), 0.01)
    with pytest.raises(PlantError, match='dt'):
        plant.step(np.zeros(8), 0.0)
    with pytest.raises(PlantError, match='x0'):
        Plant(model, cfg.physics, np.zeros(12))
    with pytest.raises(PlantError, match='current_ned'):
        Plant(model, cfg.physics, x0, current_ned=[1.0, 2.0])


# --- sensor noise ------------------------------------------------------------------------------------------------


RATES = SimpleNamespace(plant=100.0, imu=100.0, dvl=20.0, depth=20.0)


def test_noise_statistics_and_reproducibility():
    n = SensorNoiseModel.random(np.random.default_rng(3), dvl_std=0.01, depth_std=0.02, gyro_bias_walk=0.0)
    v_true = np.array([0.5, -0.1, 0.02])
    v = np.array([n.dvl(v_true) for _ in range(20000)])
    np.testing.assert_allclose(v.mean(axis=0), v_true + n.dvl_bias, atol=3e-4)
    np.testing.assert_allclose(v.std(axis=0), 0.01, rtol=0.03)
    d = np.array([n.depth(1.5) for _ in range(20000)])
    assert abs(d.mean() - 1.5 - n.depth_bias) < 6e-4 and abs(d.std() - 0.02) < 1e-3
    q = quat_from_euler(0.1, -0.2, 2.0)
    samples = [n.imu(q, np.zeros(3), np.array([0.0, 0.0, -9.81])) for _ in range(5000)]
    angles = np.array([attitude_error_angle(s[0], q) for s in samples])
    assert all(abs(np.linalg.norm(s[0]) - 1) < 1e-12 for s in samples)
    expected = math.sqrt(0.002**2 + 0.002**2 + 0.005**2)  # rms of the small-rotation angle
    assert abs(math.sqrt(np.mean(angles**2)) - expected) < 0.1 * expected
    gyro = np.array([s[1] for s in samples])
    np.testing.assert_allclose(gyro.mean(axis=0), n.gyro_bias, atol=1e-4)
    a = noise_from_settings({'enabled': True}, RATES, np.random.SeedSequence(7))
    b = noise_from_settings({'enabled': True}, RATES, np.random.SeedSequence(7))
    assert [a.depth(1.0) for _ in range(5)] == [b.depth(1.0) for _ in range(5)]
    assert noise_from_settings({'enabled': False}, RATES, 1) is None


def test_gyro_bias_walks_at_the_configured_rate():
    n = noise_from_settings({'gyro_std': 0.0, 'gyro_bias_std': 0.0, 'gyro_bias_walk': 0.01}, RATES, 11)
    q = np.array([1.0, 0, 0, 0])
    steps = 10_000  # 100 s at 100 Hz: bias std = 0.01·√100 = 0.1 rad/s per axis
    finals = []
    for _ in range(3):
        for _ in range(steps):
            w = n.imu(q, np.zeros(3), np.zeros(3))[1]
        finals.append(w.copy())
    assert 0.02 < np.std(np.concatenate(finals)) < 0.5


def test_noise_settings_errors():
    with pytest.raises(NoiseError, match='unknown'):
        noise_from_settings({'magnetometer_std': 1.0}, RATES, 1)
    with pytest.raises(NoiseError, match='dvl_std'):
        noise_from_settings({'dvl_std': -0.1}, RATES, 1)
    with pytest.raises(NoiseError, match='attitude_std'):
        noise_from_settings({'attitude_std': [0.1, 0.2]}, RATES, 1)


def test_noise_in_blocks_is_the_generator_stream_drawn_per_call():
    """The normals drawn in blocks are those of one draw per sample (12 per IMU sample, 3 per DVL, 1 per depth),
    and the float path's arithmetic is the array algebra's (quat_mul, quat_from_rotvec, np.linalg.norm)."""
    from proc_control.model.quaternion import quat_from_rotvec, quat_mul

    n = noise_from_settings({'enabled': True}, RATES, np.random.SeedSequence(5))
    rng = np.random.default_rng(np.random.SeedSequence(5))
    ref = SensorNoiseModel.random(rng, imu_rate=RATES.imu)  # the same biases; rng then drawn per call below
    q0, omega, accel = quat_from_euler(0.3, -0.1, 2.0), np.array([0.01, -0.02, 0.3]), np.array([0.1, 0.0, -9.8])
    bias = ref.gyro_bias
    for k in range(3000):  # 1.5 × the block size in IMU samples alone, with DVL and depth in between
        q, w, a = n.imu(q0, omega, accel)
        z = rng.normal(0.0, 1.0, 12)
        qe = quat_mul(q0, quat_from_rotvec(z[:3] * ref.attitude_std))
        bias = bias + z[9:] * ref.gyro_bias_walk * math.sqrt(ref.imu_dt)
        assert q.tolist() == (qe / np.linalg.norm(qe)).tolist()
        assert w.tolist() == (omega + bias + z[3:6] * ref.gyro_std).tolist()
        assert a.tolist() == (accel + ref.accel_bias + z[6:9] * ref.accel_std).tolist()
        assert n.gyro_bias.tolist() == bias.tolist()
        if k % 5 == 0:
            v = np.array([0.5, -0.1, 0.02])
            assert n.dvl(v).tolist() == (v + ref.dvl_bias + rng.normal(0.0, 1.0, 3) * ref.dvl_std).tolist()
            assert n.depth(1.5) == 1.5 + ref.depth_bias + float(rng.normal(0.0, 1.0)) * ref.depth_std


def test_plant_reuses_thrust_only_while_it_is_the_same(cfg, model):
    """T·u is kept between steps for the same thrust values: a vector changed in place, or another shape, is seen."""
    from proc_control.model.dynamics import rk4_step

    u = np.zeros(8)
    plant, x = Plant(model, cfg.physics, at_rest(1.0), bounded_buoyancy=False), at_rest(1.0)
    for k in range(6):
        if k == 3:
            u[2] = 20.0  # the same array, new values
        plant.step(u, 0.01)
        x = rk4_step(model, x, u, 0.01)  # τ = T·u computed at every step
    assert plant.state.tolist() == x.tolist()
    with pytest.raises(PlantError, match='finite thrusts'):
        plant.step(np.zeros(7), 0.01)
    u[0] = np.nan
    with pytest.raises(PlantError, match='finite thrusts'):
        plant.step(u, 0.01)
