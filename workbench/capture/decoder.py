"""Incremental decoder of the capture wire format.

One :class:`StreamDecoder` serves files, live ports and emulators: feed it
chunks of any size (one byte or megabytes) and it returns the frames completed
by each chunk. It never raises on the content of a chunk; damaged input is
skipped and counted in :class:`DecodeStats`.

Recovery rules:

* A frame ends at the next ``0x00``. Whatever lies between two delimiters is one
  candidate frame; if it does not COBS-decode, or is rejected by
  :func:`~.frame.parse_frame`, its bytes are skipped and decoding resumes right
  after its delimiter. Garbage therefore costs at most the frame it touches.
* A candidate longer than ``max_frame_bytes`` (encoded) is dropped as soon as it
  exceeds the cap: the decoder discards bytes until the next ``0x00`` and counts
  one oversize frame, so memory stays bounded on endless garbage.
* A stray ``0x00`` (an empty candidate) is skipped without counting an error.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Final

from cobs import cobs

from ..errors import ParameterError
from .errors import RecordingError
from .frame import (
    CRC_SIZE,
    HEADER_SIZE,
    CaptureFrame,
    Frame,
    FrameFault,
    max_encoded_size,
    parse_frame,
)

__all__ = ["DEFAULT_MAX_FRAME_BYTES", "DecodeStats", "StreamDecoder", "decode_bytes",
           "read_usig"]

#: Encoded size of a capture of 1 s at 250 kHz (250,000 int16 samples), the
#: default cap: 500,036 decoded bytes, 502,005 with worst-case COBS overhead
#: (a version-2 frame's 20 header bytes more fit within the COBS allowance).
DEFAULT_MAX_FRAME_BYTES: Final = max_encoded_size(HEADER_SIZE + 2 * 250_000 + CRC_SIZE)

_SEQ_MOD: Final = 2**32
_HALF: Final = 2**31


@dataclass(frozen=True)
class DecodeStats:
    """Counters of a decoder; a snapshot, cumulative since the decoder was made.

    Invariant: ``bytes_total == bytes_accepted + bytes_skipped + bytes_buffered``.

    ``framing_errors`` counts candidates that are not a frame at all or whose
    header is wrong (bad COBS, too short, bad magic, version, header size, kind,
    length or sample format); ``crc_errors`` those with a good magic but a bad
    CRC; ``payload_errors`` annotations whose payload is not a JSON object.
    ``seq_gaps`` counts the captures missing from the capture sequence numbers
    (each missing seq once); a sequence that goes backwards or repeats (a device
    restart, a looped replay) is a ``seq_resets`` instead.
    """

    frames: int = 0
    captures: int = 0
    annotations: int = 0
    bytes_total: int = 0
    bytes_accepted: int = 0
    bytes_skipped: int = 0
    bytes_buffered: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    payload_errors: int = 0
    oversize_frames: int = 0
    truncated_frames: int = 0
    seq_gaps: int = 0
    seq_resets: int = 0

    @property
    def errors(self) -> int:
        """All rejected frames: CRC, framing, payload, oversize and truncated."""
        return (
            self.crc_errors
            + self.framing_errors
            + self.payload_errors
            + self.oversize_frames
            + self.truncated_frames
        )


class StreamDecoder:
    """Decode a byte stream of frames fed in arbitrary chunks.

    ``max_frame_bytes`` caps the encoded size of one frame (without its
    delimiter); ``None`` means :data:`DEFAULT_MAX_FRAME_BYTES`. The buffer of a
    partial frame never exceeds it (:attr:`buffered`).
    """

    def __init__(self, *, max_frame_bytes: int | None = None) -> None:
        if max_frame_bytes is None:
            max_frame_bytes = DEFAULT_MAX_FRAME_BYTES
        if isinstance(max_frame_bytes, bool) or not isinstance(max_frame_bytes, int):
            raise ParameterError(f"max_frame_bytes must be an int, got {max_frame_bytes!r}")
        minimum = max_encoded_size(HEADER_SIZE + CRC_SIZE)
        if max_frame_bytes < minimum:
            raise ParameterError(f"max_frame_bytes must be >= {minimum}, got {max_frame_bytes}")
        self._max = max_frame_bytes
        self._buf = bytearray()
        self._discarding = False  # inside an oversize candidate: drop until 0x00
        self._last_seq: int | None = None
        self._n = dict.fromkeys(DecodeStats.__dataclass_fields__, 0)

    @property
    def max_frame_bytes(self) -> int:
        return self._max

    @property
    def buffered(self) -> int:
        """Bytes of the partial frame held until its delimiter arrives."""
        return len(self._buf)

    @property
    def stats(self) -> DecodeStats:
        """A snapshot of the counters."""
        return DecodeStats(**{**self._n, "bytes_buffered": len(self._buf)})

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Frame]:
        """Decode ``chunk`` and return the frames it completes, in stream order."""
        data = bytes(chunk)
        n = self._n
        n["bytes_total"] += len(data)
        out: list[Frame] = []
        pos = 0
        end = len(data)
        buf = self._buf
        while pos < end:
            idx = data.find(0, pos)
            if idx < 0:
                rest = end - pos
                if self._discarding:
                    n["bytes_skipped"] += rest
                elif len(buf) + rest > self._max:
                    n["oversize_frames"] += 1
                    n["bytes_skipped"] += len(buf) + rest
                    buf.clear()
                    self._discarding = True
                else:
                    buf += data[pos:]
                break
            if self._discarding:
                n["bytes_skipped"] += idx - pos + 1
                self._discarding = False
            elif len(buf) + idx - pos > self._max:
                n["oversize_frames"] += 1
                n["bytes_skipped"] += len(buf) + idx - pos + 1
                buf.clear()
            else:
                if buf:
                    buf += data[pos:idx]
                    candidate = bytes(buf)
                    buf.clear()
                else:
                    candidate = data[pos:idx]
                frame = self._candidate(candidate)
                if frame is not None:
                    out.append(frame)
            pos = idx + 1
        return out

    def reset(self) -> None:
        """Drop a partial frame (the link broke); counts it as truncated.

        Statistics and sequence tracking are kept, so captures lost while a
        port was away show up as ``seq_gaps``.
        """
        if self._buf:
            self._n["truncated_frames"] += 1
            self._n["bytes_skipped"] += len(self._buf)
            self._buf.clear()
        self._discarding = False

    def finish(self) -> None:
        """End of stream: a partial frame left in the buffer counts as truncated."""
        self.reset()

    # ------------------------------------------------------------------ internals

    def _candidate(self, encoded: bytes) -> Frame | None:
        n = self._n
        size = len(encoded) + 1  # with its delimiter
        if not encoded:  # a stray delimiter: not an error
            n["bytes_skipped"] += 1
            return None
        try:
            raw = cobs.decode(encoded)
        except cobs.DecodeError:
            n["framing_errors"] += 1
            n["bytes_skipped"] += size
            return None
        result = parse_frame(raw)
        if isinstance(result, FrameFault):
            if result is FrameFault.CRC:
                n["crc_errors"] += 1
            elif result is FrameFault.PAYLOAD:
                n["payload_errors"] += 1
            else:
                n["framing_errors"] += 1
            n["bytes_skipped"] += size
            return None
        n["frames"] += 1
        n["bytes_accepted"] += size
        if isinstance(result, CaptureFrame):
            n["captures"] += 1
            self._track_seq(result.seq)
        else:
            n["annotations"] += 1
        return result

    def _track_seq(self, seq: int) -> None:
        last = self._last_seq
        self._last_seq = seq
        if last is None:
            return
        step = (seq - last) % _SEQ_MOD
        if 0 < step < _HALF:
            self._n["seq_gaps"] += step - 1
        else:
            self._n["seq_resets"] += 1


# --------------------------------------------------------------------------- whole buffers


def decode_bytes(
    data: bytes | bytearray | memoryview, *, max_frame_bytes: int | None = None
) -> tuple[list[Frame], DecodeStats]:
    """Decode a whole buffer (e.g. a recording) into frames and statistics.

    Exactly :class:`StreamDecoder` fed once and finished: damaged frames are
    skipped and counted, a partial frame at the end counts as truncated. Never
    raises on the content of ``data``.
    """
    dec = StreamDecoder(max_frame_bytes=max_frame_bytes)
    frames = dec.feed(data)
    dec.finish()
    return frames, dec.stats


def read_usig(
    path: str | os.PathLike[str], *, max_frame_bytes: int | None = None
) -> tuple[list[Frame], DecodeStats]:
    """Decode a ``.usig`` recording. Raises :class:`RecordingError` if unreadable."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        reason = exc.strerror or exc
        raise RecordingError(f"cannot read recording {os.fspath(path)!r}: {reason}") from None
    return decode_bytes(data, max_frame_bytes=max_frame_bytes)
