"""A blocked line of sight (paper section 4.1; issue 13): a goodness-of-fit test of the estimate.

Step 1 of the paper takes the first arrival for the LoS and puts every candidate on
the sphere of radius d_first about the base station. Where the LoS is blocked (the
holder's body, a person), the first arrival is the shortest *reflection*, the true
position lies inside that sphere, and no position on it predicts the capture: the best
fit on the sphere is far worse than the capture's noise and the stated model errors
explain. The decision between modes (:mod:`~workbench.match.decide`) compares fits
with each other and cannot see that; this stage compares the best fit with the
capture's own error budget.

The test. chi^2 is the WLS chi^2 per sample of the best fit over the full-rate window,
with the *stated* weights (noise measured out of band, ``amplitude_uncertainty``,
``temperature_uncertainty_c``, ``geometry_uncertainty_m``): if the model explains the
capture within those errors, each sample's standardised residual has variance <= 1.
Neighbouring samples are correlated over the pulse's width, so the window's K samples
carry k_eff = K / pulse_width independent ones (the same k_eff as the ambiguity test),
and chi^2 k_eff is then at most chi^2-distributed with k_eff degrees of freedom. The
fit is rejected when its p-value, P(X >= chi^2 k_eff) for X ~ chi^2(k_eff), is below
``LocateOptions.fit_false_alarm`` (the fitted position and gain use up a few degrees
of freedom; not subtracting them makes the test conservative).

The level, 1e-6, is stricter than the LoS detector's 1e-3, for a reason that is not
in the chi^2(k_eff) reference: the stated model uncertainties are one-sigma statements
of *systematic* errors (the sound speed, a surface's reflection factor) that act
coherently over the whole window, so a capture whose model is off by 1.5-2 sigma in
one of them has a heavier-tailed chi^2 than k_eff independent samples give. Flagged
as a choice made after seeing data: at 1e-3 the test rejects golden case
``mismatch-12-3`` (issue 3's mismatch, 1.5 C against a stated 1 C and a floor of
Gamma 0.7: chi^2 1.70 over 82 independent samples, p = 7.6e-5), whose answer is right;
the foreign mismatch sets b and c (issue 10) have p >= 0.06. Blocked-LoS captures of
the development sets have p <= 1e-10 except one (p = 1.6e-3, an ``ok`` 2 m off that
this test cannot tell from a model mismatch; docs/blocked-los.md).

What a rejection means. The model, as stated, cannot produce the capture at any
position on the LoS sphere the search examined. The cause named in the status,
``los_blocked``, is the one the paper names (section 4.1) and the common one for a
hand-held receiver; an obstacle or a model error far beyond the stated uncertainties
gives the same verdict. The estimate is then not reported (``position_m`` None): it
lies on a sphere whose radius is a reflection's path length, metres from the truth
(measured: 1-4 m, ``benchmarks/results/blocked.txt``); the best fit stays available as
``grid_position_m`` and through ``chi2``. The next stage, the search off the sphere
(:mod:`~workbench.match.offsphere`), may still locate the receiver from its reflections.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.special import gammaincc

from .decide import Decision

__all__ = ["fit_p_value", "los_check"]


def fit_p_value(chi2_per_sample: float, k_eff: float) -> float:
    """P(X >= chi2_per_sample * k_eff) for X ~ chi^2(k_eff): how likely a fit this bad
    is when the model explains the capture within its stated errors."""
    if not k_eff > 0:
        return 1.0
    # the chi^2 survival function, Q(k/2, x/2) (scipy.stats costs a second to import)
    return float(gammaincc(0.5 * k_eff, 0.5 * chi2_per_sample * k_eff))


def los_check(dec: Decision, *, k_eff: float, false_alarm: float) -> Decision:
    """The decision, or ``los_blocked`` when the best fit fails the goodness-of-fit test."""
    chi2 = dec.best.chi2
    if not np.isfinite(chi2):
        return dec
    p = fit_p_value(chi2, k_eff)
    if p >= false_alarm:
        return dec
    return dataclasses.replace(
        dec, status="los_blocked", alternatives=[], likelihood_ratios=[],
        message=(f"no position on the first arrival's sphere explains the capture (chi^2 "
                 f"{chi2:.2f} per sample over {k_eff:.0f} independent samples, p = {p:.1e} < "
                 f"{false_alarm:g}): the line of sight is probably blocked and the first "
                 "arrival a reflection, or the scene is off by far more than its stated "
                 "uncertainties (e.g. a receiver axis it calls known: [receiver] "
                 "axis_spread_deg)"))

