"""python -m proc_control COMMAND"""

from proc_control.cli_support import run_cli

COMMANDS = {
    'run': (
        'run the control process (inproc or ROS 1 transport, optionally against the simulator)',
        'proc_control.cmd_run',
    ),
    'analyze': (
        'thruster matrix, trim, equilibrium, linearisation, poles, ranks (seed §6)',
        'proc_control.cmd_analyze',
    ),
    'trajectory': ('generate a trajectory from a waypoints YAML', 'proc_control.cmd_trajectory'),
    'status': ('health of the running control process (exit 0 healthy, 1 otherwise)', 'proc_control.cmd_status'),
    'msgs': (
        'write the sonia_common and gazebo_msgs types as Python packages for rostopic/rosbag, and catkin packages',
        'proc_control.cmd_msgs',
    ),
}

if __name__ == '__main__':
    raise SystemExit(run_cli('proc_control', 'S.O.N.I.A. control process', COMMANDS))
