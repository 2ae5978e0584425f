"""Robot hosts: `teleopd robot` executes a daemon's commands on a real or simulated arm and reports its state."""

from .command import add_parser

__all__ = ["add_parser"]
