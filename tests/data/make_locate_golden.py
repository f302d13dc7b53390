"""Write tests/data/locate_golden.json: the locator's answers on a fixed set of captures.

    PYTHONPATH=$PWD python tests/data/make_locate_golden.py

Made with the locator of commit f362425 (before it was split into stages,
issue 9) so that ``tests/test_match_golden.py`` can check the staged locator
gives the same answers. The cases: 8 captures of ``make_set`` (seed 11, exact
model), 8 with the issue's model mismatch (seed 12), a noise-only capture
(no_los), a clipped one (bad_capture), the mirror-symmetric office of
``benchmarks/bench_locate.py``'s tests (base station on x = Lx/2), the
5 x 4 x 2.8 m room with the base station at the ceiling centre (two captures,
one 18 cm from the symmetry plane), and three option variants (no model-error
stage, ncc without refinement, no near modes). Rerun it only on purpose: a
change of the locator's answers is a change of the golden file, and the commit
says why.

Rerun on purpose once since (issue 12, branch ridgeleak): the baseband kernel without
fastmath's ``reassoc``; the answers moved by float32 rounding (tests/test_match_golden.py).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from workbench.match import LocateOptions, Locator
from workbench.match.evaluate import MISMATCH, make_set
from workbench.physics.synth import synthesise_capture
from workbench.scene import Room, Scene, load_scene

HERE = Path(__file__).parent
GOLDEN = HERE / "locate_golden.json"


def cases(office: Scene) -> list[tuple[str, Scene, dict, np.ndarray]]:
    """(name, scene, LocateOptions changes, samples) of every golden case."""
    out: list[tuple[str, Scene, dict, np.ndarray]] = []
    for i, c in enumerate(make_set(office, 8, seed=11)):
        out.append((f"clean-11-{i}", office, {}, c.samples))
    for i, c in enumerate(make_set(office, 8, seed=12, perturb=MISMATCH)):
        out.append((f"mismatch-12-{i}", office, {}, c.samples))
    noise = np.random.default_rng(0).normal(0, 20, 12500).round().astype(np.int16)
    out.append(("no_los-noise", office, {}, noise))
    y = synthesise_capture(office, [2.6, 1.7, 1.27], snr_db=30.0, rng=12)
    out.append(("bad_capture-clipped", office, {},
                np.clip(y.astype(np.int32) * 8, -2047, 2047).astype(np.int16)))
    lx = office.room.size_m[0]
    sym = office.replace(base_position_m=(lx / 2, 0.04, 2.95))
    out.append(("office-mirror-plane", sym, {},
                synthesise_capture(sym, [lx / 2 + 0.9, 2.5, 1.3], snr_db=30, rng=3)))
    ceil = office.replace(room=Room(size_m=(5.0, 4.0, 2.8), reflection=office.room.reflection),
                          base_position_m=(2.5, 2.0, 2.75), base_axis=(0.0, 0.0, -1.0))
    for k, x in enumerate(([2.5 - 0.18, 0.33, 1.15], [1.2, 3.1, 1.4])):
        out.append((f"ceiling-centre-{k}", ceil, {},
                    synthesise_capture(ceil, x, snr_db=27, rng=7 + k)))
    y3 = make_set(office, 3, seed=13)
    out.append(("option-no-model-error", office, {"estimate_model_error": False}, y3[0].samples))
    out.append(("option-ncc-no-refine", office, {"metric": "ncc", "refine": False}, y3[1].samples))
    out.append(("option-no-near-modes", sym, {"n_near_modes": 0},
                synthesise_capture(sym, [lx / 2 - 0.3, 3.5, 1.2], snr_db=28, rng=4)))
    return out


def answer(res) -> dict:
    """The parts of a LocateResult the golden file keeps (floats exactly, as repr)."""
    def vec(v):
        return None if v is None else [float(a) for a in v]
    return {"status": res.status, "position_m": vec(res.position_m),
            "grid_position_m": vec(res.grid_position_m),
            "alternatives_m": [vec(a) for a in res.alternatives_m],
            "chi2": res.chi2, "speed_m_s": res.speed_m_s, "d_los_m": res.d_los_m,
            "match_value": res.match_value,
            "model_error": None if res.model_error is None else list(res.model_error),
            "n_candidates": res.n_candidates}


def main() -> None:
    office = load_scene("dijk2003-office")
    rows = {}
    for name, scene, changes, y in cases(office):
        res = Locator(scene, LocateOptions(**changes)).locate(y)
        rows[name] = answer(res)
        print(name, res.status, res.position_m, file=sys.stderr)
    GOLDEN.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
