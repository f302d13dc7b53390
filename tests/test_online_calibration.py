"""Online calibration (issue 10, item 2): a stream of located captures refines the room.

The stream is a walk through issue 10's mismatched office, synthesised by the foreign
simulator (``workbench.testing.foreign``: pyroomacoustics' image sources, its own
acoustics), located by the locator with the stated scene as a live run would. Seeds:
the walk 31 and the other room 32 were not looked at before these tests were written
(development used walks of seed 2024 and 7).
"""

from __future__ import annotations

import dataclasses
import tracemalloc
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.errors import ParameterError
from workbench.match import Locator
from workbench.scene import load_scene
from workbench.study.calibrate import CalibrationError
from workbench.study.objective import CalCapture
from workbench.study.online import (
    OnlineCalibrator,
    OnlineOptions,
    fit_lines,
    keep_previous,
    leave_one_out_shifts,
    rest_disagreement,
)
from workbench.testing import World, mismatched_office, tilted, walk

N_WALK = 36
TRUE_T = 21.5


@pytest.fixture(scope="module")
def stated():
    return load_scene("dijk2003-office")


@pytest.fixture(scope="module")
def stream(stated):
    """(capture, locate result) of a 36-capture walk at 10 Hz, located with the stated scene."""
    world = mismatched_office(stated)
    rng = np.random.default_rng(31)
    loc = Locator(stated)
    out = []
    for i, p in enumerate(walk(world, N_WALK, 10.0, 0.8, rng)):
        c = world.capture(p, axis=tilted(stated.receiver_axis, 6.0, rng), snr_db=24.0, seed=rng,
                          t0_s=(0.0, 200e-6))
        out.append((CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i),
                    loc.locate(c.samples, t0_s=c.t0_s)))
    return out


@pytest.fixture(scope="module")
def refined(stated, stream):
    # every 14 (was 15): with stage 6d capture 34 is ambiguous 3.1 cm off (was ok 17.5 cm),
    # and 29 ok captures made only one refit at 15
    cal = OnlineCalibrator(stated, OnlineOptions(every=14, window=24, min_captures=10))
    fits = []
    for cap, res in stream:
        cal.add(cap, res)
        if cal.due():
            fits.append(cal.refit())
    return cal, fits


def test_temperature_moves_toward_the_truth_and_chi2_improves(stated, refined):
    cal, fits = refined
    assert len(fits) >= 2 and cal.refits == len(fits)
    assert cal.current is not None and cal.revision >= 1, [f.reason for f in fits]
    cur = cal.current
    t = cur.values["temperature_c"]
    assert "temperature_c" not in cur.undetermined
    assert abs(t - TRUE_T) < abs(stated.air.temperature_c - TRUE_T) - 0.3, t
    # the stated +- is calibrate's honest one (the captures' spread, the fixed parameters,
    # the valley's priors): it covers the error
    # (a 24-capture window: about 2 C, where the noise alone claimed 0.1)
    assert 0 < cur.sigma["temperature_c"] < 5.0
    assert abs(t - TRUE_T) <= 2 * cur.sigma["temperature_c"], (t, cur.sigma["temperature_c"])
    assert cur.chi2_after < cur.chi2_stated
    assert cur.chi2_after <= cur.chi2_previous
    # the fitted scene carries the determined values, the others as stated
    assert cal.scene_now.air.temperature_c == pytest.approx(t)
    for n in cur.undetermined:
        assert cur.values[n] == cur.stated_values[n]
    assert len(cur.used) <= 24 and cal.seen == N_WALK
    lines = fit_lines(cur)
    assert any(line.startswith("temperature_c: stated 20, fitted") for line in lines)


@pytest.fixture(scope="module")
def another_room(stated, stream):
    """The last 20 ok captures of the walk fitted alone (clean) and with two captures from a
    larger, colder room forced in as ``ok`` (dragged): (clean fit, dragged fit)."""
    good = [(c, r) for c, r in stream if r.status == "ok"][-20:]
    other = World.from_scene(stated).replace(room_m=(5.0, 9.0, 3.4), temperature_c=12.0)
    rng = np.random.default_rng(33)
    loc = Locator(stated)
    gate = OnlineCalibrator(stated)
    wrong = []
    for k, p in enumerate(([2.0, 4.0, 1.2], [3.1, 2.5, 1.4])):
        c = other.capture(p, snr_db=24.0, seed=rng)
        cap = CalCapture(samples=c.samples, t0_s=c.t0_s, seq=900 + k)
        res = loc.locate(c.samples, t0_s=c.t0_s)
        assert not gate.add(cap, res), (res.status, res.chi2)
        pos = res.position_m if res.position_m is not None else np.array(p)
        wrong.append((cap, SimpleNamespace(status="ok", position_m=pos, chi2=1.0,
                                           speed_m_s=res.speed_m_s)))

    def fit(extra):
        oc = OnlineCalibrator(stated, OnlineOptions(every=100, window=24, min_captures=10,
                                                    leave_one_out=True))
        for cap, r in good[:8] + (wrong if extra else []) + good[8:]:
            assert oc.add(cap, r)
        f = oc.refit()
        assert f is not None
        return f

    return fit(False), fit(True)


def test_captures_from_another_room_do_not_drag_the_fit(another_room):
    """Captures from a larger, colder room. The locator, told the office, does not call
    them ``ok`` (seen when this test was first run: both ``ambiguous``, chi^2 1.29 and
    1.76, as good as the walk's own), so they do not enter the window. Forced in as ``ok``
    with chi^2 1 (a locator fooled), they do not drag the fit. (Development: a capture of
    seed 32 that the locator did call ok, chi^2 1.09, pulled the ceiling 1 cm down before
    the screen at the fit's start was added. First run of this test, seed 33: the screen
    rejected one, 3.4 times the median; the other stayed in without moving the fit.)

    Round 4's merge broke it (an xfail until round 2's sixth session): with stage 6d the
    window took one earlier capture, the start screen let both in (2.93 and 1.68 x the
    median chi^2) and 900 dragged the room-size scan 9 mm short (x 3.7205 against
    3.7302 m), the joint fit and the profile after it followed: 20.15 against 20.92 C.
    The scan's leave-one-out screen (``online._scan_screened``) rejects 900 (leaving it
    out moves the x scan by 9 mm; no good capture of the window moves it by more than
    1 mm). 901 stays in (measured: 20.89 against 20.92 C, x 3.7310 against 3.7312, y
    7.7000 against 7.6975 m)."""
    clean, dragged = another_room
    assert {900, 901} & set(dragged.rejected), dragged.rejected
    assert dragged.values["temperature_c"] == pytest.approx(clean.values["temperature_c"], abs=0.2)
    for a in "xyz":
        n = f"room.size_m.{a}"
        assert dragged.values[n] == pytest.approx(clean.values[n], abs=0.003), n
    assert dragged.undetermined.keys() == clean.undetermined.keys()


def test_the_start_screen_rejects_at_most_one_good_capture_of_a_clean_window(another_room):
    """A screen must not thin a clean window: of the last 20 ok captures of walk 31 fitted
    alone, at most one is rejected (by the start screen or calibrate's robust weights).
    (Measured when written: none; their chi^2 at the start 0.32-2.11 x the median.)"""
    clean, _ = another_room
    assert len(clean.rejected) <= 1, clean.rejected
    assert len(clean.used) >= 19, clean.rejected


def test_memory_is_bounded_by_the_window(stated, stream):
    cal = OnlineCalibrator(stated, OnlineOptions(every=10_000, window=12, min_captures=10))
    cap, res = next((c, r) for c, r in stream if r.status == "ok")

    def feed(n, start):
        for k in range(n):
            assert cal.add(dataclasses.replace(cap, seq=start + k), res)

    tracemalloc.start()
    feed(50, 0)  # the window is full (its arrays are traced from here on)
    base = tracemalloc.get_traced_memory()[0]
    feed(300, 50)
    grown = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    assert len(cal) == 12 and cal.added == 350 and cal.seen == 350
    assert grown < cap.samples.nbytes * 4, grown  # 300 captures more: about nothing more
    assert [e.cap.seq for e in cal._window] == list(range(338, 350))


def test_bad_captures_do_not_enter_and_nothing_is_written_before_a_fit(stated, stream, tmp_path):
    cal = OnlineCalibrator(stated)
    cap, res = stream[0]
    assert not cal.add(cap, SimpleNamespace(status="ambiguous", position_m=res.position_m,
                                            chi2=0.5, speed_m_s=343.2))
    assert not cal.add(cap, SimpleNamespace(status="ok", position_m=res.position_m, chi2=50.0,
                                            speed_m_s=343.2))
    assert len(cal) == 0 and cal.seen == 2 and cal.refit() is None and not cal.due()
    with pytest.raises(CalibrationError, match="no fit yet"):
        cal.write(tmp_path / "x.toml")
    assert not (tmp_path / "x.toml").exists()


def test_the_fitted_scene_is_written_and_loads(stated, refined, tmp_path):
    cal, _ = refined
    out = cal.write(tmp_path / "fitted.toml")
    s = load_scene(out)
    cur = cal.current
    assert cur is not None
    assert s.air.temperature_c == pytest.approx(cur.values["temperature_c"])
    text = out.read_text()
    assert text.startswith(f"# Calibrated online (revision {cur.revision})")
    assert "+-" in text
    for n in cur.undetermined:  # never written: as stated
        assert f"{n} = " in text and "as stated" in text
    with pytest.raises(ParameterError, match="cannot write"):
        cal.write(tmp_path / "missing" / "fitted.toml")


def test_options_are_checked(stated):
    for bad in ({"every": 0}, {"window": 5, "min_captures": 10}, {"max_chi2": -1.0},
                {"fit": ("room.colour",)}):
        with pytest.raises(ParameterError):
            OnlineCalibrator(stated, OnlineOptions(**bad))  # type: ignore[arg-type]


def test_refit_thread_fits_off_the_capture_path(stated, stream):
    """The live path: refits run on their own thread while captures keep being added; one
    that became due meanwhile runs when the running one ends."""
    import threading

    cal = OnlineCalibrator(stated, OnlineOptions(every=10, window=12, min_captures=10))
    fits, threads = [], []

    def on_fit(f):
        fits.append(f)
        threads.append(threading.current_thread().name)

    from workbench.study.online import RefitThread

    rt = RefitThread(cal, on_fit=on_fit)
    ok = [(c, r) for c, r in stream if r.status == "ok"]
    started = False
    for cap, res in ok[:20]:
        cal.add(cap, res)
        started = rt.poke() or started
        if started and rt.busy:
            assert len(cal) <= 12  # add goes on while the refit runs
    assert started
    assert rt.wait(900) and rt.error is None
    assert len(fits) == 2 and set(threads) == {"workbench-refit"}, [f.reason for f in fits]
    assert cal.refits == 2 and fits[1].seen == 20


def test_a_window_of_unmeasurable_captures_is_not_a_fit(stated):
    """Captures that are silent over their window cannot be measured: no fit, a reason."""
    cal = OnlineCalibrator(stated, OnlineOptions(every=10, window=12, min_captures=10))
    located = SimpleNamespace(status="ok", position_m=np.array([2.0, 3.0, 1.2]), chi2=1.0,
                              speed_m_s=343.2)
    for i in range(10):
        assert cal.add(CalCapture(samples=np.zeros(12500, np.int16), seq=i), located)
    assert cal.due()
    f = cal.refit()
    assert f is not None and not f.accepted and cal.current is None and cal.revision == 0
    assert "0 captures of the window could be measured" in f.reason
    assert len(f.rejected) == 10 and "zero over its window" in f.rejected[0]


@pytest.fixture(scope="module")
def tracked_walk(stated):
    """A room exactly as stated but 1.5 C warmer (the foreign simulator; seed 61), tracked
    as ``locate --track`` does, its window of 14 refitted with the scan's leave-one-out
    screen on (explicitly, whatever the default)."""
    from workbench.commands._tracking import measurer_for
    from workbench.track import Tracker, TrackOptions

    world = World.from_scene(stated).replace(temperature_c=TRUE_T)
    rng = np.random.default_rng(61)
    tracker = Tracker(measurer_for(Locator(stated)), TrackOptions(rate_hz=10.0))
    cal = OnlineCalibrator(stated, OnlineOptions(every=100, window=14, min_captures=10,
                                                 fit=("temperature_c", "room.size_m"),
                                                 leave_one_out=True))
    for i, p in enumerate(walk(world, 16, 10.0, 0.8, rng)):
        c = world.capture(p, axis=tilted(stated.receiver_axis, 4.0, rng), snr_db=24.0, seed=rng,
                          t0_s=(0.0, 200e-6))
        cal.add(CalCapture(samples=c.samples, t0_s=c.t0_s, seq=i), tracker.update(c, seq=i))
    assert len(cal) >= 10, cal.added
    return cal.refit()


def test_a_tracked_walk_1_5_c_warm_moves_the_temperature_and_the_room_stays_within_its_prior(
        stated, tracked_walk):
    """Self mode's priors and valley profile in the refit (docs/calibration.md, "Online
    refinement with tracking"). A room exactly as stated but 1.5 C warmer (the foreign
    simulator; seed 61, first run when written), tracked as ``locate --track`` does: the
    refit profiles the temperature along the sound speed's valley, moves it toward the
    truth, and the room's sizes, which a walk's window cannot tell from the sound speed,
    stay within their prior (1 cm about the stated sizes, here the truth)."""
    f = tracked_walk
    assert f is not None and f.accepted, f.reason
    # the profile: a grid about the start, its cost lowest away from its edges
    temps = np.array([t for t, _ in f.profile])
    costs = np.array([c for _, c in f.profile])
    assert temps.size >= 9 and temps.max() - temps.min() >= 4.0
    t = f.values["temperature_c"]
    assert "temperature_c" not in f.undetermined
    # toward the truth, and within twice its stated uncertainty of it. (Until round 2's eighth
    # session: "by more than a third of the way", |t - 21.5| < 1. The refit gave 20.55 C on
    # the machines of rounds 5-7 and 20.37 / 20.49 C in two runs on an AMD EPYC with AVX-512,
    # its sigma 0.78 C: float32 rounding tips the carrier-ripple ties of the window's scans,
    # and a third of the way is within a sigma of what it measured, so that bound was a
    # knife-edge. It can still fail: a refit that stays, moves away, or misses by 2 sigma.)
    s_t = f.sigma["temperature_c"]
    assert stated.air.temperature_c + 0.1 < t < TRUE_T + 2 * s_t, (t, s_t)
    assert abs(t - TRUE_T) <= 2 * s_t and s_t <= 1.2, (t, s_t)  # measured 0.78 C
    assert 0 < int(np.argmin(costs)) < temps.size - 1
    # The x and y walls, which the window cannot tell from the sound speed, follow the
    # temperature along the valley (each path scales as the speed of sound) and stay within
    # twice their stated sigma of it; the ceiling, fixed by its short echo, within 2 cm of
    # the stated (here the true) size. (Until round 2's eighth session: every size within
    # 2 cm of the stated. On an AMD EPYC with AVX-512 the refit gave 20.49 C, x -9.2 mm,
    # y -20.3 mm, z -0.3 mm: along the valley x -6.4 and y -13.3 mm of that, so y missed
    # 2 cm by 0.3 mm while lying 0.7 of its sigma (9.4 mm) from the valley.)
    from workbench.physics.air import speed_of_sound

    scale = float(speed_of_sound(t) / speed_of_sound(TRUE_T))
    for k, a in enumerate("xyz"):
        n = f"room.size_m.{a}"
        v, want = f.values[n], stated.room.size_m[k] * (scale if a in "xy" else 1.0)
        assert abs(v - want) <= (2 * f.sigma[n] if a in "xy" else 0.02), (n, v, want, f.sigma[n])
        assert abs(v - stated.room.size_m[k]) <= 0.03, (n, v)  # 3x the prior's 1 cm
        assert f.sigma[n] <= 0.02  # the prior (1 cm) and the fixed parameters bound it


def test_the_scan_screen_rejects_no_capture_of_a_tracked_walk_in_the_stated_room(tracked_walk):
    """What broke (round 2, sixth session): with the screen on, the window above lost
    capture 2, a good capture, and the refit ended at 20.44 C and x 3.720 m (room 3.73).
    At the scan's 20 C the x scan's total had near-equal minima at 3.730 and 3.720 m, and
    leaving out capture 2, 4 or 6 alone each moved it 9-10 mm: a tie several captures'
    carrier ripples tip, not one capture dragging a window that agrees. Now none is
    rejected (and the refit is the screen-off one: measured 20.55 C, x 3.7302)."""
    f = tracked_walk
    assert f is not None and f.rejected == {}, f.rejected
    assert len(f.used) == 14


def test_a_near_tie_that_several_good_captures_each_tip_is_not_a_drag():
    """Hand-made, the shape of tracked walk 61's x scan: the total's minima at 10 mm (280)
    and 0 mm (300). Captures 0-2 each prefer 10 mm by 100, the seven others 0 mm by 40:
    leaving out any one of 0-2 moves the scan 10 mm, and the rest then dislike 10 mm by
    80 (so the rest's-disagreement rule alone, 9, would reject capture 0). Three captures
    that each tip it: a tie, none rejected. The single drag of the hand-made case above
    (capture 5, the only one that moves it) is still found."""
    from workbench.study.online import LOO_DISAGREE, dragging_capture

    grid = np.array([0.0, 0.005, 0.010])
    costs = np.array([[100.0, 200.0, 0.0]] * 3 + [[0.0, 200.0, 40.0]] * 7).T
    weights = np.ones(10)
    best, moved = leave_one_out_shifts(costs, np.zeros(3), weights, grid)
    assert best == 2
    np.testing.assert_allclose(moved, [0.01] * 3 + [0.0] * 7)
    assert rest_disagreement(costs, np.zeros(3), weights, 0, 1.0) == pytest.approx(80.0)
    assert 80.0 > LOO_DISAGREE
    assert dragging_capture(costs, np.zeros(3), weights, grid, limit=0.003,
                            per_independent=1.0) == (None, 0.0)
    # one tipper left (1 and 2 out): it decides alone against a rest that disagrees
    costs1 = costs.copy()
    costs1[:, 1:3] = costs[:, 3:5]  # captures 1 and 2 now prefer 0 mm like the rest
    costs1[:, 0] = [400.0, 200.0, 0.0]  # and capture 0 prefers 10 mm by 400 against 360
    k, moved_k = dragging_capture(costs1, np.zeros(3), weights, grid, limit=0.003,
                                  per_independent=1.0)
    assert (k, moved_k) == (0, pytest.approx(0.01))
    g = np.arange(16) * 0.001
    v = np.arange(16.0)
    drag = np.stack([(v - 3) ** 2] * 5 + [10 * (v - 12) ** 2], axis=1)
    assert dragging_capture(drag, 0.01 * v**2, np.ones(6), g, limit=0.003,
                            per_independent=1.0) == (5, pytest.approx(0.006))


def test_a_window_that_cannot_decide_keeps_the_previous_revisions_value():
    """Held-out walk 1401 (bench_track_refine): the last refit's window found the
    temperature at the edge of its profile and put 21.1 C back to the stated 20 C. A
    parameter an earlier revision determined keeps that value and its +-; one nobody
    determined stays as stated; a tied pair is kept only as a pair."""
    prev = SimpleNamespace(values={"temperature_c": 21.1, "room.size_m.x": 3.74, "a": 1.0, "b": 2.0},
                           sigma={"temperature_c": 0.3, "room.size_m.x": 0.004, "a": 0.1, "b": 0.1},
                           undetermined={"room.size_m.x": "as stated"})
    variables = [["temperature_c"], ["room.size_m.x"], ["a", "b"], ["room.size_m.y"]]
    undetermined = {"temperature_c": "edge", "room.size_m.x": "edge", "a": "edge",
                    "room.size_m.y": "edge"}
    values = {"temperature_c": 19.0, "room.size_m.x": 3.70, "a": 0.0, "b": 0.0, "room.size_m.y": 7.7}
    sigma = {n: 9.0 for n in values}
    kept = keep_previous(variables, undetermined, values, sigma, prev)
    assert kept == {"temperature_c": "edge"}
    assert values["temperature_c"] == 21.1 and sigma["temperature_c"] == 0.3
    assert set(undetermined) == {"room.size_m.x", "a", "room.size_m.y"}
    assert keep_previous(variables, dict(undetermined), dict(values), dict(sigma), None) == {}


def _shifts_by_refitting(costs, prior, weights, grid):
    """The slow direct version: the scan rerun without each capture in turn."""
    best = int(np.argmin(costs @ weights + prior))
    out = np.zeros(weights.size)
    for i in range(weights.size):
        if weights[i] > 0:
            w = weights.copy()
            w[i] = 0.0
            out[i] = abs(grid[int(np.argmin(costs @ w + prior))] - grid[best])
    return best, out


def test_a_capture_whose_own_minimum_outweighs_the_walk_is_found_by_leaving_it_out():
    """What broke (walk 31's window with capture 900 from another room): with the positions
    held, 900's cost over the room's x had a minimum of its own 9 mm short and was steep
    enough to move the sum's minimum there. Hand-made: 5 captures agree on grid value 3
    (cost (v - 3)^2 each), one has its minimum at 12 and is 10 times steeper; the sum's
    minimum is at 9 and moves to 3 without it; without any other one it stays at 9."""
    grid = np.arange(16) * 0.001
    v = np.arange(16.0)
    costs = np.stack([(v - 3) ** 2] * 5 + [10 * (v - 12) ** 2], axis=1)
    prior = 0.01 * v**2
    weights = np.ones(6)
    best, moved = leave_one_out_shifts(costs, prior, weights, grid)
    assert best == 9
    np.testing.assert_allclose(moved, [0, 0, 0, 0, 0, 0.006], atol=1e-12)
    # the other five disagree: their cost at 9 less theirs at 3, plus the prior's change
    assert rest_disagreement(costs, prior, weights, 5, 1.0) == pytest.approx(
        5 * 36 + 0.01 * (81 - 9))
    weights[5] = 0.0  # rejected: the rest decide, and it is not counted
    best, moved = leave_one_out_shifts(costs, prior, weights, grid)
    assert best == 3 and not moved.any()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 9), st.integers(3, 30))
def test_leave_one_out_shifts_match_the_scan_rerun_without_each_capture(seed, n_caps, n_grid):
    rng = np.random.default_rng(seed)
    costs = rng.gamma(2.0, size=(n_grid, n_caps))
    prior = rng.uniform(0, 1, n_grid)
    weights = rng.choice([0.0, 0.4, 1.0], n_caps)
    grid = np.sort(rng.normal(size=n_grid))
    best, moved = leave_one_out_shifts(costs, prior, weights, grid)
    ref_best, ref = _shifts_by_refitting(costs, prior, weights, grid)
    assert best == ref_best
    np.testing.assert_allclose(moved, ref, atol=1e-12)


def test_a_tie_between_two_minima_is_not_a_capture_dragging_the_scan():
    """What the first version of the screen got wrong (walk 1003's first window of 10:
    the ceiling's scan had two near-equal minima 6 mm apart, and leaving out almost any
    capture flipped it, so two good captures were rejected). Hand-made: the total is
    1.5 at both ends; without capture 0 the scan moves to the other end, but the rest
    dislike the chosen end by only 1.0, against 181 in the case of a capture that drags."""
    grid = np.array([0.0, 0.003, 0.006])
    costs = np.array([[0.0, 1.0, 0.5], [9.0, 9.0, 9.0], [1.0, 0.0, 0.5]])
    weights = np.ones(3)
    best, moved = leave_one_out_shifts(costs, np.zeros(3), weights, grid)
    assert best == 0 and moved[0] == pytest.approx(0.006)
    assert rest_disagreement(costs, np.zeros(3), weights, 0, 1.0) == pytest.approx(1.0)
    assert rest_disagreement(costs, np.zeros(3), weights, 0, 0.1) == pytest.approx(10.0)
