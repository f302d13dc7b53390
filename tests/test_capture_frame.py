"""The capture wire format, version 1: round trips, hand-checked bytes, rejects."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from cobs import cobs

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    FrameError,
    RecordingError,
    decode_bytes,
    encode_annotation,
    encode_capture,
    encode_frame,
    read_usig,
)
from workbench.errors import WorkbenchError


def capture(seq: int = 7, n: int = 5, **kw: object) -> CaptureFrame:
    samples = (np.arange(n, dtype=np.int64) * 1000 - 2000).astype(np.int16)
    opts: dict = {"sample_rate_hz": 250_000, "t0_ns": 1_200_000, "samples": samples}
    opts.update(kw)
    return CaptureFrame(seq=seq, **opts)


def raw_frame(
    *,
    magic: bytes = b"USIG",
    version: int = 1,
    kind: int = 1,
    header_size: int = 32,
    seq: int = 1,
    rate: int = 250_000,
    t0: int = 0,
    n: int | None = None,
    bits: int = 12,
    fmt: int = 1,
    temp: int = -32768,
    hum: int = 65535,
    payload: bytes = b"\x01\x00\x02\x00",
    header_extra: bytes = b"",
    crc: int | None = None,
) -> bytes:
    """Build an encoded frame field by field, independently of the encoder."""
    if n is None:
        n = len(payload) // 2 if kind == 1 else len(payload)
    header = struct.pack(
        "<4sBBHIIiIBBhHH", magic, version, kind, header_size, seq, rate, t0, n, bits, fmt,
        temp, hum, 0,
    )  # fmt: skip
    body = header + header_extra + payload
    crc = zlib.crc32(body) if crc is None else crc
    return cobs.encode(body + crc.to_bytes(4, "little")) + b"\x00"


# ----------------------------------------------------------------- round trips


def test_capture_round_trip() -> None:
    frame = capture(temperature_c=21.5, humidity_pct=43.21, adc_bits=10)
    frames, stats = decode_bytes(encode_capture(frame))
    assert frames == [frame]
    got = frames[0]
    assert isinstance(got, CaptureFrame)
    assert got.samples.dtype == np.int16 and got.samples.shape == (5,)
    assert got.temperature_c == 21.5 and got.humidity_pct == 43.21
    assert stats.frames == stats.captures == 1 and stats.errors == 0


def test_annotation_round_trip_with_unicode() -> None:
    ann = AnnotationFrame(seq=12, data={"seq": 12, "truth_m": [2.6, 1.7, 1.27], "note": "Büro"})
    frames, stats = decode_bytes(encode_frame(ann))
    assert frames == [ann]
    assert stats.annotations == 1


def test_not_measured_and_extremes() -> None:
    frame = capture(
        seq=2**32 - 1, sample_rate_hz=2**32 - 1, t0_ns=-(2**31), temperature_c=-327.67,
        humidity_pct=0.0, samples=np.array([-32768, 32767, 0], dtype=np.int32),
    )  # fmt: skip
    (got,), _ = decode_bytes(encode_capture(frame))
    assert got == frame
    (got,), _ = decode_bytes(encode_capture(capture()))
    assert isinstance(got, CaptureFrame)
    assert got.temperature_c is None and got.humidity_pct is None


def test_empty_capture_and_decoded_samples_read_only() -> None:
    (got,), _ = decode_bytes(encode_capture(capture(n=0)))
    assert isinstance(got, CaptureFrame) and got.n == 0
    (got,), _ = decode_bytes(encode_capture(capture(n=3)))
    assert isinstance(got, CaptureFrame)
    with pytest.raises(ValueError):
        got.samples[0] = 1


def test_wire_bytes_have_no_zero_and_one_delimiter() -> None:
    wire = encode_capture(capture(samples=np.zeros(600, dtype=np.int16)))
    assert wire.endswith(b"\x00") and wire.count(0) == 1


# ----------------------------------------------------------------- hand-checked bytes


def test_header_bytes_against_the_table() -> None:
    frame = CaptureFrame(
        seq=0x01020304, sample_rate_hz=250_000, t0_ns=-5,
        samples=np.array([1, -2, 0x1234], dtype=np.int16), adc_bits=12, temperature_c=21.5,
    )  # fmt: skip
    wire = encode_capture(frame)
    raw = cobs.decode(wire[:-1])
    expected_header = bytes.fromhex(
        "55534947"  # 0  magic "USIG"
        "01"  # 4  version
        "01"  # 5  kind = capture
        "2000"  # 6  header_size = 32
        "04030201"  # 8  seq
        "90d00300"  # 12 sample rate 250,000 = 0x0003d090
        "fbffffff"  # 16 t0_ns = -5
        "03000000"  # 20 n = 3
        "0c"  # 24 adc bits
        "01"  # 25 sample format int16 LE
        "6608"  # 26 temperature 2150 centi-degC
        "ffff"  # 28 humidity not measured
        "0000"  # 30 reserved
    )
    assert raw[:32] == expected_header
    assert raw[32:38] == bytes.fromhex("0100feff3412")
    assert raw[38:] == zlib.crc32(raw[:38]).to_bytes(4, "little")
    assert len(raw) == 42


def test_annotation_header_and_payload_bytes() -> None:
    wire = encode_annotation(AnnotationFrame(seq=5, data={"seq": 5}))
    raw = cobs.decode(wire[:-1])
    payload = b'{"seq":5}'
    assert raw[:12] == b"USIG\x01\x02\x20\x00\x05\x00\x00\x00"
    assert raw[20:24] == len(payload).to_bytes(4, "little")
    assert raw[26:28] == b"\x00\x80" and raw[28:30] == b"\xff\xff"
    assert raw[32:-4] == payload


def test_independent_builder_agrees_with_encoder() -> None:
    frame = capture(seq=1, t0_ns=0, n=2, samples=np.array([1, 2], dtype=np.int16))
    assert raw_frame() == encode_capture(frame)


# ----------------------------------------------------------------- rejected frames


@pytest.mark.parametrize(
    ("wire", "counter"),
    [
        (raw_frame(crc=0), "crc_errors"),
        (raw_frame(magic=b"USIH"), "framing_errors"),
        (raw_frame(version=2), "framing_errors"),
        (raw_frame(version=0), "framing_errors"),
        (raw_frame(header_size=31), "framing_errors"),
        (raw_frame(n=3), "framing_errors"),  # n disagrees with the length
        (raw_frame(kind=3), "framing_errors"),
        (raw_frame(fmt=2), "framing_errors"),
        (b"USIG\x00", "framing_errors"),  # too short
        (b"\x05ab\x00", "framing_errors"),  # bad COBS: code overruns
        (raw_frame(kind=2, payload=b"[1, 2]"), "payload_errors"),  # not an object
        (raw_frame(kind=2, payload=b"{bad"), "payload_errors"),
        (raw_frame(kind=2, payload=b"\xff\xfe"), "payload_errors"),  # not UTF-8
        (raw_frame(kind=2, payload=b"[" * 100_000), "payload_errors"),  # too deep
    ],
)
def test_bad_frame_is_skipped_and_counted(wire: bytes, counter: str) -> None:
    good = encode_capture(capture(seq=9))
    frames, stats = decode_bytes(good + wire + good)
    assert [f.seq for f in frames] == [9, 9]
    assert getattr(stats, counter) == 1
    assert stats.errors == 1
    assert stats.bytes_skipped == len(wire)
    assert stats.bytes_total == stats.bytes_accepted + stats.bytes_skipped + stats.bytes_buffered


def test_future_header_size_is_skipped_to() -> None:
    payload = np.array([5, -6, 7], dtype="<i2").tobytes()
    # header_extra is the (unknown) header growth: header_size - 32 bytes
    wire = raw_frame(header_size=40, header_extra=b"new-fld!", payload=payload, seq=4)
    (got,), stats = decode_bytes(wire)
    assert isinstance(got, CaptureFrame)
    assert got.seq == 4 and list(got.samples) == [5, -6, 7]
    assert stats.errors == 0
    ann = raw_frame(kind=2, header_size=36, header_extra=b"abcd", payload=b'{"k": 1}')
    (got_ann,), _ = decode_bytes(ann)
    assert got_ann == AnnotationFrame(seq=1, data={"k": 1})


def test_reserved_field_is_ignored() -> None:
    header = bytearray(cobs.decode(raw_frame()[:-1])[:-4])
    header[30:32] = b"\x01\x02"
    body = bytes(header)
    wire = cobs.encode(body + zlib.crc32(body).to_bytes(4, "little")) + b"\x00"
    (got,), _ = decode_bytes(wire)
    assert got.seq == 1


# ----------------------------------------------------------------- encoder validation


@pytest.mark.parametrize(
    "kw",
    [
        {"seq": -1},
        {"seq": 2**32},
        {"seq": 1.0},
        {"seq": True},
        {"sample_rate_hz": 0},
        {"sample_rate_hz": 2**32},
        {"t0_ns": 2**31},
        {"adc_bits": 0},
        {"adc_bits": 17},
        {"samples": np.zeros((2, 2), dtype=np.int16)},
        {"samples": np.array([0.0, 1.0])},
        {"samples": np.array([32768])},
        {"samples": np.array([-32769])},
        {"samples": np.int16(3)},
        {"temperature_c": 400.0},
        {"temperature_c": float("nan")},
        {"temperature_c": "20"},
        {"humidity_pct": -1.0},
        {"humidity_pct": 700.0},
    ],
)
def test_encode_capture_rejects(kw: dict) -> None:
    frame = capture(**kw) if "seq" not in kw else capture(seq=kw.pop("seq"), **kw)
    with pytest.raises(FrameError) as info:
        encode_capture(frame)
    assert isinstance(info.value, WorkbenchError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "ann",
    [
        AnnotationFrame(seq=-1, data={}),
        AnnotationFrame(seq=1, data={"x": float("nan")}),
        AnnotationFrame(seq=1, data={"x": object()}),
        AnnotationFrame(seq=1, data=[1, 2]),  # type: ignore[arg-type]
        AnnotationFrame(seq=1, data={"seq": 2}),
    ],
)
def test_encode_annotation_rejects(ann: AnnotationFrame) -> None:
    with pytest.raises(FrameError):
        encode_annotation(ann)


def test_encode_frame_rejects_other_types() -> None:
    with pytest.raises(FrameError):
        encode_frame("frame")  # type: ignore[arg-type]
    with pytest.raises(FrameError):
        encode_capture(AnnotationFrame(seq=1))  # type: ignore[arg-type]


# ----------------------------------------------------------------- files


def test_read_usig(tmp_path: Path) -> None:
    path = tmp_path / "rec.usig"
    frames = [capture(seq=i) for i in range(3)]
    path.write_bytes(b"".join(encode_frame(f) for f in frames) + b"\x11\x22")
    got, stats = read_usig(path)
    assert got == frames
    assert stats.truncated_frames == 1 and stats.bytes_skipped == 2
    with pytest.raises(RecordingError, match="cannot read"):
        read_usig(tmp_path / "missing.usig")


def test_annotation_json_is_compact_utf8() -> None:
    wire = encode_annotation(AnnotationFrame(seq=1, data={"a": "é"}))
    raw = cobs.decode(wire[:-1])
    assert json.loads(raw[32:-4].decode("utf-8")) == {"a": "é"}
    assert raw[32:-4] == '{"a":"é"}'.encode()
