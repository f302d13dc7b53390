"""The emulator core and the in-process EmulatorSource (a real thread, no mocks)."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    CaptureSource,
    SourceState,
    decode_bytes,
    encode_frame,
    paired,
)
from workbench.capture.errors import CaptureError
from workbench.device import Emulator, EmulatorError, EmulatorSource, PathFileError
from workbench.physics.synth import synthesise_capture
from workbench.scene import Scene

RX = (2.6, 1.7, 1.27)
TIMEOUT = 20.0  # upper bounds only; nothing here asserts a timing


def test_frames_carry_truth_and_air(office: Scene) -> None:
    emu = Emulator(office, receiver_m=RX, seed=3, snr_db=25.0)
    for seq in range(3):
        ann, cap = emu.next_frames()
        assert ann.seq == cap.seq == seq
        assert ann.data["seq"] == seq
        assert ann.data["truth_m"] == list(RX)
        assert ann.data["snr_db"] == 25.0
        assert ann.data["scene"] == office.name
        assert ann.data["temperature_c"] == office.air.temperature_c
        assert cap.n == 12_500 and cap.samples.dtype == np.int16
        assert cap.sample_rate_hz == office.signal.adc_rate_hz
        assert cap.temperature_c == office.air.temperature_c
        assert cap.humidity_pct == office.air.humidity_pct
    assert emu.seq == 3


def test_samples_are_the_synthesisers(office: Scene) -> None:
    """Capture k is synthesise_capture with the k-th noise draw of the seed's generator."""
    emu = Emulator(office, receiver_m=RX, seed=11)
    rng = np.random.default_rng(11)
    for _ in range(3):
        _, cap = emu.next_frames()
        ref = synthesise_capture(office, RX, rng=rng, snr_db=30.0)
        np.testing.assert_array_equal(cap.samples, ref)


def test_same_seed_same_stream_and_it_encodes(office: Scene) -> None:
    a = Emulator(office, receiver_m=RX, seed=5)
    b = Emulator(office, receiver_m=RX, seed=5)
    wire = b"".join(encode_frame(f) for _ in range(4) for f in a.next_frames())
    frames, stats = decode_bytes(wire)
    assert stats.errors == 0 and stats.captures == 4
    for cap, ann in paired(frames):
        ref_ann, ref_cap = b.next_frames()
        assert cap == ref_cap and ann == ref_ann


def test_setters_change_later_captures(office: Scene) -> None:
    emu = Emulator(office, receiver_m=RX, seed=0)
    emu.next_frames()
    emu.set_receiver([1.0, 5.0, 1.0])
    ann, _ = emu.next_frames()
    assert ann.data["truth_m"] == [1.0, 5.0, 1.0]
    emu.set_air(temperature_c=28.5)
    ann, cap = emu.next_frames()
    assert cap.temperature_c == 28.5 and ann.data["temperature_c"] == 28.5
    assert emu.scene.air.humidity_pct == office.air.humidity_pct
    emu.set_snr(None)
    ann, cap = emu.next_frames()
    assert ann.data["snr_db"] is None
    clean = synthesise_capture(office.with_air(temperature_c=28.5), [1.0, 5.0, 1.0], snr_db=None)
    np.testing.assert_array_equal(cap.samples, clean)


def test_warmer_air_arrives_earlier(office: Scene) -> None:
    cold = Emulator(office, receiver_m=RX, snr_db=None)
    warm = Emulator(office, receiver_m=RX, snr_db=None)
    warm.set_air(temperature_c=40.0)
    first = [int(np.argmax(np.abs(e.next_frames()[1].samples) > 200)) for e in (cold, warm)]
    assert first[1] < first[0]


@pytest.mark.parametrize("kwargs, fragment", [
    ({"receiver_m": (9.0, 1.0, 1.0)}, "outside the room"),
    ({"receiver_m": (1.0, float("nan"), 1.0)}, "finite"),
    ({"receiver_m": (1.0, 1.0)}, "3 finite numbers"),
    ({}, "exactly one"),
    ({"receiver_m": RX, "rate_hz": 0.0}, "rate_hz"),
    ({"receiver_m": RX, "receiver_axis": (0, 0, 0)}, "zero vector"),
    ({"receiver_m": RX, "seed": -1}, "seed"),
    ({"receiver_m": RX, "n_samples": 0}, "n_samples"),
])
def test_bad_parameters(office: Scene, kwargs: dict[str, object], fragment: str) -> None:
    with pytest.raises(EmulatorError, match=fragment):
        Emulator(office, **kwargs)  # type: ignore[arg-type]


def test_bad_setter_values_keep_the_state(office: Scene) -> None:
    emu = Emulator(office, receiver_m=RX)
    with pytest.raises(EmulatorError, match="base station"):
        emu.set_receiver(office.base_position_m)
    with pytest.raises(EmulatorError, match="temperature_c"):
        emu.set_air(temperature_c=200.0)
    with pytest.raises(EmulatorError, match="humidity_pct"):
        emu.set_air(humidity_pct=-1)
    with pytest.raises(EmulatorError, match="snr_db"):
        emu.set_snr(float("nan"))
    ann, cap = emu.next_frames()
    assert ann.data["truth_m"] == list(RX) and cap.temperature_c == office.air.temperature_c


def test_path_from_a_file(office: Scene, tmp_path: Path) -> None:
    f = tmp_path / "walk.csv"
    f.write_text("t_s,x,y,z\n0,1,1,1\n1,2,1,1\n")
    emu = Emulator(office, path=f, rate_hz=4.0, at_end="stop")
    xs = [emu.next_frames()[0].data["truth_m"][0] for _ in range(6)]
    np.testing.assert_allclose(xs, [1.0, 1.25, 1.5, 1.75, 2.0, 2.0])
    bad = tmp_path / "bad.csv"
    bad.write_text("1,1,1\n1,1,99\n")
    with pytest.raises(PathFileError, match="bad.csv: line 2"):
        Emulator(office, path=bad)


def test_setters_are_safe_from_another_thread(office: Scene) -> None:
    emu = Emulator(office, receiver_m=RX, n_samples=2000)
    done = threading.Event()

    def mover() -> None:
        k = 0
        while not done.is_set():
            emu.set_receiver([1.0 + (k % 2), 2.0, 1.0])
            emu.set_air(temperature_c=15.0 + (k % 3))
            k += 1

    t = threading.Thread(target=mover)
    t.start()
    try:
        for _ in range(30):
            ann, cap = emu.next_frames()
            assert ann.data["truth_m"] in ([1.0, 2.0, 1.0], [2.0, 2.0, 1.0], list(RX))
            assert cap.temperature_c == ann.data["temperature_c"]
    finally:
        done.set()
        t.join()


# ---------------------------------------------------------------------- EmulatorSource


def captures(src: EmulatorSource, n: int) -> list[tuple[CaptureFrame, AnnotationFrame | None]]:
    out: list[tuple[CaptureFrame, AnnotationFrame | None]] = []
    pending: AnnotationFrame | None = None
    while len(out) < n:
        frame = src.get(timeout=TIMEOUT)
        assert frame is not None, "source ended early"
        if isinstance(frame, AnnotationFrame):
            pending = frame
        else:
            out.append((frame, pending if pending is not None and pending.seq == frame.seq else None))
            pending = None
    return out


def test_source_delivers_and_follows_the_setters(office: Scene) -> None:
    src = EmulatorSource(office, receiver_m=RX, rate_hz=50.0, seed=2, n_samples=4000)
    assert isinstance(src, CaptureSource)
    assert src.state is SourceState.IDLE
    with src:
        assert src.state is SourceState.CONNECTED
        first = captures(src, 3)
        assert [c.seq for c, _ in first] == [0, 1, 2]
        assert all(a is not None and a.data["truth_m"] == list(RX) for _, a in first)
        src.set_receiver([1.0, 4.0, 1.5])
        src.set_air(temperature_c=31.0)
        later = captures(src, 6)
        seqs = [c.seq for c, _ in later]
        assert seqs == list(range(3, 9))
        # the change shows from some capture on, and stays
        moved = [a is not None and a.data["truth_m"] == [1.0, 4.0, 1.5] for _, a in later]
        assert moved[-1] and moved == sorted(moved)
        assert later[-1][0].temperature_c == 31.0
    assert src.state is SourceState.CLOSED
    assert not src.running  # the thread was joined
    stats = src.stats
    assert stats.dropped_captures == 0 and stats.last_error is None
    assert stats.decoder.captures >= 9
    with pytest.raises(CaptureError):
        src.start()


def test_source_max_frames_ends_the_stream(office: Scene) -> None:
    with EmulatorSource(office, receiver_m=RX, rate_hz=100.0, seed=4, max_frames=5,
                        n_samples=1000) as src:
        frames = list(src)
    assert [f.seq for f in frames if isinstance(f, CaptureFrame)] == list(range(5))
    ref = Emulator(office, receiver_m=RX, seed=4, rate_hz=100.0, n_samples=1000)
    for cap, ann in paired(frames):
        ref_ann, ref_cap = ref.next_frames()
        assert cap == ref_cap and ann == ref_ann
    assert src.state is SourceState.CLOSED


def test_source_slow_consumer_drops_oldest(office: Scene) -> None:
    src = EmulatorSource(office, receiver_m=RX, rate_hz=200.0, max_queue=4, max_frames=20,
                         n_samples=500)
    with src:
        assert src.wait_for_state(SourceState.CLOSED, TIMEOUT)  # made all 20, consumed none
        frames = list(src)
    stats = src.stats
    assert stats.dropped_captures > 0
    seqs = [f.seq for f in frames if isinstance(f, CaptureFrame)]
    assert seqs == sorted(seqs) and seqs[-1] == 19
