"""System identification of the Fossen model's hydrodynamic constants (seed §5, §11), equation error.

The model (seed §4.7, Fossen 2011 eq. 10.1, diagonal added mass and damping as in the seed §4.8–4.10):

    M_RB·ν̇ + C_RB(ν)·ν + M_A·ν̇ + C_A(ν)·ν + D(ν)·ν + g(q, z) = τ = T·u

is linear in the unknowns θ = (added mass a = −[X_u̇ … N_ṙ] in kg and kg·m², cdl, cdq, the displaced volume V,
ψ = V·rb, and optionally a scale per thruster), once the rigid body (m, I_b, rg: weighed and drawn), the thruster
geometry T and the water (ρ, g) are taken from the vehicle file. With k = R(q)ᵀ·[0 0 1]ᵀ (down in the body) and
the bounded buoyancy of the plant B(z) = ρ·g·V·s(z), s(z) = ½·erf(4/H·(z − H/2)) + ½ (seed §4.11):

    y = τ − M_RB·ν̇ − C_RB(ν)·ν + [W·k; W·rg × k]
      = M_A·ν̇ + C_A(ν)·ν + (D_l + D_q|ν|)·ν + ρ·g·s(z)·[V·k; ψ × k]                (N, N·m)

Equation error (Ljung 1999 §7.3; Klein & Morelli 2006 ch. 5): ν̇ is the derivative of a Savitzky–Golay fit
(``scipy.signal.savgol_filter``, Savitzky & Golay 1964) and every other signal goes through the same smoothing,
so both sides see the same filter. The six equations of all samples are solved together by weighted linear least
squares (one weight per DOF: the inverse of its residual's standard deviation, from a first pass).

Standard errors: the heteroskedasticity and autocorrelation consistent (Newey & West 1987) sandwich covariance
(Φᵀ·Φ)⁻¹·S·(Φᵀ·Φ)⁻¹, because the smoothing makes the residuals of neighbouring samples correlated (the naive
σ²·(Φᵀ·Φ)⁻¹ would be several times too confident). rb = ψ / V by the delta method.

Identifiability: a parameter the data do not pin down (its column is empty, or its standard error is above the
tolerance of ``TOLERANCE``, typically because it is collinear with others) is not returned as a number: it is
reported as not identifiable with its would-be estimate and error, held at the vehicle file's value, and the others
are solved again without it (the worst first, one at a time). Correlations above 0.9 between the remaining
estimates and the condition number of the (column-normalised) regressor are reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import savgol_filter
from scipy.special import erf

from bag_tools.identify_data import Segment, down_in_body
from proc_control.model import VehicleModel, rk4_step
from proc_control.model.buoyancy import bounded_buoyancy
from proc_control.model.quaternion import rotation_matrix

DOF = ('surge', 'sway', 'heave', 'roll', 'pitch', 'yaw')
GROUPS = ('added_mass', 'cdl', 'cdq', 'volume', 'rb', 'thrust_scale')
DEFAULT_GROUPS = ('added_mass', 'cdl', 'cdq', 'volume', 'rb')
# a parameter is identified when its standard error is at most: this fraction of its magnitude (the smaller of the
# estimate's and the vehicle file's), or for rb this many metres, or for the volume this fraction of it
TOLERANCE = {'added_mass': 0.25, 'cdl': 0.15, 'cdq': 0.3, 'volume': 0.005, 'rb': 0.002, 'thrust_scale': 0.05}
CORRELATION_REPORTED = 0.9


class IdentificationError(ValueError):
    """The data cannot support an estimate at all (too few samples for the parameters asked)."""


@dataclass(frozen=True)
class Param:
    """One unknown of the regression: group, index in its vehicle array, its name and its prior value."""

    group: str
    index: int
    name: str
    prior: float


@dataclass
class Estimate:
    """An identified value (SI units of the vehicle file, SNAME sign for added_mass) with its standard error."""

    name: str
    group: str
    index: int
    prior: float
    value: float | None  # None: not identifiable, the vehicle file's value is kept
    se: float | None
    identified: bool
    note: str = ''
    source: str = 'fit'  # or 'static' (bag_tools.identify_static: at rest, holding a depth)

    def to_dict(self) -> dict[str, Any]:
        return {
            'name': self.name,
            'prior': self.prior,
            'value': self.value,
            'se': self.se,
            'identified': self.identified,
            'note': self.note,
            'source': self.source,
        }


@dataclass
class Identification:
    """What ``identify`` found: estimates, what could not be told apart, and the regression's diagnostics."""

    estimates: list[Estimate]
    condition_number: float
    correlations: list[tuple[str, str, float]]
    residual_std: list[float]  # per DOF, N and N·m
    samples: int
    extra: dict[str, Any] = field(default_factory=dict)
    # the regression's own view, for a refinement (identify_oe): unknowns, their values (regression units),
    # which were solved for, and why the others were not
    params: list[Param] = field(default_factory=list)
    theta: np.ndarray = field(default_factory=lambda: np.zeros(0))
    free: list[int] = field(default_factory=list)
    notes: dict[int, str] = field(default_factory=dict)

    def value(self, group: str, index: int = 0) -> Estimate:
        return next(e for e in self.estimates if e.group == group and e.index == index)

    def physics_overlay(self, base_physics: Any) -> dict[str, Any]:
        """The identified values as a ``physics:`` mapping (whole arrays, the vehicle file's value where a part
        was not identified). A thrust scale is estimated relative to the file's (its T already holds it): the
        product is written."""
        n = len(base_physics.thrusters)
        file_scale = np.ones(n) if base_physics.thrust_scale is None else np.array(base_physics.thrust_scale)
        arrays = {
            'added_mass': np.array(base_physics.added_mass, dtype=float),
            'cdl': np.array(base_physics.cdl, dtype=float),
            'cdq': np.array(base_physics.cdq, dtype=float),
            'rb': np.array(base_physics.rb, dtype=float),
            'thrust_scale': file_scale.astype(float),
        }
        out: dict[str, Any] = {}
        touched: set[str] = set()
        for e in self.estimates:
            if not e.identified or e.value is None:
                continue
            if e.group == 'volume':
                out['volume'] = float(e.value)
            elif e.group in arrays:
                arrays[e.group][e.index] = e.value * (file_scale[e.index] if e.group == 'thrust_scale' else 1.0)
                touched.add(e.group)
        for name in arrays:
            if name in touched:
                out[name] = [float(x) for x in arrays[name]]
        return out


# --- signals ---------------------------------------------------------------------------------------------------


def submerged_fraction(z: np.ndarray, height: float) -> np.ndarray:
    """s(z) = ∇(z)/∇ of the bounded buoyancy (seed §4.11, proc_control.model.buoyancy.submerged_volume)."""
    return 0.5 * erf(4.0 / height * (np.asarray(z) - 0.5 * height)) + 0.5


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (broadcast); written out: numpy's own cross costs ~10× more on small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def rigid_body_coriolis(model: VehicleModel, nu: np.ndarray) -> np.ndarray:
    """C_RB(ν)·ν over the last axis (…, 6): [m(ω×v + ω×(ω×rg)); ω×(I_b·ω) + m·rg×(ω×v)] (Fossen 2011 eq.
    3.49–3.50)."""
    v, w = nu[..., :3], nu[..., 3:]
    c = cross(w, v)
    rg = np.broadcast_to(model.rg, v.shape)
    trans = model.m * (c + cross(w, cross(w, rg)))
    rot = cross(w, w @ model.I_b.T) + model.m * cross(rg, c)
    return np.concatenate([trans, rot], axis=-1)


@dataclass(frozen=True)
class Filtered:
    """A segment's smoothed signals and derivative (equation error works on these)."""

    nu: np.ndarray  # (n, 6)
    nu_dot: np.ndarray  # (n, 6)
    k: np.ndarray  # (n, 3)
    s: np.ndarray  # (n,)
    u: np.ndarray  # (n, 8)


def smooth(seg: Segment, window_s: float, height: float, polyorder: int = 2) -> Filtered | None:
    """Savitzky–Golay smoothing of every signal of ``seg`` (window ``window_s`` s) and ν̇ = d/dt of the smoothed ν
    (central differences); None when the segment is shorter than the window.

    Not savgol's own derivative: that is the slope of each local polynomial, whose implied smoothing differs from
    the smoother's, and the difference (∝ the second derivative) biased the added mass with the window (measured:
    surge −0.40, −2.23, −2.87 kg for windows 0.5, 1, 2 s against −1.90 kg true)."""
    n = seg.t.size
    dt = float(seg.t[1] - seg.t[0]) if n > 1 else 0.0
    win = max(polyorder + 2, round(window_s / dt) | 1) if dt > 0 else 0
    if n < win + 2 or win <= polyorder:
        return None

    def sg(a: np.ndarray) -> np.ndarray:
        return savgol_filter(a, win, polyorder, axis=0, mode='interp')

    nu = sg(seg.nu)
    return Filtered(
        nu=nu,
        nu_dot=np.gradient(nu, dt, axis=0),  # d/dt of the smoothed ν: the same filter as every other signal
        k=sg(down_in_body(seg.q)),
        s=sg(submerged_fraction(seg.z, height)),
        u=sg(seg.u),
    )


# --- regression ------------------------------------------------------------------------------------------------


def parameters(physics: Any, groups: Sequence[str], thruster_names: Sequence[str]) -> list[Param]:
    """The unknowns for ``groups`` with their priors from the vehicle file (regression units: a > 0, ψ = V·rb)."""
    out: list[Param] = []
    for g in groups:
        if g == 'added_mass':
            out += [Param(g, i, f'added_mass[{DOF[i]}]', -float(physics.added_mass[i])) for i in range(6)]
        elif g in ('cdl', 'cdq'):
            out += [Param(g, i, f'{g}[{DOF[i]}]', float(getattr(physics, g)[i])) for i in range(6)]
        elif g == 'volume':
            out.append(Param(g, 0, 'volume', float(physics.volume)))
        elif g == 'rb':
            out += [Param(g, i, f'rb[{"xyz"[i]}]', float(physics.volume) * float(physics.rb[i])) for i in range(3)]
        elif g == 'thrust_scale':
            out += [Param(g, i, f'thrust_scale[{n}]', 1.0) for i, n in enumerate(thruster_names)]
    return out


def regressors(model: VehicleModel, f: Filtered) -> tuple[np.ndarray, dict[tuple[str, int], np.ndarray]]:
    """(y (n, 6), {(group, index): column (n, 6)}) of the linear equation error above, for every parameter."""
    nu, nd, k, s = f.nu, f.nu_dot, f.k, f.s
    n = nu.shape[0]
    tau = f.u @ model.T.T
    rg = np.broadcast_to(model.rg, k.shape)
    known = np.column_stack([model.W * k, model.W * cross(rg, k)])
    y_no_tau = -nd @ model.M_RB.T - rigid_body_coriolis(model, nu) + known
    cols: dict[tuple[str, int], np.ndarray] = {}
    v, w = nu[:, :3], nu[:, 3:]
    for j in range(6):
        c = np.zeros((n, 6))
        c[:, j] = nd[:, j]
        e = np.zeros((n, 3))
        if j < 3:  # C_A: ω × (A11·ν1) and ν1 × (A11·ν1)
            e[:, j] = v[:, j]
            c[:, :3] += cross(w, e)
            c[:, 3:] += cross(v, e)
        else:  # ω × (A22·ν2)
            e[:, j - 3] = w[:, j - 3]
            c[:, 3:] += cross(w, e)
        cols[('added_mass', j)] = c
        lin = np.zeros((n, 6))
        lin[:, j] = nu[:, j]
        cols[('cdl', j)] = lin
        quad = np.zeros((n, 6))
        quad[:, j] = np.abs(nu[:, j]) * nu[:, j]
        cols[('cdq', j)] = quad
    rho_g = model.rho * model.gravity
    vol = np.zeros((n, 6))
    vol[:, :3] = rho_g * s[:, None] * k
    cols[('volume', 0)] = vol
    for j in range(3):
        e = np.zeros((n, 3))
        e[:, j] = 1.0
        c = np.zeros((n, 6))
        c[:, 3:] = rho_g * s[:, None] * cross(e, k)
        cols[('rb', j)] = c
    for j in range(model.n_thrusters):
        cols[('thrust_scale', j)] = -f.u[:, j : j + 1] * model.T[:, j][None, :]
    cols[('tau', 0)] = tau  # not a parameter: y = y_no_tau + tau unless the scales are fitted
    return y_no_tau, cols


def hac(scores: list[np.ndarray], lags: int) -> np.ndarray:
    """Newey–West S = Σ_l (1 − l/(L+1))·(Γ_l + Γ_lᵀ) (Γ_0 once) of per-sample scores, summed over segments."""
    p = scores[0].shape[1]
    S = np.zeros((p, p))
    for g in scores:
        S += g.T @ g
        for lag in range(1, min(lags, g.shape[0] - 1) + 1):
            gamma = g[lag:].T @ g[:-lag]
            S += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    return S


def tolerance(p: Param, value: float) -> float:
    if p.group == 'rb':
        return TOLERANCE['rb']
    if p.group == 'volume':
        return TOLERANCE['volume'] * abs(p.prior)
    # of the smaller magnitude: an estimate far from the file (3 × its sway added mass under disturbances) must be
    # known to within the tolerance of the file's value, not of its own
    return TOLERANCE[p.group] * max(min(abs(p.prior), abs(value)), 1e-9)


def _design(
    model: VehicleModel,
    physics: Any,
    filtered: Sequence[Filtered],
    groups: Sequence[str],
    thruster_names: Sequence[str],
) -> tuple[list[Param], np.ndarray, np.ndarray]:
    """(unknowns, y (n, 6), Φ (n, 6, p)); the parameters not asked for are held at the vehicle file's value."""
    params = parameters(physics, groups, thruster_names or [f'T{i + 1}' for i in range(model.n_thrusters)])
    blocks = [regressors(model, f) for f in filtered]
    if not blocks:
        raise IdentificationError('no segment long enough for the derivative filter')
    fit_scale = 'thrust_scale' in groups
    all_keys = [(p.group, p.index) for p in params]
    full = parameters(physics, ('added_mass', 'cdl', 'cdq', 'volume', 'rb'), ())
    held = [p for p in full if (p.group, p.index) not in all_keys]
    ys, Phis = [], []
    for y0, cols in blocks:
        y = y0 + (0.0 if fit_scale else cols[('tau', 0)])
        for p in held:
            y = y - p.prior * cols[(p.group, p.index)]
        ys.append(y)
        Phis.append(np.stack([cols[key] for key in all_keys], axis=-1))  # (n, 6, p)
    Y = np.concatenate(ys)
    Phi = np.concatenate(Phis)
    if Y.shape[0] * 6 < 3 * len(params):
        raise IdentificationError(f'{Y.shape[0]} samples cannot support {len(params)} parameters')
    return params, Y, Phi


def misfit(
    model: VehicleModel,
    physics: Any,
    filtered: Sequence[Filtered],
    groups: Sequence[str] = DEFAULT_GROUPS,
    weight: np.ndarray | None = None,
) -> tuple[float, np.ndarray]:
    """(weighted mean squared equation error of the plain least-squares fit of every parameter, the weights):
    what the thrust-delay search minimises (the weights of the first call are passed to the next ones)."""
    params, Y, Phi = _design(model, physics, filtered, groups, ())
    prior = np.array([p.prior for p in params])
    if weight is None:
        weight = 1.0 / np.maximum((Y - Phi @ prior).std(axis=0), 1e-6)
    A = (Phi * weight[None, :, None]).reshape(-1, len(params))
    b = (Y * weight[None, :]).reshape(-1)
    scale = np.maximum(np.linalg.norm(A, axis=0), 1e-300)
    sol, *_ = np.linalg.lstsq(A / scale, b, rcond=None)
    r = b - (A / scale) @ sol
    return float(r @ r) / r.size, weight


def identify(
    model: VehicleModel,
    physics: Any,
    filtered: Sequence[Filtered],
    groups: Sequence[str] = DEFAULT_GROUPS,
    thruster_names: Sequence[str] = (),
    lags: int = 40,
) -> Identification:
    """Equation-error estimate of ``groups`` from smoothed segments (module docstring); ``model`` and ``physics``:
    the vehicle file (priors, known rigid body)."""
    params, Y, Phi = _design(model, physics, filtered, groups, thruster_names)
    prior = np.array([p.prior for p in params])
    n = Y.shape[0]
    # weights per DOF from the vehicle file's residual, then from the first fit's
    resid0 = Y - Phi @ prior
    weight = 1.0 / np.maximum(resid0.std(axis=0), 1e-6)
    norms = np.linalg.norm((Phi * weight[None, :, None]).reshape(-1, len(params)), axis=0)
    empty = norms < 1e-12
    free = [i for i in range(len(params)) if not empty[i]]
    notes: dict[int, str] = {int(i): 'no excitation in the data (its regressor is zero)' for i in np.flatnonzero(empty)}
    cond_all = math.nan
    theta = prior.copy()
    cov = np.zeros((len(params), len(params)))
    for it in range(len(params) + 2):
        theta, cov, resid = _solve(Y, Phi, prior, free, weight, lags)
        if it == 0:
            cond_all = _condition(Phi, weight, free)
        if it < 2:  # re-weight once with the fit's own residuals
            weight = 1.0 / np.maximum(resid.std(axis=0), 1e-6)
            if it == 0:
                continue
            theta, cov, resid = _solve(Y, Phi, prior, free, weight, lags)
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        ratio = {i: se[i] / tolerance(params[i], theta[i]) for i in free}
        wrong = [i for i in free if params[i].group in ('added_mass', 'cdl', 'cdq') and theta[i] < 0]
        worst = max(free, key=lambda i: ratio[i], default=None)
        if wrong and (worst is None or ratio[worst] <= 1.0):
            worst = min(wrong, key=lambda i: theta[i] / max(se[i], 1e-300))
            notes[worst] = (
                f'not identifiable from these data: estimate {show(params[worst], theta[worst], physics)} '
                f'({show_se(params[worst], se[worst], physics)}) has the wrong sign (the model does not explain '
                'these data on this axis); the vehicle file value is kept'
            )
            free.remove(worst)
            continue
        if worst is None or ratio[worst] <= 1.0:
            break
        v, e = theta[worst], se[worst]
        notes[worst] = (
            f'not identifiable from these data: estimate {show(params[worst], v, physics)} with standard error '
            f'{show_se(params[worst], e, physics)} above the tolerance; the vehicle file value is kept'
        )
        free.remove(worst)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    estimates = estimates_of(params, theta, cov, se, free, notes, physics)
    return Identification(
        estimates=estimates,
        condition_number=cond_all,
        correlations=correlations_of(params, cov, free),
        residual_std=[float(x) for x in resid.std(axis=0)],
        samples=n,
        extra={'condition_number_identified': _condition(Phi, weight, free)},
        params=params,
        theta=theta,
        free=list(free),
        notes=notes,
    )


def correlations_of(params: Sequence[Param], cov: np.ndarray, free: Sequence[int]) -> list[tuple[str, str, float]]:
    """Pairs of solved parameters whose estimates correlate beyond CORRELATION_REPORTED."""
    out = []
    if free:
        sub = cov[np.ix_(free, free)]
        d = np.sqrt(np.maximum(np.diag(sub), 1e-300))
        r = sub / np.outer(d, d)
        for a in range(len(free)):
            for b in range(a + 1, len(free)):
                if abs(r[a, b]) >= CORRELATION_REPORTED:
                    out.append((params[free[a]].name, params[free[b]].name, float(r[a, b])))
    return out


def _solve(
    Y: np.ndarray, Phi: np.ndarray, prior: np.ndarray, free: list[int], weight: np.ndarray, lags: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """θ (free ones solved, the others at the prior), its HAC covariance, residuals (n, 6) unweighted."""
    p = prior.size
    fixed = [i for i in range(p) if i not in free]
    Yr = Y - Phi[:, :, fixed] @ prior[fixed] if fixed else Y
    A = (Phi[:, :, free] * weight[None, :, None]).reshape(-1, len(free))
    b = (Yr * weight[None, :]).reshape(-1)
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    sol, *_ = np.linalg.lstsq(A / scale, b, rcond=None)
    sol = sol / scale
    theta = prior.copy()
    theta[free] = sol
    resid = Y - Phi @ theta
    e = resid * weight[None, :]
    # in the column-normalised coordinates: the raw columns span ~10 decades (ρ·g·k against ν), beyond a
    # pseudo-inverse of Φᵀ·Φ
    scores = np.einsum('nip,ni->np', Phi[:, :, free] * weight[None, :, None], e) / scale
    As = A / scale
    H_inv = np.linalg.pinv(As.T @ As)
    S = hac([scores], lags)
    cov = np.zeros((p, p))
    cov[np.ix_(free, free)] = (H_inv @ S @ H_inv) / np.outer(scale, scale)
    return theta, cov, resid


def _condition(Phi: np.ndarray, weight: np.ndarray, free: list[int]) -> float:
    if not free:
        return math.nan
    A = (Phi[:, :, free] * weight[None, :, None]).reshape(-1, len(free))
    A = A / np.maximum(np.linalg.norm(A, axis=0), 1e-300)
    sv = np.linalg.svd(A, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


def vehicle_value(p: Param, v: float, volume: float) -> float:
    """Regression units -> the vehicle file's: SNAME sign for added mass, rb = ψ / V."""
    if p.group == 'added_mass':
        return -v
    if p.group == 'rb':
        return v / volume
    return v


def show(p: Param, v: float, physics: Any) -> str:
    return f'{vehicle_value(p, v, float(physics.volume)):.6g}'


def show_se(p: Param, e: float, physics: Any) -> str:
    return f'{e / float(physics.volume) if p.group == "rb" else e:.3g}'


def estimates_of(
    params: list[Param],
    theta: np.ndarray,
    cov: np.ndarray,
    se: np.ndarray,
    free: list[int],
    notes: dict[int, str],
    physics: Any,
) -> list[Estimate]:
    vi = next((i for i, p in enumerate(params) if p.group == 'volume'), None)
    volume = float(theta[vi]) if vi is not None and vi in free else float(physics.volume)
    out = []
    for i, p in enumerate(params):
        prior_v = vehicle_value(p, p.prior, float(physics.volume))
        if i not in free:
            out.append(Estimate(p.name, p.group, p.index, prior_v, None, None, False, notes.get(i, '')))
            continue
        value = vehicle_value(p, float(theta[i]), volume)
        err = float(se[i])
        if p.group == 'rb':  # delta method on ψ / V
            if vi is not None and vi in free:
                J = np.zeros(len(params))
                J[i], J[vi] = 1.0 / volume, -float(theta[i]) / volume**2
                err = float(math.sqrt(max(J @ cov @ J, 0.0)))
            else:
                err = err / volume
        out.append(Estimate(p.name, p.group, p.index, prior_v, value, err, True))
    return out


def estimate_delay(
    build: Callable[[float], Sequence[Filtered]],
    model: VehicleModel,
    physics: Any,
    groups: Sequence[str] = DEFAULT_GROUPS,
    lo: float = -0.05,
    hi: float = 0.25,
    step: float = 0.03,
) -> tuple[float, list[tuple[float, float]]]:
    """The delay (s) between the recorded thrust and the force on the hull that best explains the data: the
    minimum of the equation error over a grid of delays (``build(delay)`` gives the smoothed segments), refined by
    a parabola through the best three points. A delay of the force is an inertia to the regression (the surge
    added mass moved by −0.25 kg for a −10 ms delay of the simulator's zero-order hold): it must be found first.
    Returns (delay, [(delay, misfit)...])."""
    curve: list[tuple[float, float]] = []
    weight = None
    for d in np.arange(lo, hi + 1e-9, step):
        cost, weight = misfit(model, physics, build(float(d)), groups, weight)
        curve.append((float(d), cost))
    k = int(np.argmin([c for _, c in curve]))
    if 0 < k < len(curve) - 1:
        (_, y0), (x1, y1), (_, y2) = curve[k - 1 : k + 2]
        den = y0 - 2 * y1 + y2
        best = x1 + 0.5 * step * (y0 - y2) / den if den > 0 else x1
    else:
        best = curve[k][0]
    return float(best), curve


# --- fit quality -----------------------------------------------------------------------------------------------


def _state(seg: Segment, k: int) -> list[float]:
    return [0.0, 0.0, float(seg.z[k]), *seg.q[k].tolist(), *seg.nu[k].tolist()]


def simulate(model: VehicleModel, seg: Segment, max_step: float = 0.025) -> np.ndarray:
    """Open loop: ν (n, 6) of the model from the segment's first measured state driven by its recorded thrust
    alone (RK4 with the plant's bounded buoyancy, steps of at most ``max_step`` s)."""
    buoy = bounded_buoyancy(model)
    x = np.array(_state(seg, 0))
    out = np.empty_like(seg.nu)
    out[0] = seg.nu[0]
    for k in range(seg.t.size - 1):
        dt = float(seg.t[k + 1] - seg.t[k])
        m = max(1, math.ceil(dt / max_step - 1e-9))
        for _ in range(m):
            x = rk4_step(model, x, seg.u_step[k], dt / m, buoyancy=buoy)
        out[k + 1] = x[7:]
    return out


def one_step(model: VehicleModel, seg: Segment, max_step: float = 0.025) -> np.ndarray:
    """One-step-ahead: ν̂(k+1) (n − 1, 6) from the measured state at k and the thrust held over the step."""
    buoy = bounded_buoyancy(model)
    out = np.empty((seg.t.size - 1, 6))
    for k in range(seg.t.size - 1):
        dt = float(seg.t[k + 1] - seg.t[k])
        m = max(1, math.ceil(dt / max_step - 1e-9))
        x = np.array(_state(seg, k))
        for _ in range(m):
            x = rk4_step(model, x, seg.u_step[k], dt / m, buoyancy=buoy)
        out[k] = x[7:]
    return out


def nrmse(predicted: np.ndarray, measured: np.ndarray) -> list[float | None]:
    """Per DOF: RMS(prediction − measurement) / standard deviation of the measurement (None when it is flat)."""
    err = np.sqrt(np.mean((predicted - measured) ** 2, axis=0))
    spread = measured.std(axis=0)
    return [float(e / s) if s > 1e-9 else None for e, s in zip(err, spread, strict=True)]


def fit_quality(model: VehicleModel, segments: Sequence[Segment]) -> dict[str, Any]:
    """One-step and open-loop NRMSE per DOF of ``model`` on ``segments``, and the open-loop series (for plots)."""
    sims = [simulate(model, s) for s in segments]
    steps = [one_step(model, s) for s in segments]
    meas = np.concatenate([s.nu for s in segments])
    meas_next = np.concatenate([s.nu[1:] for s in segments])
    return {
        'open_loop_nrmse': nrmse(np.concatenate(sims), meas),
        'one_step_nrmse': nrmse(np.concatenate(steps), meas_next),
        'open_loop': sims,
    }


def orientation_tilt(q: np.ndarray) -> np.ndarray:
    """Roll and pitch (rad) of each row of q, for reports."""
    R = np.array([rotation_matrix(x) for x in q])
    return np.column_stack([np.arctan2(R[:, 2, 1], R[:, 2, 2]), -np.arcsin(np.clip(R[:, 2, 0], -1, 1))])
