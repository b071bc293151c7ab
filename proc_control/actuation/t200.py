"""Blue Robotics T-200 thruster: thrust (N) <-> PWM (µs) and estimated current, at the battery voltage.

Facts: Blue Robotics' measured tables (``data/t200_<V>v.csv``: PWM 1100..1900 µs every 4 µs, force in kgf, current
in A, at 10, 12, 16, 18 and 20 V) and the seed report §3.3 (50 N forward / 40 N reverse at 16 V; 25 A per thruster
at full throttle, more than the power boards deliver, so the command must be bounded by a current budget).

Construction of the conversion at voltage V (done once, in the constructor):

1. force and current are interpolated linearly in voltage, row by row, between the two tables that bracket V;
2. each branch is made monotonic away from neutral (running maximum of thrust magnitude and of current walking
   away from neutral): the measured data dip here and there; rows left flat by that are bridged linearly between
   the points where thrust strictly grows, and that one curve serves both directions (thrust -> PWM -> thrust
   loses only the rounding to whole µs). The current is thus a conservative, non-decreasing estimate;
3. the dead band is the set of rows whose interpolated force is zero; 0 N maps to ``pwm_neutral``, a non-zero
   thrust maps to the nearest achievable value: below half the smallest tabulated non-zero thrust of its branch it
   rounds to neutral, above that it gets at least the first PWM just outside the band;
4. PWM values are rounded to whole µs and clipped to ``[pwm_min, pwm_max]`` of the vehicle configuration.
"""

from __future__ import annotations

import bisect
import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

G0 = 9.80665  # m/s², the kgf of Blue Robotics' tables
TABLE_VOLTAGES = (10, 12, 16, 18, 20)
_COLUMNS = ('pwm_us', 'current_a', 'force_kgf')
# Up to this many values a conversion runs on Python floats (a vehicle's thrusters, every control step and every
# plant tick): numpy's per-call cost (about 1 µs, a dozen calls) exceeds the arithmetic. Bit-identical to the arrays.
SMALL = 16


class T200Error(ValueError):
    """A T-200 table or a conversion setting is unusable (what and where is in the message)."""


class PowerSettings(Protocol):
    """What :meth:`T200.from_power` reads (``VehicleConfig.power``)."""

    @property
    def voltage(self) -> float: ...
    @property
    def current_limit(self) -> float: ...
    @property
    def pwm_min(self) -> int: ...
    @property
    def pwm_max(self) -> int: ...
    @property
    def pwm_neutral(self) -> int: ...


@dataclass(frozen=True)
class T200Table:
    """One measured table: PWM (µs, ascending, evenly spaced), force (N), current (A) at ``voltage`` (V)."""

    voltage: float
    pwm: NDArray[np.float64]
    force: NDArray[np.float64]
    current: NDArray[np.float64]


def parse_table(text: str, voltage: float, source: str = '<table>') -> T200Table:
    """Parse one Blue Robotics CSV (columns pwm_us, current_a, force_kgf at least); force converted kgf -> N."""
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in _COLUMNS if c not in (reader.fieldnames or ())]
    if missing:
        raise T200Error(f'{source}: missing column(s) {", ".join(missing)}')
    rows: list[tuple[float, float, float]] = []
    for lineno, row in enumerate(reader, start=2):
        try:
            values = tuple(float(row[c]) for c in _COLUMNS)
        except (TypeError, ValueError) as exc:
            raise T200Error(f'{source}:{lineno}: not a number ({exc})') from None
        if not all(math.isfinite(v) for v in values):
            raise T200Error(f'{source}:{lineno}: non-finite value')
        rows.append(values)  # type: ignore[arg-type]
    if len(rows) < 3:
        raise T200Error(f'{source}: fewer than 3 rows')
    data = np.array(rows)
    if np.any(np.diff(data[:, 0]) <= 0):
        raise T200Error(f'{source}: pwm_us is not strictly ascending')
    if np.any(data[:, 1] < 0):
        raise T200Error(f'{source}: negative current')
    return T200Table(float(voltage), _ro(data[:, 0]), _ro(data[:, 2] * G0), _ro(data[:, 1]))


def load_tables() -> tuple[T200Table, ...]:
    """The shipped tables (package data), ascending voltage."""
    folder = resources.files('proc_control.actuation').joinpath('data')
    tables = []
    for v in TABLE_VOLTAGES:
        name = f't200_{v}v.csv'
        tables.append(parse_table(folder.joinpath(name).read_text(encoding='utf-8'), v, name))
    return tuple(tables)


def interpolate_tables(tables: Sequence[T200Table], voltage: float) -> T200Table:
    """Row-by-row linear interpolation in voltage between the two tables bracketing ``voltage``."""
    tables = sorted(tables, key=lambda t: t.voltage)
    lo_v, hi_v = tables[0].voltage, tables[-1].voltage
    if not (math.isfinite(voltage) and lo_v <= voltage <= hi_v):
        raise T200Error(f'voltage {voltage} V outside the T-200 tables ({lo_v:g}..{hi_v:g} V)')
    for t in tables[1:]:
        if not np.array_equal(t.pwm, tables[0].pwm):
            raise T200Error(f'the {t.voltage:g} V table has a different PWM grid')
    i = int(np.searchsorted([t.voltage for t in tables], voltage, side='left'))
    if tables[min(i, len(tables) - 1)].voltage == voltage:
        return tables[min(i, len(tables) - 1)]
    a, b = tables[i - 1], tables[i]
    w = (voltage - a.voltage) / (b.voltage - a.voltage)
    return T200Table(voltage, a.pwm, _ro((1 - w) * a.force + w * b.force), _ro((1 - w) * a.current + w * b.current))


class T200:
    """Thrust <-> PWM and current for one T-200 model at one voltage; works elementwise on arrays of any shape."""

    def __init__(
        self,
        table: T200Table,
        current_limit: float,
        pwm_min: int = 1100,
        pwm_max: int = 1900,
        pwm_neutral: int = 1500,
    ) -> None:
        if not pwm_min < pwm_neutral < pwm_max:
            raise T200Error(f'need pwm_min < pwm_neutral < pwm_max, got {pwm_min}, {pwm_neutral}, {pwm_max}')
        if not (math.isfinite(current_limit) and current_limit > 0):
            raise T200Error(f'current_limit must be a positive number of amperes, got {current_limit}')
        pwm = table.pwm
        if not pwm[0] < pwm_neutral < pwm[-1]:
            raise T200Error(f'pwm_neutral {pwm_neutral} outside the table ({pwm[0]:g}..{pwm[-1]:g} µs)')
        self.voltage = table.voltage
        self.current_limit = float(current_limit)
        self.pwm_min, self.pwm_max, self.pwm_neutral = int(pwm_min), int(pwm_max), int(pwm_neutral)

        fwd = pwm > pwm_neutral
        rev = pwm < pwm_neutral
        force = np.where(fwd | rev, table.force, 0.0)
        current = np.where(fwd | rev, table.current, 0.0)
        # Monotonic away from neutral: running max (forward) / min (reverse), the reverse side walked downwards.
        force[fwd] = np.maximum.accumulate(np.maximum(force[fwd], 0.0))
        force[rev] = np.minimum.accumulate(np.minimum(force[rev], 0.0)[::-1])[::-1]
        current[fwd] = np.maximum.accumulate(current[fwd])
        current[rev] = np.maximum.accumulate(current[rev][::-1])[::-1]
        # Dead band rows draw no thrust and, by definition here, no current.
        current[force == 0.0] = 0.0
        # Inverse tables: only the points where thrust strictly grows away from neutral (first PWM reaching it).
        self._fwd_f, self._fwd_p = _strict_branch(force[fwd], pwm[fwd])
        rf, rp = _strict_branch(-force[rev][::-1], pwm[rev][::-1])
        self._rev_f, self._rev_p = rf, rp  # magnitudes ascending, PWM descending
        if self._fwd_f.size == 0 or self._rev_f.size == 0:
            raise T200Error(f'the {self.voltage:g} V table has no non-zero thrust on one side of neutral')
        # The forward map is the same piecewise-linear curve through those points (flat rows inside a branch are
        # bridged), so that thrust -> PWM -> thrust only loses the rounding to whole µs.
        on_fwd = pwm >= self._fwd_p[0]
        on_rev = pwm <= self._rev_p[0]
        force[on_fwd] = np.interp(pwm[on_fwd], self._fwd_p, self._fwd_f)
        force[on_rev] = -np.interp(pwm[on_rev], self._rev_p[::-1], self._rev_f[::-1])
        self._pwm = _ro(pwm)
        self._force = _ro(force)
        self._current = _ro(current)
        self._fwd_end = float(pwm[fwd][-1])
        self._rev_end = float(pwm[rev][0])
        # the scalars of thrust_to_pwm_float as Python floats: numpy scalars cost more in every expression there
        self._fwd_max, self._rev_max = float(self._fwd_f[-1]), float(self._rev_f[-1])
        self._fwd_half, self._rev_half = 0.5 * float(self._fwd_f[0]), 0.5 * float(self._rev_f[0])
        self._pwm_lo, self._pwm_hi = float(self.pwm_min), float(self.pwm_max)
        self._neutral = float(self.pwm_neutral)
        # the tables as lists, for the float path (_interp)
        self._fwd_fl, self._fwd_pl = self._fwd_f.tolist(), self._fwd_p.tolist()
        self._rev_fl, self._rev_pl = self._rev_f.tolist(), self._rev_p.tolist()
        self._pwm_l, self._current_l = self._pwm.tolist(), self._current.tolist()

    @classmethod
    def from_power(cls, power: PowerSettings, voltage: float | None = None) -> T200:
        """From ``VehicleConfig.power``; ``voltage`` (V) overrides the configured one (e.g. a measured battery)."""
        v = float(power.voltage if voltage is None else voltage)
        return cls(
            interpolate_tables(load_tables(), v), power.current_limit, power.pwm_min, power.pwm_max, power.pwm_neutral
        )

    def at_voltage(self, voltage: float) -> T200:
        """The same settings at another battery voltage (V)."""
        return T200(
            interpolate_tables(load_tables(), voltage), self.current_limit, self.pwm_min, self.pwm_max, self.pwm_neutral
        )

    # -- limits -------------------------------------------------------------------------------------------------

    @property
    def max_thrust(self) -> float:
        """Largest forward thrust (N) reachable inside [pwm_min, pwm_max]."""
        return float(self.pwm_to_thrust(np.array([self.pwm_max]))[0])

    @property
    def min_thrust(self) -> float:
        """Largest reverse thrust (N, negative) reachable inside [pwm_min, pwm_max]."""
        return float(self.pwm_to_thrust(np.array([self.pwm_min]))[0])

    @property
    def table(self) -> T200Table:
        """The monotonic table actually used (PWM µs, force N, current A)."""
        return T200Table(self.voltage, self._pwm, self._force, self._current)

    # -- conversions --------------------------------------------------------------------------------------------

    def thrust_to_pwm_float(self, thrust: ArrayLike) -> NDArray[np.float64]:
        """Unrounded PWM (µs) for thrust (N); non-finite -> neutral; clipped to [pwm_min, pwm_max]."""
        f = np.asarray(thrust, dtype=np.float64)
        if f.size <= SMALL:
            return np.array([self._pwm_of(v) for v in f.ravel().tolist()], dtype=np.float64).reshape(f.shape)
        finite = np.isfinite(f)
        f = np.where(finite, f, 0.0)
        mag = np.abs(f)
        p_fwd = self._branch_pwm(mag, self._fwd_f, self._fwd_p, self._fwd_end, self._fwd_max)
        p_rev = self._branch_pwm(mag, self._rev_f, self._rev_p, self._rev_end, self._rev_max)
        neutral = float(self.pwm_neutral)
        forward = f > 0
        out = np.where(forward, p_fwd, np.where(f < 0, p_rev, neutral))
        # Nearest achievable: below half the smallest non-zero thrust, neutral is closer than the first step.
        small = np.where(forward, mag < self._fwd_half, mag < self._rev_half)
        out = np.where(small | ~finite, neutral, out)
        return np.minimum(np.maximum(out, self._pwm_lo), self._pwm_hi)  # np.clip: out is finite

    def _pwm_of(self, f: float) -> float:
        """thrust_to_pwm_float of one thrust on Python floats: the array form's operations, in its order."""
        if f > 0.0 and f != math.inf:
            if f < self._fwd_half:
                return _clip_pwm(self._neutral, self._pwm_lo, self._pwm_hi)
            p = self._fwd_end if f >= self._fwd_max else _interp(f, self._fwd_fl, self._fwd_pl)
        elif f < 0.0 and f != -math.inf:
            mag = -f
            if mag < self._rev_half:
                return _clip_pwm(self._neutral, self._pwm_lo, self._pwm_hi)
            p = self._rev_end if mag >= self._rev_max else _interp(mag, self._rev_fl, self._rev_pl)
        else:  # zero, NaN, ±inf
            p = self._neutral
        return _clip_pwm(p, self._pwm_lo, self._pwm_hi)

    def thrust_to_pwm(self, thrust: ArrayLike) -> NDArray[np.int64]:
        """PWM (whole µs) for thrust (N), elementwise; never NaN: non-finite input -> pwm_neutral."""
        f = np.asarray(thrust, dtype=np.float64)
        if f.size <= SMALL:  # round() is np.rint's half-to-even
            return np.array([round(self._pwm_of(v)) for v in f.ravel().tolist()], dtype=np.int64).reshape(f.shape)
        return np.rint(self.thrust_to_pwm_float(f)).astype(np.int64)

    def pwm_to_thrust(self, pwm: ArrayLike) -> NDArray[np.float64]:
        """Thrust (N) of a PWM command (µs), from the monotonic table; clipped to [pwm_min, pwm_max]; NaN -> 0 N."""
        p = np.asarray(pwm, dtype=np.float64)
        p = np.where(np.isfinite(p), np.clip(p, self.pwm_min, self.pwm_max), self.pwm_neutral)
        return np.interp(p, self._pwm, self._force)

    def current_at_pwm(self, pwm: ArrayLike) -> NDArray[np.float64]:
        """Estimated current (A) drawn by one thruster at a PWM command (µs)."""
        p = np.asarray(pwm, dtype=np.float64)
        if p.size <= SMALL:
            return np.array([self._current_of(v) for v in p.ravel().tolist()], dtype=np.float64).reshape(p.shape)
        p = np.where(np.isfinite(p), np.clip(p, self.pwm_min, self.pwm_max), self.pwm_neutral)
        return np.interp(p, self._pwm, self._current)

    def _current_of(self, pwm: float) -> float:
        """current_at_pwm of one PWM on Python floats, with the array form's operations."""
        p = _clip_pwm(pwm, self._pwm_lo, self._pwm_hi) if math.isfinite(pwm) else self._neutral
        return _interp(p, self._pwm_l, self._current_l)

    def current(self, thrust: ArrayLike) -> NDArray[np.float64]:
        """Estimated current (A) per thruster for thrust (N): the current of the PWM actually sent."""
        return self.current_at_pwm(self.thrust_to_pwm(thrust))

    def limit_current(self, thrust: ArrayLike, current_limit: float | None = None) -> NDArray[np.float64]:
        """Thrusts (N) scaled by one common factor s in [0, 1] so that the total current <= the limit (seed §3.3).

        A common factor keeps the direction of the commanded wrench. Non-finite entries become 0 N. The factor is
        the largest one found by bisection for which the estimated total current of the rounded PWM holds the limit.
        """
        return self.limit_current_pwm(thrust, current_limit)[0]

    def limit_current_pwm(
        self, thrust: ArrayLike, current_limit: float | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.int64] | None]:
        """``limit_current`` and, when the thrusts were within the limit (returned unscaled), their PWM
        (``thrust_to_pwm``), already computed for the current estimate; None when they were scaled."""
        limit = self.current_limit if current_limit is None else float(current_limit)
        f = np.asarray(thrust, dtype=np.float64)
        if f.size <= SMALL:  # the float path of the same steps (np.sum of the same array: the same total)
            values = [v if math.isfinite(v) else 0.0 for v in f.ravel().tolist()]
            whole = [round(self._pwm_of(v)) for v in values]
            f = np.array(values, dtype=np.float64).reshape(f.shape)
            if float(np.sum(np.array([self._current_of(p) for p in whole], dtype=np.float64))) <= limit:
                return f, np.array(whole, dtype=np.int64).reshape(f.shape)
        else:
            f = np.where(np.isfinite(f), f, 0.0)
            pwm = self.thrust_to_pwm(f)
            if float(np.sum(self.current_at_pwm(pwm))) <= limit:
                return f, pwm
        lo, hi = 0.0, 1.0
        for _ in range(40):  # current(s·f) is non-decreasing in s: bisection on the step function
            mid = 0.5 * (lo + hi)
            if float(np.sum(self.current(mid * f))) <= limit:
                lo = mid
            else:
                hi = mid
        return lo * f, None

    # -- internals ----------------------------------------------------------------------------------------------

    @staticmethod
    def _branch_pwm(
        mag: NDArray[np.float64], fs: NDArray[np.float64], ps: NDArray[np.float64], end: float, top: float
    ) -> NDArray[np.float64]:
        # Thrust beyond the branch maximum ``top`` (fs[-1]) saturates at the branch's extreme PWM (full throttle).
        p = np.interp(mag, fs, ps)
        return np.where(mag >= top, end, p)


def _clip_pwm(p: float, lo: float, hi: float) -> float:
    """np.minimum(np.maximum(p, lo), hi) of one float (np.clip's operation on finite values)."""
    p = p if p > lo else lo
    return p if p < hi else hi


def _interp(x: float, xp: list[float], fp: list[float]) -> float:
    """np.interp of one float x on a strictly increasing ``xp``, with numpy's arithmetic: bit-identical."""
    if x > xp[-1]:
        return fp[-1]
    if x < xp[0]:
        return fp[0]
    if x != x:
        return x
    j = bisect.bisect_right(xp, x) - 1
    if j >= len(xp) - 1 or xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    return slope * (x - xp[j]) + fp[j]


def _strict_branch(force: NDArray[np.float64], pwm: NDArray[np.float64]):
    """Points of a non-decreasing, non-negative thrust sequence where it strictly increases from zero."""
    keep = np.empty(force.shape, dtype=bool)
    keep[:] = False
    last = 0.0
    for i, f in enumerate(force):
        if f > last:
            keep[i] = True
            last = f
    return _ro(force[keep]), _ro(pwm[keep])


def _ro(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a
