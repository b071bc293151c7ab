"""Identification time for a 10-minute recording (issue 16; target ≤ 30 s on the project's 2-core machine).

    python benchmarks/bench_identify.py [--minutes 10] [--repeat 3] [--work DIR] [--method oe|ee]

Records a session with ``sim run`` (the test-local excitation of tests/test_identify.py, its waypoints repeated to
fill the duration, the hidden plant and the sensor noise on), then times ``bag_tools identify`` on it, in-process
(the command's ``run``: reading, delay search, equation error, output error, held-out scoring, overlay and
report), ``--repeat`` times: median and max wall time, and the CPU time of the process.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'tests'))

from test_identify import SCENARIO  # noqa: E402  (the excitation and hidden truth of the tests)

from bag_tools import cmd_identify  # noqa: E402


def record(work: Path, minutes: float) -> Path:
    bag = work / 'run' / 'bench_identify.bag'
    if bag.exists():
        return bag
    work.mkdir(parents=True, exist_ok=True)
    scenario = dict(SCENARIO, name='bench_identify', duration=60.0 * minutes)
    legs = SCENARIO['waypoints']
    scenario['waypoints'] = legs * max(1, round(minutes * 60.0 / 140.0))
    path = work / 'bench_identify.yaml'
    path.write_text(yaml.safe_dump(scenario))
    cmd = [sys.executable, '-m', 'sim', 'run', str(path), '--vehicle', 'auv8', '--out', str(work / 'run'), '--json']
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr)
    return Path(json.loads(proc.stdout)['bag'])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--work', default='/tmp/bench_identify')
    ap.add_argument('--method', choices=('oe', 'ee'), default='oe')
    a = ap.parse_args()
    work = Path(a.work)
    bag = record(work, a.minutes)
    parser = argparse.ArgumentParser()
    cmd_identify.add_arguments(parser)
    walls, cpus = [], []
    summary = {}
    for i in range(a.repeat):
        args = parser.parse_args(
            [str(bag), '--vehicle', 'auv8', '--out', str(work / f'identified{i}.yaml'),
             '--report', str(work / 'report'), '--json', '--method', a.method]
        )  # fmt: skip
        out = io.StringIO()
        t0, c0 = time.perf_counter(), time.process_time()
        with contextlib.redirect_stdout(out):
            cmd_identify.run(args)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        summary = json.loads(out.getvalue())
    fit, held = summary['fit_seconds'], summary['holdout_seconds']
    print(f'recording: {bag} ({fit + held:.0f} s usable: {fit:.0f} s fitted, {held:.0f} s held out)')
    print(f'identify --method {a.method}: median {statistics.median(walls):.2f} s wall, max {max(walls):.2f} s, '
          f'median {statistics.median(cpus):.2f} s CPU, {a.repeat} runs (target <= 30 s)')  # fmt: skip


if __name__ == '__main__':
    main()
