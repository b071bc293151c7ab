"""Property tests: for random valid waypoint lists, every acceptance property of issue 5 holds."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from proc_control.config import load_vehicle
from proc_control.trajectory import Status, TrajectoryError, Waypoint, generate

CFG = load_vehicle('auv8')
TS = CFG.mpc.ts

coord = st.floats(-4.0, 4.0, allow_nan=False)
depth = st.floats(0.0, 4.0, allow_nan=False)
angle = st.floats(-400.0, 400.0, allow_nan=False)
waypoint = st.builds(
    Waypoint,
    st.tuples(coord, coord, depth),
    st.tuples(st.floats(-30, 30), st.floats(-30, 30), angle),
    st.just(0),
    st.integers(0, 2),
    st.sampled_from([0.0, 0.0, 0.2, 1.0]),
    st.booleans(),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(waypoint, min_size=1, max_size=6), st.integers(0, 2), st.tuples(coord, coord, depth))
def test_random_waypoints_keep_limits_pass_through_and_stay_finite(wps: list, interpolation: int, start) -> None:
    try:
        tr = generate(np.array(start), np.array([1.0, 0, 0, 0]), wps, interpolation, CFG.trajectory, TS)
    except TrajectoryError as exc:
        # Only a spline overshoot out of the water column may refuse valid waypoints.
        assert exc.status in (Status.MAY_SURFACE, Status.MAX_DEPTH) and 'interpolated path' in str(exc)
        return
    arrays = (tr.position, tr.quaternion, tr.linear_velocity, tr.angular_velocity, tr.linear_acceleration)
    assert all(np.all(np.isfinite(a)) for a in arrays)
    # Every sample against the speed profile of the segment it belongs to (profiles mix along the path).
    profiles = CFG.trajectory.speed_profiles
    vlim = np.array([p.linear_speed for p in profiles])[tr.linear_profile][:, None]
    alim = np.array([p.acceleration for p in profiles])[tr.linear_profile][:, None]
    wlim = np.array([p.angular_speed for p in profiles])[tr.angular_profile][:, None]
    awlim = np.array([p.acceleration for p in profiles])[tr.angular_profile][:, None]
    assert np.all(np.abs(tr.world_velocity) <= vlim * 1.02)
    assert np.all(np.abs(tr.world_acceleration) <= alim * 1.02)
    assert np.all(np.abs(tr.angular_velocity) <= wlim * 1.02)
    assert np.all(np.abs(tr.angular_acceleration) <= awlim * 1.02)
    # The profile indices are the waypoints' own: the samples up to waypoint i's attitude use waypoint i's speed.
    k0, sharp_before = 0, True
    for i, (wp, k) in enumerate(zip(wps, tr.waypoint_index, strict=True)):
        assert np.all(tr.angular_profile[k0 + 1 : k] == wp.speed)
        if sharp_before and (wp.fine == 0.0 or i == len(wps) - 1):  # position knots are the waypoints here
            assert np.all(tr.linear_profile[k0:k] == wp.speed)
        k0, sharp_before = k, wp.fine == 0.0 or i == len(wps) - 1
    for wp in [w for w in wps if w.fine == 0.0] + [wps[-1]]:
        assert np.min(np.linalg.norm(tr.position - np.array(wp.position), axis=1)) <= 1e-3
    for wp in wps:
        assert np.min(np.linalg.norm(tr.position - np.array(wp.position), axis=1)) <= wp.fine + 1e-3
    assert np.all(np.sum(tr.quaternion[1:] * tr.quaternion[:-1], axis=1) > 0.95)
    amax = max(p.acceleration for p in profiles)
    assert np.max(np.abs(np.diff(tr.world_velocity, axis=0))) <= amax * TS * 1.02
