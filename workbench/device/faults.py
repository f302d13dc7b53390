"""Fault injection for the emulated device: damaged bytes, garbage, stalls, disconnects.

Byte faults damage one frame each and never touch its ``0x00`` delimiter, so
a fault costs exactly the frame it hits (the decoder resynchronises at the
delimiter); garbage is inserted between frames and ends with a ``0x00`` of its
own, so it costs nothing but itself. Everything is drawn from one seeded
generator: the same seed gives the same faults at the same places.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import EmulatorError

__all__ = ["FaultConfig", "FaultCounts", "FaultInjector"]

#: Longest garbage burst, bytes (its terminating 0x00 included).
MAX_GARBAGE = 64


def _probability(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EmulatorError(f"{name} must be a probability, got {value!r}")
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise EmulatorError(f"{name} must be a probability in [0, 1], got {value}")
    return float(value)


def _every(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise EmulatorError(f"{name} must be a non-negative int (0: never), got {value!r}")
    return value


def _seconds(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EmulatorError(f"{name} must be a number of seconds, got {value!r}")
    if not (math.isfinite(value) and 0.0 <= value <= 3600.0):
        raise EmulatorError(f"{name} must be in [0, 3600] seconds, got {value}")
    return float(value)


@dataclass(frozen=True)
class FaultConfig:
    """What to break, and how often.

    drop_bytes, flip_bits : probability, per frame, of losing one random byte /
        flipping one random bit of it. garbage : probability, per capture, of a
        burst of 1..64 random bytes before its annotation. stall_every /
        disconnect_every : every N-th capture (0: never) the link stalls for
        ``stall_s`` seconds in the middle of that capture's bytes / the device
        disappears for ``disconnect_s`` seconds after it.
    """

    drop_bytes: float = 0.0
    flip_bits: float = 0.0
    garbage: float = 0.0
    stall_every: int = 0
    stall_s: float = 0.0
    disconnect_every: int = 0
    disconnect_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("drop_bytes", "flip_bits", "garbage"):
            _probability(name, getattr(self, name))
        for name in ("stall_every", "disconnect_every"):
            _every(name, getattr(self, name))
        for name in ("stall_s", "disconnect_s"):
            _seconds(name, getattr(self, name))

    @property
    def byte_faults(self) -> bool:
        return self.drop_bytes > 0 or self.flip_bits > 0 or self.garbage > 0


@dataclass
class FaultCounts:
    """What the injector did (a plain record, owned by one injector)."""

    damaged_frames: int = 0
    dropped_bytes: int = 0
    flipped_bits: int = 0
    garbage_bursts: int = 0
    garbage_bytes: int = 0


class FaultInjector:
    """Applies the byte faults of a :class:`FaultConfig` to the frames of one capture."""

    def __init__(self, config: FaultConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self.counts = FaultCounts()

    def apply(self, frames: Sequence[bytes]) -> bytes:
        """The wire bytes of ``frames`` (each ending in 0x00) with faults injected.

        The counts of what was done are added to :attr:`counts`.
        """
        cfg, rng, counts = self.config, self._rng, self.counts
        if not cfg.byte_faults:
            return b"".join(frames)
        out = bytearray()
        if cfg.garbage > 0 and rng.random() < cfg.garbage:
            n = int(rng.integers(1, MAX_GARBAGE))
            out += rng.integers(0, 256, size=n, dtype=np.uint8).tobytes() + b"\x00"
            counts.garbage_bursts += 1
            counts.garbage_bytes += n + 1
        for frame in frames:
            body = bytearray(frame[:-1])  # spare the delimiter
            damaged = False
            if cfg.flip_bits > 0 and body and rng.random() < cfg.flip_bits:
                k = int(rng.integers(len(body)))
                body[k] ^= 1 << int(rng.integers(8))
                counts.flipped_bits += 1
                damaged = True
            if cfg.drop_bytes > 0 and body and rng.random() < cfg.drop_bytes:
                del body[int(rng.integers(len(body)))]
                counts.dropped_bytes += 1
                damaged = True
            counts.damaged_frames += damaged
            out += body
            out += frame[-1:]
        return bytes(out)

    def stall_due(self, made: int) -> bool:
        """Whether the ``made``-th capture (1-based) is followed by a stall."""
        every = self.config.stall_every
        return every > 0 and self.config.stall_s > 0 and made % every == 0

    def disconnect_due(self, made: int) -> bool:
        """Whether the device disappears after the ``made``-th capture (1-based)."""
        every = self.config.disconnect_every
        return every > 0 and made % every == 0
