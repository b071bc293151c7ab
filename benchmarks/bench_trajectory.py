"""Trajectory generation time: 20 waypoints, ~5 minutes, sampled at 10 Hz (issue 5: <= 50 ms).

    .venv/bin/python benchmarks/bench_trajectory.py [--repeat 50] [--json]

Reports median and p99 per interpolation method, and, as a same-run baseline, the time of one bare scipy spline
build + sampling through the same knots (what any generator must at least pay). Also compares the arrival times with
the seed's (per-axis linear distance / speed, slowest axis): total duration, and how far a pchip on the seed's times
exceeds the profile's speed and acceleration.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.interpolate import PchipInterpolator

from proc_control.config import load_vehicle
from proc_control.trajectory import Waypoint, generate

LIMIT_S = 0.050


def waypoints(seed: int = 5) -> list[Waypoint]:
    """20 waypoints of a pool mission: legs of 2–4.5 m, depths 1–3 m, yaw changes, a few rounded corners."""
    rng = np.random.default_rng(seed)
    out, p, yaw = [], np.array([0.0, 0.0, 1.0]), 0.0
    for i in range(20):
        step = rng.uniform(2.0, 4.5) * np.array([np.cos(yaw), np.sin(yaw), 0.0])
        p = p + step
        p[2] = rng.uniform(1.0, 3.0)
        yaw += np.radians(rng.uniform(-120, 120))
        out.append(Waypoint(tuple(p), (0.0, 0.0, float(np.degrees(yaw))), 0, i % 3, 0.3 if i % 4 == 1 else 0.0))
    return out


def _stats(samples: list[float]) -> dict[str, float]:
    a = np.array(samples)
    return {'median_ms': float(np.median(a) * 1e3), 'p99_ms': float(np.percentile(a, 99) * 1e3)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=50)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    cfg = load_vehicle('auv8')
    wps = waypoints()
    start_p, start_q = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])
    result: dict[str, object] = {'waypoints': len(wps), 'ts': cfg.mpc.ts, 'limit_ms': LIMIT_S * 1e3}
    for interp in (0, 1, 2):
        traj = generate(start_p, start_q, wps, interp, cfg.trajectory, cfg.mpc.ts)
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            generate(start_p, start_q, wps, interp, cfg.trajectory, cfg.mpc.ts)
            times.append(time.perf_counter() - t0)
        result[f'interpolation_{interp}'] = {'duration_s': traj.duration, 'samples': len(traj.t), **_stats(times)}
    # Baseline: a bare pchip through the resolved waypoints at the same sample count.
    knots = np.array([start_p] + [w.position for w in wps])
    tk = np.linspace(0.0, traj.duration, len(knots))
    grid = np.arange(len(traj.t)) * cfg.mpc.ts
    base = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        s = PchipInterpolator(tk, knots, axis=0)
        s(grid), s.derivative()(grid)
        base.append(time.perf_counter() - t0)
    result['baseline_bare_pchip'] = _stats(base)
    # The seed's arrival times: per segment, the slowest axis's |Δp| / linear_speed (accelerations ignored).
    seed_d = np.array(
        [
            max(np.max(np.abs(b - a)) / cfg.trajectory.speed_profiles[w.speed].linear_speed, cfg.mpc.ts)
            for a, b, w in zip(knots[:-1], knots[1:], wps, strict=True)
        ]
    )
    seed_t = np.concatenate(([0.0], np.cumsum(seed_d)))
    seed = PchipInterpolator(seed_t, knots, axis=0)
    dense = np.linspace(0.0, seed_t[-1], 20000)
    prof = [cfg.trajectory.speed_profiles[w.speed] for w in wps]
    seg = np.clip(np.searchsorted(seed_t, dense, side='right') - 1, 0, len(wps) - 1)
    vlim = np.array([p.linear_speed for p in prof])[seg]
    alim = np.array([p.acceleration for p in prof])[seg]
    ours = generate(start_p, start_q, wps, 0, cfg.trajectory, cfg.mpc.ts)
    ours_v = np.array([p.linear_speed for p in cfg.trajectory.speed_profiles])[ours.linear_profile]
    ours_a = np.array([p.acceleration for p in cfg.trajectory.speed_profiles])[ours.linear_profile]
    result['seed_timing'] = {
        'duration_s': float(seed_t[-1]),
        'peak_speed_over_limit': float(np.max(np.abs(seed.derivative(1)(dense)).max(axis=1) / vlim)),
        'peak_accel_over_limit': float(np.max(np.abs(seed.derivative(2)(dense)).max(axis=1) / alim)),
        'ours_duration_s': ours.duration,
        'ours_peak_speed_over_limit': float(np.max(np.abs(ours.world_velocity).max(axis=1) / ours_v)),
        'ours_peak_accel_over_limit': float(np.max(np.abs(ours.world_acceleration).max(axis=1) / ours_a)),
    }
    worst = max(result[f'interpolation_{i}']['p99_ms'] for i in (0, 1, 2))  # type: ignore[index]
    pchip, bare = result['interpolation_0'], result['baseline_bare_pchip']
    result['ratio_median_vs_baseline'] = pchip['median_ms'] / bare['median_ms']  # type: ignore[index]
    result['within_limit'] = bool(worst <= LIMIT_S * 1e3)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f'{k}: {v}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
