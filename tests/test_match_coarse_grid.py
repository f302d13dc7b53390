"""Issue 14, item 13: a coarse grid made the locator 10x slower than the paper's grid.

The first scans about each mode covered +-0.75 grid steps every 3 mm, so their
cost grew with the square of the grid step: with ``grid_step_m=0.5`` (154
candidates) they scored 278,617 poses on the paper's capture, against 7,549 on
the default grid. Now a mode of a coarser grid is re-gridded at the paper's step
within its cell first (``RefineSchedule.scan_grid_step_rad``).
"""

import numpy as np
import pytest

import workbench.match.refine as refine_module
from workbench.match import LocateOptions, Locator
from workbench.match.schedule import RefineSchedule
from workbench.physics.synth import synthesise_capture

RX = np.array([2.6, 1.7, 1.27])


@pytest.fixture(scope="module")
def capture(office):
    return synthesise_capture(office, RX, snr_db=27.0, rng=1)


def _scored(monkeypatch, loc, y):
    """(result, poses scored by the refinement's scans and fits) of one locate."""
    real = refine_module.scores
    n = [0]

    def counting(model, x, *args, **kwargs):
        n[0] += len(x)
        return real(model, x, *args, **kwargs)

    monkeypatch.setattr(refine_module, "scores", counting)
    res = loc.locate(y)
    monkeypatch.setattr(refine_module, "scores", real)
    return res, n[0]


def test_coarse_grid_scans_do_not_grow_with_the_grid_step(office, capture, monkeypatch):
    coarse, n_coarse = _scored(monkeypatch, Locator(office, LocateOptions(grid_step_m=0.5)),
                               capture)
    paper, n_paper = _scored(monkeypatch, Locator(office), capture)
    old, n_old = _scored(monkeypatch, Locator(office, LocateOptions(
        grid_step_m=0.5, schedule=RefineSchedule(scan_grid_step_rad=np.inf))), capture)
    assert coarse.n_candidates < 200 and paper.n_candidates > 10000
    assert n_old > 200_000  # the scans sized by the 0.5 m grid: what was slow ...
    assert n_coarse < 2 * n_paper  # ... and now about the paper grid's work
    assert coarse.status == "ok"
    assert np.linalg.norm(coarse.position_m - RX) < 0.02
    assert np.linalg.norm(coarse.position_m - paper.position_m) < 0.01


def test_default_grid_is_unchanged_by_the_re_gridding(office, capture):
    """The paper's grid is not coarser than the scans' step: nothing is re-gridded."""
    a = Locator(office).locate(capture)
    b = Locator(office, LocateOptions(schedule=RefineSchedule(scan_grid_step_rad=np.inf)))
    np.testing.assert_array_equal(a.position_m, b.locate(capture).position_m)
