"""The `teleopd` command: run the daemon and its companion tools.

Every subcommand lives in its own module, which registers it with `add_parser(sub)`. Only the module of
the subcommand being run is imported, so `teleopd run` does not pay for the simulator or the dashboard.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__, logs

# subcommand -> the module whose add_parser(sub) registers it
COMMANDS = {
    "run": "teleopd.service",
    "check-config": "teleopd.service",
    "watch": "teleopd.watch",
    "sim": "teleopd.sim.publisher",
    "record": "teleopd.recording",
    "replay": "teleopd.recording",
    "info": "teleopd.recording",
    "dashboard": "teleopd.dashboard",
    "foxglove": "teleopd.foxglove",
    "router": "teleopd.router",
    "demo": "teleopd.demo",
    "robot": "teleopd.robothost",
    "sensor": "teleopd.sensorhost.cli",
}

LOG_LEVELS = ("debug", "info", "warning", "error")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand, or only `only`'s (which then imports just its module)."""
    parser = argparse.ArgumentParser(prog="teleopd", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"teleopd {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = [COMMANDS[only]] if only in COMMANDS else COMMANDS.values()
    for module in dict.fromkeys(wanted):
        importlib.import_module(module).add_parser(sub)
    for command in sub.choices.values():  # one --log-level, the same for every subcommand
        command.add_argument("--log-level", choices=LOG_LEVELS, help="log level (default: the command's own)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = next((a for a in argv if not a.startswith("-")), None)
    args = build_parser(command).parse_args(argv)
    logs.setup(args.log_level or getattr(args, "log_level_default", "info"))
    return args.func(args)
