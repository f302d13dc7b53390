"""The tracker with the locator's stages, on captures of the foreign simulator.

The captures come from :mod:`workbench.testing.foreign` (pyroomacoustics' image
sources, its own acoustics), not from the project's model, so the local
searches are tested against a room nobody here modelled.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.match import Locator
from workbench.scene import load_scene
from workbench.testing import foreign
from workbench.track import Tracker, TrackOptions, smooth
from workbench.track.measure import LocatorMeasurer


@pytest.fixture(scope="module")
def setup():
    scene = load_scene("dijk2003-office")
    world = foreign.World.from_scene(scene)
    return scene, world, Locator(scene)


def _walk_caps(world, n, seed, snr_db=27.0):
    rng = np.random.default_rng(seed)
    path = foreign.walk(world, n, 10.0, 0.8, rng)
    return path, [world.capture(x, snr_db=snr_db, seed=rng) for x in path]


def test_walk_is_tracked_with_local_searches(setup):
    scene, world, loc = setup
    path, caps = _walk_caps(world, 25, seed=3)
    tr = Tracker(LocatorMeasurer(loc), TrackOptions(rate_hz=10.0))
    ups = [tr.update(c, seq=k) for k, c in enumerate(caps)]
    err = np.array([np.linalg.norm(u.position_m - x) for u, x in zip(ups, path, strict=True)])
    assert all(u.status == "ok" for u in ups)
    assert np.median(err) < 0.02 and err.max() < 0.08
    assert sum(u.searched == "local" for u in ups) >= 20  # the full search only now and then
    assert all(np.isfinite(u.accuracy_m) for u in ups)
    speed = np.linalg.norm(ups[-1].velocity_mps)
    assert 0.3 < speed < 1.5, speed
    sm = smooth(tr)
    err_s = np.array([np.linalg.norm(u.position_m - x) for u, x in zip(sm, path, strict=True)])
    assert np.median(err_s) < 0.02


def test_jump_and_no_los_run_with_the_locator(setup):
    scene, world, loc = setup
    rng = np.random.default_rng(5)
    a = np.array([1.2, 2.0, 1.2]) + np.outer(np.arange(8) / 10.0, [0.5, 0.0, 0.0])
    b = a[-1] + np.array([0.3, 2.0, 0.0]) + np.outer(np.arange(1, 8) / 10.0, [0.5, 0.0, 0.0])
    caps = [world.capture(x, snr_db=27.0, seed=rng) for x in np.vstack([a, b])]
    # three captures of noise only (no credible LoS) in the middle of the second leg
    noise = [np.rint(rng.normal(0, 3.0, caps[0].samples.size)).astype(np.int16) for _ in range(3)]
    seq = list(caps[:11]) + noise + list(caps[11:])
    truth = list(np.vstack([a, b])[:11]) + [None] * 3 + list(np.vstack([a, b])[11:])
    tr = Tracker(LocatorMeasurer(loc), TrackOptions(rate_hz=10.0))
    ups = [tr.update(c, seq=k) for k, c in enumerate(seq)]
    # re-acquired within 3 captures of the 2 m jump (capture 8)
    after = [np.linalg.norm(u.position_m - x) for u, x in zip(ups[8:11], truth[8:11], strict=True)]
    assert min(after) < 0.05 and after[-1] < 0.05, after
    assert [u.status for u in ups[11:14]] == ["coasted"] * 3
    assert all(u.coasted for u in ups[11:14])
    assert all(np.linalg.norm(u.position_m - x) < 0.05 for u, x in zip(ups[15:], truth[15:],
                                                                        strict=True))


def test_locate_track_cli_rows_and_smoothing(tmp_path):
    import json
    import subprocess
    import sys

    from workbench.capture import Recorder
    from workbench.device import Emulator

    # a short walk (0.8 m/s), recorded from the emulator's frames (truth annotations too)
    csv = tmp_path / "walk.csv"
    csv.write_text("t_s,x,y,z\n0,1.2,2.0,1.2\n1.0,2.0,2.0,1.2\n")
    emu = Emulator(load_scene("dijk2003-office"), path=csv, seed=2)
    rec2 = tmp_path / "walk.usig"
    with Recorder(rec2) as recorder:
        for _ in range(8):
            ann, cap = emu.next_frames()
            recorder.write_frame(ann)
            recorder.write_frame(cap)
    for extra in ([], ["--smooth"], ["--range-scale"], ["--no-range-scale"]):
        r = subprocess.run([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                            str(rec2), "--track", "--json", *extra], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        rows = [json.loads(line) for line in r.stdout.splitlines()]
        caps, summ = rows[:-1], rows[-1]["summary"]
        assert len(caps) == 8 and summ["frames"] == 8
        for row in caps:
            assert {"velocity_mps", "accuracy_m", "coasted", "chi2", "model_error", "speed_m_s",
                    "alternative_scores", "error_m"} <= set(row)
            assert row["status"] == "ok" and row["error_m"] < 0.05
        assert caps[-1]["velocity_mps"] is not None
    for wrong in (["--smooth"], ["--range-scale"], ["--track", "--range-scale", "--refine-room"]):
        bad = subprocess.run([sys.executable, "-m", "workbench", "locate", "dijk2003-office",
                              str(rec2), *wrong], capture_output=True, text=True)
        assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1, (wrong, bad.stderr)


def test_the_range_scale_is_on_by_default_unless_the_room_is_refitted():
    """Eighth session: ``locate --track`` and the viewer estimate the range scale by default
    (held-out walks 4301-4303 met the rule fixed before their run); not with --refine-room
    or --self-calibrate, which fit the temperature themselves (an explicit --range-scale with
    --refine-room stays refused, test above); --no-range-scale is round 7's plain tracker."""
    import argparse

    from workbench.app.tracking import viewer_track_options
    from workbench.commands._tracking import range_scale_on

    def args(**kw):
        base = {"track": True, "range_scale": None, "refine_room": False, "self_calibrate": False}
        return argparse.Namespace(**{**base, **kw})

    assert range_scale_on(args())
    assert not range_scale_on(args(range_scale=False))
    assert not range_scale_on(args(refine_room=True))
    assert not range_scale_on(args(self_calibrate=True))
    assert range_scale_on(args(self_calibrate=True, range_scale=True))
    assert viewer_track_options(10.0).range_scale
    assert not viewer_track_options(10.0, range_scale=False).range_scale
    # the Python API keeps its default (off): TrackOptions() is round 7's plain tracker
    assert not TrackOptions().range_scale


def test_a_fix_on_a_ridge_is_uncertain_along_the_ridge(setup):
    """The local fix's covariance from the region's landscape (seed 12's ridge: fits equal
    to a few hundredths of chi^2 along the azimuth, sharp across it)."""
    scene, _, loc = setup
    m = LocatorMeasurer(loc)
    base = np.asarray(scene.base_position_m, float)
    x = np.array([2.0, 3.0, 1.2])
    u = (x - base) / np.linalg.norm(x - base)
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    a, b = (g.ravel() for g in np.meshgrid(np.arange(-0.3, 0.301, 0.006),
                                           np.arange(-0.3, 0.301, 0.006), indexing="ij"))
    pts = x + a[:, None] * e1 + b[:, None] * e2
    k_eff = 60.0
    # a likelihood exp(-(a / 5 cm)^2 / 2 - (b / 5 mm)^2 / 2): a ridge along e1
    vals = -0.5 - ((a / 0.05) ** 2 + (b / 0.005) ** 2) / k_eff
    c = m._fix_cov(x, pts, vals, k_eff)
    sd = lambda v: float(np.sqrt(v @ c @ v))  # noqa: E731
    assert 0.045 < sd(e1) < 0.055
    assert 0.009 < sd(e2) < 0.013  # at least min_tangential_std_m (1 cm)
    assert abs(sd(u) - m.radial_std_m) < 1e-6


def test_the_frames_measured_air_sets_the_sound_speed(setup):
    """A frame's measured temperature and humidity override the scene's (as untracked
    `workbench locate` does): a room 1.5 C warmer than stated no longer puts every fix
    short along the line of sight."""
    from types import SimpleNamespace

    scene, _, loc = setup
    warm = foreign.World.from_scene(scene, temperature_c=21.5, humidity_pct=35.0)
    rng = np.random.default_rng(8)
    path = foreign.walk(warm, 12, 10.0, 0.8, rng)
    caps = [warm.capture(x, snr_db=27.0, seed=rng) for x in path]
    base = np.asarray(scene.base_position_m, float)

    def radial_bias(with_air: bool) -> float:
        m = LocatorMeasurer(loc)
        tr = Tracker(m, TrackOptions(rate_hz=10.0))
        rad = []
        for k, (c, x) in enumerate(zip(caps, path, strict=True)):
            frame = SimpleNamespace(samples=c.samples, sample_rate_hz=c.sample_rate_hz,
                                    t0_s=c.t0_s, temperature_c=21.5 if with_air else None,
                                    humidity_pct=35.0 if with_air else None)
            u = tr.update(frame, seq=k)
            v = (x - base) / np.linalg.norm(x - base)
            rad.append(float((u.position_m - x) @ v))
        if with_air:
            ev = m.prepare(frame)
            assert ev.handle.locator.scene.air.temperature_c == 21.5
            assert m.air_locator(frame) is ev.handle.locator  # one locator per air state
        else:
            assert m.prepare(frame).handle.locator is loc
        return float(np.mean(rad))

    stated, measured = radial_bias(False), radial_bias(True)
    assert stated < -0.004  # the stated 20 C: every fix short
    assert abs(measured) < abs(stated) - 0.003, (stated, measured)


def _bench_walk_window(seed: int, start: int, stop: int, n: int = 200):
    """Captures start..stop-1 of benchmarks/bench_track.py's walk ``seed``, exactly: the
    random draws of the captures before ``start`` are made without their synthesis."""
    scene = load_scene("dijk2003-office")
    world = foreign.mismatched_office(scene)
    rng = np.random.default_rng(seed)
    path = foreign.walk(world, n, 10.0, 0.8, rng)
    caps = []
    for k in range(stop):
        if k < start:  # foreign.tilted's and World.capture's draws (t0, headroom, noise)
            rng.normal(size=3)
            rng.uniform()
            rng.uniform()
            rng.normal(size=world.n_samples)
            continue
        axis = foreign.tilted(scene.receiver_axis, 4.0, rng)
        caps.append(world.capture(path[k], axis=axis, snr_db=24.0, seed=rng, t0_s=(0.0, 200e-6)))
    return path[start:stop], caps


def test_the_track_does_not_slide_along_the_azimuth_ridge_seed_12(setup):
    """Seed 12's walk, captures 108-127 (the benchmark's mismatched office): at 121 the
    full search's fix 22 cm off on the ridge along the azimuth about the base station
    (fitting as well as the truth) was the track's only measurement, with the stated 2 cm
    across the line of sight; the track snapped onto it and followed the ridge to 46 cm,
    every answer ``ok``. Now a full search's fix competes with the local fix by fit and
    motion together, and the track stays within centimetres.

    Issue 12: this test failed in a process that had compiled the numba kernels (the full
    suite in a fresh clone) and passed in one that loaded them from the cache: the two codes
    rounded the grid scans apart (tests/test_jit.py's bitwise test now guards that)."""
    scene, _, loc = setup
    path, caps = _bench_walk_window(12, 108, 128)
    tr = Tracker(LocatorMeasurer(loc), TrackOptions(rate_hz=10.0))
    ups = [tr.update(c, seq=108 + k) for k, c in enumerate(caps)]
    err = np.array([np.linalg.norm(u.position_m - x) for u, x in zip(ups, path, strict=True)])
    ok = np.array([u.status == "ok" for u in ups])
    assert ok.sum() >= 18
    assert err[ok].max() < 0.12, np.round(err * 100, 1)


def test_the_range_scaled_track_sliding_along_the_ridge_is_not_ok_far_off_seed_12(setup):
    """Issue 12, round 5: with the online range scale (``TrackOptions(range_scale=True)``)
    the benchmark's seed 12 gave ``ok`` answers 31-39 cm off at 122-124. The scale was not
    in flux there (+0.136 % since capture 33): at 121 the local fix moved 20 cm along the
    azimuth ridge from the prediction to a place that fits better (chi^2 0.57 against 0.81
    near the prediction), and the single track followed the ridge. Reproduced here with
    the scale applied as the scaled run had it. Now a fix that far from its prediction
    splits the track (``TrackOptions.split_m``): the prediction's sibling stays on the
    truth, the report is ``ambiguous`` while both fit within the landscape's misfit, and
    the sibling takes over when the ridge no longer fits (125). (The split is on by default
    with the range scale only; the scale is applied by hand here, so it is asked for.)"""
    scene, _, loc = setup
    path, caps = _bench_walk_window(12, 108, 128)

    def run(**opts):
        m = LocatorMeasurer(loc)
        m.set_range_scale(1.00136)  # 0.1 C steps: +0.136 % applied
        tr = Tracker(m, TrackOptions(rate_hz=10.0, **{"split_m": 0.1, **opts}))
        ups = [tr.update(c, seq=108 + k) for k, c in enumerate(caps)]
        err = np.array([np.linalg.norm(u.position_m - x) for u, x in zip(ups, path, strict=True)])
        return ups, err, np.array([u.status == "ok" for u in ups])

    ups, err, ok = run()
    assert ok.sum() >= 14
    assert err[ok].max() < 0.12, np.round(err * 100, 1)
    # where the track was off on the ridge, its sibling (the alternative) was near the truth
    for u, e, x in zip(ups, err, path, strict=True):
        if e > 0.12:
            assert u.status == "ambiguous"
            assert min(np.linalg.norm(a - x) for a in u.alternatives_m) < 0.08
    # Without the split the same captures gave the far-off oks (what broke) on the machines
    # of rounds 5-7 (the no-split track > 30 cm off). The slide is a knife-edge of float32
    # rounding: on an AMD EPYC with AVX-512 (round 2's eighth session) the no-split track
    # stays within 4.9 cm, so that control is not asserted; the assertions above are the test.


@pytest.mark.parametrize("split", [
    pytest.param(None, marks=pytest.mark.xfail(strict=True, reason=(
        "issue 12, not fixed in the plain tracker: the ridge decision is a knife-edge of the "
        "search regions. Started at capture 107, the track's region at 121 is 24.5 cm wide and "
        "reaches a sharp place on the ridge 27 cm off that fits capture 121 better than the truth "
        "(chi^2 0.57 against 0.87), and the track slides to 46 cm. Round 6's split rule "
        "(split_m=0.1 with split_sigma and split_confirms) fixes it (the other case), but on "
        "held-out walks 4201-4203 it cost the plain tracker ok answers (577 against 592 of 600), "
        "so plain --track does not split by default"))),
    0.1], ids=["plain-default", "split"])
def test_the_track_started_one_capture_earlier_does_not_slide_along_the_ridge_seed_12(
        setup, split):
    """The ridge test's walk and captures, the tracker started one capture earlier (107):
    only the full-search schedule differs. With round 6's split rule the track keeps the
    prediction at 121 and does not slide; the plain default (no split) still slides."""
    scene, _, loc = setup
    path, caps = _bench_walk_window(12, 107, 128)
    tr = Tracker(LocatorMeasurer(loc), TrackOptions(rate_hz=10.0, split_m=split))
    ups = [tr.update(c, seq=107 + k) for k, c in enumerate(caps)][1:]
    err = np.array([np.linalg.norm(u.position_m - x) for u, x in zip(ups, path[1:], strict=True)])
    ok = np.array([u.status == "ok" for u in ups])
    assert ok.sum() >= 18
    assert err[ok].max() < 0.12, np.round(err * 100, 1)
