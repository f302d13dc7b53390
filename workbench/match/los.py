"""Line-of-sight detection on a measured signature (paper section 4.1, algorithm step 1).

The paper uses "a straightforward first-peak detection". Two things make that
fragile, and this detector handles both:

* The LoS need not be the strongest peak: with a directional receiver the LoS
  can arrive far off-axis and be weaker than a ceiling reflection that arrives
  on-axis. So the detector takes the *first* arrival above the noise, not the
  maximum.
* "Above the noise" is decided against the capture's own noise floor, not a
  fitted constant: the white-noise level is measured out of band
  (:func:`~workbench.dsp.chain.raw_noise_std`), carried through the chain
  (:func:`~workbench.dsp.chain.baseband_noise_std`), and the threshold is set
  for a chosen false-alarm probability. Noise alone gives a Rayleigh envelope,
  P(|z| > T) = exp(-T^2 / sigma_z^2), so over K samples a false alarm
  probability P_fa needs T = sigma_z sqrt(ln(K / P_fa)).

The arrival time comes from the *leading edge* of the first peak: the time at
which the envelope rises through half of that peak, plus the known half-rise
time of one ray's pulse (``rise_s``). The peak itself (parabolic
interpolation) is used when no rise time is given. When early reflections
overlap the LoS (a base station centimetres under the ceiling makes the LoS,
ceiling and wall paths arrive within a few centimetres) the blended peak sits
at the strongest of them, centimetres late, while the leading edge still
belongs to the first; the locator also treats the radius as a free parameter
in its refinement. A weak first peak
may be a noise spike or the LoS itself: then a second hypothesis, the next
clear peak, is offered too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LosHypothesis", "detect_los", "los_threshold"]


@dataclass(frozen=True)
class LosHypothesis:
    """A candidate LoS arrival: time (s), distance (m), envelope peak and its SNR."""

    time_s: float
    distance_m: float
    peak: float
    snr: float  # peak / sigma_z


def los_threshold(sigma_z: float, n_samples: int, *, false_alarm: float) -> float:
    """Envelope threshold for a false-alarm probability over ``n_samples`` noise samples."""
    return float(sigma_z * np.sqrt(np.log(max(n_samples, 1) / false_alarm)))


def _peak_after(env: np.ndarray, k: int, limit: int) -> int:
    end = min(env.size - 1, k + limit)
    while k < end and env[k + 1] >= env[k]:
        k += 1
    return k


def _interpolate(env: np.ndarray, k: int) -> float:
    if 0 < k < env.size - 1:
        a, b, c = env[k - 1], env[k], env[k + 1]
        den = a - 2 * b + c
        if den < 0:
            return float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))
    return 0.0


def detect_los(
    envelope: np.ndarray,
    time_s: np.ndarray,
    *,
    sigma_z: float,
    speed_m_s: float,
    false_alarm: float = 1e-3,
    pulse_samples: int = 20,
    weak_snr_factor: float = 2.0,
    min_gap_m: float = 0.1,
    rise_s: float | None = None,
) -> list[LosHypothesis]:
    """LoS hypotheses from an (uncompensated) envelope, most likely first; [] when none.

    envelope, time_s : (K,) matched-filter envelope |z| and its times.
    sigma_z : RMS of the noise's complex baseband (same units as envelope).
    pulse_samples : how far after the crossing the first peak may lie.
    rise_s : time from half maximum to maximum of one ray's envelope; when
        given, the arrival is timed on the leading edge (module docstring).
    weak_snr_factor : a first peak below this many thresholds is "weak" and
        gets the next peak as a second hypothesis.
    """
    env = np.asarray(envelope, dtype=float)
    if env.size < 3 or not np.any(env > 0):
        return []
    thr = los_threshold(sigma_z, env.size, false_alarm=false_alarm) if sigma_z > 0 else 0.0
    above = np.flatnonzero(env > thr)
    if above.size == 0:
        return []
    dt = float(time_s[1] - time_s[0])
    out: list[LosHypothesis] = []
    k = _peak_after(env, int(above[0]), pulse_samples)
    while True:
        t = float(time_s[k]) + _interpolate(env, k) * dt
        if rise_s is not None:
            half = 0.5 * env[k]
            j = k
            while j > 0 and env[j - 1] > half:
                j -= 1
            if j > 0:
                frac = (half - env[j - 1]) / (env[j] - env[j - 1])
                t = min(t, float(time_s[j - 1]) + frac * dt + rise_s)
        out.append(LosHypothesis(time_s=t, distance_m=t * speed_m_s, peak=float(env[k]),
                                 snr=float(env[k] / sigma_z) if sigma_z > 0 else float("inf")))
        if len(out) >= 2 or env[k] >= weak_snr_factor * thr:
            break
        gap = int(np.ceil(min_gap_m / speed_m_s / dt))
        nxt = above[above > k + gap]
        # the next crossing after the current peak has fallen back
        fallen = np.flatnonzero(env[k:] < thr)
        if fallen.size:
            nxt = nxt[nxt > k + fallen[0]]
        if nxt.size == 0:
            break
        k = _peak_after(env, int(nxt[0]), pulse_samples)
    return out
