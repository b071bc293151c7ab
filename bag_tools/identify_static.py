"""Static estimates of ``bag_tools identify`` (seed §5.4): the centre of buoyancy from the attitude at rest with zero
thrust, and the net buoyancy (the displaced volume) from the steady heave force while holding a depth, each with its
standard error, beside the dynamic (output-error) fit's values; the one with the smaller error goes into the overlay.

At rest (ν = 0, ν̇ = 0) with zero thrust the model (seed §4.11, §4.15) reduces to g(q, z) = 0:

    force  (W − B·s(z))·k = 0            ⇒ B·s(z) = W (the vehicle floats: the surface carries the rest)
    moment (W·rg − B·s(z)·rb) × k = 0     ⇒ rg − rb ∥ k ⇒ rb_x,y = rg_x,y − (rg_z − rb_z)·k_x,y / k_z

with k = R(q)ᵀ·[0 0 1]ᵀ measured by the IMU and rb_z (the metacentric height) from the dynamic fit: the attitude at
rest gives the horizontal centre of buoyancy relative to rg (the seed's §5.4 method). Holding a depth (ν ≈ 0,
fully submerged, s = 1) the force balance along k gives the buoyancy: ρ·g·V = W + k·(τ − M·ν̇ − D(ν)·ν)_force,
τ the recorded thrust (the inertial and damping terms, small in a hold, from the identified constants; the velocity
about its mean over the hold, whose true mean is zero: the measured mean is the DVL's bias).

Each is the mean over its samples; its standard error is the Newey–West one (Newey & West 1987) of that mean over the
runs of samples (the attitude at rest rocks with the roll/pitch period, a hold answers slow disturbances), and for
rb also the share of rb_z's error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from bag_tools.identify import TOLERANCE, Estimate, Identification, hac, submerged_fraction, tolerance
from bag_tools.identify_data import Segment, down_in_body
from proc_control.model import VehicleModel

REST_THRUST_N = 0.05  # N: every thruster below this is zero thrust
STEADY_SPEED = 0.03  # m/s and rad/s: at rest, or holding
SETTLE_S = 3.0  # s after a thrust or a motion before the samples count (the motion decays)
MIN_SECONDS = 2.0  # s of samples at least for an estimate
FLOATING = 0.999  # s(z) below this: partly out of the water (floating); above: submerged
LAG_S = 5.0  # s, Newey–West bandwidth


@dataclass(frozen=True)
class StaticEstimate:
    """A static estimate (vehicle-file units) with its standard error and the data behind it."""

    name: str
    value: float
    se: float
    seconds: float
    how: str

    def to_dict(self) -> dict[str, Any]:
        return {'name': self.name, 'value': self.value, 'se': self.se, 'seconds': round(self.seconds, 2),
                'how': self.how}  # fmt: skip


def _settled(mask: np.ndarray, dt: float) -> np.ndarray:
    """``mask`` less its first SETTLE_S of every run of True."""
    out = mask.copy()
    k = max(1, round(SETTLE_S / dt))
    start = np.flatnonzero(np.diff(np.r_[False, mask].astype(int)) == 1)
    for a in start:
        out[a : a + k] = False
    return out


def _mean_se(series: Sequence[np.ndarray], dt: float) -> tuple[float, float, int]:
    """(mean, its Newey–West standard error, samples) of the runs ``series`` taken as one sample."""
    x = np.concatenate(series)
    mean = float(x.mean())
    lags = max(1, round(LAG_S / dt))
    S = hac([(s - mean)[:, None] for s in series], lags)
    return mean, float(math.sqrt(max(S[0, 0], 0.0)) / x.size), int(x.size)


def _runs(mask: np.ndarray, values: np.ndarray) -> list[np.ndarray]:
    idx = np.flatnonzero(mask)
    if not idx.size:
        return []
    cuts = np.flatnonzero(np.diff(idx) > 1) + 1
    return [values[part] for part in np.split(idx, cuts)]


def static_estimates(
    model: VehicleModel, physics: Any, segments: Sequence[Segment], result: Identification
) -> list[StaticEstimate]:
    """The static volume and rb x, y from ``segments`` (those of the fit), with the rest of the constants from the
    dynamic ``result`` (rb_z, damping, added mass; the vehicle file's where it kept them); [] without such data.

    A rest or a hold lasts seconds, shorter than a slow disturbance: what its samples show of it (the Newey–West
    error) misses the part that stays over the whole stretch. The output error's estimate of the unmodelled force
    (its spread sd per window of ``horizon_s``, ``result.extra``) adds sd·√(horizon / T) over T s of samples
    (independent windows): in force for the volume (/ ρ·g), in roll / pitch moment for rb y / x (/ W)."""
    cdl = np.asarray(physics.cdl, dtype=float).copy()
    cdq = np.asarray(physics.cdq, dtype=float).copy()
    added = -np.asarray(physics.added_mass, dtype=float)
    rb_z, rb_z_se = float(physics.rb[2]), 0.0
    for e in result.estimates:
        if e.identified and e.value is not None:
            if e.group == 'cdl':
                cdl[e.index] = e.value
            elif e.group == 'cdq':
                cdq[e.index] = e.value
            elif e.group == 'added_mass':
                added[e.index] = -e.value
            elif e.group == 'rb' and e.index == 2:
                rb_z, rb_z_se = e.value, float(e.se or 0.0)
    rg = np.asarray(model.rg, dtype=float)
    rho_g = model.rho * model.gravity
    rest_x: list[np.ndarray] = []
    rest_y: list[np.ndarray] = []
    slope_x: list[np.ndarray] = []
    slope_y: list[np.ndarray] = []
    volume: list[np.ndarray] = []
    dt = 0.05
    for seg in segments:
        if seg.t.size < 5:
            continue
        dt = float(seg.t[1] - seg.t[0])
        win = min(seg.t.size // 2 * 2 - 1, max(5, round(0.5 / dt) | 1))
        nu = savgol_filter(seg.nu, win, 2, axis=0) if win >= 5 else seg.nu
        still = np.all(np.abs(nu) < STEADY_SPEED, axis=1)
        k = down_in_body(seg.q)
        s = submerged_fraction(seg.z, float(physics.sub_height))
        zero = np.all(np.abs(seg.u) < REST_THRUST_N, axis=1)
        rest = _settled(still & zero, dt)
        # rb_x,y = rg_x,y − (rg_z − rb_z)·k_x,y / k_z (moment balance at rest, B·s = W)
        tx, ty = k[:, 0] / k[:, 2], k[:, 1] / k[:, 2]
        rest_x += _runs(rest, rg[0] - (rg[2] - rb_z) * tx)
        rest_y += _runs(rest, rg[1] - (rg[2] - rb_z) * ty)
        slope_x += _runs(rest, tx)
        slope_y += _runs(rest, ty)
        hold = _settled(still & ~zero & (s > FLOATING), dt)
        if hold.any():
            nu_dot = np.gradient(nu, dt, axis=0)
            tau = seg.u @ np.asarray(model.T, dtype=float).T
            m = model.m + added[:3]
            for run in _runs(hold, np.arange(seg.t.size)):
                # a hold's mean velocity is zero: the measured one's mean is the DVL's bias, not damping
                v = nu[run, :3] - nu[run, :3].mean(axis=0)
                f = tau[run, :3] - m * nu_dot[run, :3] - (cdl[:3] + cdq[:3] * np.abs(v)) * v
                volume.append((model.W + np.einsum('ni,ni->n', k[run], f)) / (rho_g * s[run]))
    sd = np.zeros(6)
    given = result.extra.get('disturbance_sd') or []
    if len(given) >= 6:
        sd = np.asarray(given[:6], dtype=float)
    horizon = float(result.extra.get('horizon_s', 0.0))

    def unseen(seconds: float, force: float) -> float:
        return force * math.sqrt(horizon / seconds) if horizon > 0 else 0.0

    out: list[StaticEstimate] = []
    if volume and sum(v.size for v in volume) * dt >= MIN_SECONDS:
        v, se, n = _mean_se(volume, dt)
        se = math.hypot(se, unseen(n * dt, sd[2]) / rho_g)
        out.append(StaticEstimate('volume', v, se, n * dt, 'steady heave force while holding a depth'))
    if rest_x and sum(r.size for r in rest_x) * dt >= MIN_SECONDS:
        for name, series, slope, moment in (('rb[x]', rest_x, slope_x, sd[4]), ('rb[y]', rest_y, slope_y, sd[3])):
            v, se, n = _mean_se(series, dt)
            share = float(np.concatenate(slope).mean()) * rb_z_se  # d rb_x,y / d rb_z · se(rb_z)
            se = math.sqrt(se**2 + share**2 + (unseen(n * dt, moment) / model.W) ** 2)
            out.append(StaticEstimate(name, v, se, n * dt, 'attitude at rest with zero thrust (seed §5.4)'))
    return out


def choose(result: Identification, static: Sequence[StaticEstimate], physics: Any) -> dict[str, str]:
    """Put the static value in place of the dynamic one where its standard error is the smaller (or the dynamic
    one was not identifiable and the static one is within the tolerance): the two come largely from the same
    samples, so they are not combined as independent. Returns {name: 'static' or 'dynamic'}."""
    chosen: dict[str, str] = {}
    by_name = {e.name: (i, e) for i, e in enumerate(result.estimates)}
    params = {p.name: p for p in result.params}
    for st in static:
        if st.name not in by_name:
            continue
        i, e = by_name[st.name]
        p = params.get(st.name)
        within = p is not None and st.se <= (TOLERANCE['rb'] if p.group == 'rb' else tolerance(p, st.value))
        better = e.identified and e.se is not None and st.se < e.se
        if better or (not e.identified and within):
            was = f'{e.value:.6g} ({e.se:.2g})' if e.identified else 'not identifiable'
            result.estimates[i] = Estimate(
                e.name, e.group, e.index, e.prior, st.value, st.se, True,
                f'static estimate from the {st.how} ({st.seconds:.0f} s); the dynamic fit gave {was}',
                source='static',
            )  # fmt: skip
            chosen[st.name] = 'static'
        else:
            chosen[st.name] = 'dynamic'
    return chosen
