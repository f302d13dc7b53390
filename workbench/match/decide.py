"""Stage 7 of the locator: the decision between the refined modes.

The best refined mode is the estimate. Another mode whose fit is not clearly
worse makes the result ``ambiguous`` and is listed as an alternative: the test
is a likelihood ratio. chi^2 is per sample, and neighbouring samples are
correlated over the pulse's width, so K samples carry about K / width
independent ones (``k_eff``); and where even the best fit is worse than the
noise and the stated model uncertainty explain (chi^2 > 1 per sample), the
model is misspecified and chi^2 differences are scaled down by that dispersion
(quasi-likelihood).

After stages 8 and 9, an ``ok`` answer that cannot be trusted
(:func:`~workbench.match.offsphere.doubt`: it sits on a room surface, or where two of its
paths arrive as one peak with a fit the goodness-of-fit test rejects at the LoS detector's
level) is reported ``ambiguous`` by :func:`doubted`: the position is kept, with no
alternative, and the message says why (docs/blocked-los.md, "Unknown furniture").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .refine import ModeFit

__all__ = ["Decision", "Status", "decide", "doubted"]

Status = Literal["ok", "no_los", "ambiguous", "bad_capture", "los_blocked"]


@dataclass(frozen=True)
class Decision:
    """The estimate, the alternatives that fit (nearly) as well, and the status."""

    status: Status
    best: ModeFit
    alternatives: list[ModeFit] = field(default_factory=list)
    message: str = ""
    #: Each alternative's likelihood ratio against the best, exp(delta / 2) with delta the
    #: chi^2 difference over the independent samples, scaled by the dispersion (>= 1).
    likelihood_ratios: list[float] = field(default_factory=list)


def decide(fits: list[ModeFit], *, k_eff: float, ambiguity_evidence: float,
           near_m: float) -> Decision:
    """Pick the best fit (lowest chi^2) and the alternatives within the evidence.

    k_eff : independent samples of the window. ambiguity_evidence : likelihood
    ratio above which a mode is clearly worse. near_m : modes closer than this to
    the estimate or to an alternative already listed are the same position (two
    modes can converge on one optimum).
    """
    chi = np.array([f.chi2 for f in fits])
    order = np.argsort(chi)
    b = int(order[0])
    evidence = 2.0 * np.log(ambiguity_evidence)
    dispersion = max(1.0, float(chi[b]))
    alternatives: list[ModeFit] = []
    ratios: list[float] = []
    for j in order[1:]:
        far = all(np.linalg.norm(fits[j].position_m - q.position_m) > near_m
                  for q in [fits[b], *alternatives])
        delta = (chi[j] - chi[b]) * k_eff / dispersion
        if far and delta < evidence:
            alternatives.append(fits[j])
            ratios.append(float(np.exp(0.5 * delta)))
    if not alternatives:
        return Decision(status="ok", best=fits[b])
    return Decision(status="ambiguous", best=fits[b], alternatives=alternatives,
                    likelihood_ratios=ratios,
                    message=f"{len(alternatives)} other position(s) fit as well (likelihood "
                            f"ratio < {ambiguity_evidence:g})")


def doubted(dec: Decision, reason: str | None) -> Decision:
    """The decision, or, where an ``ok`` answer cannot be trusted (``reason``, from
    :func:`~workbench.match.offsphere.doubt`), ``ambiguous``: the same position and fit, no
    alternative (none is known), the reason as the message."""
    if reason is None or dec.status != "ok":
        return dec
    return dataclasses.replace(dec, status="ambiguous", message=f"not trusted: {reason}")
