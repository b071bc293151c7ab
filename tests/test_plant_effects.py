"""The plant apart from the controller (issue 15): physics overlay, the thruster path (PWM, dead band, lag,
battery, faults), sensor effects, and a thruster declared failed taken out of the MPC."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.actuation import T200
from proc_control.config import load_vehicle
from proc_control.messages import TopicMap
from proc_control.model import VehicleModel
from proc_control.mpc import MpcController
from sim.loop import plant_model
from sim.plant_effects import Actuators, PlantSettingsError, ThrusterPath, parse_plant
from sim.runner import ClosedLoop, run_scenario
from sim.scenario import ScenarioError, load_scenario

CFG = load_vehicle('auv8')


def test_physics_overlay_scales_and_replaces_fields_for_the_plant_only():
    s = load_scenario(
        'station_keeping',
        {'plant.physics.cdl.scale': 0.7, 'plant.physics.mass': 31.5, 'plant.physics.rb.offset': [0, 0, 0.005]},
    )
    physics = s.plant.plant_physics(CFG.physics)
    assert np.allclose(physics.cdl, 0.7 * CFG.physics.cdl) and physics.mass == 31.5
    assert np.allclose(physics.rb, CFG.physics.rb + np.array([0, 0, 0.005]))
    assert np.array_equal(physics.cdq, CFG.physics.cdq)  # untouched fields stay
    loop = ClosedLoop(CFG, s.with_options(duration=2.0))
    # the plant runs the overlaid model, the node keeps the vehicle file's
    assert loop.plant.model.M[0, 0] == pytest.approx(VehicleModel.from_physics(physics).M[0, 0])
    assert loop.node.model.M[0, 0] == pytest.approx(VehicleModel.from_physics(CFG.physics).M[0, 0])
    assert loop.plant.model.M[0, 0] != loop.node.model.M[0, 0]
    moved = s.plant.plant_physics(CFG.physics)
    assert plant_model(CFG, s).M[0, 0] == pytest.approx(VehicleModel.from_physics(moved).M[0, 0])


def test_plant_vehicle_makes_the_plant_independent_of_the_controllers_file():
    # a hidden truth (sim/overlays/identification_truth.yaml): auv8 changed, whatever file the controller flies with
    s = load_scenario('simulation1', {'plant.vehicle': 'auv8', 'plant.physics.cdl.scale': 0.8})
    other = load_vehicle('auv7')
    for cfg in (CFG, other):
        assert np.array_equal(plant_model(cfg, s).cdl, 0.8 * CFG.physics.cdl)
    loop = ClosedLoop(other, s.with_options(duration=2.0))
    assert np.array_equal(loop.node.model.cdl, other.physics.cdl) and loop.plant.model.m == CFG.physics.mass
    # without it, the overlay applies to the controller's file
    assert np.array_equal(plant_model(other, load_scenario('simulation1', {'plant.physics.cdl.scale': 0.8})).cdl,
                          0.8 * other.physics.cdl)  # fmt: skip


@pytest.mark.parametrize(
    ('overlay', 'message'),
    [
        ({'plant.physics.cdll': 1}, r'plant.physics.cdll: unknown key \(did you mean plant.physics.cdl\?\)'),
        ({'plant.physics.cdl.scale': [1, 2]}, 'does not fit'),
        ({'plant.physics.cdl': {'scale': 1, 'offset': 0}}, 'give one of'),
        ({'plant.thrusters.faults': [{'thruster': 'T9'}]}, 'unknown thruster'),
        ({'plant.thrusters.battery': [16.8, 14.8]}, 'set plant.thrusters.pwm'),
        ({'plant.sensors.dvl.latency': -1}, 'outside'),
        ({'plant.sensors.sonar': {}}, 'plant.sensors.sonar: unknown key'),
        ({'plant.vehicle': 'auv9'}, 'plant.vehicle: auv9: unknown vehicle'),
    ],
)
def test_bad_plant_sections_name_the_key(overlay, message):
    with pytest.raises((ScenarioError, PlantSettingsError), match=message):  # physics shapes: when the plant is built
        ClosedLoop(CFG, load_scenario('simulation1', overlay))


def test_pwm_path_dead_band_whole_microseconds_and_battery():
    t200 = T200.from_power(CFG.power)
    act = Actuators(CFG, ThrusterPath(pwm=True), duration=10.0, dt=0.01)
    # every thrust whose PWM falls in the T-200 dead band (1472..1528 µs in the tables) gives zero thrust
    small = np.linspace(-0.3, 0.3, 61)
    pwm = t200.thrust_to_pwm(small)
    inside = (pwm > 1472) & (pwm < 1528)
    assert inside.sum() > 10
    got = np.array([act.target(np.full(8, f), 0.0)[0] for f in small])
    assert np.all(got[inside] == 0.0)
    # outside it: the table's thrust of the whole-µs PWM, not the command
    u = np.array([10.0, -10.0, 5.0, -5.0, 20.0, -15.0, 1.0, 0.0])
    out = act.target(u, 0.0)
    assert np.allclose(out, t200.pwm_to_thrust(t200.thrust_to_pwm(u)))
    assert np.max(np.abs(out - u)) > 0.01
    # battery sag: the same PWM gives less thrust at 14.8 V than at 16.8 V
    sag = Actuators(CFG, ThrusterPath(pwm=True, battery_v=(16.8, 14.8)), duration=10.0, dt=0.01)
    assert sag.battery(0.0) == 16.8 and sag.battery(10.0) == pytest.approx(14.8) and sag.battery(5.0) == 15.8
    assert abs(sag.target(u, 10.0)[4]) < abs(sag.target(u, 0.0)[4]) - 0.5


def test_spin_up_lag_time_constant_measured_from_a_step():
    tau, dt = 0.15, 0.01
    act = Actuators(CFG, ThrusterPath(lag_s=tau), duration=10.0, dt=dt)
    step = np.full(8, 10.0)
    out = np.array([act.step(step, k * dt)[0] for k in range(200)])
    # the time constant measured from the step response f(t) = 10·(1 − exp(−t/τ)), t = ticks applied · dt
    t = (np.arange(len(out)) + 1) * dt
    rising = out < 9.9
    measured = -t[rising] / np.log(1.0 - out[rising] / 10.0)
    assert np.allclose(measured, tau, rtol=1e-6)
    assert (np.argmax(out >= 10.0 * (1 - math.exp(-1)) - 1e-9) + 1) * dt == pytest.approx(tau, abs=dt)
    assert out[-1] == pytest.approx(10.0, abs=1e-3)


def test_a_thruster_fault_from_its_time_on():
    act = Actuators(
        CFG, parse_plant({'thrusters': {'faults': [{'thruster': 'T3', 'at': 2.0, 'scale': 0.5}]}}).thrusters, 10.0, 0.01
    )
    u = np.full(8, 4.0)
    assert act.target(u, 1.99)[2] == 4.0 and act.target(u, 2.0)[2] == 2.0 and act.target(u, 2.0)[0] == 4.0


def _depth_messages(overlay: dict) -> list[float]:
    loop = ClosedLoop(CFG, load_scenario('station_keeping', {'duration': 2.0, 'noise.enabled': False, **overlay}))
    out: list[float] = []
    topics = TopicMap.default()
    loop.bus.subscribe(topics.name('depth'), topics['depth'].typename, lambda m: out.append(float(m.data)), None)
    loop.run()
    return out


def test_sensor_latency_dropout_and_depth_offset_in_the_loop():
    s = load_scenario(
        'station_keeping',
        {'plant.sensors.dvl': {'latency': 0.1, 'dropout': 0.2}, 'duration': 4.0, 'noise.enabled': False},
    )
    loop = ClosedLoop(CFG, s)
    seen: list[tuple[float, object]] = []
    bus = loop.bus
    topics = TopicMap.default()
    bus.subscribe(topics.name('dvl'), topics['dvl'].typename, lambda m: seen.append((bus.clock.now(), m)), None)
    loop.run()
    sensors = loop.sensors
    assert 0.1 * sensors.counts.dvl < sensors.dropped < 0.3 * sensors.counts.dvl
    # every DVL message arrives 0.1 s after its measurement time (its header stamp)
    lags = [t - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec) for t, m in seen]  # type: ignore[attr-defined]
    assert lags and np.allclose(lags, 0.1, atol=1e-6)
    sent = sensors.counts.dvl - sensors.dropped
    assert sent - 2 <= len(seen) <= sent  # those of the last 0.1 s may still be in flight at the end
    # depth offset: at t = 0 (same state with and without) the sensor reads 5 cm deeper
    plain, offset = _depth_messages({}), _depth_messages({'plant.sensors.depth.offset': 0.05})
    assert offset[0] - plain[0] == pytest.approx(0.05, abs=1e-6)


def test_declared_failed_thruster_has_zero_bounds_in_the_mpc():
    model = VehicleModel.from_physics(CFG.physics)
    mpc = MpcController(CFG, model)
    failed = np.zeros(8, dtype=bool)
    failed[4] = True
    mpc.set_failed(failed)
    x = np.zeros(13)
    x[3] = 1.0
    ref = np.tile(x, (CFG.mpc.p, 1))
    ref[:, 2] = 0.5  # dive: the vertical thrusters must work
    res = mpc.step(x, ref)
    assert res.thrust[4] == 0.0 and np.max(np.abs(res.thrust)) > 1.0
    with pytest.raises(ValueError, match='at least one'):
        mpc.set_failed(np.ones(8, dtype=bool))


def test_simulation1_with_a_failed_and_declared_thruster_reaches_the_target():
    s = load_scenario(
        'simulation1',
        {
            'plant.thrusters.faults': [{'thruster': 'T5', 'at': 0.0, 'scale': 0.0}],
            'plant.thrusters.declared_failed': ['T5'],
        },
    )
    r = run_scenario(CFG, s)
    m = r.metrics
    assert m['final_position_error_m'] <= 0.05 and m['max_thrust_violation_n'] == 0.0
    assert np.all(r.log.thrust[:, 4] == 0.0)  # the MPC never asked the failed thruster for thrust
    assert np.all(np.isfinite(r.log.thrust))


@pytest.mark.slow
@pytest.mark.parametrize('thruster', [f'T{i}' for i in range(1, 9)])
def test_simulation1_with_each_thruster_failed_and_declared(thruster: str):
    s = load_scenario(
        'simulation1',
        {
            'plant.thrusters.faults': [{'thruster': thruster, 'at': 0.0, 'scale': 0.0}],
            'plant.thrusters.declared_failed': [thruster],
        },
    )
    m = run_scenario(CFG, s).metrics
    assert m['final_position_error_m'] <= 0.05 and m['max_thrust_violation_n'] == 0.0


def test_absent_plant_section_is_the_plant_of_before():
    s = load_scenario('simulation1').with_options(duration=3.0)
    assert not s.plant.thrusters.active and not s.plant.sensors.active and not s.plant.physics
    loop = ClosedLoop(CFG, s)
    assert loop.loop.actuators is None
    with pytest.raises(PlantSettingsError):
        parse_plant({'thrusters': {'lag_s': 'fast'}})
