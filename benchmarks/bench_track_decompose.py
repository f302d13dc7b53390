"""Where the tracked walk's error comes from (issue 12): a decomposition, per capture.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_track_decompose.py --seed S [--seed S ...]
        [--untracked] [--truth-scene] [--range-scale] [--set NAME=VALUE ...] [--cache DIR]

The walk of ``bench_track.py`` (foreign simulator, the mismatched office, 200
captures at 10 Hz). Per capture and against the truth, the error of

* ``fix``: the measurement the reported hypothesis was updated with (its local
  search's fix, or a full search's fix it took); captures it coasted over have none;
* ``filtered``: the tracker's estimate (what ``--track`` reports);
* ``smoothed``: the RTS-smoothed estimate (``--smooth``);
* ``untracked`` (with ``--untracked``): the locator on its own, as on main (stage 9 on);

split into three components: along the line of sight from the base station
(``radial``; the range, set by the first arrival's distance and the sound speed),
along the true direction of motion with the radial part removed (``along``: a
filter lag shows as a negative mean, the estimate behind the truth), and across both
(``across``). Means and standard deviations are over the captures where the tracker
said ``ok`` (the same captures for every row), medians of the norm too; the
``dLoS`` line is the first arrival's distance (the LoS detector, ``d_los_m``) against
the true range. ``--truth-scene`` tracks the same captures with the world's true
room-wide parameters written as the scene (``World.as_scene``): what the tracker
could reach if the scene were right (the per-capture tilt and noise remain).
``--range-scale`` runs the tracker with the range scale in its state
(``TrackOptions.range_scale``). The ``radius`` lines (eighth session) say whether the
1-sigma accuracy radius is honest over the tracker's ``ok`` captures, filtered and
smoothed: the coverage (the fraction with |e| <= accuracy_m; about 0.6 for a right
Gaussian covariance), the mean of |e|^2 / accuracy_m^2 (1 for a right RMS radius) and its
radial (e_r^2 / P_rr) and across parts, and the median radius. ``--set`` changes a
TrackOptions field (``accel=`` sets the motion model's acceleration).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

from bench_track import cached_walk  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.testing import foreign  # noqa: E402
from workbench.track import Tracker, TrackOptions, smooth  # noqa: E402
from workbench.track.measure import LocatorMeasurer  # noqa: E402
from workbench.track.motion import MotionModel  # noqa: E402


def frames(path: np.ndarray, base: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per capture the unit vectors (radial, along the motion, across), each (n, 3)."""
    r = path - base
    r = r / np.linalg.norm(r, axis=1, keepdims=True)
    v = np.gradient(path, axis=0)
    m = v - np.sum(v * r, axis=1, keepdims=True) * r
    m = m / np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
    return r, m, np.cross(r, m)


def components(est: np.ndarray, path: np.ndarray, base: np.ndarray) -> np.ndarray:
    """(n, 4): radial, along, across error and its norm (nan where est is nan), m."""
    r, m, c = frames(path, base)
    e = est - path
    return np.column_stack([np.sum(e * r, 1), np.sum(e * m, 1), np.sum(e * c, 1),
                            np.linalg.norm(e, axis=1)])


def line(name: str, comp: np.ndarray, sel: np.ndarray) -> str:
    c = comp[sel & np.isfinite(comp[:, 3])]
    if len(c) == 0:
        return f"{name:<22} (none)"
    f = [f"{name:<22} n {len(c):3d}"]
    for k, lab in enumerate(("radial", "along", "across")):
        f.append(f"{lab} {c[:, k].mean() * 100:+5.2f} ± {c[:, k].std() * 100:4.2f}")
    f.append(f"|e| median {np.median(c[:, 3]) * 100:5.2f} p90 {np.percentile(c[:, 3], 90) * 100:5.2f} cm")
    return "  ".join(f)


def track(scene, caps, options: TrackOptions) -> tuple[Tracker, float]:
    loc = Locator(scene)
    tr = Tracker(LocatorMeasurer(loc), options)
    t = time.process_time()
    for k, c in enumerate(caps):
        tr.update(c, seq=k)
    return tr, (time.process_time() - t) / len(caps) * 1e3


def estimates(tr: Tracker, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(fix, filtered, smoothed) positions (n, 3; nan where none) and the statuses."""
    fix = np.full((n, 3), np.nan)
    filt = np.full((n, 3), np.nan)
    best = dict(tr.best_history)
    for u in tr.updates:
        if u.position_m is not None:
            filt[u.seq] = u.position_m
        h = best.get(u.seq)
        if h is not None:
            for s in h.history:
                if s.seq == u.seq and s.z is not None:
                    fix[u.seq] = s.z
    sm = np.array([np.full(3, np.nan) if u.position_m is None else u.position_m for u in smooth(tr)])
    return fix, filt, sm, [u.status for u in tr.updates]


def radius_lines(tr: Tracker, path: np.ndarray, base: np.ndarray, sel: np.ndarray) -> list[str]:
    """Whether the 1-sigma accuracy radius is honest, filtered and smoothed, over ``sel``: the
    coverage (the fraction of captures with |e| <= accuracy_m; about 0.6 for a Gaussian error
    whose covariance is the reported one: chi^2_3 or chi^2_2 at its mean), the mean of
    |e|^2 / accuracy_m^2 (1 where accuracy_m is a right RMS radius), the same ratio along the
    line of sight (e_r^2 / P_rr) and across it, and the median radius."""
    out = []
    r_hat = path - base
    r_hat = r_hat / np.linalg.norm(r_hat, axis=1, keepdims=True)
    for nm, ups in (("filtered", tr.updates), ("smoothed", smooth(tr))):
        e2, a2, er2, prr, et2, ptt = [], [], [], [], [], []
        for u in ups:
            if not sel[u.seq] or u.position_m is None or u.covariance is None:
                continue
            e = u.position_m - path[u.seq]
            p = np.asarray(u.covariance)[:3, :3]
            r = r_hat[u.seq]
            e2.append(float(e @ e))
            a2.append(float(np.trace(p)))
            er2.append(float(e @ r) ** 2)
            prr.append(float(r @ p @ r))
            et2.append(float(e @ e) - er2[-1])
            ptt.append(a2[-1] - prr[-1])
        if not e2:
            continue
        e2a, a2a = np.array(e2), np.array(a2)
        rad = np.mean(np.array(er2) / np.array(prr))
        out.append(f"radius {nm:<9} n {len(e2a):3d}  coverage {np.mean(e2a <= a2a):4.2f}  "
                   f"mean |e|^2/acc^2 {np.mean(e2a / a2a):5.2f}  radial {rad:5.2f}"
                   f"  across {np.mean(np.array(et2) / np.array(ptt)):5.2f}  median radius "
                   f"{np.median(np.sqrt(a2a)) * 100:4.2f} cm")
    return out


def summary(name: str, st: list[str], filt: np.ndarray, path: np.ndarray, cpu: float) -> str:
    ok = np.array([s == "ok" for s in st])
    err = np.where(ok, np.linalg.norm(filt - path, axis=1), np.inf)
    e_ok = np.linalg.norm(filt - path, axis=1)[ok]
    med = np.percentile(err, 50, method="higher") * 100
    p90 = np.percentile(err, 90, method="higher") * 100
    return (f"{name:<22} ok {ok.sum():3d}/{len(ok)}  median {med:5.2f}  p90 {p90:6.2f} cm  "
            f"ok>30cm {int(np.sum(e_ok > 0.3))}  cpu ms/capture {cpu:5.1f}")


def run(seed: int, n: int, a: argparse.Namespace, opts: TrackOptions) -> None:
    scene, path, caps = cached_walk(seed, n, a.cache)
    base = np.asarray(scene.base_position_m, float)
    print(f"# walk seed {seed}: {n} captures; load average {os.getloadavg()[0]:.1f}", flush=True)
    runs = [("scene as stated", scene, opts)]
    if a.truth_scene:
        runs.append(("true-parameters scene", foreign.mismatched_office(scene).as_scene(scene), opts))
    ok_ref = None
    for label, sc, o in runs:
        tr, cpu = track(sc, caps, o)
        fix, filt, sm, st = estimates(tr, n)
        ok = np.array([s == "ok" for s in st])
        if ok_ref is None:
            ok_ref = ok
        print(f"## {label}")
        print(summary("tracked", st, filt, path, cpu))
        sel = ok & ok_ref
        for nm, est in (("fix", fix), ("filtered", filt), ("smoothed", sm)):
            print(line(nm, components(est, path, base), sel))
        for ln in radius_lines(tr, path, base, ok):
            print(ln)
        rng_true = np.linalg.norm(path - base, axis=1)
        d = np.array([np.nan if u.d_los_m is None else u.d_los_m for u in tr.updates])
        dd = (d - rng_true)[sel & np.isfinite(d)]
        rel = ((np.linalg.norm(filt - base, axis=1) - rng_true) / rng_true)[sel]
        print(f"dLoS - range: {dd.mean() * 100:+.2f} ± {dd.std() * 100:.2f} cm;  filtered range error "
              f"/ range {rel.mean() * 100:+.3f} ± {rel.std() * 100:.3f} % (mean range "
              f"{rng_true[sel].mean():.2f} m)")
        rs = getattr(tr, "range_scale", None)
        if rs is not None:
            hist = np.array(rs.history) * 100
            marks = "  ".join(f"{k}: {hist[k - 1]:+.3f}" for k in (10, 25, 50, 100, 150)
                              if k <= len(hist))
            print(f"range scale: {rs.n_profiles} profiles, estimate {rs.offset * 100:+.3f} % "
                  f"(sd {rs.sd * 100:.3f} %), applied {tr.measurer.applied_range_scale() - 1:+.4%}; "
                  f"after profiles {marks}")
        if a.untracked and label == "scene as stated":
            loc = Locator(sc)
            un = np.full((n, 3), np.nan)
            un_ok = np.zeros(n, bool)
            t = time.process_time()
            for k, c in enumerate(caps):
                r = loc.locate(c.samples, t0_s=c.t0_s)
                if r.position_m is not None:
                    un[k] = r.position_m
                un_ok[k] = r.status == "ok"
            cpu_u = (time.process_time() - t) / n * 1e3
            print(summary("untracked", ["ok" if x else "no" for x in un_ok], un, path, cpu_u))
            print(line("untracked", components(un, path, base), sel))
            print(line("untracked (its ok)", components(un, path, base), un_ok))
        sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, action="append", required=True)
    ap.add_argument("-n", type=int, default=200)
    ap.add_argument("--untracked", action="store_true")
    ap.add_argument("--truth-scene", action="store_true")
    ap.add_argument("--range-scale", action="store_true")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--cache", help="a directory of synthesised walks (bench_track.py --cache)")
    a = ap.parse_args()
    opts = TrackOptions(rate_hz=10.0)
    for kv in a.set:
        k, v = kv.split("=")
        if k == "accel":
            opts = dataclasses.replace(opts, motion=MotionModel(accel_std_mps2=float(v)))
        else:
            t = float if getattr(opts, k) is None else type(getattr(opts, k))
            opts = dataclasses.replace(opts, **{k: t(v) if t is not bool else v == "1"})
    if a.range_scale:
        opts = dataclasses.replace(opts, range_scale=True)
    print(f"# track decomposition; NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'unset')}; "
          f"options changed: {a.set + (['range_scale'] if a.range_scale else [])}")
    for s in a.seed:
        run(s, a.n, a, opts)


if __name__ == "__main__":
    main()
