"""python -m drivers COMMAND"""

from proc_control.cli_support import run_cli

COMMANDS = {
    'decode': ('decode raw bytes (vn100, pathfinder, depth, rs485) to one JSON object per frame', 'drivers.cmd_decode'),
    'stream': ('read a sensor on a serial port or socket and publish its messages', 'drivers.cmd_stream'),
    'thrusters': ('thruster provider: PWM from the bus or ROS 1 -> RS-485 frames', 'drivers.cmd_thrusters'),
    'thrust-to-pwm': ('convert eight thrusts (N) to T-200 PWM (µs)', 'drivers.cmd_thrust_to_pwm'),
}

if __name__ == '__main__':
    raise SystemExit(run_cli('drivers', 'S.O.N.I.A. driver shims', COMMANDS))
