"""Stage 9's side move, capture by capture: its gain against its bound (round 2, seventh session).

    NUMBA_NUM_THREADS=1 PYTHONPATH=$PWD python benchmarks/diag_side_moves.py --reseeds 1300,1400 [--n 20]

Each capture of bench_foreign's set e-h (``--reseed K`` for each K) is located twice: with the
side move off (``OffSphereSchedule.side_moves=False``: the side fit only a rival) and in its
first form (``side_move_trials=False``: the ambiguity evidence alone). Stage 9's own side fits
and verdicts are recorded by wrapping :func:`workbench.match.offsphere.judge_side` where the
locator calls it (this script only; nothing in the package is changed). Per capture that
stage 9's side test judged: the answer's chi^2 on the common window, the best far side fit's
chi^2 and distance to the truth, its gain ln LR over the answer, the bound of the default
(second) form ln(evidence x N), and the second form's result: the first form's where the gain
passes the bound, the move-off result otherwise (the two forms differ only there). Then, per
set, the LoS-clear captures' ok count with the move off and in the second form.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
from typing import Any

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
import bench_foreign as bf  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.match.offsphere import quasi_delta  # noqa: E402
from workbench.scene import load_scene  # noqa: E402

LOC = importlib.import_module("workbench.match.locate")
SIDE: list[dict[str, Any]] = []


def _recording(real: Any) -> Any:
    def judge_side(h0: float, pos: np.ndarray, fits: list[Any], **kw: Any) -> Any:
        v = real(h0, pos, fits, **kw)
        SIDE.append(dict(h0=h0, pos=np.array(pos), fits=[(f.position_m.copy(), f.chi2) for f in fits],
                         k_eff=kw["k_eff"], move_evidence=kw.get("move_evidence")))
        return v
    return judge_side


def main() -> None:
    args = sys.argv[1:]
    reseeds = [int(x) for x in args[args.index("--reseeds") + 1].split(",")]
    n = int(args[args.index("--n") + 1]) if "--n" in args else 20
    LOC.judge_side = _recording(LOC.judge_side)  # type: ignore[attr-defined]
    scene = load_scene("dijk2003-office")
    seed0, make, _ = bf.sets(scene)["e-h holder's body"]
    loc = Locator(scene)
    sch = loc.options.off_sphere_schedule
    off = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, side_moves=False))
    first = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, side_moves=True,
                                                                     side_move_trials=False))
    near = sch.side_near_m
    for rs in reseeds:
        seed = seed0 + rs
        rng = np.random.default_rng(seed)
        counts = [0, 0, 0]  # clear, ok with the move off, ok in the second form
        for i in range(n):
            _, cap = make(i, rng)
            got = []
            for lc in (off, first):
                SIDE.clear()
                r = lc.locate(cap.samples, t0_s=cap.t0_s)
                err = np.nan if r.position_m is None else float(np.linalg.norm(r.position_m - cap.position_m))
                got.append((r.status, err, list(SIDE)))
            (st0, e0, side), (st1, e1, _) = got
            second = (st0, e0)
            los = "blocked" if cap.los_blocked else "clear  "
            line = f"e-h {seed} #{i:<2} {los} off {st0:<11} {e0 * 100:7.1f} cm"
            if side:
                s = side[0]
                far = [f for f in s["fits"] if np.linalg.norm(f[0] - s["pos"]) > near]
                if far:
                    gain = quasi_delta(s["h0"], far[0][1], s["k_eff"]) / 2
                    bound = float(np.log(s["move_evidence"]))
                    if (st1, e1) != (st0, e0) and gain > bound:
                        second = (st1, e1)
                    line += (f" | answer {s['h0']:.2f} side {far[0][1]:.2f} "
                             f"({np.linalg.norm(far[0][0] - cap.position_m) * 100:.0f} cm from the truth) "
                             f"gain {gain:5.1f} bound {bound:4.1f} | first form {st1:<11} {e1 * 100:7.1f} cm")
            line += f" | second form {second[0]:<11} {second[1] * 100:7.1f} cm"
            print(line, flush=True)
            if not cap.los_blocked:
                counts[0] += 1
                counts[1] += st0 == "ok"
                counts[2] += second[0] == "ok"
        print(f"# e-h {seed}: LoS clear {counts[0]}, ok with the move off {counts[1]}, "
              f"in the second form {counts[2]}", flush=True)


if __name__ == "__main__":
    main()
