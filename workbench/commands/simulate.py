"""``workbench simulate``: synthesised captures of a receiver, written as a ``.usig`` recording."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ..capture import AnnotationFrame, CaptureFrame, encode_annotation, encode_capture
from ..device.person import CAPTURE_RATE_HZ
from ..physics.orientation import random_axis_in_cone
from ..physics.rays import arrivals
from ..physics.synth import add_noise_and_quantise, clean_capture
from ..physics.transducer import ray_waveform
from ..scene import check_receiver
from ._common import (
    UsageError,
    add_holder_argument,
    add_person_argument,
    add_receiver_arguments,
    add_scene_argument,
    max_distance,
    output_file,
    person_walk,
    receiver_pose,
    scene_from,
    snr_db,
    world_scene,
)
from ._orientation import add_axis_spread_argument, add_imu_arguments, axis_spread, imu_model

#: Largest recording one ``simulate`` writes (int16 samples plus frame overhead).
MAX_OUTPUT_BYTES = 4_000_000_000


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "simulate", help="write synthesised captures of a receiver to a .usig recording",
        description="Synthesise the raw ADC captures a receiver at --rx would record, with "
                    "noise, in the capture wire format (docs/capture-format.md). Each capture "
                    "is preceded by an annotation frame with its true position.")
    add_scene_argument(p)
    add_receiver_arguments(p)
    p.add_argument("--snr-db", type=float, default=30.0, metavar="DB",
                   help="peak-to-noise ratio at the ADC in dB (default 30); 'inf' for none")
    p.add_argument("--frames", type=int, default=1, metavar="N", help="captures (default 1)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="noise seed")
    p.add_argument("--samples", type=int, default=12500, metavar="N",
                   help="samples per capture (default 12500: 50 ms at 250 kHz)")
    p.add_argument("--t0-us", type=float, default=0.0, metavar="T",
                   help="time of sample 0 after the emission, microseconds (default 0)")
    p.add_argument("--max-distance", type=float, default=15.0, metavar="M",
                   help="longest ray path in metres (default 15)")
    add_person_argument(p)
    add_holder_argument(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE.usig", help="output file")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    add_axis_spread_argument(p)
    add_imu_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scene = world_scene(scene_from(args), args.person)
    x, v = receiver_pose(scene, args.rx, args.axis)
    if args.holder:
        scene = world_scene(scene, None, holder_at=x)
    check_receiver(scene, x)
    walk = person_walk(args, scene, receiver_m=x)
    if not 1 <= args.frames <= 1_000_000:
        raise UsageError(f"--frames must be in [1, 1000000], got {args.frames}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be zero or more, got {args.seed}")
    if not 0 < args.samples <= 2**24:
        raise UsageError(f"--samples must be in [1, 16777216], got {args.samples}")
    size = args.frames * (2 * args.samples + 64)
    if size > MAX_OUTPUT_BYTES:
        raise UsageError(f"--frames {args.frames} x --samples {args.samples} would write about "
                         f"{size / 1e9:.1f} GB; at most {MAX_OUTPUT_BYTES / 1e9:g} GB per file")
    if not -1e6 < args.t0_us < 1e6:
        raise UsageError(f"--t0-us must be within +-1 s, got {args.t0_us}")
    snr = snr_db("--snr-db", args.snr_db)
    spread = axis_spread(args)
    imu = imu_model(args)
    out = output_file("-o", args.output, overwrite=args.overwrite)  # before any work
    d_max = max_distance(scene, "--max-distance", args.max_distance)

    fs = scene.signal.adc_rate_hz
    t0_ns = int(round(args.t0_us * 1e3))
    template = ray_waveform(scene)

    def capture_at(axis: np.ndarray, seq: int = 0) -> tuple[np.ndarray, int]:
        world = scene if walk is None else walk.world(scene, seq)
        a = arrivals(world, x, receiver_axis=axis, max_distance=d_max)
        return clean_capture(a.delay_s, a.amplitude, template=template, adc_rate_hz=fs,
                             n_samples=args.samples, t0_s=t0_ns * 1e-9), len(a)

    clean, n_rays = capture_at(v)
    rng = np.random.default_rng(args.seed)
    # the axes' own generator, so that the noise of a seed does not depend on the spread
    axis_rng = np.random.default_rng(None if args.seed is None else [abs(args.seed), 0xA815])
    truth = {"truth_m": [float(c) for c in x], "axis": [float(c) for c in v],
             "snr_db": snr, "scene": scene.name, "source": "workbench simulate"}
    if args.person is not None:
        truth["person_m"] = [float(c) for c in args.person]
    if args.holder:
        truth["holder"] = True
    tmp = out.with_name(out.name + ".part")
    try:
        with open(tmp, "wb") as f:
            for seq in range(args.frames):
                axis = v
                if spread:
                    axis = random_axis_in_cone(v, spread, axis_rng)
                if spread or (walk is not None and seq > 0):
                    clean, n_rays = capture_at(axis, seq)
                samples = add_noise_and_quantise(clean, snr_db=snr, rng=rng)
                data = {"seq": seq, **truth, "axis": [float(c) for c in axis]}
                if walk is not None:
                    data["person_m"] = [float(c) for c in walk.position(seq)]
                    data["t_s"] = seq / CAPTURE_RATE_HZ
                f.write(encode_annotation(AnnotationFrame(seq=seq, data=data)))
                f.write(encode_capture(CaptureFrame(
                    seq=seq, sample_rate_hz=fs, t0_ns=t0_ns, samples=samples, adc_bits=12,
                    temperature_c=scene.air.temperature_c, humidity_pct=scene.air.humidity_pct,
                    orientation=None if imu is None else imu.reading(axis))))
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"cannot write {out}: {exc.strerror or exc}") from None
    print(f"wrote {args.frames} capture(s) of {args.samples} samples to {out} "
          f"({out.stat().st_size} bytes, {n_rays} rays)", file=sys.stderr)
    return 0
