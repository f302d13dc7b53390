"""Exception types of the device emulator.

All derive from :class:`workbench.errors.WorkbenchError`, so the command line
prints them as one line and exits non-zero.
"""

from __future__ import annotations

from ..errors import WorkbenchError

__all__ = ["DeviceError", "EmulatorError", "PathFileError"]


class DeviceError(WorkbenchError):
    """Base class of every error of the device emulator."""


class EmulatorError(DeviceError, ValueError):
    """A parameter of the emulator is invalid (receiver outside the room, bad rate ...)."""


class PathFileError(DeviceError, ValueError):
    """A waypoint file is unreadable or invalid; the message names the file and line."""

    def __init__(self, source: str, line: int | None, message: str) -> None:
        self.source = source
        self.line = line
        self.detail = message
        where = f"{source}: line {line}" if line is not None else source
        super().__init__(f"{where}: {message}")
