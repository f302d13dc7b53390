"""The tracker's filter and hypothesis logic, with a scripted measurer.

The measurer here is not the locator: it answers from a known trajectory (the
truth plus noise, or a chosen wrong answer), so each test states exactly what a
capture said and checks what the tracker made of it. The locator-backed
measurer is tested in ``test_track_locate.py``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.track import Evidence, Fix, MotionModel, Tracker, TrackOptions, smooth

BASE = np.array([0.95, 0.04, 2.95])


class Scripted:
    """Answers each capture (a dict) from its own script: 'truth', 'los', 'fixes'."""

    def __init__(self, rng: int = 0, noise_m: float = 0.005) -> None:
        self.rng = np.random.default_rng(rng)
        self.noise_m = noise_m
        self.full_calls = 0
        self.local_calls = 0

    def base_position(self) -> np.ndarray:
        return BASE

    def plausible(self, ev: Evidence, chi2: float) -> bool:
        return chi2 < 50.0  # the scripted landscape: 1 at the truth

    def prepare(self, capture: dict) -> Evidence:
        if not capture.get("los", True):
            return Evidence(status="no_los", message="no credible line of sight")
        return Evidence(status="ok", k_eff=200.0, handle=capture,
                        d_los_m=float(np.linalg.norm(capture["truth"] - BASE)))

    def _chi2(self, capture: dict, x: np.ndarray) -> float:
        # a landscape: 1 at the truth, rising with the distance from it (and from the
        # capture's decoys, which fit as well as the truth if 'decoy_chi2' says so)
        d = np.linalg.norm(x - capture["truth"])
        best = 1.0 + capture.get("misfit", 0.0) + (d / 0.05) ** 2
        for dec, c in capture.get("decoys", []):
            best = min(best, c + (np.linalg.norm(x - dec) / 0.05) ** 2)
        return float(best)

    def local(self, ev: Evidence, centre_m: np.ndarray, radius_m: float, *,
              prior_cov: np.ndarray | None = None) -> Fix:
        self.local_calls += 1
        cap = ev.handle
        targets = [cap["truth"]] + [d for d, _ in cap.get("decoys", [])]
        inside = [t for t in targets if np.linalg.norm(t - centre_m) <= radius_m]
        if inside:
            t = min(inside, key=lambda t: self._chi2(cap, t))
            x = t + self.rng.normal(0, self.noise_m, 3)
            return Fix(x, self._chi2(cap, t), cov=self._fix_cov(cap, x))
        # nothing there: the edge of the region towards the nearest target
        t = min(targets, key=lambda t: np.linalg.norm(t - centre_m))
        u = (t - centre_m) / np.linalg.norm(t - centre_m)
        x = centre_m + radius_m * u
        return Fix(x, self._chi2(cap, x), edge=True)

    @staticmethod
    def _fix_cov(cap: dict, x: np.ndarray) -> np.ndarray | None:
        """A local fix's own covariance where the capture names its width across the line of
        sight ('fix_sd_m': the landscape's, as LocatorMeasurer.local gives; 4 mm along it);
        None: the tracker's stated accuracy."""
        sd = cap.get("fix_sd_m")
        if sd is None:
            return None
        u = (x - BASE) / np.linalg.norm(x - BASE)
        return sd**2 * (np.eye(3) - np.outer(u, u)) + 0.004**2 * np.outer(u, u)

    def full(self, ev: Evidence) -> tuple[Evidence, list[Fix]]:
        self.full_calls += 1
        cap = ev.handle
        fixes = [Fix(cap["truth"] + self.rng.normal(0, self.noise_m, 3), 1.0 + cap.get("misfit", 0.0))]
        fixes += [Fix(np.asarray(d, float), c) for d, c in cap.get("decoys", [])]
        fixes.sort(key=lambda f: f.chi2)
        return ev, fixes


def walk(n: int, *, v=(0.8, 0.0, 0.0), start=(1.0, 2.0, 1.2), rate=10.0) -> np.ndarray:
    t = np.arange(n) / rate
    return np.asarray(start) + np.outer(t, v)


def run(tracker: Tracker, caps: list[dict], seqs: list[int] | None = None):
    seqs = list(range(len(caps))) if seqs is None else seqs
    return [tracker.update(c, seq=s) for s, c in zip(seqs, caps, strict=True)]


def test_constant_velocity_walk_is_followed_and_velocity_estimated():
    truth = walk(60)
    m = Scripted()
    ups = run(Tracker(m), [{"truth": x} for x in truth])
    err = [np.linalg.norm(u.position_m - x) for u, x in zip(ups, truth, strict=True)]
    assert all(u.status == "ok" for u in ups)
    assert np.median(err[10:]) < 0.01
    # one capture's velocity is uncertain by about 0.1 m/s (5 mm fixes 0.1 s apart, a
    # walking hand's 2 m/s^2): the mean over the last 3 s is the walk's
    assert np.allclose(np.mean([u.velocity_mps for u in ups[30:]], axis=0), [0.8, 0, 0],
                       atol=0.05)
    # after the first, the captures are measured locally; full searches only now and then
    assert m.full_calls <= 1 + 60 // TrackOptions().full_every
    assert ups[-1].accuracy_m is not None and 0 < ups[-1].accuracy_m < 0.03


def test_receiver_standing_still_for_a_minute_does_not_drift():
    x0 = np.array([2.0, 3.0, 1.2])
    ups = run(Tracker(Scripted(noise_m=0.01)), [{"truth": x0} for _ in range(600)])
    pos = np.array([u.position_m for u in ups])
    err = np.linalg.norm(pos - x0, axis=1)
    # no drift: the mean of the last 10 s is where the receiver stands, and no estimate
    # wanders further than the fixes' own noise (1 cm per axis) explains
    assert np.linalg.norm(pos[-100:].mean(axis=0) - x0) < 0.005
    assert err[50:].max() < 0.05
    # and it is not thought to move: the velocity averages to nothing (one capture's is
    # uncertain by 0.1-0.2 m/s per axis with 1 cm fixes)
    vel = np.array([u.velocity_mps for u in ups[-100:]])
    assert np.linalg.norm(vel.mean(axis=0)) < 0.03
    assert np.median(np.linalg.norm(vel, axis=1)) < 0.3


def test_jump_of_two_metres_is_reacquired_within_three_captures():
    a = walk(30)
    b = a[-1] + np.array([0.0, 2.0, 0.0]) + walk(20, start=(0, 0, 0))
    truth = np.vstack([a, b])
    ups = run(Tracker(Scripted()), [{"truth": x} for x in truth])
    after = [np.linalg.norm(u.position_m - x) for u, x in zip(ups[30:], b, strict=True)]
    first_ok = next(k for k, e in enumerate(after) if e < 0.05)
    assert first_ok < 3, after[:5]
    assert all(e < 0.05 for e in after[first_ok:])


def test_single_wrong_capture_does_not_move_the_track():
    truth = walk(40)
    caps = [{"truth": x} for x in truth]
    # capture 25's best fit is 1.5 m away (a decoy that fits slightly better); the next
    # ones are normal
    caps[25] = {"truth": truth[25], "decoys": [(truth[25] + [0, 1.5, 0], 0.9)]}
    ups = run(Tracker(Scripted()), caps)
    assert np.linalg.norm(ups[25].position_m - truth[25]) < 0.05
    assert all(np.linalg.norm(u.position_m - x) < 0.05 for u, x in zip(ups[26:], truth[26:],
                                                                         strict=True))


def test_five_captures_without_los_coast_then_recover():
    truth = walk(40)
    caps = [{"truth": x, "los": not (20 <= k < 25)} for k, x in enumerate(truth)]
    ups = run(Tracker(Scripted()), caps)
    for u in ups[20:25]:
        assert u.status == "coasted" and u.coasted
        assert u.position_m is not None
    # predicted over at constant velocity: still close to the walk
    assert all(np.linalg.norm(u.position_m - x) < 0.1 for u, x in zip(ups[20:25], truth[20:25],
                                                                        strict=True))
    assert all(u.status == "ok" and not u.coasted for u in ups[25:])
    assert np.linalg.norm(ups[26].position_m - truth[26]) < 0.03
    # the accuracy radius grows while coasting and shrinks after
    assert ups[24].accuracy_m > ups[19].accuracy_m
    assert ups[30].accuracy_m < ups[24].accuracy_m


def test_sequence_number_gap_is_predicted_over():
    truth = walk(50)
    keep = [k for k in range(50) if not 20 <= k < 28]  # 8 captures lost
    tr = Tracker(Scripted())
    ups = run(tr, [{"truth": truth[k]} for k in keep], seqs=keep)
    u = ups[keep.index(28)]
    assert u.gap == 8
    assert np.linalg.norm(u.position_m - truth[28]) < 0.03
    assert u.status == "ok"


def test_mirror_ambiguity_is_kept_until_the_data_decide():
    truth = walk(40)
    mirror = truth * [1, 1, 1] + [0, 0, 0]
    mirror[:, 0] = 2 * 1.865 - truth[:, 0]  # the mirror image in x = Lx / 2
    # both fit equally for the first 15 captures, then only the truth fits
    caps = [{"truth": x, "decoys": [(m, 1.0)] if k < 15 else []}
            for k, (x, m) in enumerate(zip(truth, mirror, strict=True))]
    ups = run(Tracker(Scripted()), caps)
    assert ups[5].status == "ambiguous"
    assert any(np.linalg.norm(a - mirror[5]) < 0.05 for a in ups[5].alternatives_m) or \
        np.linalg.norm(ups[5].position_m - mirror[5]) < 0.05
    assert all(u.status == "ok" for u in ups[20:])
    assert all(np.linalg.norm(u.position_m - x) < 0.05 for u, x in zip(ups[20:], truth[20:],
                                                                        strict=True))


def test_smoothing_is_at_least_as_good_as_filtering_on_a_noisy_walk():
    truth = walk(80)
    tr = Tracker(Scripted(noise_m=0.02))
    ups = run(tr, [{"truth": x} for x in truth])
    sm = smooth(tr)
    e_f = np.median([np.linalg.norm(u.position_m - x) for u, x in zip(ups, truth, strict=True)])
    e_s = np.median([np.linalg.norm(u.position_m - x) for u, x in zip(sm, truth, strict=True)])
    assert e_s < e_f
    assert [u.seq for u in sm] == [u.seq for u in ups]


def test_a_capture_nothing_explains_is_coasted_over():
    """A blocked LoS: every searched position fits badly; the track must not follow it."""
    truth = walk(30)
    caps = [{"truth": x} for x in truth]
    for k in (15, 16):  # no position fits: the best fit there is 100 times worse than noise
        caps[k] = {"truth": truth[k] + [0, 4.0, 0], "misfit": 100.0}
    ups = run(Tracker(Scripted()), caps)
    assert [u.status for u in ups[15:17]] == ["coasted", "coasted"]
    assert all(np.linalg.norm(u.position_m - x) < 0.05 for u, x in zip(ups, truth, strict=True))


def test_no_track_reports_the_captures_status():
    ups = run(Tracker(Scripted()), [{"truth": np.zeros(3), "los": False}])
    assert ups[0].status == "no_los" and ups[0].position_m is None


@pytest.mark.parametrize("kw", [{"rate_hz": 0}, {"max_hypotheses": 0}, {"radial_std_m": -1},
                                {"lost_chi2_ratio": 1.0}, {"drift_chi2_ratio": -1.0}])
def test_bad_options_are_refused(kw):
    with pytest.raises(ParameterError):
        TrackOptions(**kw).validated()
    with pytest.raises(ParameterError):
        MotionModel(accel_std_mps2=0)


def test_wrong_lock_ends_when_the_full_search_finds_a_better_fit_seed_1203():
    """Seed 1203's wrong lock (1.7 s, up to 1.2 m off): the track followed a place that fit
    nearly as well; the full search found the truth, but the birth there (velocity unknown,
    too uncertain for a local search) was never measured again: it coasted and fell behind
    the track, which its own worse fits did not make look lost. Now a birth that may take
    over is measured by the full search until the data decide."""
    truth = walk(40)
    decoy = truth + np.array([0.0, 0.6, 0.0])  # a parallel place, 60 cm away
    caps = []
    for k, (x, d) in enumerate(zip(truth, decoy, strict=True)):
        if k < 15:  # the decoy fits better: the track locks onto it
            caps.append({"truth": x, "misfit": 2.0, "decoys": [(d, 0.9)]})
        else:  # now the truth fits far better, the decoy only somewhat worse than before
            caps.append({"truth": x, "decoys": [(d, 1.6)]})
    ups = run(Tracker(Scripted(), TrackOptions(full_every=5)), caps)
    assert np.linalg.norm(ups[10].position_m - decoy[10]) < 0.05  # locked on the decoy
    first = next(k for k in range(15, 40) if ups[k].searched == "full")
    assert first < 20
    # within two captures of the full search that found it, the track is on the truth
    assert all(np.linalg.norm(u.position_m - x) < 0.05 and u.status == "ok"
               for u, x in zip(ups[first + 2:], truth[first + 2:], strict=True))


def test_motion_model_is_filterpys_and_takes_a_vertical_noise():
    from filterpy.common import Q_discrete_white_noise

    q = Q_discrete_white_noise(dim=2, dt=0.1, var=4.0, block_size=3, order_by_dim=False)
    assert np.allclose(MotionModel().process_noise(0.1), q)
    mv = MotionModel(vertical_accel_std_mps2=1.0, max_vertical_speed_mps=0.5)
    qv = mv.process_noise(0.1)
    assert np.allclose(qv[[0, 1, 3, 4]][:, [0, 1, 3, 4]], q[[0, 1, 3, 4]][:, [0, 1, 3, 4]])
    assert np.isclose(qv[5, 5], 1.0 * 0.1**2) and np.isclose(qv[2, 5], 0.5 * 0.1**3)
    assert np.isclose(mv.initial_covariance(np.eye(3))[5, 5], 0.25**2)
    with pytest.raises(ParameterError):
        MotionModel(vertical_accel_std_mps2=-1.0)


def test_a_far_mode_fitting_better_in_two_of_three_captures_does_not_take_over_seed_1302():
    """Seed 1302, captures 74-82 (the foreign walk): a mode 3 cm from the x1 wall, 36 cm
    above the floor, 3.1 m from the receiver, moving with it and fitting better than the
    truth in most captures, took over the track (reported ``ok`` 3.1 m off). It cannot be
    reached from the track at any walking speed: a jump, reported only after it has
    fitted best 3 captures in a row. Here it fits best two captures of every three."""
    truth = walk(50)
    far = truth + np.array([2.4, 1.0, -0.8])
    caps = []
    for k, (x, d) in enumerate(zip(truth, far, strict=True)):
        if 30 <= k < 42:
            caps.append({"truth": x, "decoys": [(d, 1.2 if k % 3 == 2 else 0.85)]})
        else:
            caps.append({"truth": x})
    ups = run(Tracker(Scripted()), caps)
    assert all(np.linalg.norm(u.position_m - x) < 0.05 for u, x in zip(ups, truth, strict=True))
    # the far place fits better, but within the landscape's misfit (0.85 against 1.0, under
    # clear_chi2_ratio), and the track fits as well as before: ok (was ambiguous at 30-42)
    assert all(u.status == "ok" for u in ups)
    # where the far place fits clearly better (0.78 against 1.0, two captures in three)
    # it is reported as a rival
    clear = [dict(c, decoys=[(d, 0.78 if k % 3 != 2 else 1.2) for d, _ in c["decoys"]])
             if "decoys" in c else c for k, c in enumerate(caps)]
    ups = run(Tracker(Scripted()), clear)
    assert all(np.linalg.norm(u.position_m - x) < 0.05 for u, x in zip(ups, truth, strict=True))
    assert any(u.status == "ambiguous" for u in ups[30:42])
    assert all(u.status == "ok" for u in ups[:30] + ups[45:])
    tr = Tracker(Scripted())
    for k, c in enumerate(caps[:38]):
        u = tr.update(c, seq=k)
    # the far place is likelier by its fits, but the reported track is the confirmed one
    assert tr.hypotheses[0].log_w > tr.best.log_w and not tr.hypotheses[0].confirmed
    assert np.allclose(tr.best.position_m, u.position_m)


def test_a_far_mode_that_fits_best_three_captures_in_a_row_takes_over():
    """The other side of the rule above: a real jump (the old place no longer fits at
    all) is re-acquired within 3 captures, also when the old place still fits a little."""
    a = walk(30)
    b = a[-1] + np.array([0.3, 2.0, 0.0]) + walk(20, start=(0, 0, 0))
    caps = [{"truth": x} for x in a]
    # after the jump the old track's continuation fits worse than the new place, but not
    # so badly that the old hypothesis is dropped at once
    cont = a[-1] + walk(21, start=(0, 0, 0))[1:]
    caps += [{"truth": x, "decoys": [(c, 1.4)]} for x, c in zip(b, cont, strict=True)]
    ups = run(Tracker(Scripted()), caps)
    after = [np.linalg.norm(u.position_m - x) for u, x in zip(ups[30:], b, strict=True)]
    assert after[2] < 0.05 and all(e < 0.05 for e in after[2:]), after[:5]
    assert all(u.status == "ok" for u in ups[33:])
    # never ok far off: before the jump is reported, and while it is reported unconfirmed
    # (the old track pruned at 32, the jump not yet confirmed: ambiguous)
    truth = np.vstack([a, b])
    assert not any(u.status == "ok" and np.linalg.norm(u.position_m - x) > 0.3
                   for u, x in zip(ups[31:], truth[31:], strict=True))
    assert ups[32].status == "ambiguous" and after[2] < 0.05



def _ridge_caps(n: int, start: int, offset_m: float, decoy_chi2: float) -> tuple[np.ndarray, list[dict]]:
    """A walk whose captures from ``start`` on have a decoy ``offset_m`` across the line of
    sight from the truth, moving with it and fitting ``decoy_chi2`` (the truth: 1)."""
    truth = walk(n)
    caps = []
    for k, x in enumerate(truth):
        u = (x - BASE) / np.linalg.norm(x - BASE)
        e = np.cross(u, [1.0, 0.0, 0.0])
        e /= np.linalg.norm(e)
        caps.append({"truth": x} if k < start else {"truth": x, "decoys": [(x + offset_m * e, decoy_chi2)]})
    return truth, caps


ROUND5 = {"split_sigma": 0.0, "split_confirms": False}  # round 5's split rule


def _widths(caps: list[dict], start: int, before_m: float, after_m: float) -> list[dict]:
    """The captures with their local fixes' width across the line of sight: ``before_m``
    before ``start`` (a flat ridge: the prediction grows as wide), ``after_m`` from it."""
    return [{**c, "fix_sd_m": before_m if k < start else after_m} for k, c in enumerate(caps)]


def test_a_sharp_fix_far_from_the_prediction_splits_and_the_track_stays_on_the_prediction():
    """Issue 12 (seed 12's azimuth ridge, captures 121-125): a local fix 30 cm from the
    prediction, sharp (its own landscape 1.5 cm wide), on a place that fits within the misfit
    of the truth's (0.95 against 1). Round 4's single track jumped there, ``ok``; round 5's
    split reported the far fix (the twin) and made it ``ambiguous``. Now the far fix is a
    second place that must fit clearly better ``confirm_captures`` captures in a row, as a
    jump must, before it is reported: the prediction's sibling stays the track, ``ok``, and
    the decoy, never clearly better, is never reported."""
    # a region wide enough to reach the decoy (the prediction's spread), sharp fixes
    opts = TrackOptions(tangential_std_m=0.12, max_search_m=0.6, full_every=0, split_m=0.1)
    truth, caps = _ridge_caps(30, 20, 0.3, 0.95)
    caps = _widths(caps, 20, 0.1, 0.015)
    ups = run(Tracker(Scripted(), opts), caps)
    assert all(u.status == "ok" for u in ups[:20])
    at = ups[20]
    assert at.status == "ok" and at.n_hypotheses == 2  # the decoy kept as the twin
    for u, x in zip(ups[20:], truth[20:], strict=True):
        assert np.linalg.norm(u.position_m - x) < 0.03
    # what broke: no split, the track on the decoy, ok; round 5's split: ambiguous (its
    # sibling rule: any far twin fitting within the ratio), an ok answer lost
    plain = run(Tracker(Scripted(), dataclasses.replace(opts, split_m=0.0)), caps)
    assert plain[20].status == "ok" and np.linalg.norm(plain[20].position_m - truth[20]) > 0.1
    old = run(Tracker(Scripted(), dataclasses.replace(opts, **ROUND5, split_m=0.1)), caps)
    assert old[20].status == "ambiguous"


def test_a_fix_far_along_a_flat_ridge_that_reaches_the_prediction_does_not_split():
    """A fix as far from the prediction whose own landscape is as wide as the distance (a
    flat ridge: the fix's covariance, 12 cm, covers the prediction within ``split_sigma``) is
    one uncertain measurement, weighed against the prediction by the Kalman update: no split
    (seed 12, capture 120: 11 cm from the prediction, 8 cm sd along the ridge). Round 5's rule
    split there too."""
    opts = TrackOptions(tangential_std_m=0.12, max_search_m=0.6, full_every=0, split_m=0.1)
    truth, caps = _ridge_caps(30, 20, 0.3, 0.95)
    caps = _widths(caps, 20, 0.1, 0.12)
    ups = run(Tracker(Scripted(), opts), caps)
    assert ups[20].n_hypotheses == 1
    old = run(Tracker(Scripted(), dataclasses.replace(opts, **ROUND5, split_m=0.1)), caps)
    assert old[20].n_hypotheses == 2


def test_the_split_is_on_with_the_range_scale_only_by_default():
    # held-out walks 4201-4203: the split cost the plain tracker ok answers (577 / 592)
    assert TrackOptions().split_distance_m == 0.0
    assert TrackOptions(split_m=0.1).split_distance_m == 0.1
    assert TrackOptions(range_scale=True).split_distance_m == 0.1
    assert TrackOptions(split_m=0.0).split_distance_m == 0.0
    # round 5's rule: on only with the range scale
    assert TrackOptions(**ROUND5).split_distance_m == 0.0
    assert TrackOptions(range_scale=True, **ROUND5).split_distance_m == 0.1
    with pytest.raises(ParameterError):
        TrackOptions(split_m=-0.1).validated()
    with pytest.raises(ParameterError):
        TrackOptions(split_sigma=-1.0).validated()


def test_a_far_place_that_fits_clearly_better_takes_over_after_the_split():
    """The far twin is reported once it fitted clearly better (``clear_chi2_ratio``) than the
    track: a far better fit elsewhere (the truth after a turn the prediction missed) is
    ``ambiguous`` at its first capture, then followed, ``ok``, within ``confirm_captures``."""
    opts = TrackOptions(tangential_std_m=0.12, max_search_m=0.6, full_every=0, split_m=0.1)
    truth, caps = _ridge_caps(30, 20, 0.3, 0.5)
    caps = _widths(caps, 20, 0.1, 0.015)
    ups = run(Tracker(Scripted(), opts), caps)
    assert ups[20].status != "ok" or np.linalg.norm(ups[20].position_m - truth[20]) < 0.03
    decoy = [c["decoys"][0][0] for c in caps[20:]]
    for u, d in zip(ups[20 + opts.confirm_captures:], decoy[opts.confirm_captures:], strict=True):
        assert u.status == "ok" and np.linalg.norm(u.position_m - d) < 0.03


def test_a_full_search_fix_far_from_the_prediction_splits_the_track_too():
    """Issue 12, round 5 (seed 1703 with the range scale, capture 189): a hypothesis took a
    full search's fix 30 cm from its prediction (it fitted better: the association) and ran
    away from the truth, ``ok`` to 80 cm. Now the association splits the track as a far
    local fix does: a sibling keeps the local fix and stays the track, the far fix waits to
    be confirmed; round 5 reported the far fix, ``ambiguous``; without the split the jump is
    ``ok``."""
    opts = TrackOptions(tangential_std_m=0.06, full_every=1, split_m=0.1)  # a full search every capture
    truth, caps = _ridge_caps(30, 20, 0.3, 0.83)  # the decoy beyond the local region
    ups = run(Tracker(Scripted(), opts), caps)
    assert all(u.status == "ok" for u in ups[:20])
    for u, x in zip(ups[20:], truth[20:], strict=True):
        assert np.linalg.norm(u.position_m - x) < 0.03
    assert ups[20].n_hypotheses >= 2
    old = run(Tracker(Scripted(), dataclasses.replace(opts, **ROUND5, split_m=0.1)), caps)
    assert old[20].status == "ambiguous" and np.linalg.norm(old[20].position_m - truth[20]) > 0.1
    plain = run(Tracker(Scripted(), dataclasses.replace(opts, split_m=0.0)), caps)
    assert plain[20].status == "ok" and np.linalg.norm(plain[20].position_m - truth[20]) > 0.1


def _turn_caps(n: int, turn: int, decoy_chi2: list[float]) -> tuple[np.ndarray, list[dict]]:
    """A walk at 0.8 m/s along x that turns to y at capture ``turn`` (11 m/s^2 in one capture:
    a walker turning at a wall); from the turn on each capture has a decoy on the old line
    (where the constant-velocity prediction goes) fitting ``decoy_chi2[k - turn]`` (the
    truth: 1), worse capture by capture but under ``lost_chi2_ratio`` (2)."""
    v = np.array([0.8, 0.0, 0.0])
    start = np.array([1.0, 2.0, 1.2])
    truth, line = [], []
    for k in range(n):
        line.append(start + v * k / 10.0)
        truth.append(line[-1] if k < turn else line[turn - 1] + np.array([0, 0.8, 0]) * (k - turn + 1) / 10)
    caps = [{"truth": x} if k < turn else {"truth": x, "decoys": [(line[k], decoy_chi2[k - turn])]}
            for k, x in enumerate(truth)]
    return np.array(truth), caps


@pytest.mark.parametrize("confirm_births", [False, True])
def test_a_track_sliding_on_after_a_turn_the_prediction_missed_is_not_ok_far_off_walk_4202(
        confirm_births):
    """Issue 12, walk 4202 captures 59-63 (every mode): the walker turned at a wall (y 0.40 m,
    10.8 m/s^2); the local region about the constant-velocity prediction no longer held the
    receiver, and its best fit followed the old line, fitting worse capture by capture (0.85,
    0.91, 1.31, 1.09, 1.40 against a median of 0.7: under the lost-track ratio of 2, never on
    the region's edge). One hypothesis, 2.4 cm accuracy radius, ``ok`` up to 52 cm off until
    the periodic full search. Now a clear rise of the track's fits two captures in a row
    (``drift_chi2_ratio``) runs the full search, which finds the receiver."""
    decoy = [1.3, 1.6, 1.7, 1.8, 1.9] + [1.9] * 15
    truth, caps = _turn_caps(40, 20, decoy)
    opts = TrackOptions(full_every=0, drift_chi2_ratio=1.5,  # no periodic full search
                        confirm_births=confirm_births)
    ups = run(Tracker(Scripted(), opts), caps)
    err = [np.linalg.norm(u.position_m - x) for u, x in zip(ups, truth, strict=True)]
    assert all(u.status == "ok" for u in ups[:20])
    assert not any(u.status == "ok" and e > 0.3 for u, e in zip(ups, err, strict=True)), \
        [(k, u.status, round(e, 3)) for k, (u, e) in enumerate(zip(ups, err, strict=True))][18:30]
    # the rise is clear at 21 (the fit 1.6 after 1.3): the full search finds the receiver 23 cm
    # from the track, a birth outside its gate; it takes over at the next capture, or (with
    # confirm_births) is confirmed like a jump first: ok within 3 captures
    assert ups[21].searched == "full"
    if confirm_births:
        assert ups[21].status != "ok"
    done = 23 if confirm_births else 22
    assert all(u.status == "ok" and e < 0.03 for u, e in zip(ups[done:], err[done:], strict=True))
    # what broke: the decoy's fits stay under the lost-track ratio, the track follows it, ok
    old = run(Tracker(Scripted(), dataclasses.replace(opts, drift_chi2_ratio=0.0)), caps)
    assert any(u.status == "ok" and np.linalg.norm(u.position_m - x) > 0.3
               for u, x in zip(old, truth, strict=True))


def test_the_drift_trigger_is_on_with_the_range_scale_only_by_default():
    # round 7's dev walks: without the range scale it cost ok answers (1302, 1703)
    assert TrackOptions().drift_ratio == 0.0
    assert TrackOptions(range_scale=True).drift_ratio == 1.5
    assert TrackOptions(drift_chi2_ratio=1.5).drift_ratio == 1.5
    assert TrackOptions(range_scale=True, drift_chi2_ratio=0.0).drift_ratio == 0.0
