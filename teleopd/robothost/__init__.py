"""Robot hosts: `teleopd robot` executes a daemon's commands on a real or simulated arm and reports its state."""

from .command import add_parser
from .driver import Driver, DriverError, Measured
from .host import RobotHost

__all__ = ["Driver", "DriverError", "Measured", "RobotHost", "add_parser"]
