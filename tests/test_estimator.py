"""The estimator against imperfect sensors (issue 15; docs/plant.md "What the estimator assumes"): a late DVL,
DVL outliers and dropouts, a gyro bias with random walk. Sensor messages are the emulated sensors' own
(sim.sensors), fed to ``StateEstimator`` at chosen arrival times, against a known true motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.estimation.estimator import HISTORY_S, StateEstimator
from proc_control.messages import Bus, SimClock, TopicMap, default_types
from proc_control.model.quaternion import quat_from_euler
from sim.runner import run_scenario
from sim.scenario import load_scenario
from sim.sensors import EmulatedSensors

CFG = load_vehicle('auv8')
DT = 0.01  # s, IMU period; the DVL answers every 5th tick (20 Hz)
SPEED, YAW_RATE = 0.5, 0.5  # m/s north, rad/s: a vehicle translating while it turns (prequalification's pole)


def _truth(t: float) -> np.ndarray:
    """Constant NED velocity SPEED north while yawing at YAW_RATE: the body velocity turns at −YAW_RATE."""
    yaw = YAW_RATE * t
    x = np.zeros(13)
    x[0] = SPEED * t
    x[3:7] = quat_from_euler(0.0, 0.0, yaw)
    x[7:10] = [SPEED * math.cos(yaw), -SPEED * math.sin(yaw), 0.0]
    x[12] = YAW_RATE
    return x


def _run(
    latency: float,
    strip_stamps: bool = False,
    outlier_every: int = 0,
    drop: bool = False,
    duration: float = 2 * math.pi,
) -> float:
    """Feeds the estimator for ``duration`` s; DVL messages stamped at measurement and delivered ``latency`` s
    later (``strip_stamps``: stamped at arrival, as a driver that does not know it); every ``outlier_every``-th DVL
    sample 0.5 m/s off on each axis (``drop``: not sent at all). Returns the final horizontal position error (m)."""
    sensors = EmulatedSensors(CFG, Bus(default_types(), SimClock(0.0)), TopicMap.default(), (1, 5, 5), DT)
    est = StateEstimator(CFG)
    x0 = _truth(0.0)
    est.set_pose(x0[0:3], x0[3:7])
    pending: list[tuple[float, object]] = []
    delay = round(latency / DT)
    n_dvl = 0
    for k in range(round(duration / DT) + 1):
        t = k * DT
        x = _truth(t)
        est.on_imu(sensors.imu_message(t, x, None), t)
        if k % 5 == 0:
            n_dvl += 1
            msg = sensors.dvl_message(t, x)
            if outlier_every and n_dvl % outlier_every == 0:
                if drop:
                    continue
                msg.xVelBtm += 0.5
                msg.yVelBtm -= 0.5
                msg.zVelBtm += 0.5
            pending.append(((k + delay) * DT, msg))
        while pending and pending[0][0] <= t + 1e-9:
            arrival, msg = pending.pop(0)
            if strip_stamps:
                msg.header.stamp = sensors.dvl_message(arrival, x).header.stamp
            est.on_dvl(msg, arrival)
        est.propagate(t)
    return float(np.linalg.norm(est.state()[0:2] - _truth(duration)[0:2]))


def test_a_late_dvl_is_integrated_at_its_stamp_as_if_on_time() -> None:
    on_time = _run(0.0)
    # the 20 Hz zero-order hold of a turning body velocity: SPEED·ω·(50 ms / 2) per second over a full turn
    assert on_time < SPEED * YAW_RATE * 0.025 * 2 * math.pi
    for latency in (0.05, 0.1):
        # the same but for the last L s, predicted from the sample before (the last one has not arrived yet)
        assert abs(_run(latency) - on_time) < SPEED * YAW_RATE * latency**2
    # taken at its arrival, the same sample is a heading ω·(L + 25 ms of hold) old: SPEED·ω·(L + 0.025) per second
    arrival = _run(0.1, strip_stamps=True)
    assert arrival == pytest.approx(SPEED * YAW_RATE * (0.1 + 0.025) * 2 * math.pi, rel=0.05)


def test_a_stamp_older_than_the_history_is_taken_at_arrival() -> None:
    assert _run(HISTORY_S + 0.1) == pytest.approx(_run(HISTORY_S + 0.1, strip_stamps=True), abs=1e-12)


def test_dvl_outliers_are_rejected_and_never_integrated() -> None:
    # every outlier rejected, none integrated: the same estimate as with those samples never sent
    assert _run(0.05, outlier_every=7) == pytest.approx(_run(0.05, outlier_every=7, drop=True), abs=1e-12)
    est = StateEstimator(CFG)
    sensors = EmulatedSensors(CFG, Bus(default_types(), SimClock(0.0)), TopicMap.default(), (1, 5, 5), DT)
    x = _truth(0.0)
    assert est.on_dvl(sensors.dvl_message(0.0, x), 0.0)
    bad = sensors.dvl_message(0.05, x)
    bad.xVelBtm += 0.5
    assert not est.on_dvl(bad, 0.05)
    assert 'jumps 0.500 m/s' in (est.last_reason or '') and est.counters.rejected_dvl == 1
    assert est.state()[7] == pytest.approx(x[7], abs=1e-12)
    # a real change of velocity (a collision): the second sample that agrees with the first is taken
    again = sensors.dvl_message(0.1, x)
    again.xVelBtm += 0.5
    fresh = StateEstimator(CFG)
    assert fresh.on_dvl(again, 0.1)
    assert est.on_dvl(again, 0.1) and est.state()[7:10] == pytest.approx(fresh.state()[7:10], abs=1e-12)
    assert np.max(np.abs(est.state()[7:10] - x[7:10])) == pytest.approx(0.5, abs=1e-9)


def _station_keeping(**plant: object) -> dict[str, float]:
    scenario = load_scenario('station_keeping', {'duration': 20.0, 'plant': {'sensors': plant}})
    return run_scenario(CFG, scenario).metrics


def test_closed_loop_under_gyro_bias_walk_and_dvl_dropouts_outliers_stays_within_bounds() -> None:
    """The bounds docs/plant.md states: a gyro bias walk (10× sim.noise's) does not move the position estimate (the
    attitude is the VN-100's own; only the rates carry the bias); 10 % DVL dropouts and 5 % outliers of 0.5 m/s
    keep the navigation error under 2 cm over 20 s of station keeping."""
    base = _station_keeping()
    bias = _station_keeping(imu={'gyro_bias_walk': 1e-3})
    rough = _station_keeping(dvl={'dropout': 0.1, 'outlier_rate': 0.05})
    assert base['final_navigation_error_m'] < 0.01
    assert abs(bias['final_navigation_error_m'] - base['final_navigation_error_m']) < 0.005
    assert bias['final_attitude_error_deg'] < 1.0
    assert rough['final_navigation_error_m'] < 0.02
    assert rough['final_position_error_m'] < 0.03
