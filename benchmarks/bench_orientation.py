"""Benchmark of the receiver-orientation fit (issue 11): accuracy and time, side by side.

    python benchmarks/bench_orientation.py [--n 20] [--seeds 1101 1102] [--stretch] [--imu]

Captures come from the simulator that is not the project's
(``workbench.testing.foreign``: its own image sources and transducer model),
when it is installed; otherwise from the project's own synthesiser (said in the
output). The paper's office, the model otherwise exact, SNR 30 dB, receivers
at random positions (heights 1.0-1.6 m) with axes uniform over the cone of
30 degrees about the scene's axis (0, -1, 0), as a hand holds a device.

Per capture, in the same run, interleaved capture by capture:

* ``known-axis locator`` (the scene's ``axis_spread_deg = 0``, as on main):
  what the issue measured;
* ``spread-30 locator`` (``axis_spread_deg = 30``): the 5-D fit;
* timing baseline: the known-axis locator on captures whose axis *is* the
  scene's (same positions and noise seeds), so the ratio is of the work per
  capture with and without the axis fit.

``--stretch`` adds the axis entirely unknown (axes uniform over the sphere,
``axis_spread_deg = 180``). ``--imu`` adds captures carrying an IMU orientation:
right (1 degree of noise, stated accuracy 2 degrees) and wrong (40 degrees
off, stating 2 degrees).

Seeds: 1101 was used while developing the axis search. 1102-1104 were first
run with the previous version (a grid at the cone's centre only and two extra
modes): their summaries were seen (p90 7.3 and 19.4 cm on 1102 and 1104, two ok
answers 19-24 cm off), and two captures of 1104 were investigated (the truth
fitted better than the estimate: the grid had missed the true region), which
led to the ring of axes on the grid's best candidates and to dropping the two
extra modes (time). 1105-1107 were never run before the committed output (a
run that timed the three locators one after the other was stopped while on
1105, its 1105 lines unread, and replaced by this interleaved one).
"""

from __future__ import annotations

import os

# The development machine is shared by many processes on 2 cores: with numba's
# thread pool the many small calls of the refinement wait for descheduled
# threads (measured: 10x slower, and not in proportion across stages). One
# thread per process makes the side-by-side ratio a ratio of work. Override
# with NUMBA_NUM_THREADS in the environment.
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.physics.orientation import (  # noqa: E402
    angle_deg,
    quaternion_from_axis,
    random_axis_in_cone,
    tilt,
)
from workbench.scene import Scene, load_scene  # noqa: E402


@dataclass
class Cap:
    samples: np.ndarray
    truth: np.ndarray
    axis: np.ndarray
    t0_s: float


def make_captures(scene: Scene, n: int, seed: int, spread: float, *, foreign: bool
                  ) -> tuple[list[Cap], list[Cap]]:
    """n captures with axes in the cone, and the same positions/noise with the scene's axis."""
    rng = np.random.default_rng(seed)
    size = np.asarray(scene.room.size_m)
    axis0 = np.asarray(scene.receiver_axis)
    pos = np.array([[rng.uniform(0.2, size[0] - 0.2), rng.uniform(0.2, size[1] - 0.2),
                     rng.uniform(1.0, 1.6)] for _ in range(n)])
    axes = random_axis_in_cone(axis0, spread, rng, size=n)
    tilted_caps, nominal_caps = [], []
    if foreign:
        from workbench.testing.foreign import World

        world = World.from_scene(scene)
        for i in range(n):
            for out, ax in ((tilted_caps, axes[i]), (nominal_caps, axis0)):
                c = world.capture(pos[i], axis=ax, snr_db=30.0, seed=seed * 1000 + i)
                out.append(Cap(c.samples, pos[i], np.asarray(ax), float(c.t0_s)))
    else:
        from workbench.physics.synth import synthesise_capture

        for i in range(n):
            for out, ax in ((tilted_caps, axes[i]), (nominal_caps, axis0)):
                y = synthesise_capture(scene, pos[i], receiver_axis=ax, snr_db=30.0,
                                       headroom=0.7, rng=seed * 1000 + i)
                out.append(Cap(y, pos[i], np.asarray(ax), 0.0))
    return tilted_caps, nominal_caps


def run(loc: Locator, caps: list[Cap], **kw: object) -> tuple[list, np.ndarray]:
    out, times = [], []
    for c in caps:
        t = time.perf_counter()
        r = loc.locate(c.samples, t0_s=c.t0_s, **kw)  # type: ignore[arg-type]
        times.append(time.perf_counter() - t)
        out.append(r)
    return out, np.array(times)


def report(name: str, caps: list[Cap], res: list, times: np.ndarray) -> dict[str, float]:
    err = np.array([np.linalg.norm(r.position_m - c.truth) if r.position_m is not None
                    else np.nan for r, c in zip(res, caps, strict=True)])
    ok = np.array([r.status == "ok" for r in res])
    amb = sum(r.status == "ambiguous" for r in res)
    ax_err = np.array([angle_deg(r.axis, c.axis) if getattr(r, "axis", None) is not None
                       else np.nan for r, c in zip(res, caps, strict=True)])
    stated = np.array([np.nan if getattr(r, "axis_error_deg", None) is None else r.axis_error_deg
                       for r in res])
    located = ~np.isnan(err)
    med = float(np.median(err[located])) if located.any() else math.nan
    p90 = float(np.percentile(err[located], 90)) if located.any() else math.nan
    bad_ok = int(np.sum(err[ok] > 0.30))
    print(f"  {name:<34} ok {ok.sum():2d}/{len(caps)} ({100 * ok.mean():5.1f} %), ambiguous {amb:2d}; "
          f"median {med * 100:6.2f} cm, p90 {p90 * 100:7.2f} cm, max ok "
          f"{(np.max(err[ok]) if ok.any() else math.nan) * 100:7.2f} cm, ok > 30 cm: {bad_ok}; "
          f"axis error median {np.nanmedian(ax_err):5.2f} deg (stated median "
          f"{np.nanmedian(stated):5.2f}); time median {np.median(times) * 1e3:6.1f} ms")
    return {"ok": float(ok.mean()), "median": med, "p90": p90, "bad_ok": bad_ok,
            "axis_median": float(np.nanmedian(ax_err)), "time": float(np.median(times))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--seeds", type=int, nargs="+",
                    default=[1101, 1102, 1103, 1104, 1105, 1106, 1107])
    ap.add_argument("--stretch", action="store_true")
    ap.add_argument("--imu", action="store_true")
    ap.add_argument("--own", action="store_true", help="use the project's own synthesiser")
    args = ap.parse_args()
    scene = load_scene("dijk2003-office")
    foreign = not args.own
    if foreign:
        try:
            import workbench.testing.foreign  # noqa: F401
        except ImportError:
            foreign = False
    source = ("workbench.testing.foreign (not the project's model)" if foreign else
              "the project's own synthesiser (workbench.testing.foreign is not installed)")
    print(f"captures from: {source}")
    print(f"the paper's office, SNR 30 dB, {args.n} random positions per set, heights 1.0-1.6 m; "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}")
    known = Locator(scene)
    spread30 = Locator(scene.replace(receiver_axis_spread_deg=30.0))
    wide = Locator(scene.replace(receiver_axis_spread_deg=180.0))
    warm, _ = make_captures(scene, 1, 1, 30.0, foreign=foreign)
    known.locate(warm[0].samples)
    spread30.locate(warm[0].samples)  # compile
    for seed in args.seeds:
        print(f"\nset seed {seed}: axes uniform within 30 deg of {list(scene.receiver_axis)}")
        tilted_caps, nominal_caps = make_captures(scene, args.n, seed, 30.0, foreign=foreign)
        # interleaved per capture, so that the shared machine's load changes alike
        # for the three (the ratio is taken capture by capture)
        r_base, r_known, r_fit = [], [], []
        t_base, t_known, t_fit = (np.zeros(len(tilted_caps)) for _ in range(3))
        for i, (tc, nc) in enumerate(zip(tilted_caps, nominal_caps, strict=True)):
            for loc, cap, rs, ts in ((known, nc, r_base, t_base), (known, tc, r_known, t_known),
                                     (spread30, tc, r_fit, t_fit)):
                rr, tt = run(loc, [cap])
                rs.append(rr[0])
                ts[i] = tt[0]
        report("known axis, axis right (baseline)", nominal_caps, r_base, t_base)
        report("known-axis locator, tilted", tilted_caps, r_known, t_known)
        report("spread-30 locator, tilted", tilted_caps, r_fit, t_fit)
        print(f"  time per capture, spread-30 / known-axis (axis right), interleaved: median "
              f"{np.median(t_fit / t_base):.2f} (ratio of the medians "
              f"{np.median(t_fit) / np.median(t_base):.2f})")
        if args.stretch:
            caps180, _ = make_captures(scene, args.n, seed + 50, 180.0, foreign=foreign)
            r_w, t_w = run(wide, caps180)
            report("spread-180 locator, any axis", caps180, r_w, t_w)
        if args.imu:
            from workbench.capture import ImuOrientation

            rng = np.random.default_rng(seed + 77)
            for label, bias in (("IMU right (1 deg noise)", 0.0), ("IMU 40 deg off", 40.0)):
                res, times = [], []
                for c in tilted_caps:
                    v = c.axis if bias == 0 else tilt(c.axis, bias, rng.uniform(0, 2 * np.pi))
                    v = tilt(v, abs(rng.normal(0, 1.0)), rng.uniform(0, 2 * np.pi))
                    imu = ImuOrientation(quaternion_from_axis(v), 2.0)
                    t = time.perf_counter()
                    res.append(spread30.locate(c.samples, t0_s=c.t0_s, orientation=imu))
                    times.append(time.perf_counter() - t)
                report(label, tilted_caps, res, np.array(times))
                flagged = sum(bool(getattr(r, "imu_disagrees", False)) for r in res)
                print(f"    imu_disagrees flagged on {flagged}/{len(res)}")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
