"""``workbench locate --export DIR``: the match map and the signatures of each capture.

Per capture ``seq`` (docs/commands.md describes every field):

* ``seq-NNNNNN.npz``: the grid stage (``theta``, ``phi``, ``match``,
  ``candidates_m``, ``grid_index``, ``grid_shape``, ``match_map``: the
  (theta, phi) image with NaN outside the room), the measured signature
  (``time_s``, ``distance_m``, ``measured``), the predicted signature at the
  estimate (``predicted``, NaN without an estimate), the estimate, the
  alternatives and their scores, the truth if annotated, the fit (``chi2``,
  ``model_error``, ``speed_m_s``).
* ``seq-NNNNNN-map.csv``: one row per candidate: theta_rad, phi_rad, x_m, y_m, z_m, match.
* ``seq-NNNNNN-signature.csv``: one row per signature sample: time_s,
  distance_m, measured, predicted.

Files are written through a temporary name and renamed, so a file that exists
is complete.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, TextIO

import numpy as np

from ..capture import CaptureFrame
from ..match import LocateResult, Locator
from ._common import UsageError


def _nan(value: float | None) -> float:
    return float("nan") if value is None else float(value)


def predicted_signature(locator: Locator, cap: CaptureFrame, res: LocateResult) -> np.ndarray:
    """(K,) predicted signature at the estimate on the measured time axis (NaN without one)."""
    sig = res.signature
    if sig is None:
        return np.zeros(0)
    if res.position_m is None:
        return np.full(sig.time_s.shape, np.nan)
    pred = locator.predict(res.position_m, n_samples=int(cap.samples.size), t0_s=cap.t0_ns * 1e-9)
    if pred.time_s.shape == sig.time_s.shape and np.allclose(pred.time_s, sig.time_s):
        return np.asarray(pred.values, dtype=float)
    return np.interp(sig.time_s, pred.time_s, pred.values, left=np.nan, right=np.nan)


def match_map(res: LocateResult) -> np.ndarray:
    """(n_theta, n_phi) match values of the grid stage, NaN where no candidate (outside the room)."""
    out = np.full(res.grid_shape, np.nan)
    if res.match.size:
        out[res.grid_index[:, 0], res.grid_index[:, 1]] = res.match
    return out


def export_capture(folder: Path, locator: Locator, cap: CaptureFrame, res: LocateResult,
                   row: dict[str, Any]) -> list[Path]:
    """Write the three files of one capture; returns their paths."""
    stem = folder / f"seq-{cap.seq:06d}"
    sig = res.signature
    time_s = np.zeros(0) if sig is None else np.asarray(sig.time_s, dtype=float)
    measured = np.zeros(0) if sig is None else np.asarray(sig.values, dtype=float)
    distance = np.zeros(0) if sig is None else np.asarray(sig.distance_m, dtype=float)
    predicted = predicted_signature(locator, cap, res)
    alts = np.asarray(res.alternatives_m, dtype=float).reshape(-1, 3)
    alt_scores = np.asarray([_nan(v) for v in row["alternative_scores"]], dtype=float)
    arrays: dict[str, Any] = {
        "seq": np.int64(cap.seq), "status": np.str_(res.status), "metric": np.str_(res.metric),
        "theta": res.theta, "phi": res.phi, "match": res.match, "candidates_m": res.candidates_m,
        "grid_index": res.grid_index, "grid_shape": np.asarray(res.grid_shape, dtype=np.int64),
        "match_map": match_map(res),
        "time_s": time_s, "distance_m": distance, "measured": measured, "predicted": predicted,
        "position_m": np.full(3, np.nan) if res.position_m is None else res.position_m,
        "alternatives_m": alts, "alternative_scores": alt_scores,
        "truth_m": np.asarray(row["truth_m"] if row["truth_m"] is not None else [np.nan] * 3,
                              dtype=float),
        "match_value": _nan(res.match_value), "chi2": _nan(res.chi2),
        "model_error": np.asarray(res.model_error if res.model_error is not None
                                  else (np.nan, np.nan), dtype=float),
        "speed_m_s": _nan(res.speed_m_s), "los_distance_m": _nan(res.d_los_m),
    }
    npz = stem.with_name(stem.name + ".npz")
    _atomic(npz, lambda f: np.savez_compressed(f, **arrays), "wb")
    map_csv = stem.with_name(stem.name + "-map.csv")

    def write_map(f: TextIO) -> None:
        w = csv.writer(f)
        w.writerow(["theta_rad", "phi_rad", "x_m", "y_m", "z_m", "match"])
        for th, ph, x, m in zip(res.theta, res.phi, res.candidates_m, res.match, strict=True):
            w.writerow([f"{th:.6f}", f"{ph:.6f}", f"{x[0]:.5f}", f"{x[1]:.5f}", f"{x[2]:.5f}",
                        f"{m:.6g}"])

    _atomic(map_csv, write_map, "w")
    sig_csv = stem.with_name(stem.name + "-signature.csv")

    def write_sig(f: TextIO) -> None:
        w = csv.writer(f)
        w.writerow(["time_s", "distance_m", "measured", "predicted"])
        for row_t in zip(time_s, distance, measured, predicted, strict=True):
            w.writerow([f"{row_t[0]:.9g}", f"{row_t[1]:.6g}", f"{row_t[2]:.6g}", f"{row_t[3]:.6g}"])

    _atomic(sig_csv, write_sig, "w")
    return [npz, map_csv, sig_csv]


def _atomic(path: Path, write: Callable[[Any], None], mode: str) -> None:
    """Write ``path`` through ``write(file)`` on a temporary name, then rename it."""
    tmp = path.with_name(f".{path.name}.part")
    try:
        f: IO[Any]
        if mode == "w":
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                write(f)
        else:
            with open(tmp, "wb") as f:
                write(f)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None
