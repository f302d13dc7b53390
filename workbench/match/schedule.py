"""The refinement's schedule: every constant of the modes, scans, polish and model-error fit.

The values are those the locator was developed with (README, "The locator");
none is fitted to a test set. Lengths "in grid steps" are arcs on the LoS
sphere, ``grid step (rad) x d_LoS``; "in spacings" are multiples of
``scan_spacing_m``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..errors import ParameterError

__all__ = ["RefineSchedule"]


@dataclass(frozen=True)
class RefineSchedule:
    """Named constants of the refinement (:mod:`workbench.match.refine` and its callers)."""

    #: Candidates examined for well-separated modes, at most (best first).
    mode_pool: int = 2000
    #: Inner modes (stage 6d, :func:`~workbench.match.locate.refine_modes`): the grid's best
    #: candidates at least ``inner_separation_m`` from every mode and from each other, this
    #: many at most, refined like the modes; one that lands farther than the near distance
    #: from every refined mode and fits better than the best is kept (0: none). Why: the
    #: modes are 0.5 m apart, so a second optimum 0.15-0.5 m from the best one is never
    #: refined (measured: foreign e-h 1707 #4, the holder's body beside the receiver, ``ok``
    #: 33 cm off with chi^2 0.74 while the truth, rank 5 on the grid, fits with 0.64).
    inner_modes: int = 2
    #: ... at least this far from every mode and from each other, m.
    inner_separation_m: float = 0.2
    #: The near modes and mirror images are this many grid steps apart (about
    #: the reach of one mode's scans).
    near_steps: float = 2.0
    #: A mirror plane qualifies only if it turns the base station's axis by at most
    #: this, degrees: turned by 10 degrees, the transmitter's beam (ka 3.7) is 5 %
    #: weaker on its axis and 29 % weaker 30 degrees off it, more than the stated
    #: 10 % amplitude uncertainty, so a larger turn makes the image's signature
    #: unlike the position's.
    mirror_axis_deg: float = 10.0
    #: Whether the 45-degree planes through the room's vertical edges are mirror
    #: candidates (False, with ``mirror_axis_deg=180``: the vertical mid-planes only,
    #: as before issue 14 item 17).
    mirror_diagonals: bool = True
    #: The region model covers the grid's bounding box grown by this much, m.
    region_margin_m: float = 0.3
    #: The scans are sized for a grid step of at most this, rad (the paper's): the
    #: modes of a coarser grid are first re-gridded at this step within their cell,
    #: so that the scans' cost does not grow with the square of the grid step.
    scan_grid_step_rad: float = 0.017
    #: Scan spacing, m: below the coherent landscape's ripple period (4.3 mm).
    scan_spacing_m: float = 3e-3
    #: The narrow first scan covers +- this many grid steps about a mode's grid point.
    narrow_span_steps: float = 0.75
    #: The wide first scan (second opinion) covers +- this many grid steps ...
    wide_span_steps: float = 2.5
    #: ... every this many spacings ...
    wide_spacing: float = 2.0
    #: ... keeping this many best points (at least 1.5 of its steps apart) ...
    wide_top: int = 4
    #: ... each scanned again +- this many spacings, every spacing.
    wide_local_spacings: float = 3.0
    #: Best points of one scan are at least this many of its steps apart.
    top_separation_steps: float = 1.5
    #: The fine scans cover +- this many spacings ...
    fine_span_spacings: float = 5.0
    #: ... at this fraction of the spacing; a fine-scan optimum that moves less
    #: than this fraction of the spacing has converged.
    fine_step: float = 0.5
    #: Fine scans repeated about a new optimum (LoS-bias fixed point), at most.
    fixed_point_rounds: int = 2
    #: ... only while the fit improves by more than this, chi^2 over independent samples
    #: (a likelihood ratio of e).
    fixed_point_gain_chi2: float = 2.0
    #: The LoS-bias prediction reaches this far past the LoS, m.
    bias_reach_m: float = 1.0
    #: A best fit worse than this chi^2 per sample triggers the wide second opinion.
    second_opinion_chi2: float = 1.0
    #: Polish: initial pattern step, m, with the stated weights ...
    polish_step_m: float = 1.5e-3
    #: ... and its reach from the start, m.
    polish_reach_m: float = 0.01
    #: Polish with the capture's own (lower) model error: initial step, m ...
    polish_step_fitted_m: float = 0.75e-3
    #: ... and reach, m.
    polish_reach_fitted_m: float = 3e-3
    #: The pattern search stops below this step, m.
    polish_min_step_m: float = 2e-4
    #: Relative sound-speed step of the pattern search (0 when the speed is not estimated).
    speed_step: float = 0.0005
    #: The sound speed stays within this many standard uncertainties of the scene's.
    speed_bound_sigmas: float = 3.0
    #: Pattern-search iterations, at most.
    pattern_iterations: int = 60
    #: The pattern search keeps positions this far inside the room, m.
    wall_margin_m: float = 1e-3
    #: Fractions of the stated eps^2 and timing term tried by the model-error fit.
    model_error_fractions: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.2, 0.35, 0.6, 1.0)
    #: The fitted model error is used only when one scale is below this fraction
    #: of the stated one (otherwise little would change).
    model_error_keep: float = 0.8

    def validated(self) -> RefineSchedule:
        """Raise :class:`ParameterError` for constants that make no sense (all must be
        positive; ``mirror_diagonals`` is a flag, ``model_error_fractions`` in [0, 1])."""
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "mirror_diagonals":
                continue
            if f.name == "inner_modes":
                if v < 0:
                    raise ParameterError(f"schedule.inner_modes must be >= 0, got {v!r}")
                continue
            if f.name == "model_error_fractions":
                if not v or any(not 0.0 <= a <= 1.0 for a in v):
                    raise ParameterError("model_error_fractions must be fractions in [0, 1]")
                continue
            if not v > 0:
                raise ParameterError(f"schedule.{f.name} must be positive, got {v!r}")
        return self
