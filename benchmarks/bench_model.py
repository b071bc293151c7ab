"""Per-call cost of the vehicle model: f(x, u), the analytic Jacobians, one RK4 step, one plant step.

Targets of issue #3 on this machine: f ≤ 20 µs, both Jacobians together ≤ 100 µs. Baselines in the same run:
the textbook numpy form (M⁻¹·(τ − C(ν)ν − D(ν)ν − g(q)) with the 6 × 6 matrices) for f, and central finite
differences of f (2·(13 + 8) calls) for the Jacobians.

    .venv/bin/python benchmarks/bench_model.py [--vehicle auv8] [--n 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from proc_control.config import load_vehicle
from proc_control.model import VehicleModel, f, jacobians, rk4_step, rotation_matrix
from proc_control.model.dynamics import C, D, g
from sim.disturbances import disturbances_from_settings
from sim.plant import Plant

TARGETS_US = {'f': 20.0, 'jacobians': 100.0}


def timings(fn: Callable[[int], object], n: int) -> dict[str, float]:
    for i in range(min(1000, n)):
        fn(i)
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        samples[i] = clock() - t0
    us = samples / 1000.0
    return {'median_us': float(np.median(us)), 'p99_us': float(np.percentile(us, 99)), 'calls': n}


def textbook_f(model: VehicleModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    nu = x[7:]
    q = x[3:7]
    R = rotation_matrix(q)
    w, e1, e2, e3 = q
    E2 = 0.5 * np.array([[-e1, -e2, -e3], [w, -e3, e2], [e3, w, -e1], [-e2, e1, w]])
    nu_dot = model.M_inv @ (model.T @ u - C(model, nu) @ nu - D(model, nu) @ nu - g(model, q))
    return np.concatenate([R @ nu[:3], E2 @ nu[3:], nu_dot])


def fd_jacobians(model: VehicleModel, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h = 1e-6
    A = np.column_stack([(f(model, x + d, u) - f(model, x - d, u)) / (2 * h) for d in h * np.eye(13)])
    B = np.column_stack([(f(model, x, u + d) - f(model, x, u - d)) / (2 * h) for d in h * np.eye(8)])
    return A, B


def sample_inputs() -> tuple[np.ndarray, np.ndarray]:
    """256 random states (unit quaternions) and thrusts, the same on every run (seed 0)."""
    rng = np.random.default_rng(0)
    xs = np.zeros((256, 13))
    xs[:, :3] = rng.uniform(-5, 5, (256, 3))
    q = rng.normal(size=(256, 4))
    xs[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    xs[:, 7:] = rng.uniform(-1, 1, (256, 6))
    us = rng.uniform(-25, 30, (256, 8))
    return xs, us


def f_timings(model: VehicleModel, xs: np.ndarray, us: np.ndarray, n: int) -> dict[str, float]:
    """The f of this script (the machine's speed, by which issue 17 scales its targets)."""
    return timings(lambda i: f(model, xs[i & 255], us[i & 255]), n)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--vehicle', default='auv8')
    parser.add_argument('--n', type=int, default=20000, help='timed calls per function')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()

    cfg = load_vehicle(args.vehicle)
    model = VehicleModel.from_physics(cfg.physics)
    xs, us = sample_inputs()
    n = args.n
    plant = Plant(
        model,
        cfg.physics,
        xs[0],
        disturbances=disturbances_from_settings({}, cfg.physics, 0),
        current_ned=[0.1, 0.05, 0.0],
    )

    results = {
        'f': f_timings(model, xs, us, n),
        'f_textbook_numpy': timings(lambda i: textbook_f(model, xs[i & 255], us[i & 255]), n),
        'jacobians': timings(lambda i: jacobians(model, xs[i & 255], us[i & 255]), n),
        'jacobians_finite_differences': timings(
            lambda i: fd_jacobians(model, xs[i & 255], us[i & 255]), max(n // 20, 200)
        ),
        'rk4_step': timings(lambda i: rk4_step(model, xs[i & 255], us[i & 255], 0.01), n),
        'plant_step': timings(lambda i: plant.step(np.zeros(8), 0.01), n),
    }
    ratios = {
        'f_speedup_vs_textbook': results['f_textbook_numpy']['median_us'] / results['f']['median_us'],
        'jacobians_speedup_vs_fd': results['jacobians_finite_differences']['median_us']
        / results['jacobians']['median_us'],
    }
    verdict = {k: results[k]['median_us'] <= v for k, v in TARGETS_US.items()}
    if args.json:
        print(json.dumps({'results': results, 'ratios': ratios, 'targets_us': TARGETS_US, 'met': verdict}))
    else:
        print(f'vehicle {cfg.name}, {n} calls each (median / p99, µs)')
        for name, r in results.items():
            target = (
                f'   target {TARGETS_US[name]:g} µs: {"met" if verdict[name] else "MISSED"}'
                if name in TARGETS_US
                else ''
            )
            print(f'  {name:30s} {r["median_us"]:9.2f} {r["p99_us"]:9.2f}{target}')
        for name, v in ratios.items():
            print(f'  {name:30s} {v:9.1f}x')
    return 0 if all(verdict.values()) else 1


if __name__ == '__main__':
    raise SystemExit(main())
