"""Stage 9c's cost before and after the furnok2 cut, on the development captures, one process.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_table_cost.py record FILE   # locate, keep 9c's inputs
    NUMBA_NUM_THREADS=1 python benchmarks/bench_table_cost.py replay FILE   # before vs after on them

``record`` draws bench_foreign.py's development captures (e 1005/1605/1705/1805/1799/5005, e-k
1009, a 1001, e-p 1006, e-h 1007: bench_foreign --reseed 0/600/700/800/794/4000 and 0, 20 each)
and locates those on which stage 9c ran (the per-capture list in benchmarks/results/foreign.txt,
"DEVELOPMENT, per capture"; on the others it does not run, so neither code is called), keeping
the inputs of stage 9c (the sphere's grid, the two match contexts, the ok decision, k_eff) and
the locate's status, error and CPU time. ``replay`` runs stage 9c on each capture's inputs with
the code before (benchmarks/_furniture_d6e00c2.py, a frozen copy) and the current code, CPU time
(time.process_time) of each, and compares the verdicts (judge_table's decision: status,
position, chi^2, alternatives, message): the locate's answer is the same wherever they agree,
stage 9c being the only code that changed.
"""

from __future__ import annotations

import os
import pickle
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import _furniture_d6e00c2 as before  # noqa: E402
import bench_foreign as bf  # noqa: E402

from workbench.match import Locator  # noqa: E402
from workbench.match import furniture as after  # noqa: E402
from workbench.scene import load_scene  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "foreign.txt"


def _dev_list() -> dict[tuple[str, int], list[int]]:
    """(set name, seed) -> the captures on which stage 9c ran (foreign.txt's per-capture list)."""
    txt = RESULTS.read_text().split("DEVELOPMENT, per capture")[1]
    want: dict[tuple[str, int], list[int]] = {}
    cur = None
    for line in txt.splitlines()[1:]:  # the header line's rest first
        m = re.match(r"# (.+) seed (\d+)$", line)
        if m:
            cur = (m.group(1).strip(), int(m.group(2)))
            want[cur] = []
            continue
        m = re.match(r"#(\d+)\s+\S+.* tab\s+([\d.]+)", line)
        if m and cur and float(m.group(2)) > 0:
            want[cur].append(int(m.group(1)))
        elif not line.startswith("#") or line.startswith("# ---"):
            break
    return want


def record(path: str) -> None:
    scene = load_scene("dijk2003-office")
    makers = bf.sets(scene)
    out = []
    for (name, seed), idx in _dev_list().items():
        _, make, other = makers[name]
        loc = Locator(other) if other is not None else Locator(scene)
        rec: list[dict] = []
        orig = loc._table

        def hook(dec, grid, ctx_coarse, ctx, axis, k_eff, _o=orig, _r=rec):  # type: ignore[no-untyped-def]
            _r.append(dict(dec=dec, pos=np.array(grid.positions), index=np.array(grid.index),
                           ctx_coarse=ctx_coarse, ctx=ctx, axis=np.array(axis), k_eff=k_eff))
            return _o(dec, grid, ctx_coarse, ctx, axis, k_eff)

        loc._table = hook  # type: ignore[method-assign]
        rng = np.random.default_rng(seed)
        for i in range(max(idx) + 1 if idx else 0):
            _, cap = make(i, rng)
            if i not in idx:
                continue
            rec.clear()
            t = time.process_time()
            r = loc.locate(cap.samples, t0_s=cap.t0_s)
            t = time.process_time() - t
            err = (float(np.linalg.norm(r.position_m - cap.position_m)) if r.position_m is not None
                   else float("nan"))
            out.append(dict(set=name, seed=seed, i=i, status=r.status, err=err, cpu=t,
                            inputs=list(rec)))
            print(f"{name[:3]} {seed} #{i} {r.status} {err * 100:.1f} cm cpu {t:.2f}", flush=True)
    with open(path, "wb") as f:
        pickle.dump(out, f)


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    return (a.status == b.status and np.array_equal(a.best.position_m, b.best.position_m)
            and a.best.chi2 == b.best.chi2 and a.message == b.message
            and len(a.alternatives) == len(b.alternatives)
            and all(np.array_equal(x.position_m, y.position_m)
                    for x, y in zip(a.alternatives, b.alternatives, strict=True)))


def replay(path: str) -> None:
    recs = pickle.load(open(path, "rb"))
    scene = load_scene("dijk2003-office")
    locs: dict[str, Locator] = {}
    makers = bf.sets(scene)
    print(f"# stage 9c before (d6e00c2) and after, same process, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} at the start")
    print("# set      seed  #   status       err_cm | 9c CPU s before  after  ratio | verdict "
          "same | locate CPU s (recorded, before)")
    tb, ta, rest, n_same = [], [], [], 0
    for r in recs:
        name = r["set"]
        if name not in locs:
            other = makers[name][2]
            locs[name] = Locator(other) if other is not None else Locator(scene)
        loc = locs[name]
        for a in r["inputs"]:
            kw = dict(base_m=np.asarray(loc.scene.base_position_m, dtype=float),
                      room_m=np.asarray(loc.scene.room.size_m, dtype=float),
                      speed_m_s=a["dec"].best.speed_m_s, ctx_coarse=a["ctx_coarse"], ctx=a["ctx"],
                      table_coarse=loc.table_coarse, table=loc.table, axis=a["axis"])
            jkw = dict(k_eff=a["k_eff"], evidence=loc.options.ambiguity_evidence,
                       separation_m=loc.options.separation_m)
            if not tb:  # compile both before timing
                before.table_search(loc.model, a["pos"], a["index"], sch=before.TableSchedule(), **kw)
                after.table_search(loc.model, a["pos"], a["index"], sch=after.TableSchedule(),
                                   answer_m=a["dec"].best.position_m, far_m=jkw["separation_m"], **kw)
            t = time.process_time()
            fb = before.table_search(loc.model, a["pos"], a["index"], sch=before.TableSchedule(), **kw)
            db = before.judge_table(a["dec"], fb, **jkw)
            t1 = time.process_time()
            fa = after.table_search(loc.model, a["pos"], a["index"], sch=after.TableSchedule(),
                                    answer_m=a["dec"].best.position_m, far_m=jkw["separation_m"], **kw)
            da = after.judge_table(a["dec"], fa, **jkw)
            t2 = time.process_time()
            same = _same(db, da)
            n_same += same
            tb.append(t1 - t)
            ta.append(t2 - t1)
            rest.append(max(r["cpu"] - (t1 - t), 1e-3))
            print(f"{name[:8]:<8} {r['seed']:>5} #{r['i']:<2} {r['status']:<12} {r['err'] * 100:6.1f} | "
                  f"{t1 - t:15.3f} {t2 - t1:6.3f} {(t2 - t1) / (t1 - t):6.2f} | {db.status:<9} "
                  f"{'yes' if same else 'NO'} | {r['cpu']:.2f}", flush=True)
    tb_a, ta_a, rest_a = np.array(tb), np.array(ta), np.array(rest)
    print(f"# {len(tb)} stage 9c runs; verdict identical on {n_same}")
    print(f"# 9c CPU median before {np.median(tb_a):.3f} s, after {np.median(ta_a):.3f} s; "
          f"median per-capture ratio after/before {np.median(ta_a / tb_a):.2f}; "
          f"sum before {tb_a.sum():.1f} s, after {ta_a.sum():.1f} s ({ta_a.sum() / tb_a.sum():.2f}x)")
    print(f"# 9c's cost as a fraction of the rest of its locate (recorded locate CPU less 9c before; "
          f"median): before {np.median(tb_a / rest_a):.2f}x, after {np.median(ta_a / rest_a):.2f}x")
    print(f"# end load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] not in ("record", "replay"):
        sys.exit("usage: bench_table_cost.py record|replay FILE")
    (record if sys.argv[1] == "record" else replay)(sys.argv[2])
