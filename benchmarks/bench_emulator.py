"""Pace of the device emulator.

1. Median time to synthesise and encode one capture (12,500 samples, annotation
   included): it must be well under the 100 ms a capture may take at 10 Hz.
2. The sustained rate on a real pty with a reader (SerialSource through
   pyserial): the emulator is asked for 1000 captures/s and we count what the
   reader decodes per second, with the emulator's dropped/lost counts.

Run: ``python benchmarks/bench_emulator.py``.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import median_ms  # noqa: E402

from workbench.capture import CaptureFrame, SerialSource, SourceState, encode_frame  # noqa: E402
from workbench.device import Emulator  # noqa: E402
from workbench.device.faults import FaultConfig, FaultInjector  # noqa: E402
from workbench.device.port import PtyPort  # noqa: E402
from workbench.device.stream import stream  # noqa: E402
from workbench.scene import load_scene  # noqa: E402

RX = (2.6, 1.7, 1.27)


def bench_capture() -> None:
    emu = Emulator(load_scene("dijk2003-office"), receiver_m=RX, seed=0)

    def one() -> None:
        ann, cap = emu.next_frames()
        encode_frame(ann)
        encode_frame(cap)

    med, p90 = median_ms(one, repeat=51, warmup=3)
    print(f"synthesise + encode one capture: median {med:.2f} ms, p90 {p90:.2f} ms "
          f"({1000 / med:.0f} captures/s on one core; 10 Hz needs < 100 ms)")


def bench_pty(n: int = 300, rate_hz: float = 1000.0) -> None:
    emu = Emulator(load_scene("dijk2003-office"), receiver_m=RX, seed=0, rate_hz=rate_hz)
    stop = threading.Event()
    ports: list[PtyPort] = []
    opened = threading.Event()

    def open_port() -> PtyPort:
        p = PtyPort()
        ports.append(p)
        opened.set()
        return p

    result: dict[str, object] = {}
    t = threading.Thread(target=lambda: result.update(stats=stream(
        emu, open_port, faults=FaultInjector(FaultConfig(), np.random.default_rng(0)), stop=stop,
        frames=n, max_units=16)))
    t.start()
    opened.wait()
    received = 0
    with SerialSource(ports[0].slave_name, baudrate=921_600, max_queue=4 * n,
                      reconnect=False) as src:
        src.wait_for_state(SourceState.CONNECTED, 10)
        first = last = None
        while True:
            frame = src.get(timeout=1.0)
            if frame is None:
                if not t.is_alive():
                    break
                continue
            if isinstance(frame, CaptureFrame):
                received += 1
                now = time.perf_counter()
                first = first if first is not None else now
                last = now
    t.join()
    stats = result["stats"]
    span = (last or 0.0) - (first or 0.0)
    rate = (received - 1) / span if span > 0 else float("nan")
    print(f"pty with a reader, asked for {rate_hz:.0f}/s: {received}/{n} captures decoded, "
          f"sustained {rate:.0f} captures/s ({rate * 25_080 / 1e6:.1f} MB/s); emulator: "
          f"{stats.line()}")  # type: ignore[attr-defined]


def main() -> None:
    bench_capture()
    bench_pty()


if __name__ == "__main__":
    main()
