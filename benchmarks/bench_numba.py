"""What numba would cost and give for the simulation plant's RK4 step (issue 17's compiled-dependency question).

numba is NOT a dependency of the project: this script measures the case for it, and needs ``pip install numba``.
The candidate kernel below is the plant's step (`proc_control.model.dynamics.rk4_floats` with the bounded buoyancy
and a current) written for numba in the same operation order; it is a measurement baseline, not a second model.
Reported, each in fresh processes with a fresh on-disk JIT cache (NUMBA_CACHE_DIR in a temporary folder):
  - import numba in a process that has already imported the simulator (sim.runner, proc_control.node);
  - the first call of the kernel: cold (compiled and written to the cache) and warm (loaded from the cache);
  - per call: the kernel, `rk4_floats` (what it would replace) and `Plant.step` (CPU time, min of the repeats),
    and the simulated seconds of 100 Hz plant ticks after which the warm start-up cost is paid back;
  - bit-identity of the kernel against rk4_floats over random states (count of differing states, max |Δ|).

    .venv/bin/python benchmarks/bench_numba.py [--states 5000] [--calls 20000] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import timeit
from typing import Any

import numpy as np

PROJECT_IMPORTS = 'import sim.runner, sim.cmd_run, proc_control.node'


def kernels() -> Any:
    """The candidate kernel (benchmarks/numba_plant_kernel.py: compiled on first call, cached on disk)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import numba_plant_kernel

    return numba_plant_kernel.rk4


def model_arrays() -> tuple[Any, np.ndarray, np.ndarray]:
    from proc_control.config import load_vehicle
    from proc_control.model import VehicleModel

    model = VehicleModel.from_physics(load_vehicle('auv8').physics)
    k = model.consts
    c = np.array([k.m, *k.rg, *k.I_b, *k.added, *k.cdl, *k.cdq, k.W, *k.W_rg, *k.rb, *k.M_inv])
    hull = np.array([model.rho * model.gravity, model.volume, model.sub_height])
    return model, c, hull


def child_start() -> dict[str, float]:
    """In a fresh process: project imports, then import numba, then the kernel's first call."""
    t0 = time.perf_counter()
    exec(PROJECT_IMPORTS)
    t1 = time.perf_counter()
    rk4 = kernels()  # imports numba
    t2 = time.perf_counter()
    _, c, hull = model_arrays()
    t3 = time.perf_counter()
    rk4(c, np.full(13, 0.1), np.ones(6), 0.01, hull, np.zeros(3))
    t4 = time.perf_counter()
    return {'project_imports_s': t1 - t0, 'import_numba_s': t2 - t1, 'first_call_s': t4 - t3}


def child_calls(n_states: int, n_calls: int) -> dict[str, Any]:
    from proc_control.model.buoyancy import bounded_buoyancy
    from proc_control.model.dynamics import rk4_floats
    from sim.disturbances import disturbances_from_settings
    from sim.plant import Plant

    rk4 = kernels()
    model, c, hull = model_arrays()
    bb = bounded_buoyancy(model)
    rng = np.random.default_rng(3)
    differ, max_diff = 0, 0.0
    for _ in range(n_states):
        x = np.zeros(13)
        x[:3] = rng.uniform(-5, 5, 3)
        q = rng.normal(size=4)
        x[3:7] = q / np.linalg.norm(q)
        x[7:] = rng.uniform(-1.5, 1.5, 6)
        tau, cur = rng.uniform(-50, 50, 6), rng.uniform(-0.3, 0.3, 3)
        a = np.array(rk4_floats(model, x.tolist(), tau.tolist(), 0.01, bb, cur.tolist()))
        b = rk4(c, x, tau, 0.01, hull, cur)
        differ += not np.array_equal(a, b)
        max_diff = max(max_diff, float(np.max(np.abs(a - b))))
    x = np.zeros(13)
    x[3], x[2] = 1.0, 0.5
    tau, cur = np.ones(6), np.array([0.1, 0.05, 0.0])
    xl, tl, cl = x.tolist(), tau.tolist(), cur.tolist()
    plant = Plant(model, model_physics(), x, disturbances_from_settings({}, None, 0), current_ned=cur)
    u = np.zeros(model.n_thrusters)

    def per_call(fn: Any, n: int) -> float:
        return min(timeit.Timer(fn, timer=time.process_time).repeat(number=n, repeat=7)) / n * 1e6

    return {
        'states': n_states,
        'states_differing': differ,
        'max_abs_difference': max_diff,
        'numba_rk4_us': per_call(lambda: rk4(c, x, tau, 0.01, hull, cur), n_calls),
        'rk4_floats_us': per_call(lambda: rk4_floats(model, xl, tl, 0.01, bb, cl), n_calls // 4),
        'plant_step_us': per_call(lambda: plant.step(u, 0.01), n_calls // 4),
    }


def model_physics() -> Any:
    from proc_control.config import load_vehicle

    return load_vehicle('auv8').physics


def run_child(args: list[str], cache: str) -> dict[str, Any]:
    env = {**os.environ, 'NUMBA_CACHE_DIR': cache}
    out = subprocess.run([sys.executable, __file__, *args], env=env, capture_output=True, text=True, check=True)
    result: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--states', type=int, default=5000, help='random states compared bit for bit')
    parser.add_argument('--calls', type=int, default=20000, help='timed kernel calls per repeat')
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--child', choices=('start', 'calls'), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child == 'start':
        print(json.dumps(child_start()))
        return 0
    if args.child == 'calls':
        print(json.dumps(child_calls(args.states, args.calls)))
        return 0
    try:
        import numba
    except ImportError:
        print('bench_numba: numba is not installed (it is not a dependency): pip install numba to measure it')
        return 2
    with tempfile.TemporaryDirectory() as cache:
        cold = run_child(['--child', 'start'], cache)
        warm = [run_child(['--child', 'start'], cache) for _ in range(3)]
        calls = run_child(['--child', 'calls', '--states', str(args.states), '--calls', str(args.calls)], cache)
    start = {k: float(np.median([w[k] for w in warm])) for k in warm[0]}
    per_process = start['import_numba_s'] + start['first_call_s']
    saved_us = calls['rk4_floats_us'] - calls['numba_rk4_us']  # the part of Plant.step the kernel replaces
    result = {
        'numba': numba.__version__,
        'cold': cold,
        'warm_median_of_3': start,
        'start_up_per_process_s': per_process,
        **calls,
        'break_even_simulated_s_at_100_hz': per_process / (saved_us * 1e-6) / 100.0 if saved_us > 0 else None,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f'numba {result["numba"]}')
    print(f'  cold: import {cold["import_numba_s"]:.3f} s, first call (compiled, cached) {cold["first_call_s"]:.2f} s')
    print(
        f'  warm (median of 3 processes): project imports {start["project_imports_s"]:.2f} s, import numba '
        f'{start["import_numba_s"]:.3f} s, first call (cache load) {start["first_call_s"]:.3f} s '
        f'-> {per_process:.2f} s per process'
    )
    print(
        f'  per call (CPU, min): numba rk4 {calls["numba_rk4_us"]:.2f} us, rk4_floats {calls["rk4_floats_us"]:.2f} us, '
        f'Plant.step {calls["plant_step_us"]:.2f} us'
    )
    print(
        f'  bit-identity: {calls["states_differing"]} of {calls["states"]} states differ '
        f'(max |diff| {calls["max_abs_difference"]:.3g})'
    )
    be = result['break_even_simulated_s_at_100_hz']
    print(f'  start-up paid back after {be:.0f} simulated s of 100 Hz plant ticks' if be else '  never paid back')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
