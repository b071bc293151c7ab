"""Byte-level driver shims: VN-100, PathFinder DVL, depth sensor, T-200 PWM and RS-485; serial and UDP links."""
