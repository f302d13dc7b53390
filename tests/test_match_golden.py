"""The locator split into stages (issue 9) gives the answers of the locator before the split.

``tests/data/locate_golden.json`` was written by ``tests/data/make_locate_golden.py``
with the locator of commit f362425 (one 846-line module), on 24 captures: exact
model and model mismatch, no LoS, a clipped capture, mirror-symmetric rooms and
three option variants. The split is a pure refactor. It is not bitwise
reproducible even with the old code: the compiled kernels' vectorised sums may
start at a different element depending on where an array happens to be
allocated, which moves a match value by about 1e-9 relative (seen once, on the
ncc case, with the old code itself). So the test allows 1e-6 m in positions and
a relative 1e-6 in chi^2 and match values (measured: positions agree to the last
bit on all 24 cases).

Regenerated once on purpose (issue 12): the baseband kernel lost fastmath's ``reassoc``
(its compiled and cached codes rounded apart), which moved the answers by float32
rounding: positions by at most 1.1 mm (mismatch-12-1), chi^2 by at most 1.1e-3 relative,
no status, candidate count or alternative changed.

The compiled kernels' float32 sums also round apart between machines: numba compiles for
the host CPU, so the vector width (AVX2 against AVX-512) changes the order of the sums. On
an AMD EPYC with AVX-512 (numba 0.68.1, llvmlite 0.50.0, numpy 2.4.6; round 2's eighth
session) every status, candidate count and alternative count still agreed, positions to
4e-8 m on 23 of the 24 cases, chi^2 and match values to 3.1e-5 relative (clean-11-2); the
one flat fit the reassoc change had moved most, mismatch-12-1, moved again by 0.75 mm and
1.1e-3 relative, as then. So the tolerances are 1e-6 m and 1e-4 relative, and for that
case (``FLAT``) 2e-3 m and 2e-3 relative, about twice what either rounding change gave.
"""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from workbench.match import LocateOptions, Locator

DATA = Path(__file__).parent / "data"


def _golden_module():
    spec = importlib.util.spec_from_file_location("make_locate_golden",
                                                  DATA / "make_locate_golden.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GOLDEN = json.loads((DATA / "locate_golden.json").read_text())

#: the case whose fit is flat enough for float32 rounding to move its polish by a millimetre
FLAT = {"mismatch-12-1"}


@pytest.fixture(scope="module")
def cases(office):
    return {name: (scene, changes, y) for name, scene, changes, y in _golden_module().cases(office)}


def test_golden_file_covers_every_outcome():
    statuses = {row["status"] for row in GOLDEN.values()}
    assert statuses == {"ok", "ambiguous", "no_los", "bad_capture"}
    assert len(GOLDEN) == 24


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_staged_locator_gives_the_golden_answers(cases, name):
    scene, changes, y = cases[name]
    want = GOLDEN[name]
    got = _golden_module().answer(Locator(scene, LocateOptions(**changes)).locate(y))
    atol, rel = (2e-3, 2e-3) if name in FLAT else (1e-6, 1e-4)
    assert got["status"] == want["status"]
    assert got["n_candidates"] == want["n_candidates"]
    for key in ("position_m", "grid_position_m"):
        if want[key] is None:
            assert got[key] is None
        else:
            np.testing.assert_allclose(got[key], want[key], rtol=0, atol=atol)
    assert len(got["alternatives_m"]) == len(want["alternatives_m"])
    for a, b in zip(got["alternatives_m"], want["alternatives_m"], strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=atol)
    for key in ("chi2", "speed_m_s", "d_los_m", "match_value"):
        if want[key] is None:
            assert got[key] is None
        else:
            assert got[key] == pytest.approx(want[key], rel=rel, abs=1e-12)
    if want["model_error"] is None:
        assert got["model_error"] is None
    else:
        np.testing.assert_allclose(got["model_error"], want["model_error"], rtol=rel)


def test_a_decoded_frame_is_located_with_its_own_start_time():
    """Regression: locate(CaptureFrame) ignored the frame's t0 (frames carry t0_ns, not t0_s)."""
    from workbench.capture import CaptureFrame
    from workbench.match import Locator
    from workbench.physics.synth import synthesise_capture
    from workbench.scene import load_scene

    scene = load_scene("dijk2003-office")
    x = np.array([2.0, 3.0, 1.2])
    y = synthesise_capture(scene, x, snr_db=30.0, rng=4, t0_s=150e-6)
    fr = CaptureFrame(seq=0, sample_rate_hz=scene.signal.adc_rate_hz, t0_ns=150_000, samples=y)
    loc = Locator(scene)
    a = loc.locate(fr)
    b = loc.locate(y, t0_s=150e-6)
    assert a.status == "ok" and np.allclose(a.position_m, b.position_m)
    assert np.linalg.norm(a.position_m - x) < 0.03
