"""Whether the tracker's 1-sigma accuracy radius is honest (issue 12, eighth session).

``accuracy_m`` is sqrt(trace) of the reported position covariance: an RMS radius, so
mean |e|^2 / accuracy_m^2 is 1 where it is right. Scripted walks (the measurer of
``test_track_filter.py``) whose fixes are noisier than stated, exact, or carry a common
range scale: the innovation-based scale of R (``TrackOptions.noise_window``) must widen
the radius over noisier fixes and leave it alone over good ones; the sound speed's
consider term (``TrackOptions.range_sd``) must cover a range bias the innovations cannot
see.
"""

from __future__ import annotations

import numpy as np
from test_track_filter import BASE, Scripted, run, walk

from workbench.track import Tracker, TrackOptions, smooth


def _ratio(ups, truth, skip: int = 30) -> tuple[float, float]:
    """(mean |e|^2 / accuracy_m^2, coverage: the fraction with |e| <= accuracy_m) after
    ``skip`` captures (the track's start)."""
    e2 = np.array([np.sum((u.position_m - x) ** 2) for u, x in zip(ups, truth, strict=True)])[skip:]
    a2 = np.array([u.accuracy_m**2 for u in ups])[skip:]
    return float(np.mean(e2 / a2)), float(np.mean(e2 <= a2))


def _radial_ratio(ups, truth, skip: int = 30) -> float:
    """mean e_r^2 / P_rr along the line of sight."""
    out = []
    for u, x in list(zip(ups, truth, strict=True))[skip:]:
        r = (x - BASE) / np.linalg.norm(x - BASE)
        out.append(float((u.position_m - x) @ r) ** 2 / float(r @ u.covariance[:3, :3] @ r))
    return float(np.mean(out))


def test_the_radius_covers_fixes_noisier_than_stated():
    """Fixes 3 cm off per axis, stated as 4 mm along the line of sight and 2 cm across it:
    without the scale the radius says about a centimetre and a half while the errors are
    three times that; with it the radius is an RMS radius of the errors."""
    truth = walk(200, v=(0.4, 0.3, 0.0))
    caps = [{"truth": x} for x in truth]
    off = run(Tracker(Scripted(rng=3, noise_m=0.03), TrackOptions(noise_window=0, range_sd=0.0)), caps)
    on = run(Tracker(Scripted(rng=3, noise_m=0.03), TrackOptions(range_sd=0.0)), caps)
    r_off, c_off = _ratio(off, truth)
    r_on, c_on = _ratio(on, truth)
    assert r_off > 2.5 and c_off < 0.3
    assert 0.6 < r_on < 1.5 and c_on > 0.45
    # the smoothed radius too (the smoother runs on the scaled filter's covariances)
    tr = Tracker(Scripted(rng=3, noise_m=0.03), TrackOptions(range_sd=0.0))
    run(tr, caps)
    r_sm, _ = _ratio(smooth(tr), truth)
    assert 0.6 < r_sm < 1.5
    # the scales are about the noise's: (3 cm / 4 mm)^2 = 56 along the line of sight,
    # (3 cm / 2 cm)^2 = 2.25 across it
    lr, lt = np.median([u.noise_scale for u in on[30:]], axis=0)
    assert 25 < lr < 100 and 1.2 < lt < 3.5
    # the positions are the filter's with the stated R: only the reported covariance moved
    assert np.allclose([u.position_m for u in on], [u.position_m for u in off])


def test_the_radius_stays_small_where_the_fixes_are_as_stated_or_better():
    """Fixes 2 mm off (better than stated): the innovations never ask for more, the scale
    stays 1 and the radius is what it was without it."""
    truth = walk(200, v=(0.4, 0.3, 0.0))
    caps = [{"truth": x} for x in truth]
    tr_off = Tracker(Scripted(rng=4, noise_m=0.002), TrackOptions(noise_window=0, range_sd=0.0))
    off = run(tr_off, caps)
    tr = Tracker(Scripted(rng=4, noise_m=0.002), TrackOptions(range_sd=0.0))
    on = run(tr, caps)
    a_off = np.array([u.accuracy_m for u in off])
    a_on = np.array([u.accuracy_m for u in on])
    assert np.allclose(a_on, a_off, rtol=1e-9)
    # and smoothed: the reported covariances' recursion is filterpy's RTS where the scale is 1
    assert np.allclose([u.accuracy_m for u in smooth(tr)], [u.accuracy_m for u in smooth(tr_off)],
                       rtol=1e-9)
    assert tr.noise_scales == (1.0, 1.0) and all(u.noise_scale == (1.0, 1.0) for u in on)
    assert _ratio(on, truth)[0] < 1.0


def test_a_common_range_bias_is_covered_by_the_sound_speeds_consider_term():
    """Every fix 0.3 % long along its line of sight (a sound speed 0.3 % high; at 2-3 m
    from the base station 6-9 mm, against a stated 4 mm): the innovations cannot see it
    (the walk is as smooth scaled), so the scale of R stays near 1 and the radial error
    is many times the filter's radial variance; with the sound speed's sd (0.3 %, the
    measurer's prior) in the reported covariance it is covered. Where the measurer states
    no sound-speed uncertainty the radius is the filter's."""
    truth = walk(200, v=(0.4, 0.3, 0.0))
    biased = BASE + 1.003 * (truth - BASE)
    caps = [{"truth": x} for x in biased]

    class WithPrior(Scripted):
        def range_scale_prior_sd(self) -> float:
            return 0.003

    plain = run(Tracker(Scripted(rng=5, noise_m=0.001)), caps)
    considered = run(Tracker(WithPrior(rng=5, noise_m=0.001)), caps)
    assert all(u.range_sd == 0.0 for u in plain) and all(u.range_sd == 0.003 for u in considered)
    assert _radial_ratio(plain, truth) > 3.0
    assert 0.3 < _radial_ratio(considered, truth) < 2.0
    # the term is along the line of sight only: the radius grows by about the bias
    a_p = np.median([u.accuracy_m for u in plain])
    a_c = np.median([u.accuracy_m for u in considered])
    r = np.median(np.linalg.norm(truth - BASE, axis=1))
    assert np.isclose(a_c**2 - a_p**2, (0.003 * r) ** 2, rtol=0.15)
