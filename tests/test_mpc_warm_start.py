"""The MPC's warm start (issue 17): OSQP starts each solve from the last solution shifted by one stage, which moves
where OSQP starts and never the optimum it returns."""

from __future__ import annotations

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.model import quat_from_euler
from proc_control.mpc import MpcController
from proc_control.mpc.controller import _shift_indices
from proc_control.mpc.qp import NS, QpLayout

TIGHT = {'eps_abs': 1e-10, 'eps_rel': 1e-10, 'polishing': True, 'max_iter': 200000, 'time_limit': 10.0}


def test_shift_indices_move_blocks_and_stages_one_step_earlier():
    lay = QpLayout(p=4, m=2, n_u=3)
    x_map, y_map = _shift_indices(lay)
    # variables: move 0 ← move 1, move 1 kept (the last block), slacks kept
    assert x_map.tolist() == [3, 4, 5, 3, 4, 5, *range(lay.n_U, lay.n)]
    # rows: the thrust rows follow their moves, slack rows kept; velocity rows (stages 0..p−1 here) of stage k ≥ 1
    # ← stage min(k + 1, p − 1), stage 0 (the QP's stage 1, bounded by the free response) keeps its own
    stage_of = np.arange(lay.n_rows - lay.r_vel) // (2 * NS)
    assert y_map[: lay.n_U].tolist() == x_map[: lay.n_U].tolist()
    assert y_map[lay.r_slack : lay.r_vel].tolist() == list(range(lay.r_slack, lay.r_vel))
    shifted_stage = (y_map[lay.r_vel :] - lay.r_vel) // (2 * NS)
    assert shifted_stage.tolist() == [{0: 0, 1: 2, 2: 3, 3: 3}[k] for k in stage_of]
    assert ((y_map[lay.r_vel :] - lay.r_vel) % (2 * NS)).tolist() == (
        np.arange(lay.n_rows - lay.r_vel) % (2 * NS)
    ).tolist()
    # m = 1: the single move stays where it is
    x1, _ = _shift_indices(QpLayout(p=10, m=1, n_u=8))
    assert x1.tolist() == list(range(14))


@pytest.mark.parametrize('profile', [None, 'seed2021'])  # m = 1, and m = 2 (the moves shift too)
def test_the_shifted_warm_start_does_not_move_the_optimum(model, profile, monkeypatch):
    """Solved tightly along a path where a velocity bound is active, the thrusts are the same with the shifted warm
    start as with OSQP's own iterates (the previous solution unshifted)."""
    cfg = load_vehicle('auv8', profile=profile)
    shifted = MpcController(cfg, model, solver_settings=TIGHT)
    kept = MpcController(cfg, model, solver_settings=TIGHT)
    monkeypatch.setattr(kept, '_warm_start_shifted', lambda: None)
    x = np.zeros(13)
    x[2], x[3:7], x[7:] = 0.5, quat_from_euler(0.0, 0.0, 0.3), [0.45, 0.0, 0.0, 0.0, 0.0, 0.55]
    ref = np.zeros(13)
    ref[:3], ref[3:7] = [8.0, 3.0, 2.0], quat_from_euler(0.0, 0.0, 2.5)
    active = 0
    for _ in range(12):
        a, b = shifted.step(x, ref), kept.step(x, ref)
        assert a.ok and b.ok
        assert np.abs(a.thrust - b.thrust).max() < 1e-5
        active += shifted.solver._solver.solution.x[shifted.layout.s].max() > 1.0  # slack > 1 mm/s
        x = x.copy()
        x[7:] += [0.05, 0.0, 0.01, 0.0, 0.0, 0.02]  # faster each step: new QPs, a bound active
    assert active > 0
