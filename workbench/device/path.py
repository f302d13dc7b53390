"""Receiver paths: a CSV file of waypoints the emulated receiver moves along.

File format (UTF-8 text, one waypoint per line)::

    # comments and blank lines are ignored
    t_s,x,y,z          <- optional header: "t_s,x,y,z" or "x,y,z"
    0.0, 1.0, 2.0, 1.2
    2.5, 2.0, 4.0, 1.2

* With a ``t_s`` column (seconds, strictly increasing) the receiver is at
  waypoint ``k`` at time ``t_s[k] - t_s[0]`` after the first capture and moves
  linearly between waypoints; capture ``seq`` is taken at ``seq / rate_hz``.
* With ``x,y,z`` only, waypoint ``k`` is the position of capture ``k``
  (one waypoint per capture, no interpolation).

A person's path on the floor (``plan=True``: ``workbench simulate --person-path``,
see :mod:`.person`) has the columns ``t_s,x,y`` or ``x,y``; its points get z = 0.

At the end of the path the receiver either starts again at the first waypoint
(``at_end="loop"``, the default: a closed path is a smooth loop, an open one
jumps back) or stays at the last waypoint (``at_end="stop"``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np

from .errors import PathFileError

__all__ = ["AtEnd", "ReceiverPath", "parse_path", "load_path"]

AtEnd: TypeAlias = Literal["loop", "stop"]

_HEADERS: dict[tuple[str, ...], bool] = {("t_s", "x", "y", "z"): True, ("x", "y", "z"): False}
#: a plan path (``plan=True``: a person walking on the floor): no z column
_PLAN_HEADERS: dict[tuple[str, ...], bool] = {("t_s", "x", "y"): True, ("x", "y"): False}


@dataclass(frozen=True, eq=False)
class ReceiverPath:
    """Waypoints of a receiver path.

    points_m : np.ndarray [shape=(K, 3)], metres. times_s : np.ndarray
    [shape=(K,)] strictly increasing, starting at 0, or None (one waypoint per
    capture). lines : the 1-based line of each waypoint in ``source``.
    """

    points_m: np.ndarray
    times_s: np.ndarray | None
    lines: tuple[int, ...]
    source: str = "<memory>"
    at_end: AtEnd = "loop"

    def __len__(self) -> int:
        return int(self.points_m.shape[0])

    @property
    def duration_s(self) -> float | None:
        """Time from the first to the last waypoint, or None for a per-capture path."""
        return None if self.times_s is None else float(self.times_s[-1])

    def with_at_end(self, at_end: AtEnd) -> ReceiverPath:
        if at_end not in ("loop", "stop"):
            raise PathFileError(self.source, None, f"at_end must be 'loop' or 'stop', got {at_end!r}")
        return ReceiverPath(self.points_m, self.times_s, self.lines, self.source, at_end)

    def check_inside(self, size_m: Sequence[float], *, avoid: Sequence[float] | None = None) -> None:
        """Raise :class:`PathFileError` naming the first waypoint outside the box ``size_m``
        (or at the point ``avoid``, e.g. the base station)."""
        size = np.asarray(size_m, dtype=float)
        outside = np.any((self.points_m < 0) | (self.points_m > size), axis=1)
        if avoid is not None:
            outside |= np.all(np.isclose(self.points_m, np.asarray(avoid, dtype=float)), axis=1)
        if np.any(outside):
            k = int(np.argmax(outside))
            raise PathFileError(self.source, self.lines[k],
                                f"waypoint {self.points_m[k].tolist()} is outside the room "
                                f"{size.tolist()} or at the base station")

    def position(self, seq: int, rate_hz: float) -> np.ndarray:
        """Receiver position [shape=(3,)] of capture ``seq`` at ``rate_hz`` captures per second."""
        pts, n = self.points_m, len(self)
        if self.times_s is None:
            k = seq % n if self.at_end == "loop" else min(seq, n - 1)
            return pts[k].copy()
        times = self.times_s
        t = seq / rate_hz
        end = float(times[-1])
        if end <= 0.0:
            return pts[0].copy()
        t = math.fmod(t, end) if self.at_end == "loop" else min(t, end)
        return np.array([np.interp(t, times, pts[:, i]) for i in range(3)])


def _number(source: str, line: int, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise PathFileError(source, line, f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise PathFileError(source, line, f"{text!r} is not a finite number")
    return v


def parse_path(text: str, *, source: str = "<memory>", at_end: AtEnd = "loop",
               plan: bool = False) -> ReceiverPath:
    """Parse the text of a waypoint file (see the module docstring).

    ``plan``: a path on the floor (a person walking), columns ``t_s,x,y`` or
    ``x,y``; its points get z = 0.

    Raises :class:`PathFileError` naming ``source`` and the line for: a wrong
    header, a wrong number of columns, a non-numeric or non-finite value, times
    that do not strictly increase, or no waypoint at all.
    """
    headers = _PLAN_HEADERS if plan else _HEADERS
    spatial = "x,y" if plan else "x,y,z"
    n_sp = 2 if plan else 3
    timed: bool | None = None
    rows: list[list[float]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        fields = [f.strip() for f in body.split(",")]
        if not rows and timed is None and fields and not _looks_numeric(fields[0]):
            key = tuple(f.lower() for f in fields)
            if key not in headers:
                raise PathFileError(source, lineno,
                                    f"header must be 't_s,{spatial}' or '{spatial}', got {body!r}")
            timed = headers[key]
            continue
        if timed is None:
            if len(fields) not in (n_sp, n_sp + 1):
                raise PathFileError(source, lineno,
                                    f"expected {n_sp} ({spatial}) or {n_sp + 1} (t_s,{spatial}) "
                                    f"columns, got {len(fields)}")
            timed = len(fields) == n_sp + 1
        want = n_sp + 1 if timed else n_sp
        if len(fields) != want:
            names = f"t_s,{spatial}" if timed else spatial
            raise PathFileError(source, lineno, f"expected {want} columns ({names}), got {len(fields)}")
        values = [_number(source, lineno, f) for f in fields]
        if timed and rows and not values[0] > rows[-1][0]:
            raise PathFileError(source, lineno,
                                f"t_s must increase strictly: {values[0]} after {rows[-1][0]}")
        rows.append(values)
        lines.append(lineno)
    if not rows:
        raise PathFileError(source, None, "no waypoints")
    arr = np.asarray(rows, dtype=float)
    if timed:
        times = arr[:, 0] - arr[0, 0]
        points = arr[:, 1:]
    else:
        times, points = None, arr
    if plan:
        points = np.column_stack([points, np.zeros(len(points))])
    return ReceiverPath(np.ascontiguousarray(points), times, tuple(lines), source).with_at_end(at_end)


def _looks_numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def load_path(path: str | os.PathLike[str], *, at_end: AtEnd = "loop",
              plan: bool = False) -> ReceiverPath:
    """Read and parse a waypoint file (``plan``: x, y only); :class:`PathFileError` if
    unreadable or invalid."""
    name = os.fspath(path)
    try:
        with open(name, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise PathFileError(name, None, f"cannot read: {reason}") from None
    return parse_path(text, source=name, at_end=at_end, plan=plan)
