"""Issue 14 item 16: ``locate`` exports the fit, the match map and the signatures.

Regression: the JSON rows lacked chi^2, the model error, the fitted sound speed
and the alternatives' scores, and nothing exported the match map or the measured
and predicted signatures. Checked against the library run in this process (the
same capture located by :class:`Locator` directly) and against the files' own
internal consistency.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.capture import CaptureFrame, read_usig
from workbench.match import Locator
from workbench.scene import Scene

HANG_GUARD_S = 300.0
TRUTH = (1.5, 3.0, 1.2)


def wb(*args: str) -> subprocess.CompletedProcess[str]:
    r = subprocess.run([sys.executable, "-m", "workbench", *args], capture_output=True,
                       text=True, timeout=HANG_GUARD_S)
    assert r.returncode == 0, r.stderr
    return r


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, list[dict]]:
    tmp = tmp_path_factory.mktemp("export")
    rec = tmp / "c.usig"
    wb("simulate", "dijk2003-office", "--rx", *map(str, TRUTH), "--frames", "2", "--seed", "9",
       "-o", str(rec))
    out = tmp / "missing-yet" / "exp"  # made by --export
    rows = [json.loads(x) for x in
            wb("locate", "dijk2003-office", str(rec), "--json", "--export", str(out))
            .stdout.splitlines()]
    return rec, out, rows


def test_json_rows_have_the_fit(run: tuple[Path, Path, list[dict]], office: Scene) -> None:
    rec, _, rows = run
    caps = [f for f in read_usig(rec)[0] if isinstance(f, CaptureFrame)]
    locator = Locator(office)
    for row, cap in zip(rows[:-1], caps, strict=True):
        res = locator.locate(cap.samples, t0_s=cap.t0_ns * 1e-9, sample_rate_hz=cap.sample_rate_hz)
        assert row["status"] == res.status == "ok"
        assert res.chi2 is not None and res.speed_m_s is not None and res.model_error is not None
        assert row["chi2"] == pytest.approx(res.chi2, abs=1e-5)
        assert row["speed_m_s"] == pytest.approx(res.speed_m_s, abs=1e-3)
        assert row["model_error"] == pytest.approx(list(res.model_error), abs=1e-5)
        assert len(row["alternative_scores"]) == len(row["alternatives"])
        for alt, score in zip(res.alternatives_m, row["alternative_scores"], strict=True):
            assert score == pytest.approx(locator.score(res, alt), abs=1e-5)
    assert "summary" in rows[-1]


def test_export_files_per_capture(run: tuple[Path, Path, list[dict]]) -> None:
    _, out, rows = run
    names = sorted(p.name for p in out.iterdir())
    assert names == ["locate.jsonl", "seq-000000-map.csv", "seq-000000-signature.csv",
                     "seq-000000.npz", "seq-000001-map.csv", "seq-000001-signature.csv",
                     "seq-000001.npz"]
    jsonl = [json.loads(x) for x in (out / "locate.jsonl").read_text().splitlines()]
    assert jsonl == rows  # the same rows and summary as stdout


def test_export_npz_match_map_and_signatures(run: tuple[Path, Path, list[dict]],
                                             office: Scene) -> None:
    _, out, rows = run
    for row in rows[:-1]:
        z = np.load(out / f"seq-{row['seq']:06d}.npz")
        n = row["candidates"]
        assert z["theta"].shape == z["phi"].shape == z["match"].shape == (n,)
        assert z["candidates_m"].shape == (n, 3)
        assert tuple(z["match_map"].shape) == tuple(z["grid_shape"])
        assert np.count_nonzero(np.isfinite(z["match_map"])) == n  # NaN outside the room
        it, ip = z["grid_index"].T
        assert np.array_equal(z["match_map"][it, ip], z["match"])
        # the candidates lie on the LoS sphere about the base station at the stated angles
        # (theta azimuth from +x, phi elevation; r rounded to 0.1 mm in the row)
        r = row["los_distance_m"]
        u = np.stack([np.cos(z["phi"]) * np.cos(z["theta"]), np.cos(z["phi"]) * np.sin(z["theta"]),
                      np.sin(z["phi"])], axis=1)
        centre = z["candidates_m"] - r * u
        assert np.allclose(centre, office.base_position_m, atol=2e-4)
        # the estimate and the fit as in the row
        assert np.allclose(z["position_m"], row["position_m"], atol=1e-4)
        assert float(z["chi2"]) == pytest.approx(row["chi2"], abs=1e-5)
        assert np.allclose(z["truth_m"], TRUTH)
        # measured and predicted signatures on one time axis; the prediction at the
        # estimate explains the measurement inside the matching range (LoS .. 8 m)
        t, m, p = z["time_s"], z["measured"], z["predicted"]
        assert t.shape == m.shape == p.shape and np.all(np.diff(t) > 0)
        window = (z["distance_m"] > r - 0.2) & (z["distance_m"] < 8.0)
        assert np.corrcoef(m[window], p[window])[0, 1] > 0.95
        # a wrong pose does not explain it as well (the check can fail)
        assert np.corrcoef(m[window], np.roll(p, 40)[window])[0, 1] < 0.8


def test_export_csvs_hold_the_npz_values(run: tuple[Path, Path, list[dict]]) -> None:
    _, out, _ = run
    z = np.load(out / "seq-000001.npz")
    with open(out / "seq-000001-map.csv", newline="") as f:
        table = list(csv.reader(f))
    assert table[0] == ["theta_rad", "phi_rad", "x_m", "y_m", "z_m", "match"]
    vals = np.array(table[1:], dtype=float)
    assert vals.shape == (z["match"].size, 6)
    assert np.allclose(vals[:, 5], z["match"], rtol=1e-5, atol=1e-6)
    assert np.allclose(vals[:, 2:5], z["candidates_m"], atol=1e-5)
    with open(out / "seq-000001-signature.csv", newline="") as f:
        sig = list(csv.reader(f))
    assert sig[0] == ["time_s", "distance_m", "measured", "predicted"]
    s = np.array(sig[1:], dtype=float)
    assert np.allclose(s[:, 2], z["measured"], rtol=1e-5, atol=1e-6)
    assert np.allclose(s[:, 3], z["predicted"], rtol=1e-5, atol=1e-6)
