"""Record the device emulator from a real pseudo-terminal, replay the recording and locate it.

The whole hardware-free path a capture takes, as a user would run it:

1. ``workbench emulate SCENE --pty`` (the device stand-in, a subprocess)
   streams captures with their truth annotations on a new pty, in the wire
   format of docs/capture-format.md;
2. :class:`wb.SerialSource` reads the pty through pyserial and hands every
   byte to a :class:`wb.Recorder`, which writes the ``.usig`` file frame by
   frame (default ``out/emulated.usig``);
3. :class:`wb.ReplaySource` plays the recording back; each capture, paired
   with its annotation, is located with :class:`wb.Locator` and compared with
   the truth the emulator sent.

Run: ``python examples/record_and_replay.py [--frames 5] [--rx X Y Z] [-o FILE.usig]``
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import workbench as wb
from workbench.capture import paired


def record(scene_name: str, rx: list[float], frames: int, seed: int, out: Path,
           timeout_s: float) -> wb.Recorder:
    """Run the emulator on a pty and record ``frames`` captures from it into ``out``."""
    cmd = [sys.executable, "-m", "workbench", "emulate", scene_name, "--pty", "--rx",
           *map(str, rx), "--seed", str(seed), "--frames", str(frames), "--rate-hz", "20"]
    emu = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert emu.stdout is not None
        first = emu.stdout.readline()  # "device: /dev/pts/N"
        if not first.startswith("device: "):
            raise SystemExit(f"emulator did not start: {first!r} {emu.communicate()[1]}")
        port = first.split(": ", 1)[1].strip()
        print(f"emulator on {port}, recording {frames} captures to {out}")
        rec = wb.Recorder(out, overwrite=True, max_captures=frames)
        deadline = time.monotonic() + timeout_s
        with wb.SerialSource(port, on_bytes=rec.write) as src:
            # the emulator sends each capture's annotation before it: done at the last capture
            while rec.captures_written < frames and time.monotonic() < deadline:
                src.get(timeout=0.1)  # the recorder is fed by on_bytes; keep the queue short
        rec.close()
        if rec.captures_written < frames:
            raise SystemExit(f"only {rec.captures_written} of {frames} captures in {timeout_s} s")
        return rec
    finally:
        emu.terminate()
        emu.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="dijk2003-office")
    ap.add_argument("--rx", type=float, nargs=3, default=[2.6, 1.7, 1.27], metavar=("X", "Y", "Z"))
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--timeout-s", type=float, default=120.0)
    ap.add_argument("-o", "--output", type=Path, default=Path("out") / "emulated.usig")
    args = ap.parse_args()
    args.output.parent.mkdir(parents=True, exist_ok=True)

    rec = record(args.scene, args.rx, args.frames, args.seed, args.output, args.timeout_s)
    print(f"recorded {rec.stats.captures} captures, {rec.stats.annotations} annotations, "
          f"{rec.bytes_written:,} bytes\n")

    scene = wb.load_scene(args.scene)
    locator = wb.Locator(scene)
    print(f"{'seq':>4s} {'status':10s} {'estimate (m)':26s} {'error cm':>8s}")
    with wb.ReplaySource(args.output) as replay:
        for capture, note in paired(replay):
            res = locator.locate(capture.samples, t0_s=capture.t0_ns * 1e-9,
                                 sample_rate_hz=capture.sample_rate_hz)
            truth = None if note is None else np.asarray(note.data["truth_m"])
            err = (np.nan if truth is None or res.position_m is None
                   else 100 * float(np.linalg.norm(res.position_m - truth)))
            where = "-" if res.position_m is None else str(res.position_m.round(3).tolist())
            print(f"{capture.seq:4d} {res.status:10s} {where:26s} {err:8.2f}")


if __name__ == "__main__":
    main()
