"""Target reached (seed §9.1): sphere and cone held for time_in_tolerance once the trajectory is at its end."""

from __future__ import annotations

import math

import numpy as np

from proc_control.config import load_vehicle
from proc_control.model.quaternion import quat_from_euler
from proc_control.trajectory import TargetReachedDetector

TOL = load_vehicle('auv8').target_reached  # 0.2 m, 0.3 rad, 3 s
TP = np.array([1.0, 2.0, 1.0])
TQ = quat_from_euler(0.0, 0.0, 0.5)


def _run(det: TargetReachedDetector, times: np.ndarray, pos, quat, at_end: bool = True) -> list[bool]:
    return [det.update(float(t), pos, quat, TP, TQ, at_end) for t in times]


def test_reached_after_time_in_tolerance_inside_sphere_and_cone() -> None:
    det = TargetReachedDetector(TOL)
    pos = TP + np.array([0.1, 0.1, 0.05])  # 0.15 m < 0.2
    quat = quat_from_euler(0.1, 0.0, 0.5 + 0.15)  # about 0.18 rad < 0.3
    out = _run(det, np.arange(0.0, 5.0, 0.1), pos, quat)
    first = out.index(True)
    assert math.isclose(first * 0.1, TOL.time_in_tolerance, abs_tol=0.1 + 1e-9)
    assert all(out[first:]) and not any(out[:first])
    assert det.reached


def test_not_reached_before_the_end_of_the_trajectory() -> None:
    det = TargetReachedDetector(TOL)
    assert not any(_run(det, np.arange(0.0, 10.0, 0.1), TP, TQ, at_end=False))


def test_outside_the_sphere_or_the_cone_is_not_reached() -> None:
    det = TargetReachedDetector(TOL)
    assert not any(_run(det, np.arange(0.0, 10.0, 0.1), TP + np.array([0.0, 0.0, 0.21]), TQ))
    det = TargetReachedDetector(TOL)
    assert not any(_run(det, np.arange(0.0, 10.0, 0.1), TP, quat_from_euler(0.0, 0.0, 0.5 + 0.31)))


def test_leaving_resets_the_count() -> None:
    det = TargetReachedDetector(TOL)
    times = np.arange(0.0, 2.5, 0.1)
    assert not any(_run(det, times, TP, TQ))
    assert not det.update(2.5, TP + np.array([0.3, 0.0, 0.0]), TQ, TP, TQ, True)  # out, just before 3 s
    later = _run(det, np.arange(2.6, 5.5, 0.1), TP, TQ)
    assert not any(later)  # 2.9 s back inside: not yet
    assert det.update(5.6, TP, TQ, TP, TQ, True)  # 3.0 s after re-entering
    assert not det.update(5.7, TP, TQ, TP, TQ, False)  # a new trajectory started: reset
    assert not det.reached


def test_cone_uses_the_quaternion_angle_and_ignores_the_sign() -> None:
    det = TargetReachedDetector(TOL)
    assert det.inside(TP, -TQ, TP, TQ)  # −q is the same attitude
    q_err = quat_from_euler(0.0, 0.0, 0.5 + 0.29)
    assert det.inside(TP, q_err, TP, TQ)
    # Each Euler error is below 0.3 rad but the rotation between the attitudes (≈ 0.32 rad) is not: outside.
    assert not det.inside(TP, quat_from_euler(0.2, 0.0, 0.5 + 0.25), TP, TQ)


def test_non_finite_state_is_outside_and_never_raises() -> None:
    det = TargetReachedDetector(TOL)
    assert not det.update(0.0, [math.nan, 0, 0], TQ, TP, TQ, True)
    assert not det.update(1.0, TP, [0.0, 0.0, 0.0, 0.0], TP, TQ, True)
    assert not det.reached


def test_time_going_backwards_restarts() -> None:
    det = TargetReachedDetector(TOL)
    _run(det, np.arange(0.0, 3.5, 0.1), TP, TQ)
    assert det.reached
    assert not det.update(1.0, TP, TQ, TP, TQ, True)
