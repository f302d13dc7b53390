"""Exception types of the capture layer.

All of them derive from :class:`workbench.errors.WorkbenchError`, so the command
line prints them as one line and exits non-zero.
"""

from __future__ import annotations

from ..errors import WorkbenchError

__all__ = [
    "CaptureError",
    "FrameError",
    "PortError",
    "RecordingError",
    "RecordingExistsError",
]


class CaptureError(WorkbenchError):
    """Base class of every error of the capture layer."""


class FrameError(CaptureError, ValueError):
    """A frame cannot be encoded: a field is out of range or of the wrong type.

    The message names the field and the offending value.
    """


class PortError(CaptureError):
    """A serial port (or pyserial URL) cannot be opened or used."""


class RecordingError(CaptureError, OSError):
    """A recording file cannot be created, written or read."""


class RecordingExistsError(RecordingError, FileExistsError):
    """The output file of a recording exists and ``overwrite`` was not given."""
