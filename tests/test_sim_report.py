"""Figures of a run from a synthetic log: every PNG is written (atomically), with and without a gate."""

from __future__ import annotations

import math

import matplotlib.image as mpimg
import numpy as np

from proc_control.config import load_vehicle
from proc_control.model.quaternion import quat_from_euler
from sim.metrics import Limits, RunLog
from sim.report import PLOTS, FigureLimits, write_plots
from sim.scenario import load_scenario

CFG = load_vehicle('auv8')


def _log() -> RunLog:
    t = np.arange(0.0, 20.0 + 1e-9, 0.02)
    x = np.zeros((len(t), 13))
    x[:, 0] = t  # 1 m/s north through a gate at x = 10 m
    x[:, 2] = 1.0 + 0.1 * np.sin(t)
    x[:, 3:7] = [quat_from_euler(0.0, 0.0, math.radians(5 * s)) for s in t]
    tr = t[::5]
    thrust = np.column_stack([np.sin(tr + k) * 10 for k in range(8)])
    pwm = 1500 + 20 * thrust
    return RunLog(t_truth=t, x_truth=x, t_ref=tr, x_ref=x[::5], t_est=tr, x_est=x[::5], t_thrust=tr, thrust=thrust,
                  t_pwm=tr, pwm=pwm, t_solve=tr, solve_ms=5 + np.cos(tr))  # fmt: skip


def test_all_figures_are_written(tmp_path):
    scenario = load_scenario('prequalification')
    paths = write_plots(_log(), tmp_path, 'synthetic', Limits.from_mpc(CFG.mpc), 0.1, scenario, None,
                        figure_limits=FigureLimits.from_config(CFG, scenario))  # fmt: skip
    assert [p.name for p in paths] == list(PLOTS)
    for p in paths:
        img = mpimg.imread(p)
        assert img.shape[0] > 400 and img.shape[1] > 600
        assert np.std(img[..., :3]) > 0.05  # not a blank canvas
    assert sorted(f.name for f in tmp_path.iterdir()) == sorted(PLOTS)  # no temporary file left


def test_figures_without_gate_or_estimate(tmp_path):
    log = _log()
    bare = RunLog(t_truth=log.t_truth, x_truth=log.x_truth, t_ref=log.t_ref, x_ref=log.x_ref)
    paths = write_plots(bare, tmp_path, 'bare', Limits.from_mpc(CFG.mpc), 0.0, None, None)
    assert all(p.stat().st_size > 10_000 for p in paths)
