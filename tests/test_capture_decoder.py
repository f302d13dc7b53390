"""Property tests of the incremental decoder (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.capture import (
    DEFAULT_MAX_FRAME_BYTES,
    AnnotationFrame,
    CaptureFrame,
    Frame,
    StreamDecoder,
    decode_bytes,
    encode_frame,
)

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

captures = st.builds(
    CaptureFrame,
    seq=st.integers(0, 2**32 - 1),
    sample_rate_hz=st.integers(1, 2**32 - 1),
    t0_ns=st.integers(-(2**31), 2**31 - 1),
    samples=st.lists(st.integers(-32768, 32767), max_size=300).map(
        lambda xs: np.array(xs, dtype=np.int16)
    ),
    adc_bits=st.integers(1, 16),
    temperature_c=st.none() | st.integers(-32767, 32767).map(lambda c: c / 100),
    humidity_pct=st.none() | st.integers(0, 65534).map(lambda c: c / 100),
)
json_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**53), 2**53)
    | st.text(max_size=10)
    | st.floats(allow_nan=False, allow_infinity=False)
)
json_values = st.recursive(
    json_scalars,
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3)
    ),
    max_leaves=10,
)
annotation_st = st.builds(
    AnnotationFrame,
    seq=st.integers(0, 2**32 - 1),
    data=st.dictionaries(st.text(max_size=8).filter(lambda k: k != "seq"), json_values, max_size=4),
)
frames_st = st.lists(captures | annotation_st, max_size=8)
garbage = st.binary(max_size=64)


def check_invariant(dec: StreamDecoder) -> None:
    s = dec.stats
    assert s.bytes_total == s.bytes_accepted + s.bytes_skipped + s.bytes_buffered
    assert s.frames == s.captures + s.annotations
    assert dec.buffered <= dec.max_frame_bytes


def decode_in_chunks(data: bytes, cuts: list[int], **kw: int) -> tuple[list[Frame], object]:
    dec = StreamDecoder(**kw)
    out: list[Frame] = []
    prev = 0
    for cut in [*sorted(cuts), len(data)]:
        out += dec.feed(data[prev:cut])
        check_invariant(dec)
        prev = cut
    dec.finish()
    check_invariant(dec)
    return out, dec.stats


@SETTINGS
@given(st.binary(max_size=4096))
def test_any_bytes_never_raise(data: bytes) -> None:
    dec = StreamDecoder(max_frame_bytes=600)
    dec.feed(data)
    check_invariant(dec)
    dec.finish()
    check_invariant(dec)
    assert dec.buffered == 0


@SETTINGS
@given(frames_st, st.data())
def test_frames_between_garbage_all_recovered(frames: list[Frame], data: st.DataObject) -> None:
    stream = b""
    for frame in frames:
        junk = data.draw(garbage)
        stream += junk + (b"\x00" if junk else b"") + encode_frame(frame)
    stream += data.draw(garbage)
    got, _ = decode_bytes(stream)
    assert got == frames


@SETTINGS
@given(frames_st, st.data())
def test_damaged_frames_lost_others_kept(frames: list[Frame], data: st.DataObject) -> None:
    """Bit flips and truncations cost exactly the damaged frames."""
    stream = b""
    kept: list[Frame] = []
    for frame in frames:
        wire = encode_frame(frame)
        body = bytearray(wire[:-1])
        how = data.draw(st.sampled_from(["ok", "flip", "truncate"]))
        if how == "flip":
            bit = data.draw(st.integers(0, 8 * len(body) - 1))
            body[bit // 8] ^= 1 << (bit % 8)
        elif how == "truncate":
            body = body[: data.draw(st.integers(0, len(body) - 1))]
        else:
            kept.append(frame)
        stream += bytes(body) + b"\x00"
    got, stats = decode_bytes(stream)
    assert got == kept
    assert stats.frames == len(kept)


@SETTINGS
@given(frames_st, garbage, st.lists(st.integers(0, 10_000), max_size=20))
def test_chunking_does_not_change_the_result(
    frames: list[Frame], junk: bytes, cuts: list[int]
) -> None:
    stream = junk + b"".join(encode_frame(f) + junk for f in frames)
    cuts = [c % (len(stream) + 1) for c in cuts]
    whole, whole_stats = decode_bytes(stream)
    got, stats = decode_in_chunks(stream, cuts)
    assert got == whole and stats == whole_stats


@settings(max_examples=25, deadline=None)
@given(frames_st, garbage)
def test_one_byte_at_a_time(frames: list[Frame], junk: bytes) -> None:
    stream = b"".join(junk + encode_frame(f) for f in frames) + junk
    whole, whole_stats = decode_bytes(stream)
    got, stats = decode_in_chunks(stream, list(range(len(stream))))
    assert got == whole and stats == whole_stats


@SETTINGS
@given(st.binary(min_size=1, max_size=3000), st.lists(st.integers(0, 3000), max_size=10))
def test_chunking_of_arbitrary_bytes(data: bytes, cuts: list[int]) -> None:
    whole, whole_stats = decode_bytes(data, max_frame_bytes=500)
    got, stats = decode_in_chunks(data, [c % (len(data) + 1) for c in cuts], max_frame_bytes=500)
    assert got == whole and stats == whole_stats


@pytest.mark.parametrize("cap", [None, 1000])
def test_endless_garbage_keeps_memory_bounded(cap: int | None) -> None:
    dec = StreamDecoder(max_frame_bytes=cap)
    rng = np.random.default_rng(1)
    limit = DEFAULT_MAX_FRAME_BYTES if cap is None else cap
    for _ in range(40):
        chunk = rng.integers(1, 256, size=65536, dtype=np.uint8).tobytes()
        assert dec.feed(chunk) == []
        assert dec.buffered <= limit
        check_invariant(dec)
    assert dec.stats.oversize_frames == 1  # one endless candidate
    good = CaptureFrame(seq=1, sample_rate_hz=1, t0_ns=0, samples=np.arange(3, dtype=np.int16))
    assert dec.feed(b"\x00" + encode_frame(good)) == [good]  # resynchronised


def test_oversize_frame_skipped_then_next_decoded() -> None:
    big = CaptureFrame(seq=1, sample_rate_hz=1, t0_ns=0, samples=np.ones(1000, dtype=np.int16))
    small = CaptureFrame(seq=2, sample_rate_hz=1, t0_ns=0, samples=np.ones(10, dtype=np.int16))
    for chunk in (4096, 7, 100_000):
        dec = StreamDecoder(max_frame_bytes=500)
        stream = encode_frame(big) + encode_frame(small) + encode_frame(big) + encode_frame(small)
        got = [f for i in range(0, len(stream), chunk) for f in dec.feed(stream[i : i + chunk])]
        assert got == [small, small]
        assert dec.stats.oversize_frames == 2


def test_default_cap_holds_one_second_at_250_khz() -> None:
    frame = CaptureFrame(
        seq=0, sample_rate_hz=250_000, t0_ns=0, samples=np.full(250_000, 1, dtype=np.int16)
    )
    wire = encode_frame(frame)
    assert len(wire) - 1 <= DEFAULT_MAX_FRAME_BYTES
    (got,), stats = decode_bytes(wire)
    assert got == frame and stats.errors == 0


def test_seq_gaps_and_resets() -> None:
    def cap(seq: int) -> bytes:
        return encode_frame(
            CaptureFrame(seq=seq, sample_rate_hz=1, t0_ns=0, samples=np.zeros(1, np.int16))
        )

    seqs = [5, 6, 9, 10, 2**32 - 1, 0, 3, 3, 1]
    _, stats = decode_bytes(b"".join(cap(s) for s in seqs))
    # 6->9 misses 2; 10->2**32-1 goes "forward" by > 2**31: a reset; wrap to 0 is fine;
    # 0->3 misses 2; 3->3 and 3->1 are resets.
    assert stats.seq_gaps == 4
    assert stats.seq_resets == 3
    ann = encode_frame(AnnotationFrame(seq=100))
    _, stats = decode_bytes(cap(1) + ann + cap(2))
    assert stats.seq_gaps == 0 and stats.seq_resets == 0  # annotations do not count


def test_reset_drops_partial_frame() -> None:
    dec = StreamDecoder()
    wire = encode_frame(AnnotationFrame(seq=1, data={"a": 1}))
    dec.feed(wire[:10])
    dec.reset()
    assert dec.stats.truncated_frames == 1 and dec.buffered == 0
    assert dec.feed(wire) == [AnnotationFrame(seq=1, data={"a": 1})]


def test_stray_delimiters_are_not_errors() -> None:
    wire = encode_frame(AnnotationFrame(seq=1))
    _, stats = decode_bytes(b"\x00\x00" + wire + b"\x00")
    assert stats.errors == 0 and stats.bytes_skipped == 3


@pytest.mark.parametrize("bad", [0, 10, -5, 1.5, True])
def test_bad_cap_rejected(bad: object) -> None:
    with pytest.raises((TypeError, ValueError)):
        StreamDecoder(max_frame_bytes=bad)  # type: ignore[arg-type]
