"""A/B timing of the locator: an old git revision against the working tree, in one run.

    python benchmarks/bench_locate_ab.py [--rev f362425] [--new REV] [--n 12] [--repeat 3]

On a machine shared with other work, two benchmark runs made at different
times are not comparable. So this script exports the old revision's code
(``git archive``) into a temporary folder and starts two worker processes, one
importing the old ``workbench`` and one the current one. Both locate the same
captures (made once, by the current code, and handed to both as one file),
taking turns capture by capture, with the order within each pair alternating,
so that both see the same load. Each worker times its own ``locate`` call
(no inter-process traffic inside the timing). Printed: the median time of
each, the median of the per-capture ratios new / old, and whether both gave the
same answers.

The captures: the paper's position (SNR 27 dB), ``n`` positions of
``make_set`` with the exact model (seed 901) and ``n`` with the model mismatch
(seed 902), each located ``repeat`` times.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent

WORKER = r"""
import sys, time
import numpy as np
from workbench.match import Locator
from workbench.scene import load_scene
import workbench
caps = np.load(sys.argv[1])
loc = Locator(load_scene("dijk2003-office"))
for _ in range(2):
    loc.locate(caps["c0"])  # compile / load the kernels, warm the caches
print("ready", workbench.__file__, flush=True)
for line in sys.stdin:
    i = int(line)
    y = caps[f"c{i}"]
    t = time.perf_counter()
    r = loc.locate(y)
    dt = time.perf_counter() - t
    x = r.position_m if r.position_m is not None else [np.nan] * 3
    print(f"{dt!r} {r.status} {float(x[0])!r} {float(x[1])!r} {float(x[2])!r}", flush=True)
"""


def _export(rev: str, dest: Path) -> None:
    data = subprocess.run(["git", "-C", str(REPO), "archive", rev], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")


def _worker(root: Path, caps: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(root))
    p = subprocess.Popen([sys.executable, "-c", WORKER, str(caps)], cwd=root, env=env,
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()
    if not line.startswith("ready"):
        raise SystemExit(f"worker in {root} failed to start")
    print(f"# worker {line.split()[1]}", flush=True)
    return p


def _ask(p: subprocess.Popen[str], i: int) -> tuple[float, str, np.ndarray]:
    assert p.stdin is not None and p.stdout is not None
    p.stdin.write(f"{i}\n")
    p.stdin.flush()
    dt, status, *x = p.stdout.readline().split()
    return float(dt), status, np.array([float(v) for v in x])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="f362425", help="the old revision (default f362425)")
    ap.add_argument("--new", default=None,
                    help="the new revision (default: the working tree)")
    ap.add_argument("--n", type=int, default=12, help="captures per set (default 12)")
    ap.add_argument("--repeat", type=int, default=3, help="locates per capture (default 3)")
    args = ap.parse_args()

    sys.path.insert(0, str(REPO))
    from workbench.match.evaluate import MISMATCH, make_set
    from workbench.physics.synth import synthesise_capture
    from workbench.scene import load_scene

    scene = load_scene("dijk2003-office")
    caps = [synthesise_capture(scene, [2.6, 1.7, 1.27], snr_db=27.0, rng=1)]
    caps += [c.samples for c in make_set(scene, args.n, seed=901)]
    caps += [c.samples for c in make_set(scene, args.n, seed=902, perturb=MISMATCH)]
    rev = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], check=True,
                         capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "workbench"],
                           check=True, capture_output=True, text=True).stdout.strip()
    new_name = (f"{args.new}" if args.new else
                f"the working tree (HEAD {rev}{', modified' if dirty else ''})")
    print(f"# locator A/B: old {args.rev} against {new_name}, {os.cpu_count()} cores, "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}")
    print(f"# {len(caps)} captures (paper position; make_set seed 901 clean, 902 mismatch), "
          f"{args.repeat} rounds, turns alternating")
    with tempfile.TemporaryDirectory() as tmp:
        old_root = Path(tmp) / "old"
        old_root.mkdir()
        _export(args.rev, old_root)
        npz = Path(tmp) / "caps.npz"
        np.savez(npz, **{f"c{i}": y for i, y in enumerate(caps)})
        new_root = REPO
        if args.new:
            new_root = Path(tmp) / "new"
            new_root.mkdir()
            _export(args.new, new_root)
        old, new = _worker(old_root, npz), _worker(new_root, npz)
        t_old: list[float] = []
        t_new: list[float] = []
        ratios: list[float] = []
        same, worst = 0, 0.0
        k = 0
        for _ in range(args.repeat):
            for i in range(len(caps)):
                first, second = (old, new) if k % 2 == 0 else (new, old)
                a = _ask(first, i)
                b = _ask(second, i)
                (ro, rn) = (a, b) if first is old else (b, a)
                k += 1
                t_old.append(ro[0])
                t_new.append(rn[0])
                ratios.append(rn[0] / ro[0])
                if ro[1] == rn[1] and (np.all(np.isnan(ro[2])) or np.array_equal(ro[2], rn[2])):
                    same += 1
                d = float(np.linalg.norm(ro[2] - rn[2])) if not np.any(np.isnan(ro[2])) else 0.0
                worst = max(worst, d)
        for p in (old, new):
            assert p.stdin is not None
            p.stdin.close()
            p.wait()
    to, tn = np.array(t_old) * 1e3, np.array(t_new) * 1e3
    r = np.array(ratios)
    print(f"old  {args.rev:>10}: median {np.median(to):6.1f} ms (p90 {np.percentile(to, 90):6.1f})")
    print(f"new  {args.new or 'tree':>10}: median {np.median(tn):6.1f} ms (p90 {np.percentile(tn, 90):6.1f})")
    print(f"ratio new / old, per capture: median {np.median(r):.3f} "
          f"(p10 {np.percentile(r, 10):.3f}, p90 {np.percentile(r, 90):.3f}); "
          f"ratio of medians {np.median(tn) / np.median(to):.3f}")
    print(f"same status and bitwise-equal position: {same} of {len(r)} locates "
          f"(largest position difference {worst:.2e} m)")


if __name__ == "__main__":
    main()
