"""Actuation: the T-200 thrust (N) <-> PWM (µs) conversion and current budget used by the control node."""

from proc_control.actuation.t200 import (
    G0,
    T200,
    TABLE_VOLTAGES,
    PowerSettings,
    T200Error,
    T200Table,
    interpolate_tables,
    load_tables,
    parse_table,
)

__all__ = [
    'G0',
    'T200',
    'TABLE_VOLTAGES',
    'PowerSettings',
    'T200Error',
    'T200Table',
    'interpolate_tables',
    'load_tables',
    'parse_table',
]
