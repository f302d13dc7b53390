"""Throughput of the capture decoder (MB/s of wire bytes).

Encodes 200 captures of 12,500 int16 samples (50 ms at 250 kHz, 12-bit noise)
with their annotations and times :class:`StreamDecoder` over them, fed in 4 kB
chunks (like a serial port) and whole (like a file). Prints the median of a few
repeats. Run: ``python benchmarks/bench_decoder.py``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from workbench.capture import AnnotationFrame, CaptureFrame, StreamDecoder, encode_frame


def make_stream(n_captures: int = 200, n_samples: int = 12_500, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    parts = []
    for seq in range(n_captures):
        samples = rng.integers(-2048, 2048, size=n_samples).astype(np.int16)
        parts.append(encode_frame(CaptureFrame(seq=seq, sample_rate_hz=250_000, t0_ns=0,
                                               samples=samples)))  # fmt: skip
        parts.append(
            encode_frame(AnnotationFrame(seq=seq, data={"seq": seq, "truth_m": [1, 2, 3]}))
        )
    return b"".join(parts)


def run_once(data: bytes, chunk: int | None) -> float:
    dec = StreamDecoder()
    t0 = time.perf_counter()
    if chunk is None:
        frames = dec.feed(data)
    else:
        frames = []
        for i in range(0, len(data), chunk):
            frames += dec.feed(data[i : i + chunk])
    elapsed = time.perf_counter() - t0
    if dec.stats.captures != 200 or dec.stats.errors or len(frames) != 400:
        raise RuntimeError(f"decoder lost frames: {dec.stats}")
    return len(data) / elapsed / 1e6


def main(repeats: int = 7) -> None:
    data = make_stream()
    print(f"stream: {len(data):,} bytes, 200 captures of 12,500 samples + annotations")
    for label, chunk in (("4 kB chunks", 4096), ("whole buffer", None)):
        rates = [run_once(data, chunk) for _ in range(repeats)]
        print(f"{label:>13}: median {statistics.median(rates):7.1f} MB/s "
              f"(min {min(rates):.1f}, max {max(rates):.1f}, {repeats} runs)")  # fmt: skip


if __name__ == "__main__":
    main()
