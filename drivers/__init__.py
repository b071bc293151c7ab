"""Byte-level driver shims: VN-100, PathFinder DVL, ISD4000 depth sensor and SONIA's RS-485 thruster frames;
serial, UDP and TCP links; the messages they put on the bus. (The T-200 thrust <-> PWM conversion itself is
proc_control.actuation, since the control node uses it; ``python -m drivers thrust-to-pwm`` wraps it.)"""
