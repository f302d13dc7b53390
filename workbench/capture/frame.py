"""The capture wire format, versions 1 and 2: frames, their encoders and their parser.

A byte stream is a sequence of frames, each COBS-encoded and followed by one
``0x00`` byte. A decoded frame is a little-endian header (32 bytes in version
1; version 2 appends a 20-byte extension with the device's IMU orientation), a
payload and a CRC-32 (``zlib.crc32`` of header + payload, u32 LE). See
``docs/capture-format.md`` for the tables; :data:`HEADER` and :data:`EXTENSION`
are the same layouts as :mod:`struct` formats.

A capture without an orientation is written as version 1, byte for byte as
before, so old readers keep reading it; one with an orientation is written as
version 2. The parser reads both.

This module knows bytes and frames, nothing of physics (the quaternion is
carried, not interpreted). Decoding a stream (delimiters, resynchronisation,
statistics) is :class:`~.decoder.StreamDecoder`, which builds on this module;
:func:`~.decoder.decode_bytes` and :func:`~.decoder.read_usig` are its
whole-buffer shortcuts.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Final, TypeAlias

import numpy as np
from cobs import cobs

from .errors import FrameError

__all__ = [
    "MAGIC",
    "VERSION",
    "VERSIONS",
    "HEADER_SIZE",
    "HEADER_SIZE_V2",
    "EXTENSION",
    "EXT_ORIENTATION",
    "CRC_SIZE",
    "KIND_CAPTURE",
    "KIND_ANNOTATION",
    "SAMPLE_FORMAT_INT16",
    "TEMPERATURE_NOT_MEASURED",
    "HUMIDITY_NOT_MEASURED",
    "HEADER",
    "ImuOrientation",
    "CaptureFrame",
    "AnnotationFrame",
    "Frame",
    "FrameFault",
    "encode_capture",
    "encode_annotation",
    "encode_frame",
    "parse_frame",
    "max_encoded_size",
]

MAGIC: Final = b"USIG"
#: The version of a frame without extension fields (what a v1 reader reads).
VERSION: Final = 1
#: The versions the parser reads: 1, and 2 (the IMU orientation extension).
VERSIONS: Final = (1, 2)
HEADER_SIZE: Final = 32
#: Smallest header of a version-2 frame: the v1 header plus :data:`EXTENSION`.
HEADER_SIZE_V2: Final = 52
#: Bit 0 of the extension's flags: the orientation fields are valid.
EXT_ORIENTATION: Final = 1
#: Largest orientation accuracy, centi-degrees (180 deg: nothing known).
ACCURACY_MAX_CENTIDEG: Final = 18000
CRC_SIZE: Final = 4
KIND_CAPTURE: Final = 1
KIND_ANNOTATION: Final = 2
SAMPLE_FORMAT_INT16: Final = 1
TEMPERATURE_NOT_MEASURED: Final = -32768
HUMIDITY_NOT_MEASURED: Final = 65535

#: magic, version, kind, header_size, seq, sample_rate_hz, t0_ns, n, adc_bits,
#: sample_format, temperature (centi-degC), humidity (centi-percent), reserved.
HEADER: Final = struct.Struct("<4sBBHIIiIBBhHH")
#: Version-2 extension at offset 32: flags (u16), accuracy (u16, centi-degrees),
#: quaternion w, x, y, z (4 x f32) rotating device coordinates into room
#: coordinates.
EXTENSION: Final = struct.Struct("<HH4f")
_F32_MAX: Final = float(np.finfo(np.float32).max)

_U32_MAX: Final = 2**32 - 1
_I32_MIN: Final = -(2**31)
_I32_MAX: Final = 2**31 - 1
_MIN_FRAME: Final = HEADER_SIZE + CRC_SIZE


def max_encoded_size(decoded_size: int) -> int:
    """Largest COBS encoding of ``decoded_size`` bytes, without the delimiter.

    COBS adds one code byte per started block of 254 data bytes (and one for an
    empty input): ``n + n // 254 + 1`` bytes at most.
    """
    return decoded_size + decoded_size // 254 + 1


@dataclass(frozen=True)
class ImuOrientation:
    """The device's orientation from its inertial/gravity sensors (paper section 4.4, option 3).

    ``quaternion`` is ``(w, x, y, z)``, the rotation from the device's own
    coordinates into the room's; the receiving transducer points along the
    device's +z axis, so the receiver axis is the quaternion applied to
    ``(0, 0, 1)``. It need not be exactly unit length (readers normalise; the
    format stores it as four f32). ``accuracy_deg`` is the device's 1-sigma
    statement of how far that axis may be off, in degrees (0 to 180, stored in
    hundredths). The capture layer carries these numbers and checks their
    ranges; it does not interpret them.
    """

    quaternion: tuple[float, float, float, float]
    accuracy_deg: float


@dataclass(frozen=True, eq=False)
class CaptureFrame:
    """One capture: ``n`` ADC samples starting ``t0_ns`` after the emission.

    ``samples`` is ``np.ndarray [shape=(n,), dtype=int16]``; frames returned by
    the decoder hold a read-only view of the received bytes. ``temperature_c``
    (degC) and ``humidity_pct`` (percent) are ``None`` when not measured;
    ``orientation`` is ``None`` unless the device sent one (a version-2 frame).
    Equality compares every field, the samples element-wise.
    """

    seq: int
    sample_rate_hz: int
    t0_ns: int
    samples: np.ndarray
    adc_bits: int = 12
    temperature_c: float | None = None
    humidity_pct: float | None = None
    orientation: ImuOrientation | None = None

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(np.shape(self.samples)[0]) if np.ndim(self.samples) else 0

    @property
    def duration_s(self) -> float:
        """Length of the capture in seconds (``n / sample_rate_hz``)."""
        return self.n / self.sample_rate_hz

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CaptureFrame):
            return NotImplemented
        return (
            self.seq == other.seq
            and self.sample_rate_hz == other.sample_rate_hz
            and self.t0_ns == other.t0_ns
            and self.adc_bits == other.adc_bits
            and self.temperature_c == other.temperature_c
            and self.humidity_pct == other.humidity_pct
            and self.orientation == other.orientation
            and np.array_equal(self.samples, other.samples)
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class AnnotationFrame:
    """Side information about the capture ``seq``, as a JSON object.

    E.g. ``{"seq": 12, "truth_m": [2.60, 1.70, 1.27]}``: the true receiver
    position in metres, when known.
    """

    seq: int
    data: dict[str, Any] = field(default_factory=dict)

    __hash__ = None  # type: ignore[assignment]


Frame: TypeAlias = CaptureFrame | AnnotationFrame


class FrameFault(Enum):
    """Why :func:`parse_frame` rejected a decoded frame."""

    LENGTH = "length"  # shorter than header + CRC, or n disagrees with the size
    MAGIC = "magic"
    CRC = "crc"
    VERSION = "version"
    HEADER_SIZE = "header_size"  # header_size < 32 (< 52 in version 2)
    ORIENTATION = "orientation"  # v2 orientation not finite, zero, or accuracy > 180 deg
    KIND = "kind"
    SAMPLE_FORMAT = "sample_format"
    PAYLOAD = "payload"  # annotation is not UTF-8 JSON of an object


# --------------------------------------------------------------------------- encoding


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise FrameError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if not lo <= v <= hi:
        raise FrameError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def _centi(name: str, value: float | None, lo: int, hi: int, missing: int) -> int:
    """``value`` in hundredths, checked against the field range [lo, hi]."""
    if value is None:
        return missing
    if isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise FrameError(f"{name} must be a number or None, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise FrameError(f"{name} must be finite, got {v}")
    c = round(v * 100)
    if not lo <= c <= hi:
        raise FrameError(f"{name} must be in [{lo / 100}, {hi / 100}], got {v}")
    return c


def _check_samples(samples: object) -> np.ndarray:
    arr = np.asarray(samples)
    if arr.ndim != 1:
        raise FrameError(f"samples must be 1-D, got shape {arr.shape}")
    if arr.dtype.kind not in "iu":
        raise FrameError(
            f"samples must be integers (got dtype {arr.dtype}); quantise and cast explicitly"
        )
    if arr.size and (int(arr.min()) < -32768 or int(arr.max()) > 32767):
        raise FrameError(f"samples must fit int16, got range [{int(arr.min())}, {int(arr.max())}]")
    return arr.astype("<i2", copy=False)


def _finish(header: bytes, payload: bytes) -> bytes:
    body = header + payload
    crc = zlib.crc32(body).to_bytes(4, "little")
    return cobs.encode(body + crc) + b"\x00"


def encode_capture(frame: CaptureFrame) -> bytes:
    """The wire bytes of a capture: COBS-encoded, with the trailing ``0x00``.

    Raises :class:`FrameError` (a ``ValueError``) if a field does not fit the
    format: ``seq`` not u32, ``sample_rate_hz`` not in [1, 2**32 - 1], ``t0_ns``
    not i32, ``adc_bits`` not in [1, 16], samples not 1-D integers within int16,
    temperature outside [-327.67, 327.67] degC or humidity outside [0, 655.34] %.
    """
    if not isinstance(frame, CaptureFrame):
        raise FrameError(f"expected a CaptureFrame, got {type(frame).__name__}")
    seq = _check_int("seq", frame.seq, 0, _U32_MAX)
    rate = _check_int("sample_rate_hz", frame.sample_rate_hz, 1, _U32_MAX)
    t0 = _check_int("t0_ns", frame.t0_ns, _I32_MIN, _I32_MAX)
    bits = _check_int("adc_bits", frame.adc_bits, 1, 16)
    temp = _centi("temperature_c", frame.temperature_c, -32767, 32767, TEMPERATURE_NOT_MEASURED)
    hum = _centi("humidity_pct", frame.humidity_pct, 0, 65534, HUMIDITY_NOT_MEASURED)
    samples = _check_samples(frame.samples)
    ext = b"" if frame.orientation is None else _pack_orientation(frame.orientation)
    version, size = (VERSION, HEADER_SIZE) if not ext else (2, HEADER_SIZE_V2)
    header = HEADER.pack(
        MAGIC, version, KIND_CAPTURE, size, seq, rate, t0, samples.size,
        bits, SAMPLE_FORMAT_INT16, temp, hum, 0,
    )  # fmt: skip
    return _finish(header + ext, samples.tobytes())


def _pack_orientation(o: object) -> bytes:
    """The version-2 extension of an :class:`ImuOrientation` (validated)."""
    if not isinstance(o, ImuOrientation):
        raise FrameError(f"orientation must be an ImuOrientation or None, got {type(o).__name__}")
    q = o.quaternion
    if (not isinstance(q, tuple | list) or len(q) != 4
            or any(isinstance(c, bool) or not isinstance(c, int | float | np.number) for c in q)):
        raise FrameError(f"orientation quaternion must be 4 numbers (w, x, y, z), got {q!r}")
    qf = [float(c) for c in q]
    if not all(math.isfinite(c) and abs(c) <= _F32_MAX for c in qf):
        raise FrameError(f"orientation quaternion must be finite f32 numbers, got {qf}")
    norm = math.sqrt(sum(c * c for c in qf))
    if not 0.5 <= norm <= 2.0:
        raise FrameError(f"orientation quaternion must be near unit length (0.5 ... 2), "
                         f"got norm {norm:.6g}")
    acc = _centi("orientation accuracy_deg", o.accuracy_deg, 0, ACCURACY_MAX_CENTIDEG, -1)
    return EXTENSION.pack(EXT_ORIENTATION, acc, *qf)


def _unpack_orientation(raw: bytes) -> ImuOrientation | None | FrameFault:
    """The orientation of a version-2 header, None if its flag is clear, or the fault."""
    flags, acc, w, x, y, z = EXTENSION.unpack_from(raw, HEADER_SIZE)
    if not flags & EXT_ORIENTATION:
        return None
    q = (w, x, y, z)
    norm = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else math.nan
    if not 0.5 <= norm <= 2.0 or acc > ACCURACY_MAX_CENTIDEG:
        return FrameFault.ORIENTATION
    return ImuOrientation(quaternion=q, accuracy_deg=acc / 100)


def encode_annotation(frame: AnnotationFrame) -> bytes:
    """The wire bytes of an annotation (compact UTF-8 JSON payload).

    Raises :class:`FrameError` if ``seq`` is not u32, ``data`` is not a dict
    that JSON can represent (no NaN or infinity), or ``data["seq"]`` exists and
    differs from ``seq``.
    """
    if not isinstance(frame, AnnotationFrame):
        raise FrameError(f"expected an AnnotationFrame, got {type(frame).__name__}")
    seq = _check_int("seq", frame.seq, 0, _U32_MAX)
    if not isinstance(frame.data, dict):
        raise FrameError(f"annotation data must be a dict, got {type(frame.data).__name__}")
    if "seq" in frame.data and frame.data["seq"] != seq:
        raise FrameError(f"annotation data['seq'] = {frame.data['seq']!r} differs from seq {seq}")
    try:
        text = json.dumps(frame.data, ensure_ascii=False, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        raise FrameError(f"annotation data is not JSON-serialisable: {exc}") from None
    payload = text.encode("utf-8")
    if len(payload) > _U32_MAX:
        raise FrameError(f"annotation payload too large: {len(payload)} bytes")
    header = HEADER.pack(
        MAGIC, VERSION, KIND_ANNOTATION, HEADER_SIZE, seq, 0, 0, len(payload),
        0, 0, TEMPERATURE_NOT_MEASURED, HUMIDITY_NOT_MEASURED, 0,
    )  # fmt: skip
    return _finish(header, payload)


def encode_frame(frame: Frame) -> bytes:
    """:func:`encode_capture` or :func:`encode_annotation`, by the type of ``frame``."""
    if isinstance(frame, CaptureFrame):
        return encode_capture(frame)
    if isinstance(frame, AnnotationFrame):
        return encode_annotation(frame)
    raise FrameError(f"expected a CaptureFrame or AnnotationFrame, got {type(frame).__name__}")


# --------------------------------------------------------------------------- parsing


def parse_frame(raw: bytes) -> Frame | FrameFault:
    """Parse one COBS-*decoded* frame (header + payload + CRC).

    Returns the frame, or the :class:`FrameFault` that rejects it. Checks, in
    this order: length >= 36, magic, CRC, version (1 or 2), header_size >= 32
    (>= 52 in version 2), kind, total length against ``n``, sample format,
    the version-2 orientation, annotation JSON. Never raises. A larger
    ``header_size`` is accepted: the payload starts at that offset.
    """
    if len(raw) < _MIN_FRAME:
        return FrameFault.LENGTH
    if raw[:4] != MAGIC:
        return FrameFault.MAGIC
    body_end = len(raw) - CRC_SIZE
    if zlib.crc32(memoryview(raw)[:body_end]) != int.from_bytes(raw[body_end:], "little"):
        return FrameFault.CRC
    (_, version, kind, header_size, seq, rate, t0, n, bits, fmt, temp, hum, _) = HEADER.unpack_from(
        raw
    )
    if version not in VERSIONS:
        return FrameFault.VERSION
    if header_size < (HEADER_SIZE if version == 1 else HEADER_SIZE_V2):
        return FrameFault.HEADER_SIZE
    if header_size > body_end:
        return FrameFault.LENGTH
    if kind == KIND_CAPTURE:
        if body_end - header_size != 2 * n:
            return FrameFault.LENGTH
        if fmt != SAMPLE_FORMAT_INT16:
            return FrameFault.SAMPLE_FORMAT
        orientation = None if version == 1 else _unpack_orientation(raw)
        if isinstance(orientation, FrameFault):
            return orientation
        samples = np.frombuffer(raw, dtype="<i2", count=n, offset=header_size)
        if samples.dtype != np.dtype(np.int16):  # big-endian host: make it native
            samples = samples.astype(np.int16)
            samples.flags.writeable = False
        return CaptureFrame(
            seq=seq,
            sample_rate_hz=rate,
            t0_ns=t0,
            samples=samples,
            adc_bits=bits,
            temperature_c=None if temp == TEMPERATURE_NOT_MEASURED else temp / 100,
            humidity_pct=None if hum == HUMIDITY_NOT_MEASURED else hum / 100,
            orientation=orientation,
        )
    if kind == KIND_ANNOTATION:
        if body_end - header_size != n:
            return FrameFault.LENGTH
        try:
            data = json.loads(raw[header_size:body_end].decode("utf-8"))
        except (ValueError, RecursionError):
            return FrameFault.PAYLOAD
        if not isinstance(data, dict):
            return FrameFault.PAYLOAD
        return AnnotationFrame(seq=seq, data=data)
    return FrameFault.KIND
