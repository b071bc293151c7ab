"""Waypoints -> sampled reference trajectory (seed §9.1 "TrajectoryGenerator", SONIA's planner limits).

Positions: one spline per NED axis through the knots (0 pchip, 1 cubic spline, 2 fifth order), at rest at both ends.
Attitude: per segment, slerp from the previous attitude along the segment's body rotation vector φ,
q(t) = q_prev ⊗ exp(s(t)·φ/2), with a rest-to-rest trapezoidal timing law s(t) on [0, 1], so the body angular velocity
ω = ṡ·φ is continuous and no hemisphere flip can happen.
Timing: the seed estimated arrival times per axis from linear distances (speed only); here each segment starts from
the slowest axis's rest-to-rest bang-coast-bang time (speed and acceleration), then the durations are stretched
together while a limit is exceeded and shrunk where there is slack, until no NED axis exceeds its segment's profile
on the spline and every attitude segment is long enough for its rotation. Knots fall on the sample grid (multiples
of ts), so every sharp waypoint is a sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline, PchipInterpolator, make_interp_spline

from proc_control.model.quaternion import quat_exp_batch, quat_mul_batch, rotation_matrix_batch
from proc_control.trajectory.status import Status, TrajectoryError
from proc_control.trajectory.waypoint import ResolvedPose, as_waypoint, resolve, validate_start, validate_waypoint

INTERPOLATIONS = {0: 'pchip', 1: 'cubic spline', 2: 'fifth order'}
_DENSE = 24  # evaluation points per segment when measuring the spline's peak speed and acceleration
_MIN_CORNER = 1e-6  # m; a smaller corner radius is a sharp corner
_LOCAL_ITER = 12  # stretch/shrink passes before the plain global stretching
_MAX_ITER = 40


@dataclass(frozen=True)
class Trajectory:
    """A sampled reference. Arrays have one row per sample (n); velocities and accelerations are in the body frame
    (ν = Rᵀ ṗ, ν̇ = Rᵀ p̈ − ω × ν); ``world_*`` are the NED derivatives the speed profiles bound."""

    t: np.ndarray  # (n,) s from the start
    position: np.ndarray  # (n, 3) NED, m
    quaternion: np.ndarray  # (n, 4) [w, x, y, z], continuous (no hemisphere flip)
    linear_velocity: np.ndarray  # (n, 3) body u v w, m/s
    angular_velocity: np.ndarray  # (n, 3) body p q r, rad/s
    linear_acceleration: np.ndarray  # (n, 3) body, m/s²
    angular_acceleration: np.ndarray  # (n, 3) body, rad/s²
    world_velocity: np.ndarray  # (n, 3) NED ṗ, m/s
    world_acceleration: np.ndarray  # (n, 3) NED p̈, m/s²
    waypoint_index: np.ndarray  # (number of waypoints,) sample at which each waypoint's attitude is reached
    linear_profile: np.ndarray  # (n,) speed profile (AddPose.speed) bounding each sample's ṗ and p̈
    angular_profile: np.ndarray  # (n,) speed profile bounding each sample's ω and ω̇
    waypoints: tuple[ResolvedPose, ...]
    status: int = 0

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def reference(self) -> np.ndarray:
        """(n, 13) rows [x y z qw qx qy qz u v w p q r], the controller's output vector."""
        return np.hstack((self.position, self.quaternion, self.linear_velocity, self.angular_velocity))


def _trap_time(d: np.ndarray, v: float | np.ndarray, a: float | np.ndarray) -> np.ndarray:
    """Rest-to-rest minimum time over distance d with speed v and acceleration a (bang-coast-bang)."""
    d = np.abs(d)
    return np.where(d <= v * v / a, 2.0 * np.sqrt(d / a), d / v + v / a)


def _spline(t: np.ndarray, y: np.ndarray, interpolation: int) -> Any:
    """A piecewise polynomial through (t, y) per axis, at rest at both ends."""
    zero = np.zeros(y.shape[1])
    if interpolation == 0:
        with np.errstate(over='ignore', divide='ignore'):  # scipy's harmonic mean of near-zero secants; handled there
            slopes = PchipInterpolator(t, y, axis=0).derivative()(t)
        slopes[0] = slopes[-1] = 0.0
        return CubicHermiteSpline(t, y, slopes, axis=0)
    if interpolation == 1:
        return CubicSpline(t, y, axis=0, bc_type='clamped')
    ends = [(1, zero), (2, zero)]
    return make_interp_spline(t, y, k=5, bc_type=(ends, ends), axis=0)


def _knots(start: np.ndarray, poses: Sequence[ResolvedPose]) -> tuple[np.ndarray, list[int], list[tuple[int, int]]]:
    """Position knots; fine > 0 replaces an interior corner by two knots on its legs, ``fine`` from the corner.

    Returns knots (k, 3), the speed profile of the segment ending at each knot (index 0 unused), and for each
    waypoint the pair of knots whose mid-time is its attitude time (the same knot twice for a sharp corner).
    """
    points = [start] + [p.position for p in poses]
    knots = [start]
    speeds = [poses[0].speed]
    pairs: list[tuple[int, int]] = []
    for i, pose in enumerate(poses, start=1):
        corner = None
        if pose.fine > _MIN_CORNER and i < len(poses):
            leg_in, leg_out = points[i] - points[i - 1], points[i + 1] - points[i]
            n_in, n_out = float(np.linalg.norm(leg_in)), float(np.linalg.norm(leg_out))
            # At most half of each leg, so that neighbouring corners cannot overlap.
            r = min(pose.fine, 0.5 * n_in, 0.5 * n_out)
            if r > _MIN_CORNER and np.linalg.norm(np.cross(leg_in / n_in, leg_out / n_out)) > 1e-9:
                corner = (points[i] - r * leg_in / n_in, points[i] + r * leg_out / n_out)
        if corner is None:
            knots.append(pose.position)
            speeds.append(pose.speed)
            pairs.append((len(knots) - 1, len(knots) - 1))
        else:
            knots.extend(corner)
            speeds.extend((pose.speed, pose.speed))
            pairs.append((len(knots) - 2, len(knots) - 1))
    return np.array(knots), speeds, pairs


def _rotation_limits(phi: np.ndarray, profile: Any) -> tuple[float, float]:
    """Timing-law bounds (ṡ_max, s̈_max) such that each body axis k keeps |ṡ φ_k| ≤ ω_max, |s̈ φ_k| ≤ a."""
    m = float(np.max(np.abs(phi)))
    if m < 1e-12:
        return math.inf, math.inf
    return profile.angular_speed / m, profile.acceleration / m


def _timing_law(tau: np.ndarray, duration: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rest-to-rest trapezoid s(τ) from 0 to 1 in ``duration`` with |s̈| = accel: (s, ṡ, s̈)."""
    finite = np.isfinite(accel)
    a = np.where(finite, accel, 1.0)
    T = np.maximum(duration, 1e-12)
    vc = (a * T - np.sqrt(np.maximum(a * a * T * T - 4.0 * a, 0.0))) / 2.0
    ta = vc / a
    tau = np.clip(tau, 0.0, T)
    rem = T - tau
    cruise = 0.5 * a * ta**2 + vc * (tau - ta)
    s = np.where(tau < ta, 0.5 * a * tau**2, np.where(rem < ta, 1.0 - 0.5 * a * rem**2, cruise))
    sd = np.where(tau < ta, a * tau, np.where(rem < ta, a * rem, vc))
    sdd = np.where(tau < ta, a, np.where(rem < ta, -a, 0.0))
    zero = np.zeros_like(s)
    return np.where(finite, s, zero), np.where(finite, sd, zero), np.where(finite, sdd, zero)


def _peak_ratios(spline: Any, t: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> np.ndarray:
    """Per segment, max over axes and dense points of max(|ṗ|/v, sqrt(|p̈|/a))."""
    u = np.linspace(0.0, 1.0 - 1e-9, _DENSE)  # a breakpoint evaluates on the next piece: stay inside this one
    grid = (t[:-1, None] + np.diff(t)[:, None] * u[None, :]).ravel()
    v = np.abs(spline.derivative(1)(grid)).reshape(len(t) - 1, _DENSE, -1).max(axis=(1, 2))
    a = np.abs(spline.derivative(2)(grid)).reshape(len(t) - 1, _DENSE, -1).max(axis=(1, 2))
    return np.maximum(v / vmax, np.sqrt(a / amax))


def generate(
    start_position: Sequence[float] | np.ndarray,
    start_quaternion: Sequence[float] | np.ndarray,
    waypoints: Sequence[Any],
    interpolation: int,
    cfg: Any,
    ts: float,
) -> Trajectory:
    """Validate and generate. ``waypoints``: Waypoint or sonia_common/AddPose; ``cfg``: the vehicle's
    TrajectoryConfig (max_depth, speed_profiles, size bounds) or the VehicleConfig holding it. Raises TrajectoryError
    (SONIA's status code) on invalid input, and INTERPOLATION for more than cfg.max_waypoints waypoints or more than
    cfg.max_duration s of reference, checked before the work they would cost (fitting, sampling)."""
    cfg = getattr(cfg, 'trajectory', cfg)
    p0, q0 = validate_start(start_position, start_quaternion)
    if not (math.isfinite(ts) and ts > 0):
        raise TrajectoryError(Status.INITIAL_CONDITION, f'sample time must be positive, got {ts!r}')
    if isinstance(interpolation, bool) or interpolation not in INTERPOLATIONS:
        raise TrajectoryError(Status.INTERPOLATION, f'unknown interpolation method {interpolation!r} (0, 1, 2)')
    if len(waypoints) > cfg.max_waypoints:
        raise TrajectoryError(
            Status.INTERPOLATION, f'{len(waypoints)} waypoints: at most {cfg.max_waypoints} per trajectory'
        )
    wps = [as_waypoint(w) for w in waypoints]
    if not wps:
        raise TrajectoryError(Status.INTERPOLATION, 'no waypoint')
    for i, wp in enumerate(wps):
        validate_waypoint(wp, i)
    poses = resolve(p0, q0, wps)
    for i, pose in enumerate(poses):
        _check_depth(float(pose.position[2]), cfg.max_depth, f'waypoint {i}')

    knots, speeds, pairs = _knots(p0, poses)
    profiles = [cfg.speed_profiles[s] for s in speeds]
    vmax = np.array([p.linear_speed for p in profiles[1:]])
    amax = np.array([p.acceleration for p in profiles[1:]])
    rot = [_rotation_limits(p.rotation_vector, cfg.speed_profiles[p.speed]) for p in poses]
    rot_min = np.array([float(_trap_time(np.array(1.0), sd, sdd)) if math.isfinite(sd) else 0.0 for sd, sdd in rot])

    steps = np.diff(knots, axis=0)
    # No axis can cover a segment faster than its distance at the profile's speed: a lower bound of the duration.
    _check_duration(float(np.sum(np.max(np.abs(steps), axis=1) / vmax)), cfg.max_duration, 'at least ')
    durations = np.maximum(np.max(_trap_time(steps, vmax[:, None], amax[:, None]), axis=1), ts)
    durations = _fit_durations(knots, durations, pairs, rot_min, vmax, amax, interpolation, ts)
    _check_duration(float(np.sum(durations)), cfg.max_duration, '')
    traj = _sample(knots, durations, speeds, pairs, poses, rot, q0, interpolation, ts)
    # The path between waypoints (a spline may overshoot) stays in the water column; a start slightly above the
    # surface or below the limit (sensor noise at the surface) is not held against the path leaving it.
    z = traj.position[:, 2]
    lo, hi = min(0.0, float(p0[2])), max(cfg.max_depth, float(p0[2]))
    if np.any(z > hi + 1e-9) or np.any(z < lo - 1e-9):
        k = int(np.argmax(z)) if np.any(z > hi + 1e-9) else int(np.argmin(z))
        _check_depth(float(z[k]), cfg.max_depth, f'interpolated path at t = {traj.t[k]:.1f} s')
    return traj


def _check_duration(duration: float, max_duration: float, qualifier: str) -> None:
    if duration > max_duration:
        raise TrajectoryError(
            Status.INTERPOLATION,
            f'trajectory of {qualifier}{duration:.6g} s: longer than trajectory/max_duration = {max_duration:g} s',
        )


def _check_depth(z: float, max_depth: float, where: str) -> None:
    if z > max_depth + 1e-9:
        raise TrajectoryError(Status.MAX_DEPTH, f'{where}: depth {z:.3f} m is beyond the {max_depth:g} m limit')
    if z < -1e-9:
        raise TrajectoryError(Status.MAY_SURFACE, f'{where}: depth {z:.3f} m is above the surface')


def _attitude_stretch(durations: np.ndarray, pairs: Sequence[tuple[int, int]], rot_min: np.ndarray) -> np.ndarray:
    """Lengthen the position segments under each attitude segment that is too short for its rotation."""
    d = durations.copy()
    t = np.concatenate(([0.0], np.cumsum(d)))
    prev = (0, 0)
    for (lo, hi), need in zip(pairs, rot_min, strict=True):
        have = (t[lo] + t[hi]) / 2 - (t[prev[0]] + t[prev[1]]) / 2
        if need > have + 1e-12:  # have >= ts/2 > 0: every segment lasts at least ts
            d[prev[0] : hi] *= need / have
            t = np.concatenate(([0.0], np.cumsum(d)))
        prev = (lo, hi)
    return d


def _fit_durations(
    knots: np.ndarray,
    durations: np.ndarray,
    pairs: Sequence[tuple[int, int]],
    rot_min: np.ndarray,
    vmax: np.ndarray,
    amax: np.ndarray,
    interpolation: int,
    ts: float,
) -> np.ndarray:
    """Fit segment durations to the profiles: stretch all segments together when a limit is exceeded (exact, since
    the interpolant of (k·t, y) is y(t/k): speeds scale by 1/k, accelerations by 1/k²; stretching one segment of a
    cubic spline alone can make it bulge more), and shrink the segments with slack; keep the shortest fit found."""

    def settle(x: np.ndarray) -> np.ndarray:  # long enough for the attitude, then whole samples
        return np.ceil(_attitude_stretch(np.maximum(x, ts), pairs, rot_min) / ts - 1e-9) * ts

    def ratios(x: np.ndarray) -> np.ndarray:
        t = np.concatenate(([0.0], np.cumsum(x)))
        return _peak_ratios(_spline(t, knots, interpolation), t, vmax, amax)

    d = settle(durations)
    best = None
    for _ in range(_LOCAL_ITER):
        ratio = ratios(d)
        worst = float(np.max(ratio))
        if worst > 1.0:
            d = settle(d * worst)
            continue
        if best is None or d.sum() < best.sum():
            best = d
        slack = ratio < 0.95
        shrunk = settle(np.where(slack, d * np.maximum(ratio, 0.75), d))
        if np.all(np.abs(shrunk - d) < 0.5 * ts):
            break
        d = shrunk
    if best is not None:
        return best
    for _ in range(_MAX_ITER):  # fall back on global stretching, which converges monotonically
        d = settle(d)
        t = np.concatenate(([0.0], np.cumsum(d)))
        worst = float(np.max(_peak_ratios(_spline(t, knots, interpolation), t, vmax, amax)))
        if worst <= 1.0:
            return d
        d = d * max(worst, 1.0 + 1e-3)
    raise TrajectoryError(Status.INTERPOLATION, 'could not fit the speed limits (degenerate waypoints)')


def _sample(
    knots: np.ndarray,
    durations: np.ndarray,
    speeds: Sequence[int],
    pairs: Sequence[tuple[int, int]],
    poses: Sequence[ResolvedPose],
    rot: Sequence[tuple[float, float]],
    q0: np.ndarray,
    interpolation: int,
    ts: float,
) -> Trajectory:
    tk = np.concatenate(([0.0], np.cumsum(durations)))
    spline = _spline(tk, knots, interpolation)
    n = round(tk[-1] / ts) + 1
    t = np.arange(n) * ts
    t[np.round(tk / ts).astype(int)] = tk  # knots are samples: same float, so the same spline piece is used
    piece = np.clip(np.searchsorted(tk, t, side='right') - 1, 0, len(tk) - 2)
    position = spline(t)
    position[-1] = knots[-1]
    dp = spline.derivative(1)(t)
    ddp = spline.derivative(2)(t)
    dp[-1] = ddp[-1] = 0.0

    # Attitude segments: [τ_{i-1}, τ_i] with τ_i the mid-time of waypoint i's knot pair.
    tau = np.array([0.0] + [(tk[lo] + tk[hi]) / 2 for lo, hi in pairs])
    seg = np.clip(np.searchsorted(tau, t, side='right') - 1, 0, len(poses) - 1)
    q_start = np.array([q0] + [p.quaternion for p in poses[:-1]])
    phi = np.array([p.rotation_vector for p in poses])
    accel = np.array([r[1] for r in rot])
    s, sd, sdd = _timing_law(t - tau[seg], (tau[1:] - tau[:-1])[seg], accel[seg])
    quaternion = quat_mul_batch(q_start[seg], quat_exp_batch(s[:, None] * phi[seg]))
    after = t >= tau[-1] - 1e-9
    quaternion[after] = poses[-1].quaternion
    omega = sd[:, None] * phi[seg]
    domega = sdd[:, None] * phi[seg]
    omega[after] = domega[after] = 0.0

    R = rotation_matrix_batch(quaternion)
    nu = np.einsum('nji,nj->ni', R, dp)
    dnu = np.einsum('nji,nj->ni', R, ddp) - np.cross(omega, nu)
    if not all(np.all(np.isfinite(a)) for a in (position, quaternion, nu, dnu, omega, domega)):
        raise TrajectoryError(Status.INTERPOLATION, 'interpolation produced non-finite samples')
    index = np.array([round(tt / ts) for tt in tau[1:]])
    linear_profile = np.array(speeds)[piece + 1]
    angular_profile = np.array([p.speed for p in poses])[seg]
    return Trajectory(
        t, position, quaternion, nu, omega, dnu, domega, dp, ddp, index, linear_profile, angular_profile, tuple(poses)
    )
