"""Start-up of a fresh process: the first locate with a cold kernel cache, then with a warm one.

Each trial is a new Python process that imports the package, loads the
shipped scene, synthesises one capture and locates it: the issue 9 snippet.
A cold trial gets an empty ``NUMBA_CACHE_DIR`` (numba compiles every kernel
and announces it on stderr); the warm trial after it reuses that folder
(numba loads the machine code from disk and prints nothing). Times are wall
clock, measured inside the process from its start (``import workbench``
included; the interpreter's own start-up, about 50 ms, is not), and the
process's CPU time (all threads), which depends less on the machine's load.
Quoted: medians over the trials, and the warm/cold ratio.

The machine is shared, so the absolute figures move with its load; the
ratio is measured in the same run.

Run: ``python benchmarks/bench_startup.py [--trials 3]``; writes
``benchmarks/results/startup.txt``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

TRIAL = r"""
import json, time
c0 = time.process_time()
t0 = time.perf_counter()
import workbench as wb
scene = wb.load_scene("dijk2003-office")
cap = wb.Synthesiser(scene).capture([2.6, 1.7, 1.27], snr_db=30.0, seed=1)
t1 = time.perf_counter()
loc = wb.Locator(scene)
res = loc.locate(cap.samples, t0_s=cap.t0_s)
t2 = time.perf_counter()
c2 = time.process_time()
res2 = loc.locate(cap.samples, t0_s=cap.t0_s)
t3 = time.perf_counter()
print(json.dumps({"setup_s": t1 - t0, "first_locate_s": t2 - t1, "to_first_result_s": t2 - t0,
                  "second_locate_s": t3 - t2, "cpu_to_first_result_s": c2 - c0, "status": res.status,
                  "error_cm": 100 * cap.error_m(res.position_m)}))
"""


def trial(cache: Path) -> tuple[dict[str, float], str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    r = subprocess.run([sys.executable, "-c", TRIAL], env=env, capture_output=True, text=True,
                       check=True)
    return json.loads(r.stdout), r.stderr


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("-o", "--output", type=Path,
                    default=Path(__file__).resolve().parent / "results" / "startup.txt")
    args = ap.parse_args()
    cold: list[dict[str, float]] = []
    warm: list[dict[str, float]] = []
    announced = silent = 0
    for i in range(args.trials):
        with tempfile.TemporaryDirectory(prefix="wb-numba-") as d:
            c, err_c = trial(Path(d))
            w, err_w = trial(Path(d))
        cold.append(c)
        warm.append(w)
        announced += "compiling kernels (first run only)" in err_c
        silent += "compiling" not in err_w
        print(f"trial {i + 1}: cold {c['to_first_result_s']:.2f} s, warm {w['to_first_result_s']:.2f} s",
              file=sys.stderr)

    def med(rows: list[dict[str, float]], key: str) -> float:
        return statistics.median(r[key] for r in rows)

    lines = [
        f"Start-up to the first located capture, fresh process, median of {args.trials} trials",
        "(python benchmarks/bench_startup.py; kernels cached in a fresh NUMBA_CACHE_DIR per trial)",
        "",
        f"{'':28s}{'cold cache':>12s}{'warm cache':>12s}",
    ]
    for key, label in (("setup_s", "import + scene + synthesise"),
                       ("first_locate_s", "Locator() + first locate"),
                       ("to_first_result_s", "total to first result"),
                       ("second_locate_s", "second locate"),
                       ("cpu_to_first_result_s", "CPU time to first result")):
        lines.append(f"{label:28s}{med(cold, key):11.2f}s{med(warm, key):11.2f}s")
    ratio = med(cold, "to_first_result_s") / med(warm, "to_first_result_s")
    lines += [
        "",
        f"warm start is {ratio:.0f}x faster than cold (same run)",
        f"first locate / second locate in the same process: cold "
        f"{med(cold, 'first_locate_s') / med(cold, 'second_locate_s'):.1f}x, warm "
        f"{med(warm, 'first_locate_s') / med(warm, 'second_locate_s'):.1f}x "
        "(what start-up adds over a steady-state locate; less sensitive to the load)",
        f"compile announced on stderr in {announced}/{args.trials} cold trials, "
        f"silent in {silent}/{args.trials} warm trials",
        f"statuses: cold {[r['status'] for r in cold]}, warm {[r['status'] for r in warm]}; "
        f"error {med(warm, 'error_cm'):.2f} cm",
        f"python {sys.version.split()[0]}, {os.cpu_count()} cores (shared with other work), "
        f"load average {os.getloadavg()[0]:.1f} at the end",
    ]
    text = "\n".join(lines) + "\n"
    print(text, end="")
    args.output.write_text(text)


if __name__ == "__main__":
    main()
