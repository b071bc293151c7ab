"""Every option of every ``python -m <package> <command>`` has a help line (walked in-process: the real parsers)."""

from __future__ import annotations

import argparse
import importlib

import pytest

PACKAGES = ('proc_control', 'drivers', 'bag_tools', 'sim')


def _commands() -> list[tuple[str, str, str]]:
    out = []
    for package in PACKAGES:
        for name, (_, module) in importlib.import_module(f'{package}.__main__').COMMANDS.items():
            out.append((package, name, module))
    return out


def command_parser(package: str, name: str, module: str) -> argparse.ArgumentParser:
    """The parser `python -m package name` builds (cli_support.run_cli: the module's add_arguments)."""
    parser = argparse.ArgumentParser(prog=f'{package} {name}')
    importlib.import_module(module).add_arguments(parser)
    return parser


def undocumented(parser: argparse.ArgumentParser) -> list[str]:
    """Options and positionals without help text, in this parser and every nested sub-command."""
    missing, stack = [], [parser]
    while stack:
        current = stack.pop()
        for action in current._actions:
            if isinstance(action, argparse._SubParsersAction):
                stack.extend(action.choices.values())
            elif not (action.help and action.help.strip()) or action.help == argparse.SUPPRESS:
                missing.append(f'{current.prog} {"/".join(action.option_strings) or action.dest}')
    return missing


@pytest.mark.parametrize(('package', 'name', 'module'), _commands(), ids=lambda v: v)
def test_every_option_has_help(package: str, name: str, module: str) -> None:
    assert undocumented(command_parser(package, name, module)) == []


def test_walker_finds_an_option_without_help() -> None:
    parser = argparse.ArgumentParser(prog='x')
    parser.add_argument('--documented', help='yes')
    parser.add_argument('--bare')
    sub = parser.add_subparsers().add_parser('inner', prog='x inner')
    sub.add_argument('thing')
    assert sorted(undocumented(parser)) == ['x --bare', 'x inner thing']


def test_run_help_lists_the_scenarios_and_transports() -> None:
    from sim.scenario import shipped_scenarios

    text = command_parser('proc_control', 'run', 'proc_control.cmd_run').format_help()
    flat = ' '.join(text.split())
    for scenario in shipped_scenarios():
        assert scenario in flat
    assert 'ros1: join the ROS 1 graph' in flat
