"""python -m proc_control msgs --out DIR: the sonia_common and gazebo_msgs types for the real ROS 1 tools.

``PYTHONPATH=DIR rostopic echo /proc_control/controller_info`` then decodes the stack's messages, and
``DIR/catkin_ws/src`` holds the same types as catkin packages for a workspace.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from proc_control.cli_support import CommandError, print_json
from proc_control.messages import default_types
from proc_control.messages.export import CATKIN_DIR, write_message_packages
from proc_control.messages.types import shipped_definitions


def add_arguments(parser: argparse.ArgumentParser) -> None:
    shipped = sorted({n.split('/')[0] for n in shipped_definitions()})
    parser.add_argument(
        '--out',
        required=True,
        type=Path,
        help=f'folder for the Python packages (use it as PYTHONPATH) and {CATKIN_DIR}/src/<package> catkin packages',
    )
    parser.add_argument(
        '--package',
        action='append',
        choices=shipped,
        default=None,
        help='write only this package (repeatable; default all). Leave gazebo_msgs out where the real one is '
        'installed: this one holds only ModelState and would shadow it on PYTHONPATH',
    )
    parser.add_argument('--json', action='store_true', help='print the types and folders written as one JSON object')


def run(args: argparse.Namespace) -> int:
    types = default_types()
    try:
        written = write_message_packages(types, args.out, args.package)
    except (OSError, ValueError) as exc:
        raise CommandError(f'--out {args.out}: {exc}') from None
    chosen = set(args.package or {n.split('/')[0] for n in shipped_definitions()})
    msgs = {
        n.replace('/msg/', '/'): types.md5sum(n) for n in sorted(shipped_definitions()) if n.split('/')[0] in chosen
    }
    if args.json:
        print_json({'out': str(args.out), 'folders': [str(p) for p in written], 'md5sums': msgs})
    else:
        for name, md5 in msgs.items():
            print(f'{name}  {md5}')
        print(f'Python packages: PYTHONPATH={args.out}   catkin packages: {args.out / CATKIN_DIR / "src"}')
    return 0
