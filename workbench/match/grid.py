"""Stage 4 of the locator: the grid match (paper section 4.2, steps 3-7).

Every candidate of the LoS sphere (:mod:`workbench.match.candidates`) gets its
expected signature, built from its rays and the tabulated baseband pulse, and
is compared with the measurement on the coarse signature (4x lower rate,
narrower low-pass, nearest pulse phase): the grid only ranks candidates, the
refinement decides. The ray model is built once per LoS hypothesis, for the
region of the candidates and the window's path lengths (:func:`region_model`).
"""

from __future__ import annotations

import numpy as np

from ..physics.rays import RayModel
from ..scene import Scene
from .candidates import SphereGrid
from .measure import MatchContext
from .refine import Problem
from .score import scores

__all__ = ["grid_match", "region_model"]


def region_model(scene: Scene, grid: SphereGrid, *, window_m: tuple[float, float],
                 pulse_m: float, margin_m: float, max_distance_m: float) -> RayModel:
    """The scene's ray model for receivers within ``margin_m`` of the grid's bounding
    box and path lengths up to the window's end (plus a pulse and the margin)."""
    lo = np.maximum(grid.positions.min(axis=0) - margin_m, 0.0)
    hi = np.minimum(grid.positions.max(axis=0) + margin_m, scene.room.size_m)
    return RayModel.build(scene, max_distance=min(window_m[1] + pulse_m + margin_m,
                                                  max_distance_m), region=(lo, hi))


def grid_match(problem: Problem, ctx_coarse: MatchContext, grid: SphereGrid) -> np.ndarray:
    """(N,) match values of every candidate at the scene's sound speed (higher is better)."""
    c0 = problem.model.speed_m_s
    return scores(problem.model, grid.positions, np.full(len(grid), c0), ctx_coarse,
                  problem.pulses.coarse_table, problem.metric, axis=problem.axis, interp=False)
