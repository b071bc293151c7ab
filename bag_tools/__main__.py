"""python -m bag_tools COMMAND"""

from proc_control.cli_support import run_cli

COMMANDS = {
    'info': ('topics, types, counts, rates, gaps and validity of a .bag or .mcap', 'bag_tools.cmd_info'),
    'convert': ('convert between .bag and .mcap (compression, topic and time filters)', 'bag_tools.cmd_convert'),
    'replay': ('replay a recording through the control process and report', 'bag_tools.cmd_replay'),
    'sweep': ('gain sets x recordings through replay on Dask: comparison metrics per pair', 'bag_tools.cmd_sweep'),
    'identify': ('damping, added mass, buoyancy, rb from recordings -> vehicle overlay', 'bag_tools.cmd_identify'),
}

if __name__ == '__main__':
    raise SystemExit(run_cli('bag_tools', 'S.O.N.I.A. bag tools', COMMANDS))
