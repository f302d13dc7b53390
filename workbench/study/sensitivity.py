"""Sensitivity of the locator to errors in the scene's parameters, on dask.distributed.

For each parameter key (:mod:`workbench.study.params`) and error size, N
captures are synthesised in a world where that parameter is off by that much,
and located with the scene as stated. The same seed gives the same positions,
SNRs, gains and noise for every key and error (common random numbers), so rows
differ by the error alone. One extra row, ``parameter = "none"``, is the same
captures with no error: the baseline.

The work is split into tasks of a few captures each (:func:`run_chunk`, a
plain function of picklable arguments) and submitted to a dask.distributed
``Client``: a ``LocalCluster`` on this machine by default (one single-threaded
worker process per core), or any cluster whose workers have the package
installed. The driver is :func:`sensitivity`; rows are plain dictionaries
``{parameter, unit, error, n, median_m, p90_m, ok_frac, gross, ...}``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..match import LocateOptions, Locator
from ..match.evaluate import SyntheticCapture, evaluate
from ..physics.synth import synthesise_capture
from ..scene import Scene
from .params import PARAMETERS, check_parameter, world

__all__ = ["SweepSpec", "run_chunk", "sensitivity", "rows_from", "format_table", "write_figure",
           "local_client"]

#: An ``ok`` answer further than this from the truth is a gross error, m.
GROSS_M = 0.30


@dataclass(frozen=True)
class SweepSpec:
    """What to synthesise: N positions from one seed, their SNR and height ranges."""

    positions: int = 20
    seed: int = 0
    snr_db: tuple[float, float] = (24.0, 30.0)
    heights_m: tuple[float, float] = (1.0, 1.6)
    margin_m: float = 0.2
    n_samples: int = 12500

    def validated(self, scene: Scene) -> SweepSpec:
        if self.positions < 1:
            raise ParameterError(f"positions must be at least 1, got {self.positions}")
        lo, hi = self.snr_db
        if not lo <= hi:
            raise ParameterError(f"snr_db range must be LO <= HI, got {self.snr_db}")
        a, b = self.heights_m
        if not 0 < a <= b < scene.room.size_m[2]:
            raise ParameterError(f"heights_m must lie inside the room, got {self.heights_m}")
        return self


def _capture(scene: Scene, key: str, error: float, spec: SweepSpec, i: int) -> SyntheticCapture:
    """Capture i of the sweep: the same draws for every key and error."""
    rng = np.random.default_rng([spec.seed, i])
    size = np.asarray(scene.room.size_m)
    m = spec.margin_m
    x = np.array([rng.uniform(m, size[0] - m), rng.uniform(m, size[1] - m),
                  rng.uniform(*spec.heights_m)])
    snr = float(rng.uniform(*spec.snr_db))
    headroom = float(rng.uniform(0.2, 0.9))
    w, axis = world(scene, key, error, np.random.default_rng([spec.seed, i, 1]))
    y = synthesise_capture(w, x, receiver_axis=axis, snr_db=snr, headroom=headroom, rng=rng,
                           n_samples=spec.n_samples)
    return SyntheticCapture(truth_m=x, axis=axis, snr_db=snr, samples=y)


def run_chunk(scene: Scene, key: str, error: float, spec: SweepSpec, indices: Sequence[int],
              options: LocateOptions | None = None) -> list[dict[str, Any]]:
    """Synthesise and locate captures ``indices`` of one (key, error): a dask task.

    ``key = "none"`` is the baseline (no error). Returns one dictionary per
    capture: index, status, error_m (None when not located).
    """
    k = "temperature_c" if key == "none" else key
    e = 0.0 if key == "none" else error
    caps = [_capture(scene, k, e, spec, i) for i in indices]
    ev = evaluate(scene, caps, locator=Locator(scene, options))
    return [{"index": int(i), "status": r.status,
             "error_m": None if not np.isfinite(err) else float(err)}
            for i, r, err in zip(indices, ev.results, ev.errors_m, strict=True)]


def rows_from(results: dict[tuple[str, float], list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row of statistics per (key, error), in insertion order."""
    rows = []
    for (key, error), caps in results.items():
        caps = sorted(caps, key=lambda c: c["index"])
        err = np.array([np.nan if c["error_m"] is None else c["error_m"] for c in caps])
        ok = np.array([c["status"] == "ok" for c in caps])
        located = np.isfinite(err)
        rows.append({
            "parameter": key, "unit": PARAMETERS.get(key, ("", ""))[0], "error": float(error),
            "n": len(caps),
            "median_m": float(np.median(err[located])) if located.any() else None,
            "p90_m": float(np.percentile(err[located], 90)) if located.any() else None,
            "ok_frac": float(ok.mean()) if caps else None,
            "gross": int(np.sum(err[ok] > GROSS_M)),
            "ok": int(ok.sum()),
            "ambiguous": sum(c["status"] == "ambiguous" for c in caps),
            "no_los": sum(c["status"] == "no_los" for c in caps),
            "bad_capture": sum(c["status"] == "bad_capture" for c in caps),
            "median_ok_m": float(np.median(err[ok])) if ok.any() else None,
        })
    return rows


def local_client(n_workers: int | None = None) -> Any:
    """A ``Client`` on a new ``LocalCluster``: one single-threaded process per core, loopback only."""
    from distributed import Client, LocalCluster

    n = n_workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None)
    return Client(cluster)


def sensitivity(scene: Scene, vary: Sequence[tuple[str, Sequence[float]]], spec: SweepSpec, *,
                client: Any, options: LocateOptions | None = None, chunk: int = 4,
                baseline: bool = True,
                progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run a sweep on ``client`` (a ``distributed.Client``) and return its rows.

    vary : [(key, [error, ...]), ...]. Each error is checked in the driver (one
        capture's world is built) before anything is submitted, so a bad value
        fails at once with a readable :class:`ParameterError`.
    progress : called with (captures done, captures total) as tasks finish.
    """
    from distributed import as_completed

    spec = spec.validated(scene)
    jobs: list[tuple[str, float]] = [("none", 0.0)] if baseline else []
    for key, errors in vary:
        check_parameter(key)
        if not errors:
            raise ParameterError(f"{key}: no error sizes given")
        for e in errors:
            world(scene, key, e, np.random.default_rng(0))  # raises for an impossible world
            jobs.append((key, float(e)))
    results: dict[tuple[str, float], list[dict[str, Any]]] = {j: [] for j in jobs}
    scene_f = client.scatter(scene, broadcast=True)
    futures = {}
    for key, e in jobs:
        for start in range(0, spec.positions, chunk):
            idx = list(range(start, min(start + chunk, spec.positions)))
            f = client.submit(run_chunk, scene_f, key, e, spec, idx, options, pure=False)
            futures[f] = (key, e)
    total = len(jobs) * spec.positions
    done = 0
    for f in as_completed(list(futures)):
        part = f.result()
        results[futures[f]].extend(part)
        done += len(part)
        if progress:
            progress(done, total)
    return rows_from(results)


def _fmt(v: float | None, scale: float = 100.0, digits: int = 2) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of the rows (errors in cm)."""
    lines = ["| parameter | error | n | ok | ambiguous | median (cm) | p90 (cm) | ok > 30 cm |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        err = "-" if r["parameter"] == "none" else f"{r['error']:+g} {r['unit']}"
        lines.append(f"| {r['parameter']} | {err} | {r['n']} | {r['ok']} | {r['ambiguous']} | "
                     f"{_fmt(r['median_m'])} | {_fmt(r['p90_m'])} | {r['gross']} |")
    return "\n".join(lines)


def write_figure(rows: Sequence[dict[str, Any]], path: str | Path, *, title: str = "") -> Path:
    """Located error (median, p90) and ok fraction against the parameter error, a panel each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = next((r for r in rows if r["parameter"] == "none"), None)
    keys = list(dict.fromkeys(r["parameter"] for r in rows if r["parameter"] != "none"))
    n = max(len(keys), 1)
    cols = min(n, 3)
    nrows = -(-n // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.2 * nrows), squeeze=False)
    for ax, key in zip(axes.flat, keys, strict=False):
        rs = sorted([r for r in rows if r["parameter"] == key], key=lambda r: r["error"])
        if base is not None and all(r["error"] != 0 for r in rs):
            rs = sorted([{**base, "error": 0.0}, *rs], key=lambda r: r["error"])
        x = [r["error"] for r in rs]
        med = [np.nan if r["median_m"] is None else r["median_m"] * 100 for r in rs]
        p90 = [np.nan if r["p90_m"] is None else r["p90_m"] * 100 for r in rs]
        ax.plot(x, med, "o-", label="median")
        ax.plot(x, p90, "s--", label="p90")
        ax.set_yscale("log")
        ax.set_xlabel(f"{key} error ({PARAMETERS[key][0]})")
        ax.set_ylabel("3D error (cm)")
        ax.grid(True, which="both", alpha=0.3)
        ax2 = ax.twinx()
        ax2.plot(x, [r["ok_frac"] for r in rs], "^:", color="tab:green", label="ok fraction")
        ax2.set_ylim(0, 1.05)
        ax2.set_ylabel("ok fraction", color="tab:green")
        for r in rs:
            if r["gross"]:
                ax.annotate(f"{r['gross']} gross", (r["error"], p90[rs.index(r)]), fontsize=7,
                            textcoords="offset points", xytext=(3, 3), color="tab:red")
        if key == keys[0]:
            h1, l1 = ax.get_legend_handles_labels()
            h2, l2 = ax2.get_legend_handles_labels()
            ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="lower right")
    for ax in list(axes.flat)[len(keys):]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
