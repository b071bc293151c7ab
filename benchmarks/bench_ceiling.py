"""What-if ceilings of issue 17's simulator and replay targets: the same runs with parts made free.

    .venv/bin/python benchmarks/bench_ceiling.py [--repeat 3] [--minutes 10] [--json]

`sim run simulation1` (node + plant + sensors + recorder, as bench_sim runs it) three ways, and the replay of
bench_bag's pool bag two ways, real-time factors from this process's CPU time (median of --repeat):
- as it is;
- the plant free: its RK4 step returns the state it was given (the vehicle stands still; a compiled plant costs
  ~2 µs, benchmarks/bench_numba.py);
- the plant and the MPC free: `MpcController.step` returns its first result again (what a compiled or instant
  controller would leave: the sensors, the estimator, the bus, the node's logic and the recorder).

Test doubles of the plant and the controller, for timing only: the runs' results are meaningless. What they show
is the cost of everything else, which no compiled model or controller removes. Issue 17's targets (sim RTF ≥ 100,
replay ≥ 200× at bench_model's f ≈ 18 µs) scale by 18 µs / f of this sitting (printed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from bench_bag import make_pool_bag  # (this folder is on the path when the script runs)
from bench_model import f_timings, sample_inputs

import sim.plant
from bag_tools.replay import Replay, ReplayOptions
from proc_control.config import load_vehicle
from proc_control.messages import TopicMap, default_types
from proc_control.model import VehicleModel
from proc_control.mpc import controller
from sim.runner import ClosedLoop
from sim.scenario import load_scenario

ISSUE_F_US = 18.0  # bench_model's f where issue 17's targets were set


@contextlib.contextmanager
def plant_free() -> Iterator[None]:
    real = sim.plant.rk4_floats
    sim.plant.rk4_floats = lambda model, xs, tau, dt, buoyancy=None, current=None: xs
    try:
        yield
    finally:
        sim.plant.rk4_floats = real


@contextlib.contextmanager
def mpc_free() -> Iterator[None]:
    real = controller.MpcController.step
    first: dict[int, Any] = {}

    def step(self: controller.MpcController, *args: Any, **kwargs: Any) -> Any:
        if id(self) not in first:
            first[id(self)] = real(self, *args, **kwargs)
        return first[id(self)]

    controller.MpcController.step = step  # type: ignore[method-assign]
    try:
        yield
    finally:
        controller.MpcController.step = real  # type: ignore[method-assign]


def sim_rtf(root: Path) -> float:
    cfg = load_vehicle('auv8')
    scenario = load_scenario('simulation1')
    c = time.process_time()
    ClosedLoop(cfg, scenario, root / 'run.bag').run()
    return scenario.duration / (time.process_time() - c)


def replay_rtf(bag: Path, root: Path, seconds: float) -> float:
    cfg = load_vehicle('auv8')
    topics = TopicMap.default().remapped(cfg.topics)
    c = time.process_time()
    Replay(bag, root / 'replay.bag', cfg, default_types(), topics, ReplayOptions()).run()
    return seconds / (time.process_time() - c)


def model_f_us(n: int = 5000) -> float:
    """bench_model's f (median µs) in this sitting."""
    xs, us = sample_inputs()
    return f_timings(VehicleModel.from_physics(load_vehicle('auv8').physics), xs, us, n)['median_us']


def median_of(repeat: int, run: Callable[[], float]) -> float:
    return statistics.median(run() for _ in range(repeat))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--minutes', type=float, default=10.0, help='length of the pool bag (default 10)')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    logging.disable(logging.CRITICAL)  # the standing plant trips the node's attitude-loss line in every run
    out: dict[str, Any] = {'f_us': model_f_us()}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        out['sim_rtf'] = {'as_is': median_of(args.repeat, lambda: sim_rtf(root))}
        with plant_free():
            out['sim_rtf']['plant_free'] = median_of(args.repeat, lambda: sim_rtf(root))
            with mpc_free():
                out['sim_rtf']['plant_and_mpc_free'] = median_of(args.repeat, lambda: sim_rtf(root))
        bag = root / 'pool.bag'
        make_pool_bag(bag, args.minutes)
        seconds = args.minutes * 60.0
        out['replay_rtf'] = {'as_is': median_of(args.repeat, lambda: replay_rtf(bag, root, seconds))}
        with mpc_free():
            out['replay_rtf']['mpc_free'] = median_of(args.repeat, lambda: replay_rtf(bag, root, seconds))
    out['f_us_after'] = model_f_us()
    scale = ISSUE_F_US / min(out['f_us'], out['f_us_after'])
    out['targets_here'] = {'sim_rtf': 100.0 * scale, 'replay_rtf': 200.0 * scale}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f'bench_model f {out["f_us"]:.2f} / {out["f_us_after"]:.2f} µs (before / after): targets here ×{scale:.1f}')
    s, r = out['sim_rtf'], out['replay_rtf']
    print(
        f'sim run simulation1 RTF (CPU): as is {s["as_is"]:.0f}, plant free {s["plant_free"]:.0f}, '
        f'plant and MPC free {s["plant_and_mpc_free"]:.0f}; target here ≥ {out["targets_here"]["sim_rtf"]:.0f}'
    )
    print(
        f'replay of the {args.minutes:g}-minute pool bag (CPU): as is {r["as_is"]:.0f}×, '
        f'MPC free {r["mpc_free"]:.0f}×; target here ≥ {out["targets_here"]["replay_rtf"]:.0f}×'
    )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
