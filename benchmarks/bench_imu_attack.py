"""Issue 19 item 1: a forged IMU rate during station keeping, in simulated time (sim's station_keeping scenario).

For each rate R (rad/s) the emulated IMU reports R on all three axes from --at for --length s (attitude true); printed
per rate: the true position's largest distance from where it was 0.01 s before the attack (until --until), the
longest run of saturated thrust, the IMU samples the node dropped, the control steps whose disturbance update was
gated, the final disturbance estimate, and whether health said unhealthy during the attack. A rate beyond the gyro's
range (limits/angular_rate) is dropped; one within it is what the innovation gate and the freeze handle.

    .venv/bin/python benchmarks/bench_imu_attack.py [--rates 100 30 5] [--at 10] [--length 0.3] [--until 20] [--json]
"""

from __future__ import annotations

import argparse
import json
import logging
from typing import Any

import numpy as np

from proc_control.config import load_vehicle
from proc_control.messages import Executor
from sim.runner import ClosedLoop
from sim.scenario import load_scenario


def attack(rate: float, at: float, length: float, until: float) -> dict[str, Any]:
    cfg = load_vehicle('auv8')
    loop = ClosedLoop(cfg, load_scenario('station_keeping').with_options(duration=until))
    genuine = loop.sensors.imu_message

    def forged(t: float, x: np.ndarray, x_prev: np.ndarray | None) -> Any:
        msg = genuine(t, x, x_prev)
        if at <= t < at + length:
            msg.angular_velocity.x = msg.angular_velocity.y = msg.angular_velocity.z = rate
        return msg

    loop.sensors.imu_message = forged
    executor = Executor(loop.bus)
    executor.run_until(at - 0.01)
    p0 = np.array(loop.plant.state[:3], dtype=float)
    worst, run, longest, unhealthy = 0.0, 0.0, 0.0, False
    t, dt = at - 0.01, 0.05
    while t < until - 1e-9:
        t = min(t + dt, until)
        executor.run_until(t)
        worst = max(worst, float(np.linalg.norm(np.array(loop.plant.state[:3], dtype=float) - p0)))
        u = loop.node.thrust
        run = run + dt if np.any((u >= cfg.mpc.tmax - 1e-6) | (u <= cfg.mpc.tmin + 1e-6)) else 0.0
        longest = max(longest, run)
        if at <= t <= at + length + 0.1 and not loop.node.health()['healthy']:
            unhealthy = True
    h = loop.node.health()
    return {
        'rate_rad_s': rate,
        'max_excursion_m': round(worst, 4),
        'longest_saturation_s': round(longest, 2),
        'imu_dropped': h['rejected'].get('imu', 0),
        'disturbance_gated': h['disturbance_gated'],
        'disturbance_final': [round(v, 2) for v in loop.node.mpc.disturbance.tolist()],
        'unhealthy_during_attack': unhealthy,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[100.0, 30.0, 5.0], help='forged rates, rad/s')
    parser.add_argument('--at', type=float, default=10.0, help='attack start, simulated s (default 10)')
    parser.add_argument('--length', type=float, default=0.3, help='attack length, s (default 0.3)')
    parser.add_argument('--until', type=float, default=20.0, help='end of the run, simulated s (default 20)')
    parser.add_argument('--json', action='store_true', help='one JSON object on stdout')
    args = parser.parse_args(argv)
    logging.getLogger('proc_control').setLevel(logging.ERROR)  # the drop lines are the point, not the output
    rows = [attack(r, args.at, args.length, args.until) for r in args.rates]
    if args.json:
        print(json.dumps({'attacks': rows}))
    else:
        for row in rows:
            print('  '.join(f'{k}={v}' for k, v in row.items()))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
