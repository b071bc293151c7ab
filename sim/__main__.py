"""python -m sim COMMAND"""

from proc_control.cli_support import run_cli

COMMANDS = {
    'run': ('closed-loop simulation of a scenario: bag, plots and metrics in --out', 'sim.cmd_run'),
    'plan': ('a scripted scenario as a pool test plan: segments, commands, safety, rosbag record line', 'sim.cmd_plan'),
    'hil': ("hardware-in-the-loop: the simulator speaks the sensors' serial protocols", 'sim.cmd_hil'),
    'campaign': ('scenarios x plant variants x seeds on Dask: results table, summary, HTML report', 'sim.cmd_campaign'),
    'compare': ('two runs or two campaigns side by side: metrics and overlaid plots', 'sim.cmd_compare'),
}

if __name__ == '__main__':
    raise SystemExit(run_cli('sim', 'S.O.N.I.A. simulator', COMMANDS))
