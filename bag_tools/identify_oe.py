"""Output-error refinement of an equation-error identification (bag_tools.identify), over short windows.

The equation error regresses on a differentiated, measured ν: in closed loop the controller's thrust answers the
same sensor noise that is in the regressors, and that correlation biases the estimates (errors in variables;
Ljung 1999 §13.4; Söderström & Stoica 1989 ch. 7) — measured here: the thrust delay came out +20…37 ms with noise
against −10 ms without, and the surge added mass lost its identifiability. The output error instead simulates ν
from a measured start with the recorded thrust and compares it with the measured ν: its residual is then the
measurement noise itself, white and independent of the past thrust, so the closed loop does not bias it (the
direct prediction-error approach with the right noise model, Ljung 1999 §13.4; Klein & Morelli 2006 ch. 6).

Windows of ``horizon`` s cut from each segment (multiple shooting without continuity: each window starts from the
smoothed measured ν, so a model error cannot accumulate over a whole recording and the problem stays well
conditioned, Bock & Plitt 1984). Inside a window the attitude k(t) and depth z(t) are the measured ones
(exogenous), ν follows

    ν̇ = M⁻¹·(τ − C_RB(ν)·ν − C_A(ν)·ν − (D_l + D_q|ν|)·ν + [(W − B·s(z))·k; (W·rg − B·s(z)·rb) × k])   (seed §4.15)

integrated by RK4 over the grid step with the thrust averaged over the step. ``scipy.optimize.least_squares``
(trust-region reflective, bounds a, cdl, cdq ≥ 0) minimises the residuals weighted by each DOF's measurement noise
(the measurement's deviation from its own smoothing); the thrust delay is one more unknown. Standard errors: the
sandwich (Jᵀ·J)⁻¹·S·(Jᵀ·J)⁻¹ with S of the per-sample scores J_tᵀ·r_t (Newey & West 1987) over each window.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from bag_tools.identify import (
    TOLERANCE,
    Estimate,
    Identification,
    Param,
    correlations_of,
    cross,
    estimates_of,
    hac,
    show,
    show_se,
    submerged_fraction,
    tolerance,
    vehicle_value,
)
from bag_tools.identify_data import Segment, down_in_body
from proc_control.model import VehicleModel

DELAY_BOUNDS = (-0.1, 0.3)  # s
DELAY_TOLERANCE = 0.02  # s: a thrust delay known worse than this is reported as not identified


@dataclass(frozen=True)
class Windows:
    """Windows stacked for a batch simulation: (w, L+1, ...) arrays, the thrust by window step from ``u_of``."""

    nu: np.ndarray  # (w, L+1, 6) measured
    nu0: np.ndarray  # (w, 6) smoothed start
    k: np.ndarray  # (w, L+1, 3) down in body
    s: np.ndarray  # (w, L+1) submerged fraction
    h: float  # s, grid step
    index: list[tuple[int, int]]  # (segment, first sample) of each window


def windows(segments: Sequence[Segment], horizon: float, height: float, smooth_s: float = 0.5) -> Windows:
    """Non-overlapping windows of ``horizon`` s of every segment (a shorter tail is left out)."""
    h = float(segments[0].t[1] - segments[0].t[0])
    L = max(2, round(horizon / h))
    nus, nu0, ks, ss, index = [], [], [], [], []
    win = max(5, round(smooth_s / h) | 1)
    for si, seg in enumerate(segments):
        if seg.t.size < L + 1 or seg.t.size < win:
            continue
        smooth = savgol_filter(seg.nu, win, 2, axis=0, mode='interp')
        k = down_in_body(seg.q)
        s = submerged_fraction(seg.z, height)
        for a in range(0, seg.t.size - L, L):
            nus.append(seg.nu[a : a + L + 1])
            nu0.append(smooth[a])
            ks.append(k[a : a + L + 1])
            ss.append(s[a : a + L + 1])
            index.append((si, a))
    if not nus:
        raise ValueError(f'no segment as long as the output-error horizon ({horizon:g} s)')
    return Windows(np.array(nus), np.array(nu0), np.array(ks), np.array(ss), h, index)


class Simulator:
    """ν of every window at once for P parameter vectors at once (regression units of bag_tools.identify.Param):
    the finite-difference Jacobian is one batched run."""

    def __init__(self, model: VehicleModel, params: Sequence[Param]) -> None:
        self.model = model
        self.groups = [(p.group, p.index) for p in params]

    def constants(self, thetas: np.ndarray) -> dict[str, np.ndarray]:
        """The model's constants for each row of ``thetas`` (P, p), with a leading axis P."""
        m = self.model
        P = thetas.shape[0]
        a = np.tile(np.asarray(m.added, dtype=float), (P, 1))
        cdl = np.tile(np.asarray(m.cdl, dtype=float), (P, 1))
        cdq = np.tile(np.asarray(m.cdq, dtype=float), (P, 1))
        V = np.full(P, m.volume)
        psi = np.tile(m.volume * np.asarray(m.rb, dtype=float), (P, 1))
        scale = np.ones((P, m.n_thrusters))
        for j, (g, i) in enumerate(self.groups):
            col = thetas[:, j]
            if g == 'added_mass':
                a[:, i] = col
            elif g == 'cdl':
                cdl[:, i] = col
            elif g == 'cdq':
                cdq[:, i] = col
            elif g == 'volume':
                V = col
            elif g == 'rb':
                psi[:, i] = col
            elif g == 'thrust_scale':
                scale[:, i] = col
        M = m.M_RB[None] + a[:, :, None] * np.eye(6)[None]
        rho_g = m.rho * m.gravity
        return {
            'a': a[:, None], 'cdl': cdl[:, None], 'cdq': cdq[:, None], 'B': (rho_g * V)[:, None, None],
            'rbB': (rho_g * psi)[:, None], 'M_T': np.transpose(M, (0, 2, 1)),
            'Minv_T': np.transpose(np.linalg.inv(M), (0, 2, 1)),
            'T_T': np.transpose(m.T[None] * scale[:, None, :], (0, 2, 1)),
        }  # fmt: skip

    def restoring(self, c: dict[str, np.ndarray], k: np.ndarray, s: np.ndarray) -> np.ndarray:
        """g(q, z) moved to the right-hand side, (P, w, 6): [(W − B·s)·k; (W·rg − B·s·rb) × k] (seed §4.11)."""
        m = self.model
        sk = s[:, None] * k
        P = c['B'].shape[0]
        out = np.empty((P, *k.shape[:-1], 6))
        out[..., :3] = m.W * k - c['B'] * sk
        out[..., 3:] = cross(m.W * m.rg, k) - cross(c['rbB'], sk)
        return out

    def nu_dot(self, c: dict[str, np.ndarray], nu: np.ndarray, rhs0: np.ndarray) -> np.ndarray:
        """ν̇ (P, w, 6) for states ν (P, w, 6); ``rhs0`` = τ + restoring. C(ν)·ν of M = M_RB + M_A in Kirchhoff's
        form [ω × p1; ω × p2 + v × p1] with p = M·ν (Fossen 2011 eq. 6.43 and 3.57; equal to the Newton–Euler
        terms of proc_control.model.dynamics.nu_dot by the Jacobi identity)."""
        p = nu @ c['M_T']
        v, w = nu[..., :3], nu[..., 3:]
        coriolis = np.empty_like(nu)
        coriolis[..., :3] = cross(w, p[..., :3])
        coriolis[..., 3:] = cross(w, p[..., 3:]) + cross(v, p[..., :3])
        rhs = rhs0 - coriolis - (c['cdl'] + c['cdq'] * np.abs(nu)) * nu
        out: np.ndarray = rhs @ c['Minv_T']
        return out

    def run(
        self,
        thetas: np.ndarray,
        win: Windows,
        u: np.ndarray,
        nu0: np.ndarray | None = None,
        force: np.ndarray | None = None,
    ) -> np.ndarray:
        """ν (P, w, L+1, 6) from the windows' starts; ``u`` (P or 1, w, L, n) the thrust averaged over each step;
        ``force`` (P or 1, w, L, 6) an extra body force (N, N·m) over each step (the disturbance basis)."""
        c = self.constants(thetas)
        h = win.h
        P = thetas.shape[0]
        nu = np.broadcast_to(win.nu0 if nu0 is None else nu0, (P, *win.nu0.shape)).copy()
        out = np.empty((P, *win.nu.shape))
        out[:, :, 0] = nu
        tau_all = np.einsum('pwln,pnj->pwlj', np.broadcast_to(u, (P, *u.shape[1:])), c['T_T'])
        if force is not None:
            tau_all = tau_all + force
        g_next = self.restoring(c, win.k[:, 0], win.s[:, 0])
        for j in range(win.nu.shape[1] - 1):
            g0 = g_next
            g_next = self.restoring(c, win.k[:, j + 1], win.s[:, j + 1])
            tau = tau_all[:, :, j]
            r0, r1 = tau + g0, tau + g_next
            rm = 0.5 * (r0 + r1)  # the restoring force is linear in k and s: the mid-step one is their mean
            d1 = self.nu_dot(c, nu, r0)
            d2 = self.nu_dot(c, nu + 0.5 * h * d1, rm)
            d3 = self.nu_dot(c, nu + 0.5 * h * d2, rm)
            d4 = self.nu_dot(c, nu + h * d3, r1)
            nu = nu + h / 6.0 * (d1 + 2.0 * (d2 + d3) + d4)
            out[:, :, j + 1] = nu
        return out


def measurement_noise(segments: Sequence[Segment]) -> np.ndarray:
    """Per DOF, the standard deviation of ν about its own 1 s smoothing: the sensors' white noise (m/s, rad/s)."""
    parts = []
    for seg in segments:
        n = min((seg.t.size - 1) // 2 * 2 + 1, round(1.0 / float(seg.t[1] - seg.t[0])) | 1)
        if n >= 5:
            parts.append(seg.nu - savgol_filter(seg.nu, n, 2, axis=0))
    if not parts:
        return np.full(6, 1e-3)
    out: np.ndarray = np.maximum(np.concatenate(parts).std(axis=0), 1e-5)
    return out


PRIOR_UNCERTAINTY = 0.3  # of a vehicle-file value held because the data cannot tell it (the issue's ±30 %)
PRIOR_UNCERTAINTY_RB = 0.002  # m
PRIOR_UNCERTAINTY_VOLUME = 0.02  # of the volume


def consider_covariance(
    held: list[int],
    free: list[int],
    J: np.ndarray,
    H_inv: np.ndarray,
    params: Sequence[Param],
    theta: np.ndarray,
    residuals_at: Callable[[np.ndarray], np.ndarray],
    volume: float,
) -> np.ndarray:
    """The covariance the held parameters' own uncertainty adds to the solved ones (consider analysis, Tapley,
    Schutz & Born 2004 §6.8): a held value wrong by Δ moves the estimates by −(JᵀJ)⁻¹·Jᵀ·J_h·Δ, with Δ of
    PRIOR_UNCERTAINTY. Without it, a linear damping fitted beside a quadratic one held at the file's value
    came out 3 standard errors from the truth (the quadratic's error absorbed and not counted)."""
    ths = np.repeat(theta[None], len(held) + 1, axis=0)
    steps = np.array([1e-6 * max(1.0, abs(theta[i])) for i in held])
    for j, i in enumerate(held):
        ths[j + 1, i] += steps[j]
    r = residuals_at(ths)
    Jh = ((r[1:] - r[0]) / steps[:, None]).T  # (N, h)
    A = H_inv @ (J.T @ Jh)  # (free + nuisance, h)
    sd = []
    for i in held:  # regression units: ψ = V·rb for rb
        g = params[i].group
        if g == 'rb':
            sd.append(PRIOR_UNCERTAINTY_RB * volume)
        else:
            sd.append((PRIOR_UNCERTAINTY_VOLUME if g == 'volume' else PRIOR_UNCERTAINTY) * abs(params[i].prior))
    extra = A @ np.diag(np.square(sd)) @ A.T
    out = np.zeros((len(params), len(params)))
    out[np.ix_(free, free)] = extra[: len(free), : len(free)]
    return out


DISTURBANCE_SHAPES = 2  # per window and DOF, the unmodelled force's shapes: a constant and a ramp (Legendre)
FORCE_SHAPES: tuple[Callable[[np.ndarray], np.ndarray], ...] = (
    np.ones_like, lambda x: x, lambda x: 1.5 * x**2 - 0.5,
)  # fmt: skip  # Legendre polynomials on the window mapped to [−1, 1]
SHIFT_STEPS = 4  # evaluations of the refit with one more force shape (it starts at the solution)
FORCE_STEP = 0.1  # N or N·m, finite-difference step of the force sensitivities
FORCE_SD_FLOOR = 1e-6  # N: a disturbance estimated below this is none (its force is then held at 0)


@dataclass(frozen=True)
class Projection:
    """What is taken out of each window's weighted residual before it is minimised (variable projection, Golub &
    Pereyra 1973, linearised at the parameters it was built at).

    The start state: the windows start from the measured ν, whose noise the controller has already answered, so an
    error of the start is correlated with the thrust that follows; fitting it with the constants biased them
    (measured: every quadratic damping driven to 0 and the linear ones up by 1-3 %). Its six sensitivities ``Q``
    (orthonormal, w × n × 6) are projected out: the start states as free unknowns (a fixed effect).

    The unmodelled force (currents, waves, a tether: the simulator's τ_E): per window and DOF a body force of
    ``DISTURBANCE_SHAPES`` shapes over the window (constant, ramp), a random effect b ~ N(0, diag(sd²))
    (Harville 1977; the random-effects form of a panel regression). Minimising |r − S·b|² + |b / sd|² over b
    for each window is the generalised least squares of the constants with the covariance I + S·diag(sd²)·Sᵀ of
    what the force adds; ``S`` (w × n × m) are the force sensitivities with the start part removed, ``K`` the
    per-window solution b = K·r. A force common to every window (the net buoyancy in heave, the rb moments) stays
    the constants': for the random effect it costs w·c²/sd², and the constants none. Without it, the seed's
    disturbances (the controller answering them) moved the surge added mass by +49 % and the heave damping by
    −18 % at 13 standard errors. ``sd`` (m,) comes from the data (``force_sd``); with calm data it is ~0 and the
    force is held at 0."""

    Q: np.ndarray  # (w, n, 6)
    S: np.ndarray  # (w, n, m)
    K: np.ndarray | None  # (w, m, n), None: no disturbance force
    sd: np.ndarray | None  # (m,) N or N·m

    @property
    def rows(self) -> int:
        """Residual rows per window."""
        return self.Q.shape[1] + (0 if self.K is None else self.K.shape[1])

    def starts_out(self, r: np.ndarray) -> np.ndarray:
        """(P, w, n) weighted residuals (P, w·n) without the part a start error explains."""
        w, n, _ = self.Q.shape
        r = r.reshape(r.shape[0], w, n)
        out: np.ndarray = r - np.einsum('wkj,pwj->pwk', self.Q, np.einsum('wkj,pwk->pwj', self.Q, r))
        return out

    def __call__(self, r: np.ndarray) -> np.ndarray:
        """(P, w·rows): per window the residual left by its start and its force, then the force / sd."""
        r = self.starts_out(r)
        if self.K is None or self.sd is None:
            return r.reshape(r.shape[0], -1)
        b = np.einsum('wmn,pwn->pwm', self.K, r)
        r = r - np.einsum('wnm,pwm->pwn', self.S, b)
        return np.concatenate([r, b / self.sd], axis=-1).reshape(r.shape[0], -1)

    def forces(self, r: np.ndarray) -> np.ndarray:
        """(w, m): the disturbance force of each window (N, N·m) for unprojected residuals r (1, w·n)."""
        if self.K is None:
            return np.zeros((self.Q.shape[0], 0))
        out: np.ndarray = np.einsum('wmn,wn->wm', self.K, self.starts_out(r)[0])
        return out


def force_sd(S: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Per shape and DOF (m,), the spread of the unmodelled force across windows (empirical Bayes, the method of
    moments: the mean square of each window's free least-squares force less its mean noise variance; FORCE_SD_FLOOR,
    no force, where that is not significant); ``r``
    (w, n) weighted residuals with the start part removed, whose unit variance is the measurement noise."""
    H = np.einsum('wnm,wnk->wmk', S, S)
    H_inv = np.linalg.pinv(H)
    b = np.einsum('wmk,wnk,wn->wm', H_inv, S, r)
    mean_square = np.mean(b**2, axis=0)
    var = mean_square - np.mean(np.diagonal(H_inv, axis1=1, axis2=2), axis=0)
    # kept only where the data show it: above twice its own sampling error (mean of w squares: √(2/w) of it);
    # a force where there is none costs information (calm data: the surge added mass's error doubled)
    shown = var > 2.0 * math.sqrt(2.0 / b.shape[0]) * mean_square
    out: np.ndarray = np.sqrt(np.where(shown, np.maximum(var, FORCE_SD_FLOOR**2), FORCE_SD_FLOOR**2))
    return out


def window_projection(
    sim: Simulator,
    theta: np.ndarray,
    win: Windows,
    u: np.ndarray,
    sigma: np.ndarray,
    shapes: int,
    residual: np.ndarray | None = None,
) -> Projection:
    """The ``Projection`` at ``theta``: sensitivities of the simulated ν to each window's start (finite steps of
    1e-3) and to a force of each shape on each DOF (steps of FORCE_STEP), one batched run; the force's spread from
    ``residual``, the weighted residuals (1, w·n) at the current estimate (None: no force yet, sd at the floor)."""
    w, L1, _ = win.nu.shape
    L = L1 - 1
    m = 6 * shapes
    step = 1e-3
    P = 7 + m
    starts = np.repeat(win.nu0[None], P, axis=0)
    starts[1:7] += step * np.eye(6)[:, None, :]
    force = np.zeros((P, 1, L, 6))
    x = 2.0 * (np.arange(L) + 0.5) / L - 1.0  # step midpoints on [−1, 1]
    legendre = [shape(x) for shape in FORCE_SHAPES[:shapes]]
    for k, shape in enumerate(legendre):
        for j in range(6):
            force[7 + 6 * k + j, 0, :, j] = FORCE_STEP * shape
    pred = sim.run(np.repeat(theta[None], P, axis=0), win, u[None], starts, force)  # (P, w, L+1, 6)
    d = (pred[1:, :, 1:] - pred[0][None, :, 1:]) / sigma  # (P − 1, w, L, 6)
    sens = np.transpose(d.reshape(P - 1, w, -1), (1, 2, 0))  # (w, n, P − 1)
    q, _ = np.linalg.qr(sens[:, :, :6] / step)
    if shapes == 0:
        return Projection(q, np.zeros((w, q.shape[1], 0)), None, None)
    S = sens[:, :, 6:] / FORCE_STEP
    S = S - np.einsum('wnj,wjm->wnm', q, np.einsum('wnj,wnm->wjm', q, S))
    r = Projection(q, S, None, None).starts_out(residual)[0] if residual is not None else np.zeros((w, q.shape[1]))
    sd = force_sd(S, r)
    H = np.einsum('wnm,wnk->wmk', S, S) + np.diag(1.0 / sd**2)[None]
    K = np.linalg.solve(H, np.transpose(S, (0, 2, 1)))
    return Projection(q, S, K, sd)


SPLIT_BLOCK_S = 20.0  # s: the consistency check's halves alternate blocks of windows this long
CDQ_SEPARATION = 0.95  # |correlation| of cdq with its axis' cdl beyond which the two are not told apart


def _normal_inverse(J: np.ndarray) -> np.ndarray:
    """(JᵀJ)⁻¹ by the pseudo-inverse in column-normalised coordinates (the columns span ~10 decades)."""
    scale = np.maximum(np.linalg.norm(J, axis=0), 1e-300)
    Jn = J / scale
    out: np.ndarray = np.linalg.pinv(Jn.T @ Jn) / np.outer(scale, scale)
    return out


def sandwich(Jw: np.ndarray, rw: np.ndarray, steps: int, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """((JᵀJ)⁻¹, its sandwich (JᵀJ)⁻¹·S·(JᵀJ)⁻¹) for windows Jw (w, rows, p), rw (w, rows): S the Newey–West
    estimate over ``lags`` steps of the per-step scores J_tᵀ·r_t (the six DOFs of a step summed; a window's
    disturbance rows after its last step), within each window (Newey & West 1987). The smoothing and the
    projection correlate neighbouring residuals; what correlates windows (a slow disturbance) is the split-half
    check's (``split_half``)."""
    w, rows, p = Jw.shape
    J = Jw.reshape(-1, p)
    H_inv = _normal_inverse(J)
    n = 6 * steps
    per_step = np.einsum('wlip,wli->wlp', Jw[:, :n].reshape(w, steps, 6, p), rw[:, :n].reshape(w, steps, 6))
    if rows > n:
        extra = np.einsum('wip,wi->wp', Jw[:, n:], rw[:, n:])[:, None]
        per_step = np.concatenate([per_step, extra], axis=1)
    S = hac(list(per_step), lags)
    return H_inv, H_inv @ S @ H_inv


def halves(n_windows: int, block: int) -> np.ndarray:
    """0 or 1 per window: alternate blocks of ``block`` consecutive windows (each half then sees every part of a
    session: its steps, PRBS and holds)."""
    out: np.ndarray = (np.arange(n_windows) // block) % 2
    return out


def split_half(
    Jw: np.ndarray, rw: np.ndarray, half: np.ndarray, steps: int, lags: int
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """([δ_A, δ_B], [var_A, var_B]): each half's estimate as one Gauss–Newton step from the full fit
    (δ = −(J_hᵀJ_h)⁻¹·J_hᵀ·r_h, exact for a model linear in its unknowns near the solution, and free: no new
    simulation) and the variance of each unknown from that half's own sandwich. Two halves of consistent data
    differ by no more than their errors; a force the model lacks that changes over the session (a current, the
    controller answering a disturbance) makes them differ (a split-sample test, Chow 1960; Ljung 1999 §16.6)."""
    deltas, variances = [], []
    for h in (0, 1):
        sel = half == h
        if not sel.any():
            p = Jw.shape[-1]
            deltas.append(np.zeros(p))
            variances.append(np.full(p, np.inf))
            continue
        J = Jw[sel].reshape(-1, Jw.shape[-1])
        r = rw[sel].reshape(-1)
        H_inv, c = sandwich(Jw[sel], rw[sel], steps, lags)
        deltas.append(-H_inv @ (J.T @ r))
        variances.append(np.maximum(np.diag(c), 0.0))
    return deltas, variances


def _quadratic_not_separated(params: Sequence[Param], free: list[int], cov: np.ndarray) -> dict[int, float]:
    """{cdq index: correlation} for each solved cdq whose estimate correlates with its axis' cdl beyond
    CDQ_SEPARATION: two speeds close together cannot tell D_l·ν from D_q·|ν|·ν (the plan's two-speed steps
    still gave cdq heave 1.63 against a true 0.60, at 60 standard errors: its error was the cdl's)."""
    out: dict[int, float] = {}
    where = {(params[i].group, params[i].index): i for i in free}
    for i in free:
        if params[i].group != 'cdq' or ('cdl', params[i].index) not in where:
            continue
        j = where[('cdl', params[i].index)]
        r = cov[i, j] / math.sqrt(max(cov[i, i] * cov[j, j], 1e-300))
        if abs(r) > CDQ_SEPARATION:
            out[i] = float(r)
    return out


def refine(
    model: VehicleModel,
    physics: Any,
    first: Identification,
    segments: Sequence[Segment],
    thrust_of: Callable[[float], list[np.ndarray]],
    delay0: float,
    *,
    horizon: float = 4.0,
    lags: int = 20,
    fit_delay: bool = True,
    disturbance: int = DISTURBANCE_SHAPES,
    split_block: float = SPLIT_BLOCK_S,
) -> tuple[Identification, float, float | None]:
    """(refined identification, thrust delay (s), its standard error or None when fixed).

    ``first``: the equation-error result (its solved parameters are the unknowns here, its values the start);
    ``thrust_of(delay)``: per segment, the thrust (n − 1, n_thrusters) averaged over each grid step [t_k, t_k+1]
    with the commands applied ``delay`` s after their recorded time."""
    params = first.params
    # every unknown with a regressor starts again (the equation error's screening is itself biased in closed
    # loop): from its equation-error value when it had one, else from the vehicle file
    empty = {i for i, why in first.notes.items() if why.startswith('no excitation')}
    free = [i for i in range(len(params)) if i not in empty]
    notes = {i: first.notes[i] for i in empty}
    win = windows(segments, horizon, float(physics.sub_height))
    L = win.nu.shape[1] - 1
    sigma = measurement_noise(segments)

    def stacked_u(delay: float) -> np.ndarray:
        per_seg = thrust_of(delay)
        return np.array([per_seg[si][a : a + L] for si, a in win.index])

    sim = Simulator(model, params)
    theta = first.theta.copy()
    for i in free:
        if i not in first.free:
            theta[i] = params[i].prior
    delay = float(delay0)
    delay_se: float | None = None
    bias = np.zeros(6)
    bias_se = np.zeros(6)
    proj: list[Projection] = []  # the current one (rebuilt at each fit's start, at the estimate so far)

    def project(r: np.ndarray) -> np.ndarray:
        """(P, w·rows) weighted residuals less what each window's start error and disturbance force explain."""
        return proj[0](r)

    def residuals_at(ths: np.ndarray) -> np.ndarray:
        """Weighted residuals (P, N) for parameter vectors ths (P, p) at the current biases and delay."""
        pred = sim.run(ths, win, stacked_u(delay)[None], win.nu0[None] - bias) + bias
        out: np.ndarray = ((pred[:, :, 1:] - win.nu[None, :, 1:]) / sigma).reshape(ths.shape[0], -1)
        return out

    cov = np.zeros((len(params) + 1, len(params) + 1))

    def fit(
        theta: np.ndarray, free: list[int], bias: np.ndarray, delay: float, max_nfev: int = 60
    ) -> tuple[np.ndarray, np.ndarray, float, Any, np.ndarray]:
        """least_squares over the ``free`` parameters, the sensor biases (and the delay): (θ, biases, delay,
        result, x_scale)."""
        nf = len(free)
        x_scale = np.array(
            [max(abs(theta[i]), abs(params[i].prior), 1e-6) for i in free] + [1e-3] * 6 + [0.01] * fit_delay
        )

        def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
            th = theta.copy()
            th[free] = x[:nf] * x_scale[:nf]
            return th, x[nf : nf + 6] * x_scale[nf : nf + 6], (float(x[-1] * x_scale[-1]) if fit_delay else delay)

        def batch(xs: np.ndarray) -> np.ndarray:
            """Residuals (P, N) for parameter vectors xs (P, len(x))."""
            ths, bs, ds = zip(*(unpack(x) for x in xs), strict=True)
            us = {d: stacked_u(d) for d in set(ds)}
            u = np.stack([us[d] for d in ds]) if len(us) > 1 else us[ds[0]][None]
            b = np.array(bs)[:, None, :]  # (P, 1, 6): the sensors read ν + b
            pred = sim.run(np.array(ths), win, u, win.nu0[None] - b) + b[:, :, None, :]
            # the part of each window's misfit that an error of its start explains is not the model's
            return project(((pred[:, :, 1:] - win.nu[None, :, 1:]) / sigma).reshape(len(xs), -1))

        def residuals(x: np.ndarray) -> np.ndarray:
            out: np.ndarray = batch(x[None])[0]
            return out

        def jacobian(x: np.ndarray) -> np.ndarray:
            steps = 1e-6 * np.maximum(1.0, np.abs(x))
            if fit_delay:  # piecewise linear in the delay (kinks at the command times): 1 ms steps
                steps[-1] = 0.001 / x_scale[-1]
            xs = np.vstack([x, x + np.diag(steps)])
            r = batch(xs)
            out: np.ndarray = ((r[1:] - r[0]) / steps[:, None]).T
            return out

        x0 = np.array([theta[i] for i in free] + list(bias) + [delay] * fit_delay) / x_scale
        lo = np.array([0.0 if params[i].group in ('added_mass', 'cdl', 'cdq') else -np.inf for i in free]
                      + [-np.inf] * 6 + [DELAY_BOUNDS[0]] * fit_delay) / x_scale  # fmt: skip
        hi = np.array([np.inf] * (nf + 6) + [DELAY_BOUNDS[1]] * fit_delay) / x_scale
        res = least_squares(
            residuals, np.clip(x0, lo, hi), jac=jacobian, bounds=(lo, hi), method='trf', max_nfev=max_nfev
        )
        th, b, d = unpack(res.x)
        return th, b, d, res, x_scale

    nw = win.nu.shape[0]
    half = halves(nw, max(1, round(split_block / (L * win.h))))
    consistency: dict[int, tuple[float, float, float]] = {}
    inflate = np.ones(len(params))
    shift: dict[int, float] = {}
    for _ in range(len(params) + 2):
        shift = {}
        proj[:] = [window_projection(sim, theta, win, stacked_u(delay), sigma, disturbance,
                                     residuals_at(theta[None]))]  # fmt: skip
        th, b, d, res, x_scale = fit(theta, free, bias, delay)
        J = res.jac / x_scale[None, :]
        npar = J.shape[1]
        Jw = J.reshape(nw, proj[0].rows, npar)
        rw = res.fun.reshape(nw, proj[0].rows)
        H_inv, c = sandwich(Jw, rw, L, lags)
        se = np.sqrt(np.maximum(np.diag(c), 0.0))
        # two independent halves (alternate blocks of windows), each one Gauss-Newton step from the full fit
        delta, var = split_half(Jw, rw, half, L, lags)
        consistency = {}
        inflate = np.ones(len(params))
        for j, i in enumerate(free):
            z = abs(delta[0][j] - delta[1][j]) / math.sqrt(max(var[0][j] + var[1][j], 1e-300))
            consistency[i] = (float(th[i] + delta[0][j]), float(th[i] + delta[1][j]), float(z))
            # the halves differ z times what their own errors allow: the full estimate's error is that much larger
            # than its own (the Birge ratio of the two, Birge 1932)
            inflate[i] = max(1.0, float(z))
        ratio = {i: inflate[i] * se[j] / tolerance(params[i], th[i]) for j, i in enumerate(free)}
        theta, bias, delay = th, b, d
        bias_se = se[len(free) : len(free) + 6]
        cov = np.zeros((len(params), len(params)))
        cov[np.ix_(free, free)] = c[: len(free), : len(free)]
        delay_se = float(se[-1]) if fit_delay else None
        bounded = [
            i
            for i in free
            if params[i].group in ('added_mass', 'cdl', 'cdq') and th[i] <= 1e-9 * x_scale[free.index(i)]
        ]
        if bounded:  # pushed onto a ≥ 0 bound: its Jacobian error means nothing there; the data cannot place it
            for i in bounded:
                notes[i] = (
                    'not identifiable from these data (output error): the estimate went to its bound 0 (the data '
                    'cannot tell it from the others on its axis); the vehicle file value is kept'
                )
                theta[i] = params[i].prior
                free.remove(i)
            continue
        confounded = _quadratic_not_separated(params, free, cov)
        if confounded:
            for i, r in confounded.items():
                notes[i] = (
                    f'not identifiable from these data (output error): estimate {show(params[i], th[i], physics)} '
                    f'is not separated from the linear damping of its axis (correlation {r:+.3f}: the speeds '
                    'recorded on this axis do not tell linear from quadratic damping); the vehicle file value is '
                    'kept'
                )
                theta[i] = params[i].prior
                free.remove(i)
            continue
        worst = max(free, key=lambda i: ratio[i], default=None)
        if (worst is None or ratio[worst] <= 1.0) and 0 < disturbance < len(FORCE_SHAPES) and free:
            # the same fit with one more shape of the window force (a few steps from here): an estimate that moves
            # by more than its error depends on how the unmodelled force is modelled, and its error says so
            kept = proj[0]
            proj[:] = [window_projection(sim, theta, win, stacked_u(delay), sigma, disturbance + 1,
                                         residuals_at(theta[None]))]  # fmt: skip
            th_alt = fit(theta, free, bias, delay, max_nfev=SHIFT_STEPS)[0]
            proj[:] = [kept]
            shift = {i: float(th_alt[i] - theta[i]) for i in free}
            for j, i in enumerate(free):
                inflate[i] = math.hypot(inflate[i], shift[i] / max(se[j], 1e-300))
            ratio = {i: inflate[i] * se[j] / tolerance(params[i], theta[i]) for j, i in enumerate(free)}
            worst = max(free, key=lambda i: ratio[i], default=None)
        if worst is None or ratio[worst] <= 1.0:
            break
        j = free.index(worst)
        why = 'above the tolerance'
        if worst in shift and abs(shift[worst]) > se[j]:
            why = (f'above the tolerance (a window force of {disturbance + 1} shapes instead of {disturbance} moves '
                   f'it to {show(params[worst], theta[worst] + shift[worst], physics)})')  # fmt: skip
        elif inflate[worst] > 1.0:
            a_, b_, z = consistency[worst]
            why = (f'above the tolerance (the two halves of the data give {show(params[worst], a_, physics)} and '
                   f'{show(params[worst], b_, physics)}, {z:.1f} standard errors apart)')  # fmt: skip
        notes[worst] = (
            f'not identifiable from these data (output error): estimate {show(params[worst], th[worst], physics)} '
            f'with standard error {show_se(params[worst], inflate[worst] * se[j], physics)} {why}; '
            'the vehicle file value is kept'
        )
        theta[worst] = params[worst].prior
        free.remove(worst)
    held = [i for i in range(len(params)) if i not in free and i not in empty]
    if held and free:
        cov = cov + consider_covariance(
            held, free, J, H_inv, params, theta, lambda ths: project(residuals_at(ths)), float(physics.volume)
        )
    # the halves' spread where it exceeds the model's error: the covariance scaled, its correlations kept
    cov = cov * np.outer(inflate, inflate)
    for i in free:
        if inflate[i] > 1.0:
            a_, b_, z = consistency[i]
            moved = shift.get(i, 0.0)
            notes[i] = (
                f'standard error inflated x{inflate[i]:.2g}: two independent halves of the data give '
                f'{show(params[i], a_, physics)} and {show(params[i], b_, physics)} ({z:.1f} standard errors apart)'
                + (f'; one more shape of the window force moves it to {show(params[i], theta[i] + moved, physics)}'
                   if moved else '')
            )  # fmt: skip
    se_full = np.sqrt(np.maximum(np.diag(cov), 0.0))
    fitted = sim.run(theta[None], win, stacked_u(delay)[None], win.nu0[None] - bias)[0] + bias
    resid = (fitted[:, 1:] - win.nu[:, 1:]).reshape(-1, 6)
    forces = proj[0].forces(((fitted[:, 1:] - win.nu[:, 1:]) / sigma).reshape(1, -1))
    estimates = estimates_of(params, theta, cov, se_full, free, notes, physics)
    for k, e in enumerate(estimates):
        # the final error (with the held parameters' share and the inflations) above the tolerance: said, and the
        # file's value kept for it (the others are not solved again: their errors already count this one's)
        p = params[k]
        limit = TOLERANCE['rb'] if p.group == 'rb' else tolerance(p, p.prior if e.value is None else -e.value
                                                                  if p.group == 'added_mass' else e.value)  # fmt: skip
        if e.identified and e.se is not None and e.se > limit:
            estimates[k] = Estimate(
                e.name, e.group, e.index, e.prior, None, None, False,
                f'not identifiable from these data (output error): estimate {e.value:.6g} with standard error '
                f'{e.se:.3g} above the tolerance once the held parameters and the inflations are counted'
                + (f' ({e.note})' if e.note else '') + '; the vehicle file value is kept',
            )  # fmt: skip
            free.remove(k)
    out = Identification(
        estimates=estimates,
        condition_number=first.condition_number,
        correlations=correlations_of(params, cov, free),
        residual_std=[float(x) for x in resid.std(axis=0)],
        samples=int(resid.shape[0]),
        extra={
            **first.extra,
            'method': 'output error',
            'windows': int(win.nu.shape[0]),
            'horizon_s': L * win.h,
            'noise_std': [float(x) for x in sigma],
            'sensor_bias': [float(x) for x in bias],  # DVL u v w (m/s), gyro p q r (rad/s): nuisance unknowns
            'sensor_bias_se': [float(x) for x in bias_se],
            # the unmodelled force per window: its spread (prior sd) and the windows' RMS, per shape and DOF
            'disturbance_sd': [float(x) for x in (proj[0].sd if proj[0].sd is not None else [])],
            'disturbance_rms': [float(x) for x in np.sqrt(np.mean(forces**2, axis=0))] if forces.size else [],
            'consistency': {
                params[i].name: {
                    'half_a': vehicle_value(params[i], a_, float(physics.volume)),
                    'half_b': vehicle_value(params[i], b_, float(physics.volume)),
                    'z': round(z, 2),
                    'se_inflation': round(float(inflate[i]), 3),
                    # its move with one more shape of the window force (vehicle units; None: not tried)
                    'force_model_shift': (
                        vehicle_value(params[i], theta[i] + shift[i], float(physics.volume))
                        - vehicle_value(params[i], theta[i], float(physics.volume))
                    )
                    if i in shift
                    else None,
                }
                for i, (a_, b_, z) in consistency.items()
                if i in free
            },
            'equation_error': [e.to_dict() for e in first.estimates],
        },
        params=params,
        theta=theta,
        free=free,
        notes=notes,
    )
    if delay_se is not None and not math.isfinite(delay_se):
        delay_se = None
    return out, delay, delay_se
