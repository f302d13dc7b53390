"""Per-capture statistics of the locator's answers on bench_foreign's sets (issue 13, unknown furniture).

    NUMBA_NUM_THREADS=1 python benchmarks/bench_foreign_stats.py SET[,SET] RESEED[,RESEED]
    e.g. ... e 600,800,794,0,700  and  ... a,b,e-p,e-k 0   (the study of docs/blocked-los.md
    "Unknown furniture"; output in benchmarks/results/foreign_stats.txt)

Per answer with a position: status, error (cm), whether the LoS is blocked; at the answer: chi2
per sample (stated weights, the answer's window), its p-value over k_eff independent samples,
the unexplained share u (offsphere.unexplained_share), the unexplained and the positive-residual
shares of the signature's energy (fu, fp), the largest pulse-long sum of positive standardised
residuals (peak) and where in the window (peak_at, path m), chi2 of the window's first 1.5 m and
of the rest (ce, cl), the height z; chi2 and u at the truth (the answer's speed); the model error
stage 6 fitted; the locate's wall time; the position, its distance to the nearest counted surface
(surf, as offsphere.at_surface), which paths merge (offsphere.merged_paths), whether stage 9 ran,
and the message. The locator as it is, except that the doubt step is off (so that the answers
are those the doubt step judges).
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_foreign import sets  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.match.blocked import fit_p_value  # noqa: E402
from workbench.match.locate import LocateResult  # noqa: E402
from workbench.match.offsphere import (
    merged_paths,  # noqa: E402
    unexplained_share,  # noqa: E402
)
from workbench.match.score import expected_envelopes  # noqa: E402
from workbench.scene import Scene, load_scene  # noqa: E402


def stats(loc: Locator, r: LocateResult, x: np.ndarray) -> dict[str, float]:
    ctx = r.context
    assert ctx is not None and r.speed_m_s is not None  # the caller checks (a result with a position)
    e = expected_envelopes(loc.model, x[None], r.speed_m_s, axis=loc.receiver_axis,
                           t_origin_s=ctx.t_origin_s, table=loc.table, comp=ctx.comp)[0][:ctx.s.size]
    s, w = ctx.s, ctx.w
    g = float(np.sum(w * s * e) / np.sum(w * e * e))
    res = s - g * e
    chi2 = float(np.sum(w * res**2) / s.size)
    pw = loc.pulses.pulse_width
    k_eff = s.size / pw
    z2 = w * res**2
    pos = np.where(res > 0, z2, 0.0)
    n = max(1, int(round(pw)))
    ker = np.ones(n)
    run_pos = np.convolve(pos, ker, "same")
    dm = ctx.sample_period_s * loc.model.speed_m_s
    # energy measures (unweighted)
    frac_unexpl = float(np.sum(res**2) / np.sum(s**2))
    frac_pos = float(np.sum(np.where(res > 0, res**2, 0)) / np.sum(s**2))
    # early part: first 1.5 m of path after the window start
    k1 = int(1.5 / dm)
    chi_early = float(np.sum(z2[:k1]) / max(1, min(k1, s.size)))
    chi_late = float(np.sum(z2[k1:]) / max(1, s.size - k1))
    return dict(chi2=chi2, p=fit_p_value(chi2, k_eff), k_eff=k_eff,
                u=unexplained_share(s, w, e), fu=frac_unexpl, fp=frac_pos,
                peak=float(run_pos.max()), peak_at=float(np.argmax(run_pos) * dm),
                ce=chi_early, cl=chi_late, z=float(x[2]))


def _where(scene: Scene, x: np.ndarray) -> str:
    """The position, its distance to the nearest surface offsphere.at_surface counts (not the
    base station's own walls) and which of its paths merge (offsphere.merged_paths)."""
    base, room = np.asarray(scene.base_position_m), np.asarray(scene.room.size_m)
    d = [abs(float(x[a]) - wall) for a in range(3) for wall in (0.0, float(room[a]))
         if abs(2.0 * (wall - base[a])) >= 0.3]
    merged = merged_paths(x, base, room, within_m=0.11525, min_image_sep_m=0.3)
    return f"x={np.round(x, 3).tolist()} surf={min(d):.3f} merged={merged}"


def main() -> None:
    names = sys.argv[1].split(",")
    reseeds = [int(v) for v in sys.argv[2].split(",")]
    scene = load_scene("dijk2003-office")
    base = Locator(scene)
    base = base.with_options(off_sphere_schedule=dataclasses.replace(
        base.options.off_sphere_schedule, doubt=False))
    allsets = sets(scene)
    for name in names:
        full = next(k for k in allsets if k.split()[0] == name)
        seed0, make, other = allsets[full]
        loc = (Locator(other).with_options(off_sphere_schedule=base.options.off_sphere_schedule)
               if other is not None else base)
        for rs in reseeds:
            seed = seed0 + rs
            rng = np.random.default_rng(seed)
            for i in range(20):
                _, cap = make(i, rng)
                t = time.perf_counter()
                r = loc.locate(cap.samples, t0_s=cap.t0_s)
                dt = time.perf_counter() - t
                if r.position_m is None or r.context is None:
                    print(f"{name} {seed} #{i} {r.status} - blk={cap.los_blocked}", flush=True)
                    continue
                err = float(np.linalg.norm(r.position_m - cap.position_m))
                a = stats(loc, r, np.asarray(r.position_m))
                tr = stats(loc, r, np.asarray(cap.position_m))
                print(f"{name} {seed} #{i} {r.status} err {err*100:.1f} blk={int(cap.los_blocked)} "
                      + " ".join(f"{k}={v:.3g}" for k, v in a.items())
                      + f" | truth chi2={tr['chi2']:.3g} u={tr['u']:.3g} | me={r.model_error} t={dt:.1f}"
                      + " | " + _where(scene, np.asarray(r.position_m))
                      + f" s9={'off_sphere' in r.timings_s} msg={r.message[:80]!r}",
                      flush=True)


if __name__ == "__main__":
    main()
