"""Online refinement benchmark: the cost per capture, and where the fit goes, on a walk.

A walk through issue 10's mismatched office (21.5 C where the scene says 20, room
3.74 x 7.69 x 2.975 m against 3.73 x 7.70 x 2.97, floor 0.7 against 1.0, transmitter
40.4 kHz, receiver Q 10; receiver tilted 6 deg, SNR 24 dB, t0 0-200 us), synthesised by
the foreign simulator and located with the stated scene, is streamed through an
:class:`~workbench.study.online.OnlineCalibrator` as ``workbench locate --refine-room``
does (later captures located with each accepted revision). Reported, in the same run:

* the locator's time per capture, the calibrator's ``add`` per capture, each refit's
  wall and CPU time, and the refits' CPU time amortised per capture (refit / every)
  as a ratio to the locator's;
* each refit's parameters against the truth, and its chi^2 (stated -> fitted).

``--inject N``: N captures from another room (5 x 9 x 3.4 m at 12 C, the foreign simulator,
random positions) are forced into the stream as ``ok`` with chi^2 1 (a fooled locator),
spread evenly over the walk; each refit reports which of them its start screen
(:func:`workbench.study.online._screen`) or its robust weights rejected, and which it
used. Run the same seed with and without to see whether they drag the fit.

``--screen on|off|both``: the refit's leave-one-out screen
(:attr:`~workbench.study.online.OnlineOptions.leave_one_out`); ``both`` streams the same
synthesised captures twice in one run, screen on then off, each with its own locator
and calibrator (each block headed ``=== screen on`` / ``=== screen off``).

Seed 1003 (the calibration benchmark's walk seed; this benchmark's stream differs).
Run with NUMBA_NUM_THREADS=1 on a shared machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from types import SimpleNamespace

import numpy as np

from workbench.match import Locator
from workbench.scene import load_scene
from workbench.study.fitparams import stated_value
from workbench.study.objective import CalCapture
from workbench.study.online import OnlineCalibrator, OnlineOptions
from workbench.testing import World, mismatched_office, tilted, walk

#: the seq of the first injected capture (the walk's are 0 .. captures - 1)
INJECTED = 900


def parameter_lines(f, truth) -> list[str]:
    """One line per parameter of a refit ``f``: stated, fitted +- sigma, the truth (a
    scene) and the error (also used by bench_track_refine.py)."""
    from bench_calibrate import previous_sigma

    out = []
    for n in f.stated_values:
        tv = stated_value(truth, n)
        tag = "  (undetermined: as stated)" if n in f.undetermined else ""
        parts = getattr(f, "sigma_parts", {}).get(n, {})
        err = f.values[n] - tv
        zs = ""
        if parts and n not in f.undetermined:
            old = previous_sigma(parts)
            zs = f"  z {err / f.sigma[n]:+6.2f}  (old +- {old:.2g}, z {err / old:+6.2f})"
            if getattr(f, "accepted", True):
                COVERAGE["new"].append(err / f.sigma[n])
                COVERAGE["old"].append(err / old)
        out.append(f"    {n:22s} stated {f.stated_values[n]:9.4f}  fitted {f.values[n]:9.4f} "
                   f"+- {f.sigma[n]:8.4f}  truth {tv:9.4f}  error {err:+8.4f}{zs}{tag}")
    return out


#: |z| of every determined parameter of every accepted refit, with the stated +- ("new") and
#: the one before the eighth session ("old": bench_calibrate.previous_sigma of its parts)
COVERAGE: dict[str, list[float]] = {"old": [], "new": []}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--captures", type=int, default=60)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--window", type=int, default=24)
    ap.add_argument("--seed", type=int, default=1003)
    ap.add_argument("--inject", type=int, default=0,
                    help="captures from another room forced in as ok (default 0)")
    ap.add_argument("--screen", choices=("on", "off", "both"), default="on",
                    help="the refit's leave-one-out screen (default on, as OnlineOptions)")
    args = ap.parse_args()
    stated = load_scene("dijk2003-office")
    world = mismatched_office(stated)
    truth = world.as_scene(stated)
    print(f"load average at start: {' '.join(f'{v:.1f}' for v in os.getloadavg())} on "
          f"{os.cpu_count()} cores (shared machine); NUMBA_NUM_THREADS="
          f"{os.environ.get('NUMBA_NUM_THREADS', 'unset')}")
    print(f"walk of {args.captures} captures (seed {args.seed}), refit every {args.every} good "
          f"captures, window {args.window}")
    rng = np.random.default_rng(args.seed)
    caps = []
    for p in walk(world, args.captures, 10.0, 0.8, rng):
        c = world.capture(p, axis=tilted(stated.receiver_axis, 6.0, rng), snr_db=24.0, seed=rng,
                          t0_s=(0.0, 200e-6))
        caps.append((c, p))
    other = World.from_scene(stated).replace(room_m=(5.0, 9.0, 3.4), temperature_c=12.0)
    wrong_at: dict[int, tuple] = {}  # walk index -> (CalCapture, forced result) offered before it
    if args.inject:
        loc0 = Locator(stated)
        for k, at in enumerate(np.linspace(0, args.captures, args.inject + 2)[1:-1].round()):
            p = np.array([rng.uniform(0.5, 4.5), rng.uniform(0.5, 8.5), rng.uniform(0.9, 1.6)])
            c = other.capture(p, snr_db=24.0, seed=rng, t0_s=(0.0, 200e-6))
            res = loc0.locate(c.samples, t0_s=c.t0_s)
            pos = res.position_m if res.position_m is not None else p
            print(f"injected {INJECTED + k} before capture {int(at)}: the locator said "
                  f"{res.status} chi2 {res.chi2:.2f}; forced in as ok", flush=True)
            forced = SimpleNamespace(status="ok", position_m=pos, chi2=1.0,
                                     speed_m_s=res.speed_m_s)
            wrong_at[int(at)] = (CalCapture(samples=c.samples, t0_s=c.t0_s, seq=INJECTED + k),
                                 forced)
    print("synthesised", flush=True)
    for screen in {"on": (True,), "off": (False,), "both": (True, False)}[args.screen]:
        if args.screen == "both":
            print(f"=== screen {'on' if screen else 'off'}", flush=True)
        stream(args, stated, truth, caps, wrong_at, screen)
    return 0


def stream(args, stated, truth, caps, wrong_at, screen: bool) -> None:
    """Stream the walk through a calibrator (the screen on or off) and print its refits."""
    cal = OnlineCalibrator(stated, OnlineOptions(every=args.every, window=args.window,
                                                 leave_one_out=screen))
    loc = Locator(stated)
    loc.locate(caps[0][0].samples, t0_s=caps[0][0].t0_s)  # compile and warm
    t_loc, t_add, refits = [], [], []
    errs: dict[int, list[float]] = {}
    for i, (c, p) in enumerate(caps):
        if cal.revision and loc.scene is not cal.scene_now:
            loc = Locator(cal.scene_now, loc.options)
        if i in wrong_at:
            cal.add(*wrong_at[i])
        t = time.process_time()
        res = loc.locate(c.samples, t0_s=c.t0_s)
        t_loc.append(time.process_time() - t)
        if res.position_m is not None and res.status == "ok":
            errs.setdefault(cal.revision, []).append(float(np.linalg.norm(res.position_m - p)))
        t = time.process_time()
        cal.add(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i), res)
        t_add.append(time.process_time() - t)
        if cal.due():
            w, cpu = time.perf_counter(), time.process_time()
            f = cal.refit()
            assert f is not None
            refits.append((i, f, time.perf_counter() - w, time.process_time() - cpu))
            what = f"revision {f.revision}" if f.accepted else f"not accepted: {f.reason}"
            print(f"refit after capture {i}: {what}; "
                  f"{len(f.used)} used, {len(f.rejected)} rejected; chi2/sample stated "
                  f"{f.chi2_stated:.3f}, previous {f.chi2_previous:.3f}, fitted {f.chi2_after:.3f}; "
                  f"{refits[-1][2]:.1f} s wall, {refits[-1][3]:.1f} s CPU", flush=True)
            if wrong_at:
                inj = {s for s in f.used if s >= INJECTED}
                rej = {s: why for s, why in f.rejected.items() if s >= INJECTED}
                print(f"    injected: used {sorted(inj)}, rejected "
                      f"{ {s: why[:60] for s, why in sorted(rej.items())} }", flush=True)
            good = {s: why for s, why in f.rejected.items() if s < INJECTED}
            if good:
                print(f"    walk's own captures rejected: "
                      f"{ {s: why[:70] for s, why in sorted(good.items())} }", flush=True)
            for line in parameter_lines(f, truth):
                print(line, flush=True)
    loc_med = float(np.median(t_loc))
    add_med = float(np.median(t_add))
    cpu = [r[3] for r in refits]
    print(f"locate: median {loc_med * 1e3:.0f} ms CPU per capture")
    print(f"add: median {add_med * 1e3:.2f} ms CPU per capture ({add_med / loc_med:.4f} x locate)")
    if cpu:
        per = float(np.median(cpu)) / args.every
        print(f"refit: median {np.median(cpu):.1f} s CPU ({len(cpu)} refits; first {cpu[0]:.1f} s: "
              f"the full scans), amortised {per * 1e3:.0f} ms CPU per capture = "
              f"{per / loc_med:.2f} x locate")
    for rev, e in sorted(errs.items()):
        print(f"located with revision {rev}: {len(e)} ok, median error {np.median(e) * 100:.2f} cm")
    for k in ("old", "new"):
        a = np.abs(np.array(COVERAGE[k]))
        a = a[np.isfinite(a)]
        if a.size:
            print(f"coverage, {k} +- (every determined parameter of every accepted refit so far): "
                  f"{a.size} values, |error| <= 1 sigma {np.mean(a <= 1):.0%}, <= 2 sigma "
                  f"{np.mean(a <= 2):.0%}, median |z| {np.median(a):.2f}")


if __name__ == "__main__":
    sys.exit(main())
