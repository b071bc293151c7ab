"""One command-line skeleton for the four packages (``python -m <package> <command>``).

Each command lives in its own module exposing ``add_arguments(parser)`` and ``run(args) -> int``; it is imported
only when chosen, so ``--help`` stays fast and a missing part says "not yet available" instead of failing.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from proc_control.output import jsonable


class CommandError(Exception):
    """A command failed in a way the user can fix; printed as one line, exit code 2."""


def print_json(obj: Any) -> None:
    """One JSON object on stdout (the ``--json`` contract)."""
    json.dump(obj, sys.stdout, separators=(',', ':'), allow_nan=False, default=jsonable)
    sys.stdout.write('\n')
    sys.stdout.flush()


def run_cli(
    prog: str, description: str, commands: Mapping[str, tuple[str, str]], argv: Sequence[str] | None = None
) -> int:
    """``commands``: name -> (one-line help, module path)."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    modules: dict[str, Any] = {}
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = next((a for a in argv if not a.startswith('-')), None)
    for name, (help_text, module_path) in commands.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            try:
                modules[name] = importlib.import_module(module_path)
            except ModuleNotFoundError as exc:
                if exc.name and module_path.startswith(exc.name):
                    modules[name] = None
                else:
                    raise
            if modules[name] is not None:
                modules[name].add_arguments(p)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    module = modules.get(args.command)
    if module is None:
        print(f'{prog} {args.command}: not yet available', file=sys.stderr)
        return 2
    try:
        return int(module.run(args) or 0)
    except CommandError as exc:
        print(f'{prog} {args.command}: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `... --json | head`: the reader left; exit quietly as Unix tools do, without a traceback at shutdown
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
