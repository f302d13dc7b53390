"""The locator: metrics against slow references, LoS detection, ambiguity, bad captures."""

import dataclasses

import numpy as np
import pytest

from workbench.dsp.chain import compensation
from workbench.dsp.expected import expected_baseband
from workbench.errors import ParameterError
from workbench.match import METRICS, LocateOptions, Locator
from workbench.match.candidates import sphere_grid, to_angles
from workbench.match.decide import decide
from workbench.match.los import detect_los
from workbench.match.modes import mirror_images, mirror_planes, pick_modes
from workbench.match.refine import ModeFit, los_bias
from workbench.match.schedule import RefineSchedule
from workbench.match.score import scores
from workbench.physics.rays import arrivals
from workbench.physics.synth import synthesise_capture

PAPER_RX = np.array([2.60, 1.70, 1.27])


@pytest.fixture(scope="module")
def locator(office):
    return Locator(office)


@pytest.fixture(scope="module")
def paper_capture(office):
    return synthesise_capture(office, PAPER_RX, snr_db=30.0, rng=np.random.default_rng(12))


def slow_expected(office, x, t, chain):
    """Exact (frequency-domain) compensated envelope of a pose at times t."""
    arr = arrivals(office, x)
    n = 12500
    z = expected_baseband(arr.delay_s, arr.amplitude, chain=chain, n_samples=n)
    t_all = np.arange(z.size) * chain.decimation / chain.adc_rate_hz
    env = np.abs(z) * compensation(t_all, chain=chain)
    k0 = int(round(t[0] / (t_all[1] - t_all[0])))
    return env[k0:k0 + t.size]


def slow_metric(name, s, e, w, lag):
    k = s.size
    core = e[lag:lag + k]
    if name == "wls":
        sws, swe, wee = np.sum(w * s * s), np.sum(w * s * core), np.sum(w * core * core)
        return -(sws - swe**2 / wee) / k if swe > 0 else -sws / k
    if name in ("m1", "m2"):
        g = 1 / np.sqrt(np.mean(core**2))
        d = s - g * core
        return -np.mean(np.abs(d)) if name == "m1" else -np.mean(d**2)
    lags = [0] if name == "ncc" else range(-lag, lag + 1)
    return max(np.dot(s, e[lag + ell:lag + ell + k])
               / np.sqrt(np.dot(s, s) * np.dot(e[lag + ell:lag + ell + k], e[lag + ell:lag + ell + k]))
               for ell in lags)


@pytest.mark.parametrize("metric", sorted(METRICS))
def test_kernel_metrics_match_slow_reference(office, paper_capture, metric):
    loc = Locator(office, LocateOptions(metric=metric, refine=False))
    res = loc.locate(paper_capture)
    ctx = res.context
    assert ctx is not None
    t = ctx.t_origin_s + np.arange(ctx.comp.size) * ctx.sample_period_s
    rng = np.random.default_rng(1)
    pts = PAPER_RX + rng.normal(scale=0.05, size=(4, 3))
    fast = scores(loc.model, pts, np.full(4, loc.model.speed_m_s), ctx, loc.table,
                  METRICS[metric], axis=loc.receiver_axis)
    for p, f in zip(pts, fast, strict=True):
        e = slow_expected(office, p, t, loc.chain)
        ref = slow_metric(metric, ctx.s, e, ctx.w, ctx.lag)
        assert f == pytest.approx(ref, rel=2e-3, abs=1e-4)


def test_grid_path_nearest_phase_and_carrier_lookup_agree_with_interpolation(paper_capture,
                                                                            locator):
    """The grid stage reads the nearest of 32 pulse phases and the carrier from a
    16k-entry table; over 64 poses its match values stay within 1 % of the
    interpolating, trigonometric path (measured: 0.2 %) and rank them alike."""
    res = locator.locate(paper_capture)
    pts = PAPER_RX + np.random.default_rng(1).normal(scale=0.05, size=(64, 3))
    speeds = np.full(64, locator.model.speed_m_s)
    for name in ("wls", "ncc"):
        a = scores(locator.model, pts, speeds, res.context, locator.table, METRICS[name],
                   axis=locator.receiver_axis, interp=True)
        b = scores(locator.model, pts, speeds, res.context, locator.table, METRICS[name],
                   axis=locator.receiver_axis, interp=False)
        np.testing.assert_allclose(b, a, rtol=1e-2)
        assert np.corrcoef(a, b)[0, 1] > 0.9999


def test_predict_equals_exact_expected_signature(office, locator):
    from workbench.dsp.expected import expected_signature

    for x in ([2.6, 1.7, 1.27], [0.4, 6.9, 0.5], [3.5, 3.0, 2.6]):
        fast = locator.predict(x)
        exact = expected_signature(office, x, chain=locator.chain, n_samples=12500)
        assert np.sqrt(np.mean((fast.values - exact.values) ** 2)) < 1e-3


def test_locates_the_papers_position(locator, paper_capture):
    res = locator.locate(paper_capture)
    assert res.status == "ok"
    assert res.d_los_m == pytest.approx(2.881, abs=0.01)
    assert np.linalg.norm(res.position_m - PAPER_RX) < 0.05
    # the grid is the paper's: about 11-13k candidates on this sphere
    assert 11000 <= res.n_candidates <= 14000
    assert res.match.shape == (res.n_candidates,)
    assert set(res.timings_s) >= {"signature", "grid", "refine", "total"}


def test_noise_free_refined_estimate_within_5_mm(office, locator):
    """Issue 3: on a noise-free capture the refined estimate lands within 5 mm.

    Three fixed positions (near, middle and far from the base station) and 16
    random ones at receiver heights 1.0-1.6 m (measured: median 0.2 mm, worst
    2.5 mm).
    """
    rng = np.random.default_rng(7)
    size = np.asarray(office.room.size_m)
    fixed = [np.array(x) for x in ([2.6, 1.7, 1.27], [1.9, 4.4, 1.1], [3.1, 6.2, 1.5])]
    rand = [np.array([rng.uniform(0.3, size[0] - 0.3), rng.uniform(0.3, size[1] - 0.3),
                      rng.uniform(1.0, 1.6)]) for _ in range(16)]
    errors = []
    for i, x in enumerate(fixed + rand):
        res = locator.locate(synthesise_capture(office, x, snr_db=None,
                                                rng=0 if i < 3 else i - 3))
        assert res.status == "ok"
        errors.append(float(np.linalg.norm(res.position_m - x)))
    assert max(errors) < 0.005, np.round(np.array(errors) * 1000, 1)


def test_long_los_radius_is_corrected_by_the_modelled_bias(office, locator):
    """Regression: at (0.32, 6.13, 1.48) rays 9 mm and 95 mm behind the LoS made the
    leading edge 21 mm long, the sphere scan ran on a radius 21 mm long and the
    estimate missed by 26 mm."""
    x = np.array([0.3164804, 6.13072177, 1.47824166])
    true_d = float(np.linalg.norm(x - np.asarray(office.base_position_m)))
    res = locator.locate(synthesise_capture(office, x, snr_db=None, rng=2))
    assert res.d_los_m - true_d > 0.015  # the detector's bias is real ...
    grid = sphere_grid(office.base_position_m, res.d_los_m, office.room.size_m)
    problem = locator.problem(grid, res.d_los_m, res.context.window_m)
    assert los_bias(problem, x) == pytest.approx(res.d_los_m - true_d, abs=0.002)  # ... and modelled
    assert np.linalg.norm(res.position_m - x) < 0.005


def test_misfit_gets_a_second_opinion_from_wider_scans(office, locator):
    """Regression: capture 0 of mismatch set 203 was reported ok 1.59 m off, on the
    floor. Its true region was the third mode, but the mode's grid point lay 15 cm
    from the truth, outside the scans; even the best fit had chi^2 1.29 per sample
    (worse than noise and stated model errors explain), which now triggers the wide
    scans of every mode."""
    from workbench.match.evaluate import MISMATCH, make_set

    cap = make_set(office, 1, seed=203, perturb=MISMATCH)[0]
    res = locator.locate(cap.samples)
    assert res.position_m is not None
    assert np.linalg.norm(res.position_m - cap.truth_m) < 0.15
    # The near modes (added later) find it too; without them, the second opinion
    # alone does, and the narrow pass alone (the second opinion switched off by its
    # threshold in the schedule) does not, so the test proves something.
    alone = Locator(office, LocateOptions(n_near_modes=0))
    res_a = alone.locate(cap.samples)
    assert np.linalg.norm(res_a.position_m - cap.truth_m) < 0.15
    narrow = alone.with_options(schedule=RefineSchedule(second_opinion_chi2=np.inf))
    res_n = narrow.locate(cap.samples)
    assert np.linalg.norm(res_n.position_m - cap.truth_m) > 1.0


def test_model_error_is_estimated_and_reported(office, locator, paper_capture):
    """A capture of the exact model needs less than the stated uncertainties; with the
    stage switched off the result reports the stated ones."""
    res = locator.locate(paper_capture)
    assert res.model_error is not None
    eps, lam = res.model_error
    assert 0.0 <= eps < locator.options.amplitude_uncertainty and 0.0 <= lam < 1.0
    off = locator.with_options(estimate_model_error=False).locate(paper_capture)
    assert off.model_error == (locator.options.amplitude_uncertainty, 1.0)
    assert locator.with_options(metric="ncc").locate(paper_capture).model_error is None


def test_noise_floor_is_at_least_the_quantisation(office, locator):
    """Regression: a noise-free capture is zero for most samples, so the out-of-band
    estimate gave 0.17 counts; rounding alone has 1/sqrt(12) = 0.29."""
    res = locator.locate(synthesise_capture(office, PAPER_RX, snr_db=None, rng=0))
    assert res.noise_std >= np.sqrt(1 / 12) - 1e-12


def test_gain_does_not_matter(office, locator):
    a = synthesise_capture(office, PAPER_RX, snr_db=30, rng=5, headroom=0.8)
    b = synthesise_capture(office, PAPER_RX, snr_db=30, rng=5, headroom=0.2)
    ra, rb = locator.locate(a), locator.locate(b)
    assert np.linalg.norm(ra.position_m - rb.position_m) < 0.03


def test_noise_only_capture_is_no_los(locator):
    y = np.random.default_rng(0).normal(0, 20, 12500).round().astype(np.int16)
    res = locator.locate(y)
    assert res.status == "no_los" and res.position_m is None and "line of sight" in res.message


def test_weak_los_is_found_before_a_stronger_reflection(office, locator):
    """Receiver facing away: the LoS arrives off-axis, weaker than later on-axis reflections."""
    x = np.array([2.0, 6.5, 1.2])
    axis = np.array([0.0, 1.0, 0.0])  # pointing away from the base station
    arr = arrivals(office, x, receiver_axis=axis)
    assert arr.amplitude[0] < 0.2 * arr.amplitude[1:].max()  # the LoS is far from the strongest ray
    y = synthesise_capture(office, x, receiver_axis=axis, snr_db=30, rng=2)
    sig_res = Locator(office, LocateOptions(receiver_axis=(0.0, 1.0, 0.0))).locate(y)
    assert sig_res.d_los_m == pytest.approx(arr.distance_m[0], abs=0.02)


def test_los_detector_threshold_and_hypotheses():
    t = np.arange(2000) / 50000
    env = np.full(2000, 0.5)
    env[300:305] = [2, 4, 6, 4, 2]  # weak first arrival, just above threshold
    env[600:605] = [20, 40, 60, 40, 20]
    hyps = detect_los(env, t, sigma_z=1.0, speed_m_s=343.0, false_alarm=1e-3)
    assert [round(h.time_s * 50000) for h in hyps] == [302, 602]
    assert detect_los(np.full(2000, 0.5), t, sigma_z=1.0, speed_m_s=343.0) == []


def test_mirror_symmetric_room_is_ambiguous(office):
    """Base station on the plane x = Lx/2, axes symmetric in x: (x, y, z) and (Lx - x, y, z) match equally."""
    lx = office.room.size_m[0]
    sym = office.replace(base_position_m=(lx / 2, 0.04, 2.95))
    x = np.array([lx / 2 + 0.9, 2.5, 1.3])
    y = synthesise_capture(sym, x, snr_db=30, rng=3)
    res = Locator(sym).locate(y)
    assert res.status == "ambiguous"
    cands = [res.position_m, *res.alternatives_m]
    mirror = x * [-1, 1, 1] + [lx, 0, 0]
    assert min(np.linalg.norm(c - x) for c in cands) < 0.1
    assert min(np.linalg.norm(c - mirror) for c in cands) < 0.1


@pytest.mark.parametrize("offset_m", [0.18, 0.37, 1.3])
def test_mirror_near_the_symmetry_plane_is_ambiguous(office, offset_m):
    """Regression: base station at the centre of a 5 x 4 x 2.8 m ceiling, pointing down.
    A receiver 18 or 37 cm from the plane x = 2.5 m has its mirror 0.36-0.74 m away:
    within one mode (0.5 m apart), or refined less well than the best mode, so it was
    reported ok at the mirror, 0.36-0.75 m off."""
    from workbench.scene import Room

    room = Room(size_m=(5.0, 4.0, 2.8), reflection=(1.0,) * 6)
    sym = office.replace(room=room, base_position_m=(2.5, 2.0, 2.75), base_axis=(0.0, 0.0, -1.0))
    x = np.array([2.5 - offset_m, 0.33, 1.15])
    mirror = np.array([2.5 + offset_m, 0.33, 1.15])
    res = Locator(sym).locate(synthesise_capture(sym, x, snr_db=27, rng=7))
    assert res.status == "ambiguous"
    cands = [res.position_m, *res.alternatives_m]
    assert min(np.linalg.norm(c - x) for c in cands) < 0.05
    assert min(np.linalg.norm(c - mirror) for c in cands) < 0.05


@pytest.mark.parametrize(("kind", "reason"), [
    ("rate", "sample rate"), ("clipped", "clipped"), ("empty", "empty"),
    ("short", "too short"), ("constant", "constant"),
])
def test_bad_captures(locator, paper_capture, kind, reason):
    y, rate = paper_capture, 250000
    if kind == "rate":
        rate = 200000
    elif kind == "clipped":
        y = np.clip(paper_capture.astype(np.int32) * 8, -2047, 2047).astype(np.int16)
    elif kind == "empty":
        y = np.zeros(0, np.int16)
    elif kind == "short":
        y = paper_capture[:200]
    elif kind == "constant":
        y = np.full(12500, 7, np.int16)
    res = locator.locate(y, sample_rate_hz=rate)
    assert res.status == "bad_capture" and reason in res.message


def test_options_are_validated(office):
    with pytest.raises(ParameterError, match="unknown metric"):
        LocateOptions(metric="best").validated()
    with pytest.raises(ParameterError):
        LocateOptions(window_m=(5.0, 2.0)).validated()
    with pytest.raises(ParameterError):
        Locator(office, LocateOptions(grid_step_rad=-1.0))


def test_sphere_grid_round_trip_and_exclusions():
    c = np.array([0.95, 0.04, 2.95])
    g = sphere_grid(c, 2.89, (3.73, 7.70, 2.97))
    th, ph, r = to_angles(c, g.positions)
    np.testing.assert_allclose(r, 2.89)
    np.testing.assert_allclose(ph, g.phi, atol=1e-9)
    off_pole = np.cos(g.phi) > 1e-3  # azimuth is undefined at the poles
    wrap = np.angle(np.exp(1j * (th - g.theta)))
    np.testing.assert_allclose(wrap[off_pole], 0.0, atol=1e-6)
    low = sphere_grid(c, 2.89, (3.73, 7.70, 2.97), max_height_m=2.5)
    assert len(low) < len(g) and low.positions[:, 2].max() <= 2.5
    metres = sphere_grid(c, 2.89, (3.73, 7.70, 2.97), step_m=0.1)
    assert metres.step_rad == pytest.approx(0.1 / 2.89)


def test_with_options_keeps_scene(office, locator):
    other = locator.with_options(metric="ncc")
    assert other.scene is office and other.options.metric == "ncc"
    assert dataclasses.replace(other.options, metric="wls") == locator.options


class _Capture:
    """A capture object as ``wb.Capture`` has it (duck-typed by the locator)."""

    def __init__(self, samples, sample_rate_hz, t0_s):
        self.samples, self.sample_rate_hz, self.t0_s = samples, sample_rate_hz, t0_s


def test_locate_accepts_a_capture_object(locator, paper_capture):
    raw = locator.locate(paper_capture)
    res = locator.locate(_Capture(paper_capture, 250000.0, 0.0))
    assert res.status == raw.status == "ok"
    np.testing.assert_array_equal(res.position_m, raw.position_m)
    # the capture's own rate and start time are used
    assert locator.locate(_Capture(paper_capture, 200000.0, 0.0)).status == "bad_capture"
    late = locator.locate(_Capture(paper_capture[250:], 250000.0, 1e-3))
    assert np.linalg.norm(late.position_m - raw.position_m) < 0.02
    shifted = locator.locate(paper_capture[250:])  # read as starting at 0: 0.34 m short
    assert shifted.d_los_m == pytest.approx(raw.d_los_m - locator.chain.speed_m_s * 1e-3, abs=0.01)


def _fit(x, chi2):
    return ModeFit(position_m=np.asarray(x, dtype=float), speed_m_s=343.0, value=-chi2,
                   chi2=chi2)


def test_decide_by_likelihood_ratio_hand_enumerated():
    """k_eff 100, evidence 100: 2 ln 100 = 9.21 in chi^2 over independent samples, i.e.
    0.0921 per sample. A mode 0.05 worse is an alternative, 0.1 worse is not, a mode
    within near_m of the estimate is the estimate; a best chi^2 of 2 halves the differences."""
    fits = [_fit([1, 1, 1], 0.60), _fit([2, 1, 1], 0.50), _fit([3, 1, 1], 0.55),
            _fit([1, 2, 1], 0.61), _fit([2.1, 1, 1], 0.52)]
    d = decide(fits, k_eff=100.0, ambiguity_evidence=100.0, near_m=0.2)
    assert d.status == "ambiguous" and d.best is fits[1]
    assert [a.chi2 for a in d.alternatives] == [0.55]
    assert decide(fits[1:2], k_eff=100.0, ambiguity_evidence=100.0, near_m=0.2).status == "ok"
    misfit = [_fit([0, 0, 1], 2.0), _fit([1, 1, 1], 2.15), _fit([2, 2, 1], 2.2)]
    d = decide(misfit, k_eff=100.0, ambiguity_evidence=100.0, near_m=0.2)
    assert [a.chi2 for a in d.alternatives] == [2.15]  # 0.15 * 100 / 2 = 7.5 < 9.21 < 10


def test_modes_are_separated_and_near_modes_added():
    from workbench.match.candidates import SphereGrid

    pos = np.array([[0, 0, 0], [0.1, 0, 0], [1.0, 0, 0], [0.3, 0, 0], [2, 0, 0]], dtype=float)
    grid = SphereGrid(positions=pos, theta=np.zeros(5), phi=np.zeros(5),
                      index=np.zeros((5, 2), int), shape=(5, 1), step_rad=0.1, radius_m=1.0)
    match = np.array([5.0, 4.0, 3.0, 2.0, 1.0])
    modes = pick_modes(grid, match, n=2, separation_m=0.5)
    assert modes == [0, 2]
    assert pick_modes(grid, match, n=1, separation_m=0.2, picked=modes) == [0, 2, 3]


def test_mirror_planes_of_a_base_station_on_a_vertical_mid_plane():
    room = np.array([4.0, 6.0, 3.0])
    assert mirror_planes(np.array([0.95, 0.04, 2.95]), room, near_m=0.1) == []
    one = mirror_planes(np.array([2.0, 0.04, 2.95]), room, near_m=0.1)
    assert [m.name for m in one] == ["x = const"]
    base = np.array([2.0, 3.0, 2.95])
    both = mirror_planes(base, room, near_m=0.1)
    assert len(both) == 3  # x, y and the half turn
    imgs = mirror_images(np.array([1.0, 1.0, 1.2]), both, room_m=room, near_m=0.1)
    np.testing.assert_allclose(imgs, [[3.0, 1.0, 1.2], [1.0, 5.0, 1.2], [3.0, 5.0, 1.2]])
    on_plane = mirror_images(np.array([2.02, 1.0, 1.2]), both[:1], room_m=room, near_m=0.1)
    assert on_plane == []  # 4 cm from its image: its own image
    # an axis the plane turns (office: tilted towards +y) rules the y mid-plane out
    tilted = mirror_planes(base, room, near_m=0.1, base_axis=np.array([0.0, 0.8, -0.6]),
                           max_axis_deg=10.0)
    assert [m.name for m in tilted] == ["x = const"]


def test_schedule_is_an_option(office):
    sch = RefineSchedule(scan_spacing_m=2e-3)
    loc = Locator(office, LocateOptions(schedule=sch))
    assert loc.options.schedule.scan_spacing_m == 2e-3
    assert LocateOptions().schedule == RefineSchedule()
    with pytest.raises(ParameterError, match="scan_spacing_m"):
        Locator(office, LocateOptions(schedule=RefineSchedule(scan_spacing_m=0.0)))
    with pytest.raises(ParameterError, match="fractions"):
        LocateOptions(schedule=RefineSchedule(model_error_fractions=(0.0, 2.0))).validated()


def test_decide_reports_each_alternatives_likelihood_ratio():
    """Hand-computed: delta = (chi_j - chi_b) k_eff / max(1, chi_b), ratio = exp(delta / 2)."""
    import math

    from workbench.match.decide import decide
    from workbench.match.refine import ModeFit

    fits = [ModeFit(np.array([1.0, 1.0, 1.0]), 343.0, 0.0, chi2=0.80),
            ModeFit(np.array([2.0, 1.0, 1.0]), 343.0, 0.0, chi2=0.82),   # delta 2: ratio e
            ModeFit(np.array([1.0, 3.0, 1.0]), 343.0, 0.0, chi2=0.90),   # delta 10: ratio > 100
            ModeFit(np.array([1.0, 1.0, 1.01]), 343.0, 0.0, chi2=0.805)]  # the same place
    dec = decide(fits, k_eff=100.0, ambiguity_evidence=100.0, near_m=0.1)
    assert dec.status == "ambiguous" and len(dec.alternatives) == 1
    assert dec.likelihood_ratios == [pytest.approx(math.e)]
    one = decide(fits[:1], k_eff=100.0, ambiguity_evidence=100.0, near_m=0.1)
    assert one.status == "ok" and one.likelihood_ratios == []
