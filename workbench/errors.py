"""The project's exception types.

Every error a user can cause (a bad scene file, a bad option, a bad parameter
passed to a numerical function) is raised as a subclass of
:class:`WorkbenchError`, so that the command line can print it as one line and
exit non-zero instead of showing a traceback.
"""

from __future__ import annotations

__all__ = ["WorkbenchError", "ParameterError", "SceneError"]


class WorkbenchError(Exception):
    """Base class of every error the workbench raises on purpose."""


class ParameterError(WorkbenchError, ValueError):
    """A numerical function was given a parameter it cannot work with.

    Like librosa's ``ParameterError``: raised by the shared validators of the
    physics and DSP layers, with a message that names the parameter and value.
    """


class SceneError(WorkbenchError, ValueError):
    """A scene file is missing, unreadable or invalid.

    The message names the file, the key (dotted, e.g. ``room.reflection.z0``)
    and the offending value.
    """

    def __init__(self, source: str, key: str | None, message: str) -> None:
        self.source = source
        self.key = key
        self.detail = message
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {message}")
