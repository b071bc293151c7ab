"""``bag_tools identify`` against what the data cannot separate (issue 16): the disturbance force's spread, the
split-half consistency check, cdq against cdl, and the static estimates of seed §5.4 (rest, hold). Synthetic data
with known answers, a few seconds; the end-to-end runs are tests/test_identify.py."""

from __future__ import annotations

import numpy as np
import pytest

from bag_tools.identify import Estimate, Identification, Param, submerged_fraction
from bag_tools.identify_data import Segment, down_in_body
from bag_tools.identify_oe import FORCE_SD_FLOOR, _quadratic_not_separated, force_sd, halves, split_half
from bag_tools.identify_static import choose, static_estimates
from proc_control.config import load_vehicle
from proc_control.model import VehicleModel

RATE = 20.0


def test_force_spread_is_none_without_a_force_and_found_with_one() -> None:
    rng = np.random.default_rng(1)
    w, n, m = 300, 60, 3
    S = rng.normal(0.0, 1.0, (w, n, m)) * 3.0
    noise = rng.normal(0.0, 1.0, (w, n))
    assert np.all(force_sd(S, noise) == FORCE_SD_FLOOR)  # noise alone: no force
    b = rng.normal(0.0, 1.0, (w, m)) * np.array([0.5, 0.05, 0.003])
    sd = force_sd(S, noise + np.einsum('wnm,wm->wn', S, b))
    # each window's force is known to 1/(3·√60) ≈ 0.04: 0.5 and 0.05 are shown over 300 windows, 0.003 is not
    assert sd[0] == pytest.approx(0.5, rel=0.15) and sd[1] == pytest.approx(0.05, rel=0.3)
    assert sd[2] == FORCE_SD_FLOOR


def _linear_windows(theta_of_window: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Windows (w, 6L, p) of y = X·θ_w + noise and the residuals at the pooled least squares: (Jw, rw)."""
    w, p = theta_of_window.shape
    L = 10
    X = rng.normal(0.0, 1.0, (w, 6 * L, p))
    y = np.einsum('wnp,wp->wn', X, theta_of_window) + rng.normal(0.0, 0.1, (w, 6 * L))
    theta, *_ = np.linalg.lstsq(X.reshape(-1, p), y.reshape(-1), rcond=None)
    r = np.einsum('wnp,p->wn', X, theta) - y
    return X, r


def test_split_half_agrees_on_consistent_data_and_flags_a_drift() -> None:
    rng = np.random.default_rng(2)
    w = 80
    half = halves(w, 4)
    assert half.tolist()[:9] == [0, 0, 0, 0, 1, 1, 1, 1, 0] and half.sum() == w // 2
    same = np.tile([1.0, -2.0], (w, 1))
    Jw, rw = _linear_windows(same, rng)
    delta, var = split_half(Jw, rw, half, 10, 5)
    z = np.abs(delta[0] - delta[1]) / np.sqrt(var[0] + var[1])
    assert np.all(z < 3.0), z
    drift = same.copy()
    drift[half == 1, 1] = -2.1  # the second parameter differs between the halves by 5 %
    Jw, rw = _linear_windows(drift, rng)
    delta, var = split_half(Jw, rw, half, 10, 5)
    z = np.abs(delta[0] - delta[1]) / np.sqrt(var[0] + var[1])
    assert z[0] < 3.0 < z[1], z
    assert delta[1][1] - delta[0][1] == pytest.approx(-0.1, abs=0.01)  # each half's own value, from one step


def test_quadratic_damping_not_separated_from_linear_is_said() -> None:
    params = [Param('cdl', 2, 'cdl[heave]', 23.0), Param('cdq', 2, 'cdq[heave]', 0.5), Param('cdq', 0, 'cdq[surge]', 1)]
    cov = np.diag([1.0, 1.0, 1.0])
    assert _quadratic_not_separated(params, [0, 1, 2], cov) == {}
    cov[0, 1] = cov[1, 0] = 0.997
    assert _quadratic_not_separated(params, [0, 1, 2], cov) == {1: pytest.approx(0.997)}
    assert _quadratic_not_separated(params, [1, 2], cov) == {}  # cdl held: nothing to be confounded with


def _segment(t0: float, seconds: float, z: float, roll: float, pitch: float, u: np.ndarray, rng) -> Segment:
    n = int(seconds * RATE) + 1
    t = t0 + np.arange(n) / RATE
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    q = np.tile([cr * cp, sr * cp, cr * sp, -sr * sp], (n, 1))  # roll then pitch, no yaw
    nu = rng.normal(0.0, 1e-3, (n, 6))
    return Segment('synthetic', t, nu, q, np.full(n, z), np.tile(u, (n, 1)), np.tile(u, (n, 1)))


def test_static_estimates_from_rest_and_hold_and_the_smaller_error_goes_in() -> None:
    cfg = load_vehicle('auv8')
    model = VehicleModel.from_physics(cfg.physics)
    rng = np.random.default_rng(3)
    rb_z = 0.0207
    # rest: floating tilted with zero thrust; the attitude gives rb x, y = rg − (rg_z − rb_z)·k_xy / k_z
    rest = _segment(0.0, 12.0, 0.1, 0.05, -0.03, np.zeros(model.n_thrusters), rng)
    assert submerged_fraction(rest.z, cfg.physics.sub_height)[0] < 0.999
    k = down_in_body(rest.q[:1])[0]
    true_rb = np.asarray(model.rg)[:2] - (model.rg[2] - rb_z) * k[:2] / k[2]
    # hold at 1.5 m, level: the thrust cancels the net buoyancy W − ρ·g·V of a volume 1.2 % above the file's
    true_volume = cfg.physics.volume * 1.012
    tau = np.zeros(6)
    tau[2] = -(model.W - model.rho * model.gravity * true_volume)
    u = np.linalg.pinv(np.asarray(model.T)) @ tau
    hold = _segment(20.0, 15.0, 1.5, 0.0, 0.0, u, rng)
    rbz = Estimate('rb[z]', 'rb', 2, float(cfg.physics.rb[2]), rb_z, 1e-6, True)
    result = Identification([
        Estimate('volume', 'volume', 0, cfg.physics.volume, cfg.physics.volume, 1e-3, True),
        Estimate('rb[x]', 'rb', 0, float(cfg.physics.rb[0]), None, None, False, 'not identifiable'),
        Estimate('rb[y]', 'rb', 1, float(cfg.physics.rb[1]), float(cfg.physics.rb[1]), 1e-9, True), rbz,
    ], 1.0, [], [0.0] * 6, 0, params=[Param('volume', 0, 'volume', cfg.physics.volume),
                                     *[Param('rb', i, f'rb[{a}]', 0.0) for i, a in enumerate('xyz')]])  # fmt: skip
    static = {s.name: s for s in static_estimates(model, cfg.physics, [rest, hold], result)}
    assert sorted(static) == ['rb[x]', 'rb[y]', 'volume']
    assert static['volume'].value == pytest.approx(true_volume, rel=1e-4)
    assert abs(static['volume'].value - true_volume) < 3 * static['volume'].se < 1e-4 * true_volume
    assert static['volume'].seconds == pytest.approx(15.0 - 3.0, abs=0.1)  # the first 3 s settle
    for i, a in enumerate('xy'):
        s = static[f'rb[{a}]']
        assert s.value == pytest.approx(true_rb[i], abs=1e-6) and 0 < s.se < 1e-5, (s, true_rb)
    chosen = choose(result, list(static.values()), cfg.physics)
    # volume: the static error is the smaller; rb x: the fit could not, the static can; rb y: the fit's is smaller
    assert chosen == {'volume': 'static', 'rb[x]': 'static', 'rb[y]': 'dynamic'}
    by = {e.name: e for e in result.estimates}
    assert by['volume'].value == static['volume'].value and by['volume'].source == 'static'
    assert by['rb[x]'].identified and 'static estimate from the attitude at rest' in by['rb[x]'].note
    assert by['rb[y]'].source == 'fit' and by['rb[y]'].se == 1e-9
