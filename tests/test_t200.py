"""T-200 thrust <-> PWM conversion and current budget (proc_control.actuation), checked against the raw CSV tables."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proc_control.actuation import T200, T200Error, interpolate_tables, load_tables, parse_table
from proc_control.config import load_vehicle

KGF = 9.80665
PKG_DATA = Path(__file__).resolve().parents[1] / 'proc_control' / 'actuation' / 'data'
SHARED_DATA = Path(__file__).resolve().parents[1].parent / 'shared' / 'data' / 't200'


def raw(voltage: int) -> dict[int, tuple[float, float]]:
    """pwm -> (force N, current A), read with the csv module independently of the package."""
    with open(PKG_DATA / f't200_{voltage}v.csv', newline='') as fh:
        return {int(r['pwm_us']): (float(r['force_kgf']) * KGF, float(r['current_a'])) for r in csv.DictReader(fh)}


@pytest.fixture(scope='module')
def power():
    return load_vehicle('auv8').power


@pytest.fixture(scope='module')
def t16(power):
    return T200.from_power(power, voltage=16.0)


def test_shipped_tables_are_the_shared_ones():
    if not SHARED_DATA.exists():
        pytest.skip('shared data not mounted')
    for v in (10, 12, 16, 18, 20):
        assert (PKG_DATA / f't200_{v}v.csv').read_bytes() == (SHARED_DATA / f't200_{v}v.csv').read_bytes()


def test_16v_end_points_match_blue_robotics(t16):
    # protocols.md: 1100 µs -4.07 kgf (24.3 A), 1900 µs 5.25 kgf (23.83 A); max 16 V +51.48 N / -39.91 N.
    assert t16.pwm_to_thrust([1100, 1900]) == pytest.approx([-4.07 * KGF, 5.25 * KGF])
    assert t16.max_thrust == pytest.approx(51.48, abs=0.01)
    assert t16.min_thrust == pytest.approx(-39.91, abs=0.01)
    # Current is made non-decreasing away from neutral (conservative): 1900 µs gets 1896 µs's 23.9 A, not 23.83.
    table = raw(16)
    assert table[1900][1] == 23.83 and table[1896][1] == 23.9
    assert t16.current_at_pwm([1100, 1896, 1900, 1500]) == pytest.approx([24.3, 23.9, 23.9, 0.0])


def test_zero_thrust_is_neutral_at_every_voltage(power):
    for v in (10.0, 11.0, 12.5, 16.0, 17.2, 20.0):
        t = T200.from_power(power, voltage=v)
        assert t.thrust_to_pwm(np.zeros(8)).tolist() == [1500] * 8


def test_non_finite_thrust_is_neutral_never_nan(t16):
    pwm = t16.thrust_to_pwm([np.nan, np.inf, -np.inf, 1.0, -1.0, 0.0, 1e300, -1e300])
    assert pwm.dtype.kind == 'i'
    assert pwm.tolist()[:3] == [1500, 1500, 1500]
    assert pwm.tolist()[6:] == [1900, 1100]
    assert np.all(np.isfinite(t16.pwm_to_thrust([np.nan, 1500.0])))


def test_dead_band_smallest_thrust_lands_just_outside(t16):
    table = raw(16)
    zero_rows = sorted(p for p, (f, _) in table.items() if f == 0.0)
    assert zero_rows[0] == 1472 and zero_rows[-1] == 1528
    f_fwd = table[1532][0]  # first non-zero forward row: 0.04 kgf
    f_rev = table[1468][0]  # first non-zero reverse row: -0.04 kgf
    assert t16.thrust_to_pwm([f_fwd, f_rev, 0.6 * f_fwd, 0.6 * f_rev]).tolist() == [1532, 1468, 1532, 1468]
    # Below half the first step, neutral is the nearest achievable thrust.
    assert t16.thrust_to_pwm([0.4 * f_fwd, 0.4 * f_rev, 1e-9, -1e-9]).tolist() == [1500] * 4
    assert t16.pwm_to_thrust([1532, 1468]) == pytest.approx([f_fwd, f_rev])


def test_interpolates_between_bracketing_tables(power):
    t12, t16r = raw(12), raw(16)
    t14 = T200.from_power(power, voltage=14.0)
    # Mid-range rows are monotonic in both tables: the interpolated thrust is the plain average.
    for pwm in (1300, 1400, 1600, 1700):
        expected = 0.5 * (t12[pwm][0] + t16r[pwm][0])
        assert t14.pwm_to_thrust([pwm])[0] == pytest.approx(expected)
        assert t14.current_at_pwm([pwm])[0] == pytest.approx(0.5 * (t12[pwm][1] + t16r[pwm][1]))
    t17 = T200.from_power(power, voltage=17.0)
    t18 = raw(18)
    assert t17.pwm_to_thrust([1700])[0] == pytest.approx(0.5 * (t16r[1700][0] + t18[1700][0]))


@pytest.mark.parametrize('voltage', [10.0, 12.0, 13.3, 16.0, 18.7, 20.0])
def test_monotonic(power, voltage):
    t = T200.from_power(power, voltage=voltage)
    pwm_grid = np.arange(1100, 1901)
    thrust = t.pwm_to_thrust(pwm_grid)
    assert np.all(np.diff(thrust) >= 0)
    sweep = np.linspace(t.min_thrust * 1.1, t.max_thrust * 1.1, 20001)
    assert np.all(np.diff(t.thrust_to_pwm(sweep)) >= 0)
    assert np.all(np.diff(t.thrust_to_pwm_float(sweep)) >= 0)


def test_raw_table_not_monotonic_but_conversion_is(power):
    # The 10 V table dips on the forward side; the conversion must not.
    f10 = [raw(10)[p][0] for p in range(1532, 1901, 4)]
    assert np.any(np.diff(f10) < 0)
    t = T200.from_power(power, voltage=10.0)
    assert np.all(np.diff(t.pwm_to_thrust(np.arange(1532, 1901, 4))) >= 0)


@pytest.mark.parametrize('voltage', [10.0, 14.5, 16.0, 20.0])
def test_round_trip_within_table_resolution(power, voltage):
    t = T200.from_power(power, voltage=voltage)
    force = t.table.force
    resolution = float(np.max(np.abs(np.diff(force))))  # largest step between adjacent 4 µs rows
    rng = np.random.default_rng(7)
    thrust = rng.uniform(t.min_thrust, t.max_thrust, 50000)
    # Thrusts smaller than the first non-zero step round to the nearest achievable value (0 or that step).
    back = t.pwm_to_thrust(t.thrust_to_pwm(thrust))
    assert np.max(np.abs(back - thrust)) <= resolution
    # Rounding to whole µs costs at most half a µs of slope away from the dead band: much finer than a row.
    outside = np.abs(thrust) > 2.0
    assert np.max(np.abs(back - thrust)[outside]) <= resolution / 4
    # Exact at the tabulated rows where the curve is strictly monotonic.
    rows = np.arange(1104, 1900, 4)
    f_rows = t.pwm_to_thrust(rows)
    strict = (t.pwm_to_thrust(rows - 4) < f_rows) & (f_rows < t.pwm_to_thrust(rows + 4)) & (f_rows != 0)
    assert strict.sum() > 150
    assert np.array_equal(t.thrust_to_pwm(f_rows[strict]), rows[strict])


def test_clipped_to_configured_pwm_range(power):
    narrow = replace(power, pwm_min=1200, pwm_max=1800)
    t = T200.from_power(narrow)
    pwm = t.thrust_to_pwm([-100.0, -30.0, 30.0, 100.0])
    assert pwm.min() >= 1200 and pwm.max() <= 1800
    assert pwm[0] == 1200 and pwm[-1] == 1800
    assert t.max_thrust == pytest.approx(raw(16)[1800][0])


def test_current_budget_holds(t16, power):
    assert power.current_limit == 120.0
    full = np.full(8, 100.0)  # 8 thrusters at full throttle: ~190 A > 120 A
    assert t16.current(full).sum() > power.current_limit
    rng = np.random.default_rng(3)
    for _ in range(200):
        f = rng.uniform(-45, 55, 8) * rng.integers(0, 2, 8)
        limited = t16.limit_current(f)
        total = float(t16.current(limited).sum())
        assert total <= power.current_limit + 1e-9
        if t16.current(f).sum() <= power.current_limit:
            assert np.array_equal(limited, f)
        elif np.any(f):
            # One common factor (the wrench keeps its direction), and it is the largest that holds the budget.
            nz = np.flatnonzero(f)
            s = limited[nz[0]] / f[nz[0]]
            assert 0 <= s < 1
            assert np.allclose(limited, s * f)
            assert t16.current((s + 1e-9) * f).sum() > power.current_limit


def test_limit_current_does_not_mutate_and_drops_non_finite(t16):
    f = np.array([60.0, 60.0, 60.0, 60.0, 60.0, 60.0, np.nan, np.inf])
    before = f.copy()
    out = t16.limit_current(f)
    assert np.array_equal(f, before, equal_nan=True)
    assert np.all(np.isfinite(out)) and out[6] == 0 and out[7] == 0
    assert t16.current(out).sum() <= 120.0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=8, max_size=8))
def test_any_input_gives_valid_pwm(t16, thrust):
    pwm = t16.thrust_to_pwm(thrust)
    assert pwm.shape == (8,)
    assert np.all((pwm >= 1100) & (pwm <= 1900))
    assert np.all(np.isfinite(t16.limit_current(thrust)))


def test_errors(power, tmp_path):
    with pytest.raises(T200Error, match=r'voltage 9\.5 V outside'):
        T200.from_power(power, voltage=9.5)
    with pytest.raises(T200Error, match='outside'):
        interpolate_tables(load_tables(), float('nan'))
    with pytest.raises(T200Error, match=r'bad\.csv:3: not a number'):
        parse_table('pwm_us,current_a,force_kgf\n1100,1,1\n1104,x,1\n1108,1,1\n', 16, 'bad.csv')
    with pytest.raises(T200Error, match='missing column'):
        parse_table('pwm_us,force_kgf\n1100,1\n', 16, 'bad.csv')
    with pytest.raises(T200Error, match='current_limit'):
        T200.from_power(replace(power, current_limit=0.0))


def test_float_path_is_bit_identical_to_the_arrays(power):
    # up to actuation.t200.SMALL values the conversions run on Python floats: the same bits as the array path
    from proc_control.actuation.t200 import SMALL

    rng = np.random.default_rng(7)
    for v in (10.0, 13.4, 16.0, 20.0):
        t = T200.from_power(power, voltage=v)
        knots = np.concatenate([t.table.force, t.table.force / 2, [t.max_thrust, t.min_thrust]])
        thrust = np.concatenate([
            knots, np.nextafter(knots, np.inf), np.nextafter(knots, -np.inf), rng.uniform(-60, 60, 4000),
            [0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300, -1e-300, 1e300],
        ])  # fmt: skip
        pwm = np.concatenate([np.arange(1000.0, 2001.0), rng.uniform(1000, 2000, 2000), [np.nan, np.inf, -np.inf]])
        assert thrust.size > SMALL and pwm.size > SMALL  # the array path
        whole_f, whole_p, whole_c = t.thrust_to_pwm_float(thrust), t.thrust_to_pwm(thrust), t.current_at_pwm(pwm)
        for i in range(0, thrust.size, 8):
            part = thrust[i : i + 8]
            assert t.thrust_to_pwm_float(part).tobytes() == whole_f[i : i + 8].tobytes()
            assert t.thrust_to_pwm(part).tobytes() == whole_p[i : i + 8].tobytes()
            limited, p = t.limit_current_pwm(part)
            if p is not None:  # within the budget: the finite thrusts unscaled and their PWM
                assert limited.tobytes() == np.where(np.isfinite(part), part, 0.0).tobytes()
                assert p.tobytes() == whole_p[i : i + 8].tobytes()
        for i in range(0, pwm.size, 8):
            assert t.current_at_pwm(pwm[i : i + 8]).tobytes() == whole_c[i : i + 8].tobytes()
    assert t.thrust_to_pwm(3.0).shape == () and t.thrust_to_pwm([[1.0, -4.0]]).shape == (1, 2)
