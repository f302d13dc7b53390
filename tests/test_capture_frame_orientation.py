"""The capture format's version 2: the IMU orientation extension, and that v1 still reads.

Frames are built field by field with :mod:`struct` here, independently of the
encoder, and the worked examples of docs/capture-format.md are checked byte for
byte.
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.capture import (
    CaptureFrame,
    FrameError,
    ImuOrientation,
    Recorder,
    ReplaySource,
    StreamDecoder,
    decode_bytes,
    encode_capture,
    read_usig,
)
from workbench.capture.frame import FrameFault, parse_frame

DOC = Path(__file__).resolve().parents[1] / "docs" / "capture-format.md"


def v2_raw(*, flags: int = 1, acc: int = 250, quat=(1.0, 0.0, 0.0, 0.0), header_size: int = 52,
           extra: bytes = b"", payload: bytes = b"\x01\x00\xfe\xff\x00\x00",
           version: int = 2) -> bytes:
    """A decoded version-2 capture frame, field by field."""
    head = struct.pack("<4sBBHIIiIBBhHH", b"USIG", version, 1, header_size, 1, 250_000,
                       1_200_000, len(payload) // 2, 12, 1, 2150, 4000, 0)
    ext = struct.pack("<HH4f", flags, acc, *quat)
    body = head + ext + extra + payload
    return body + zlib.crc32(body).to_bytes(4, "little")


def doc_example() -> CaptureFrame:
    # as f32, what the wire holds, so that decoded frames compare equal
    c, s = (float(np.float32(v)) for v in (math.cos(math.radians(15)), math.sin(math.radians(15))))
    q = (c, s, 0.0, 0.0)
    return CaptureFrame(seq=1, sample_rate_hz=250_000, t0_ns=1_200_000,
                        samples=np.array([1, -2, 0], np.int16), adc_bits=12, temperature_c=21.5,
                        humidity_pct=40.0, orientation=ImuOrientation(q, 2.5))


def doc_hex_blocks() -> list[bytes]:
    """The hex dumps of the decoded worked examples in the format document, in order."""
    text = DOC.read_text(encoding="utf-8")
    out = []
    for block in re.findall(r"```\n(.*?)```", text, flags=re.S):
        lines = [ln for ln in block.splitlines() if re.match(r"^[0-9a-f]{2}( |$)", ln)]
        data = b"".join(bytes.fromhex(" ".join(re.findall(r"\b[0-9a-f]{2}\b",
                                                          ln.split("   ")[0])))
                        for ln in lines)
        out.append(data)
    return out


def test_v2_worked_example_matches_the_document_byte_for_byte():
    raw = cobs.decode(encode_capture(doc_example())[:-1])
    assert raw in doc_hex_blocks()
    assert len(raw) == 62 and raw[4] == 2 and struct.unpack_from("<H", raw, 6)[0] == 52


def test_frame_without_orientation_is_still_version_1_byte_for_byte():
    f = doc_example()
    v1 = CaptureFrame(seq=f.seq, sample_rate_hz=f.sample_rate_hz, t0_ns=f.t0_ns,
                      samples=f.samples, adc_bits=12, temperature_c=21.5, humidity_pct=40.0)
    wire = encode_capture(v1)
    # the v1 worked example of the document, as on the wire
    assert wire.hex() == ("0855534947010120020101010490d00304804f1202030101070c016608a00f"
                          "01020103feff010599caef3800")
    frames, stats = decode_bytes(wire)
    assert stats.errors == 0 and frames[0].orientation is None and frames[0] == v1


def test_old_v1_bytes_with_grown_header_still_read():
    """A v1 frame with header_size 40 (unknown growth) reads, without an orientation."""
    head = struct.pack("<4sBBHIIiIBBhHH", b"USIG", 1, 1, 40, 3, 250_000, 0, 2, 12, 1,
                       -32768, 65535, 0)
    body = head + b"8 bytes!" + b"\x05\x00\x06\x00"
    raw = body + zlib.crc32(body).to_bytes(4, "little")
    f = parse_frame(raw)
    assert isinstance(f, CaptureFrame) and f.orientation is None
    assert f.samples.tolist() == [5, 6]


def test_v2_frame_built_by_hand_decodes_to_its_fields():
    q = (0.5, 0.5, 0.5, 0.5)
    f = parse_frame(v2_raw(quat=q, acc=1234))
    assert isinstance(f, CaptureFrame)
    assert f.orientation == ImuOrientation(quaternion=q, accuracy_deg=12.34)
    assert f.samples.tolist() == [1, -2, 0] and f.temperature_c == 21.5


def test_v2_with_flag_clear_has_no_orientation_and_larger_header_is_skipped():
    f = parse_frame(v2_raw(flags=0, quat=(0.0, 0.0, 0.0, 0.0)))
    assert isinstance(f, CaptureFrame) and f.orientation is None
    g = parse_frame(v2_raw(header_size=60, extra=b"future!!"))
    assert isinstance(g, CaptureFrame) and g.samples.tolist() == [1, -2, 0]
    assert g.orientation is not None and g.orientation.accuracy_deg == 2.5


@pytest.mark.parametrize(("raw", "fault"), [
    (v2_raw(header_size=32), FrameFault.HEADER_SIZE),
    (v2_raw(header_size=51), FrameFault.HEADER_SIZE),
    (v2_raw(version=3), FrameFault.VERSION),
    (v2_raw(quat=(0.0, 0.0, 0.0, 0.0)), FrameFault.ORIENTATION),
    (v2_raw(quat=(float("nan"), 0.0, 0.0, 1.0)), FrameFault.ORIENTATION),
    (v2_raw(quat=(3.0, 0.0, 0.0, 0.0)), FrameFault.ORIENTATION),
    (v2_raw(acc=18001), FrameFault.ORIENTATION),
])
def test_bad_v2_frames_are_rejected_and_counted(raw, fault):
    assert parse_frame(raw) is fault
    dec = StreamDecoder()
    assert dec.feed(cobs.encode(raw) + b"\x00") == []
    assert dec.stats.framing_errors == 1


@pytest.mark.parametrize(("orientation", "match"), [
    (ImuOrientation((0.0, 0.0, 0.0, 0.0), 1.0), "near unit length"),
    (ImuOrientation((1.0, 0.0, 0.0), 1.0), "4 numbers"),  # type: ignore[arg-type]
    (ImuOrientation((1.0, 0.0, float("inf"), 0.0), 1.0), "finite"),
    (ImuOrientation((1.0, 0.0, 0.0, 0.0), 180.5), "accuracy"),
    (ImuOrientation((1.0, 0.0, 0.0, 0.0), -1.0), "accuracy"),
    ("up", "ImuOrientation"),
])
def test_encoder_refuses_bad_orientation(orientation, match):
    f = CaptureFrame(seq=0, sample_rate_hz=250_000, t0_ns=0, samples=np.zeros(2, np.int16),
                     orientation=orientation)
    with pytest.raises(FrameError, match=match):
        encode_capture(f)


f32 = st.floats(min_value=-1.0, max_value=1.0, width=32)


@st.composite
def orientations(draw):
    q = draw(st.tuples(f32, f32, f32, f32).filter(
        lambda q: 0.5 <= math.sqrt(sum(c * c for c in q)) <= 2.0))
    acc = draw(st.integers(0, 18000)) / 100
    return ImuOrientation(quaternion=q, accuracy_deg=acc)


@settings(max_examples=150, deadline=None)
@given(orientation=orientations(), seq=st.integers(0, 2**32 - 1),
       samples=st.lists(st.integers(-32768, 32767), max_size=40),
       chunk=st.integers(1, 64), temp=st.none() | st.integers(-32767, 32767))
def test_orientation_round_trips_through_the_stream_decoder(orientation, seq, samples, chunk, temp):
    f = CaptureFrame(seq=seq, sample_rate_hz=250_000, t0_ns=-5, samples=np.array(samples, np.int16),
                     temperature_c=None if temp is None else temp / 100, orientation=orientation)
    wire = encode_capture(f)
    dec = StreamDecoder()
    got = []
    for i in range(0, len(wire), chunk):
        got += dec.feed(wire[i:i + chunk])
    assert got == [f]
    assert got[0].orientation == orientation  # exact: f32 in, f32 out; centi-degrees
    assert dec.stats.errors == 0


@settings(max_examples=60, deadline=None)
@given(orientation=st.none() | orientations())
def test_mixed_v1_v2_stream_keeps_every_frame(orientation):
    frames = [CaptureFrame(seq=i, sample_rate_hz=250_000, t0_ns=0,
                           samples=np.full(3, i, np.int16),
                           orientation=orientation if i % 2 else None) for i in range(4)]
    got, stats = decode_bytes(b"".join(encode_capture(f) for f in frames))
    assert got == frames and stats.errors == 0


def test_recorder_keeps_and_replay_gives_back_the_orientation(tmp_path):
    frames = [doc_example(), CaptureFrame(seq=2, sample_rate_hz=250_000, t0_ns=0,
                                          samples=np.arange(4, dtype=np.int16))]
    path = tmp_path / "imu.usig"
    with Recorder(path) as rec:
        for f in frames:
            wire = encode_capture(f)
            rec.write(wire[:7])  # in pieces, as from a port
            rec.write(wire[7:])
    back, stats = read_usig(path)
    assert back == frames and stats.errors == 0
    src = ReplaySource(path)
    src.start()
    replayed = [src.get(timeout=1.0), src.get(timeout=1.0)]
    src.stop()
    assert replayed == frames
    assert replayed[0].orientation == doc_example().orientation
    assert replayed[1].orientation is None
