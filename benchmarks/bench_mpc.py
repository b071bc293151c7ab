"""MPC step time and tracking on simulation1, against a full nonlinear MPC (CasADi + IPOPT) in the same run.

    .venv/bin/python benchmarks/bench_mpc.py [--profile seed2021] [--duration 45] [--no-nmpc] [--json]
        [--osqp KEY=VALUE[,VALUE...] ...]

Both controllers see the exact state of the same plant (the model's RK4 with 10 sub-steps per sample, no
disturbance, so that the comparison measures the controllers and not the estimate) and follow the same reference
(seed §10.1: submerge 1 m, turn 90°, advance 2 m, sampled by proc_control.trajectory at Ts). The nonlinear MPC
(`bench_nmpc_casadi.NonlinearMpc`) has the same model (the project's equations, evaluated symbolically), the
same cost in SONIA's form (squared ov weights on the quaternion components, hemisphere-aligned), the same horizon,
move blocking, thrust bounds and soft velocity limits, solved to convergence by IPOPT with a shifted warm start.

Prints the LTV MPC step time (the whole `step`: estimate update + linearise + update + solve) p50/p99/max, wall
clock and CPU time; the baseline of the same run: OSQP alone (update + solve) on the same sequence of QPs, and the
ratio of the two medians (issue 17 target ≤ 3×, p99 ≤ 1 ms at bench_model's f ≈ 18 µs);
the NMPC solve time, their ratio (target ≥ 20×), and the position tracking RMS of both and their ratio
(target ≤ 1.15). The NMPC reference needs the optional 'bench' extra (casadi); without it that part is skipped
with a message (and "nmpc_skipped" in --json) and the rest runs.

`--osqp KEY=VALUE` overrides an OSQP setting of the controller (and of the bare OSQP baseline) over
`DEFAULT_SOLVER_SETTINGS`; with several values (`--osqp scaling=2,10 --osqp adaptive_rho_interval=20,50`) it sweeps
their combinations instead: one line each with OSQP's iterations p50/p99/max, the CPU time of the step and of the
bare OSQP p50/p99, and the tracking RMS against the first combination's (no NMPC).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from proc_control.config import load_vehicle
from proc_control.model import VehicleModel, attitude_error_angle, quat_from_euler, rk4_step
from proc_control.mpc import MpcController
from proc_control.mpc.controller import _OSQP_STATUS, DEFAULT_SOLVER_SETTINGS, MpcStatus
from proc_control.trajectory import generate
from sim.scenario import load_scenario

PLANT_SUBSTEPS = 10


def simulation1_reference(cfg) -> tuple[np.ndarray, np.ndarray]:
    """(x0 (13,), reference (n, 13)) of seed §10.1, sampled at the controller's Ts."""
    sc = load_scenario('simulation1')
    q0 = quat_from_euler(*np.radians(sc.start.orientation_deg))
    traj = generate(sc.start.position, q0, sc.waypoints, sc.interpolation_method, cfg.trajectory, cfg.mpc.ts)
    x0 = np.zeros(13)
    x0[:3], x0[3:7] = sc.start.position, q0
    return x0, traj.reference()


def closed_loop(
    step: Callable[[np.ndarray, np.ndarray], np.ndarray],
    model: VehicleModel,
    cfg,
    x0: np.ndarray,
    reference: np.ndarray,
    duration: float,
) -> dict:
    """Run a controller `step(x, ref_window) -> thrust` against the plant; return errors and step times, wall clock
    and CPU time of this process (the machine may be shared: CPU time is what the algorithm costs)."""
    ts, p = cfg.mpc.ts, cfg.mpc.p
    x = x0.copy()
    last = len(reference) - 1
    pos_err, att_err, times, cpu, thrust_violation = [], [], [], [], 0.0
    for k in range(round(duration / ts)):
        window = reference[np.minimum(np.arange(k + 1, k + 1 + p), last)]
        t0, c0 = time.perf_counter(), time.process_time()
        thrust = step(x, window)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        thrust_violation = max(
            thrust_violation, float(np.max(thrust - cfg.mpc.tmax)), float(np.max(cfg.mpc.tmin - thrust))
        )
        for _ in range(PLANT_SUBSTEPS):
            x = rk4_step(model, x, thrust, ts / PLANT_SUBSTEPS)
        ref = reference[min(k + 1, last)]
        pos_err.append(float(np.linalg.norm(x[:3] - ref[:3])))
        att_err.append(float(np.degrees(attitude_error_angle(x[3:7], ref[3:7]))))
    e, a, t, c = np.array(pos_err), np.array(att_err), np.array(times), np.array(cpu)
    return {
        'rms_position_error_m': float(np.sqrt(np.mean(e**2))),
        'max_position_error_m': float(e.max()),
        'final_position_error_m': float(e[-1]),
        'rms_attitude_error_deg': float(np.sqrt(np.mean(a**2))),
        'final_attitude_error_deg': float(a[-1]),
        'max_thrust_violation_n': max(0.0, thrust_violation),
        'step_ms': {
            'p50': float(np.percentile(t, 50) * 1e3),
            'p99': float(np.percentile(t, 99) * 1e3),
            'max': float(t.max() * 1e3),
        },
        'step_cpu_ms': {
            'p50': float(np.percentile(c, 50) * 1e3),
            'p99': float(np.percentile(c, 99) * 1e3),
            'max': float(c.max() * 1e3),
        },
        'steps': len(t),
    }


def _percentiles(t: list[float]) -> dict[str, float]:
    a = np.array(t) * 1e3
    return {'p50': float(np.percentile(a, 50)), 'p99': float(np.percentile(a, 99)), 'max': float(a.max())}


def bare_osqp(
    cfg,
    model: VehicleModel,
    x0: np.ndarray,
    reference: np.ndarray,
    duration: float,
    settings: Mapping[str, object] | None = None,
) -> dict:
    """The baseline of the same run: OSQP alone on the same sequence of QPs (update of q, l, u and the values of
    P and A, then solve, warm-started as in the controller), timed per step. The QPs are recorded from a second,
    identical closed loop (the recording is not inside the controller's timed loop), then replayed on solvers
    set up exactly as the controller's (with `settings` over its defaults): once through the same calls as the
    controller (the compiled solver's update and solve, `step_ms`), once through osqp's Python wrapper
    (`OSQP.update` + `OSQP.solve`, `wrapper_step_ms`). The controller's warm start after each solve (its solution
    shifted by one stage) is made on both, untimed: the baseline times the update and the solve."""
    mpc = MpcController(cfg, model, solver_settings=settings)
    solve = mpc._osqp_solve
    recorded: list[tuple[np.ndarray, ...]] = []

    def record(*data: np.ndarray) -> tuple[int, int, np.ndarray]:
        recorded.append(tuple(np.array(v, dtype=float) for v in data))
        return solve(*data)

    mpc._osqp_solve = record
    closed_loop(lambda x, ref: mpc.step(x, ref).thrust, model, cfg, x0, reference, duration)
    direct_mpc = MpcController(cfg, model, solver_settings=settings)  # set up as the controller's, nothing solved yet
    wrapper_mpc = MpcController(cfg, model, solver_settings=settings)
    direct, wrapper = direct_mpc._osqp_solve, wrapper_mpc.solver
    times, cpu, iterations, w_times, w_cpu = [], [], [], [], []
    for q, l, u, Px, Ax in recorded:  # noqa: E741
        t0, c0 = time.perf_counter(), time.process_time()
        status, it, _ = direct(q, l, u, Px, Ax)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        iterations.append(it)
        t0, c0 = time.perf_counter(), time.process_time()
        wrapper.update(q=q, l=l, u=u, Px=Px, Ax=Ax)
        res = wrapper.solve(raise_error=False)
        w_times.append(time.perf_counter() - t0)
        w_cpu.append(time.process_time() - c0)
        _warm_start_as_the_controller(direct_mpc, status)
        _warm_start_as_the_controller(wrapper_mpc, res.info.status_val)
    return {
        'step_ms': _percentiles(times),
        'step_cpu_ms': _percentiles(cpu),
        'wrapper_step_ms': _percentiles(w_times),
        'wrapper_step_cpu_ms': _percentiles(w_cpu),
        'iterations': {
            'p50': float(np.median(iterations)),
            'p99': float(np.percentile(iterations, 99)),
            'max': int(max(iterations)),
        },
        'steps': len(times),
    }


def _warm_start_as_the_controller(mpc: MpcController, status_val: int) -> None:
    """The controller's warm start after a solve of OSQP status `status_val`: its solution shifted by one stage
    when solved (`MpcController.step`), zero after a failure (`_fallback`; `reset` makes the same)."""
    if _OSQP_STATUS.get(status_val) in (MpcStatus.SOLVED, MpcStatus.SOLVED_INACCURATE):
        mpc._warm_start_shifted()
    else:
        mpc.reset()


def _setting_value(text: str) -> object:
    """An OSQP setting's value from the command line: int, float, true/false, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return {'true': True, 'false': False}.get(text.lower(), text)


def osqp_grid(items: list[str]) -> list[dict[str, object]]:
    """--osqp KEY=V1,V2 items -> the settings of each combination (one empty one without items)."""
    keys, values = [], []
    for item in items:
        key, sep, text = item.partition('=')
        if not sep or not key or not text:
            raise ValueError(f'--osqp {item!r}: expected KEY=VALUE[,VALUE...]')
        keys.append(key.strip())
        values.append([_setting_value(v.strip()) for v in text.split(',')])
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*values)]


def _settings_text(settings: Mapping[str, object]) -> str:
    return ' '.join(f'{k}={v}' for k, v in settings.items()) or '(defaults)'


def sweep(
    cfg,
    model: VehicleModel,
    x0: np.ndarray,
    reference: np.ndarray,
    duration: float,
    grid: list[dict[str, object]],
    as_json: bool,
) -> int:
    """One closed loop and one bare OSQP replay per combination of settings (over DEFAULT_SOLVER_SETTINGS): a
    line each with OSQP's iterations, CPU times and the tracking RMS against the first combination's."""
    rows = []
    for settings in grid:
        step = MpcController(cfg, model, solver_settings=settings).step
        ltv = closed_loop(lambda x, ref, step=step: step(x, ref).thrust, model, cfg, x0, reference, duration)
        rows.append(
            {'settings': settings, 'ltv': ltv, 'osqp': bare_osqp(cfg, model, x0, reference, duration, settings)}
        )
    rms0 = rows[0]['ltv']['rms_position_error_m']
    for row in rows:
        row['rms_change'] = row['ltv']['rms_position_error_m'] / rms0 - 1.0
    if as_json:
        print(json.dumps({'defaults': dict(DEFAULT_SOLVER_SETTINGS), 'sweep': rows}, indent=2))
        return 0
    print(f"simulation1, {cfg.name}: OSQP settings over the controller's ({_settings_text(DEFAULT_SOLVER_SETTINGS)})")
    print('  iterations p50 p99 max | step cpu ms p50 p99 | bare OSQP cpu ms p50 p99 | rms pos cm (change) | settings')
    for row in rows:
        it, sc, bc = row['osqp']['iterations'], row['ltv']['step_cpu_ms'], row['osqp']['step_cpu_ms']
        print(
            f'  {it["p50"]:5.0f} {it["p99"]:5.0f} {it["max"]:5d} | {sc["p50"]:6.3f} {sc["p99"]:6.3f} | '
            f'{bc["p50"]:6.3f} {bc["p99"]:6.3f} | {row["ltv"]["rms_position_error_m"] * 100:7.4f} '
            f'({row["rms_change"] * 100:+.2f} %) | {_settings_text(row["settings"])}'
        )
    return 0


NMPC_NEEDS = (
    "the NMPC reference (bench_nmpc_casadi) needs casadi, which is not installed: pip install -e '.[bench]', "
    'or pass --no-nmpc'
)


def _nonlinear_mpc_class() -> type | None:
    """bench_nmpc_casadi.NonlinearMpc, or None when casadi (the optional 'bench' extra) is not installed."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        from bench_nmpc_casadi import NonlinearMpc
    except ModuleNotFoundError as exc:
        if exc.name != 'casadi':
            raise
        return None
    return NonlinearMpc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--vehicle', default='auv8')
    parser.add_argument('--profile', default=None, help='e.g. seed2021')
    parser.add_argument('--duration', type=float, default=45.0, help='simulated seconds')
    parser.add_argument(
        '--no-nmpc',
        action='store_true',
        help='skip the CasADi + IPOPT reference (skipped with a message when casadi is not installed)',
    )
    parser.add_argument(
        '--osqp',
        action='append',
        default=[],
        metavar='KEY=VALUE[,VALUE...]',
        help="an OSQP setting over the controller's (repeatable); several values sweep the combinations",
    )
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args(argv)
    try:
        grid = osqp_grid(args.osqp)
    except ValueError as exc:
        parser.error(str(exc))

    cfg = load_vehicle(args.vehicle, profile=args.profile)
    model = VehicleModel.from_physics(cfg.physics)
    x0, reference = simulation1_reference(cfg)
    if len(grid) > 1:
        return sweep(cfg, model, x0, reference, args.duration, grid, args.json)
    settings = grid[0]
    mpc = MpcController(cfg, model, solver_settings=settings)

    def ltv_step(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
        return mpc.step(x, ref).thrust

    out: dict = {
        'vehicle': cfg.name,
        'profile': args.profile or 'default',
        'p': cfg.mpc.p,
        'm': cfg.mpc.m,
        'ts': cfg.mpc.ts,
        'osqp_settings': settings,
        'ltv': closed_loop(ltv_step, model, cfg, x0, reference, args.duration),
        'osqp': bare_osqp(cfg, model, x0, reference, args.duration, settings),
    }
    ltv, bare = out['ltv'], out['osqp']
    out['ltv_over_osqp_p50'] = ltv['step_ms']['p50'] / bare['step_ms']['p50']
    out['ltv_over_osqp_cpu_p50'] = ltv['step_cpu_ms']['p50'] / bare['step_cpu_ms']['p50']
    nonlinear = None if args.no_nmpc else _nonlinear_mpc_class()
    if nonlinear is None and not args.no_nmpc:
        out['nmpc_skipped'] = NMPC_NEEDS
        print(f'bench_mpc: {NMPC_NEEDS}; running the rest without it', file=sys.stderr)
    if nonlinear is not None:
        nmpc = nonlinear(cfg, model, mpc)

        out['nmpc'] = closed_loop(nmpc.step, model, cfg, x0, reference, args.duration)
        out['nmpc']['ipopt_failures'] = nmpc.failures
        ltv, nl = out['ltv'], out['nmpc']
        out['speedup_p50'] = nl['step_ms']['p50'] / ltv['step_ms']['p50']
        out['speedup_cpu_p50'] = nl['step_cpu_ms']['p50'] / ltv['step_cpu_ms']['p50']
        out['tracking_rms_ratio'] = ltv['rms_position_error_m'] / nl['rms_position_error_m']

    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f'simulation1, {out["vehicle"]} profile {out["profile"]}: p={out["p"]} m={out["m"]} Ts={out["ts"]} s')
    if settings:
        print(f"  OSQP settings over the controller's: {_settings_text(settings)}")
    for name in ('ltv', 'nmpc'):
        if name not in out:
            continue
        r = out[name]
        print(
            f'  {name:5s} step p50 {r["step_ms"]["p50"]:8.3f} ms  p99 {r["step_ms"]["p99"]:8.3f} ms  '
            f'max {r["step_ms"]["max"]:8.3f} ms | rms pos {r["rms_position_error_m"] * 100:6.2f} cm  '
            f'final {r["final_position_error_m"] * 100:6.2f} cm  final att {r["final_attitude_error_deg"]:5.2f}°  '
            f'thrust violation {r["max_thrust_violation_n"]:.3g} N'
        )
        c = r['step_cpu_ms']
        print(f'        cpu  p50 {c["p50"]:8.3f} ms  p99 {c["p99"]:8.3f} ms  max {c["max"]:8.3f} ms')
    b = out['osqp']
    it, bc, w = b['iterations'], b['step_cpu_ms'], b['wrapper_step_ms']
    print(
        f'  osqp  update + solve of the same QPs: p50 {b["step_ms"]["p50"]:8.3f} ms  p99 {b["step_ms"]["p99"]:8.3f} ms'
        f'  max {b["step_ms"]["max"]:8.3f} ms | iterations p50 {it["p50"]:.0f} p99 {it["p99"]:.0f} max {it["max"]}'
    )
    print(f'        cpu  p50 {bc["p50"]:8.3f} ms  p99 {bc["p99"]:8.3f} ms  max {bc["max"]:8.3f} ms')
    print(f"        through osqp's Python wrapper: p50 {w['p50']:8.3f} ms  p99 {w['p99']:8.3f} ms")
    print(
        f'  LTV step / bare OSQP: p50 wall {out["ltv_over_osqp_p50"]:.2f}×, cpu {out["ltv_over_osqp_cpu_p50"]:.2f}×'
        '   (target ≤ 3×)'
    )
    if 'nmpc' in out:
        print(
            f'  speed-up (NMPC p50 / LTV p50): wall {out["speedup_p50"]:.1f}×, cpu {out["speedup_cpu_p50"]:.1f}×'
            '   (target ≥ 20×)'
        )
        print(f'  tracking rms ratio (LTV / NMPC): {out["tracking_rms_ratio"]:.3f}   (target ≤ 1.15)')
    print('  targets: LTV p50 ≤ 3× bare OSQP, p99 ≤ 1 ms (issue 17, at bench_model f ≈ 18 µs)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
