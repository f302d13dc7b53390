"""A blocked line of sight (issue 13 deliverable 3; paper section 4.1): the goodness-of-fit
test of :mod:`workbench.match.blocked` and the search off the sphere of
:mod:`workbench.match.offsphere`.

Captures come from the foreign simulator (pyroomacoustics image sources), with a person
the locator's scene does not know of standing between the receiver and the base station
(the LoS blocked, as the simulator reports) or behind the receiver (the LoS clear). The
positions are those of ``benchmarks/bench_blocked.py``'s development seed 2001.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from workbench.errors import ParameterError
from workbench.match import LocateOptions, Locator
from workbench.match.blocked import fit_p_value, los_check
from workbench.match.decide import Decision
from workbench.match.offsphere import doubt, screen, unexplained_share
from workbench.match.refine import ModeFit
from workbench.match.schedule import RefineSchedule
from workbench.match.score import expected_envelopes
from workbench.scene import Scene
from workbench.testing import ForeignCapture, World, holder_capture, person, random_positions
from workbench.testing.foreign import BoxObstacle


@pytest.fixture(scope="module")
def world(office: Scene) -> World:
    return World.from_scene(office)


@pytest.fixture(scope="module")
def locator(office: Scene) -> Locator:
    return Locator(office)


def _set(world: World, seed: int, n: int, *, towards: bool) -> list[ForeignCapture]:
    rng = np.random.default_rng(seed)
    return [holder_capture(world, rng, towards=towards) for _ in range(n)]


def test_p_value_against_the_closed_form_for_two_degrees_of_freedom() -> None:
    # chi^2 with 2 dof: P(X >= x) = exp(-x / 2), x = chi2_per_sample * k_eff
    for c in (0.1, 1.0, 3.0, 10.0):
        assert fit_p_value(c, 2.0) == pytest.approx(np.exp(-c), rel=1e-12)
    assert fit_p_value(1.0, 60.0) == pytest.approx(chi2.sf(60.0, 60.0))
    assert fit_p_value(5.0, 0.0) == 1.0


def test_los_check_keeps_a_good_fit_and_rejects_a_bad_one() -> None:
    x = np.array([1.0, 2.0, 1.2])
    good = Decision(status="ok", best=ModeFit(x, 343.0, -0.9, chi2=0.9))
    assert los_check(good, k_eff=60.0, false_alarm=1e-6) is good
    bad = Decision(status="ambiguous", best=ModeFit(x, 343.0, -3.0, chi2=3.0),
                   alternatives=[ModeFit(x + 1, 343.0, -3.1, chi2=3.1)])
    out = los_check(bad, k_eff=60.0, false_alarm=1e-6)  # p = sf(180, 60) ~ 1e-13
    assert out.status == "los_blocked" and out.alternatives == [] and "blocked" in out.message
    nan = Decision(status="ok", best=ModeFit(x, 343.0, -1.0))  # no chi^2: nothing to test
    assert los_check(nan, k_eff=60.0, false_alarm=1e-6) is nan


def test_fit_false_alarm_is_validated(office: Scene) -> None:
    for bad in (0.0, 1.0, -1e-3):
        with pytest.raises(ParameterError, match="fit_false_alarm"):
            LocateOptions(fit_false_alarm=bad).validated()


def test_blocked_los_is_located_off_the_sphere(world: World, locator: Locator) -> None:
    """Seed 2001 captures 1 and 2: before the goodness-of-fit test, 1 was ``ok`` 1.57 m off
    and 2 ``ambiguous`` 1.29 m off (both with chi^2 >= 5 per sample); with it, both were
    ``los_blocked`` without a position. The off-sphere search (offsphere.py) finds them
    inside the first arrival's sphere, behind a body, within 1.4 and 7 cm."""
    caps = _set(world, 2001, 3, towards=True)[1:]
    for cap in caps:
        assert cap.los_blocked
        r = locator.locate(cap.samples, t0_s=cap.t0_s)
        assert r.status == "los_blocked", (r.status, r.chi2)
        assert r.position_m is not None and "blocked" in r.message, r.message
        assert np.linalg.norm(r.position_m - cap.position_m) < 0.15
        assert r.timings_s["off_sphere"] > 0


def test_blocked_los_without_the_search_gives_no_position(world: World, locator: Locator) -> None:
    """With the off-sphere stage switched off, stage 8 alone: ``los_blocked``, no position."""
    cap = _set(world, 2001, 2, towards=True)[1]
    r = locator.with_options(off_sphere=False).locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked" and r.position_m is None and r.chi2 is not None


def test_blocked_los_with_a_moderate_misfit_is_not_ok_far_off(world: World,
                                                              locator: Locator) -> None:
    """Regression: seed 2001 capture 0 was ``ok`` 2.03 m off (chi^2 1.54 per sample, p =
    1.6e-3: within what a model mismatch gives, so stage 8 let it through; a strict xfail
    until the off-sphere search). A position inside the sphere behind a body fits with
    chi^2 0.40: ``los_blocked``, located within 30 cm."""
    cap = _set(world, 2001, 1, towards=True)[0]
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked", (r.status, r.chi2)
    assert r.position_m is not None
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.30


def test_no_candidate_on_the_sphere_is_located_from_the_reflections(world: World,
                                                                    locator: Locator) -> None:
    """Seed 2001 capture 6: the first arrival is 8.77 m away, a sphere with no point in the
    room (``no_los`` before); inside it, behind a body, a position fits (3 cm off)."""
    cap = _set(world, 2001, 7, towards=True)[6]
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked" and r.position_m is not None, (r.status, r.message)
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.30


def test_clear_los_with_a_person_behind_stays_ok(world: World, locator: Locator) -> None:
    for cap in _set(world, 2501, 3, towards=False):
        assert not cap.los_blocked
        r = locator.locate(cap.samples, t0_s=cap.t0_s)
        assert r.status == "ok", (r.status, r.chi2)
        assert r.position_m is not None
        assert np.linalg.norm(r.position_m - cap.position_m) < 0.05


def test_importing_the_locator_does_not_import_scipy_stats():
    """Regression: blocked.py imported scipy.stats (about 1 s) at import, every process start."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import sys, workbench.match; "
                        "print('scipy.stats' in sys.modules)"], capture_output=True, text=True,
                       check=True)
    assert r.stdout.strip() == "False"


def test_p_value_is_the_chi2_survival_function():
    for c, k in [(1.5, 77.6), (0.5, 60.0), (3.2, 41.5), (1.0, 2.0)]:
        assert fit_p_value(c, k) == pytest.approx(chi2.sf(c * k, k), rel=1e-10)


def _holder_case(world: World, position: tuple[float, float, float],
                 body: tuple[tuple[float, float, float], tuple[float, float, float]],
                 snr_db: float) -> ForeignCapture:
    lo, hi = body
    box = BoxObstacle(lo, hi, reflection=0.3, name="holder")
    return world.capture(np.array(position), snr_db=snr_db, seed=1, extra_obstacles=(box,))


#: ``bench_foreign.py`` set e-h (seed 1007) capture 5: the holder's body beside the receiver,
#: on its x = 0 side (facing +x), the LoS clear.
HOLDER_BESIDE = ((1.8801, 2.4051, 1.2602), ((1.3083, 2.0234, 0.0), (1.6083, 2.4734, 1.8)), 28.2)
#: Set e-b (seed 1008) capture 8: the holder's back to the base station, the LoS blocked.
HOLDER_BACK = ((0.7988, 2.6034, 1.1481), ((0.6003, 2.0042, 0.0), (1.0503, 2.3042, 1.8)), 28.4)


def test_holder_body_beside_the_receiver_is_not_ok_far_off(world: World,
                                                           locator: Locator) -> None:
    """Regression, foreign set e-h #5: ``ok`` 1.86 m off with the LoS clear. The body blocks
    the x = 0 wall's echoes; the sphere's answer sits at x = 0.02 m, where that wall's echo
    merges with the LoS, the truth its mirror image in the plane x = x_T. The side test (a
    body beside the receiver at the mirror image) makes it ``ambiguous``, an alternative
    near the truth."""
    cap = _holder_case(world, *HOLDER_BESIDE)
    assert not cap.los_blocked
    sch = locator.options.off_sphere_schedule
    before = locator.with_options(off_sphere_schedule=dataclasses.replace(
        sch, screen=False, side=False, doubt=False)).locate(cap.samples, t0_s=cap.t0_s)
    assert before.status == "ok" and before.position_m is not None  # the case reproduces
    assert np.linalg.norm(before.position_m - cap.position_m) > 1.5
    # without the side test, the last check of an ok (offsphere.doubt) refuses it too: the
    # answer lies on the x = 0 wall
    assert "x = 0 wall" in str(doubt(
        "ok", float(before.chi2 or 0.0), before.position_m, k_eff=60.0,
        base_m=np.asarray(world.base_position_m), room_m=np.asarray(world.room_m),
        resolution_m=_resolution(locator), sch=sch, false_alarm=locator.options.false_alarm))
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ambiguous", (r.status, r.message)
    assert "body beside it" in r.message
    near = [np.linalg.norm(a - cap.position_m) for a in [r.position_m, *r.alternatives_m]
            if a is not None]
    # the side fit is an alternative in the truth's region, not the answer's: with the side
    # test's coarse settings (one gap, a sphere grid twice H1's step) it lands 0.2-0.6 m
    # from the truth (0.01-0.07 m with three gaps and H1's step, at several times the cost)
    assert min(near) < 0.7, near


def _resolution(locator: Locator) -> float:
    p = locator.pulses
    return p.pulse_width * p.table.sample_period_s * p.chain.speed_m_s


def test_screen_sends_a_blocked_capture_that_stage_8_accepts(world: World, office: Scene,
                                                            locator: Locator) -> None:
    """Foreign set e-b #8: the LoS blocked, the sphere's answer ``ok`` 0.86 m off with chi^2
    below 1 (no chi^2 level flags it); at that answer the x = 0 wall's echo merges with the
    LoS, so the screen sends it to stage 9, which locates it off the sphere."""
    cap = _holder_case(world, *HOLDER_BACK)
    assert cap.los_blocked
    s8 = locator.with_options(off_sphere=False).locate(cap.samples, t0_s=cap.t0_s)
    assert s8.status == "ok" and s8.position_m is not None and s8.chi2 is not None
    assert np.linalg.norm(s8.position_m - cap.position_m) > 0.5 and s8.chi2 < 1.0
    why = screen(s8.status, s8.chi2, s8.position_m,
                 base_m=np.asarray(office.base_position_m, dtype=float),
                 room_m=np.asarray(office.room.size_m, dtype=float),
                 resolution_m=_resolution(locator), sch=locator.options.off_sphere_schedule)
    assert why is not None and "one peak" in why, why
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert "off_sphere" in r.timings_s
    assert r.status == "los_blocked" and r.position_m is not None
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.10


def _unexplained(locator: Locator, r) -> float:
    """The screen's unexplained share of result r's answer on its own window."""
    ctx = r.context
    e = expected_envelopes(locator.model, r.position_m[None], r.speed_m_s, axis=r.axis,
                           t_origin_s=ctx.t_origin_s, table=locator.table, comp=ctx.comp)[0]
    return unexplained_share(ctx.s, ctx.w, e[:ctx.s.size])


def test_screen_skips_a_clear_capture(world: World, office: Scene, locator: Locator) -> None:
    """Development seed 2501 (a person behind the holder, the LoS clear), capture 2: the
    sphere's answer fits within the stated errors, no two of its paths merge and most of its
    misfit is not unexplained energy, so stage 9 is skipped and the answer is stage 8's."""
    cap = _set(world, 2501, 3, towards=False)[2]
    s8 = locator.with_options(off_sphere=False).locate(cap.samples, t0_s=cap.t0_s)
    assert s8.status == "ok" and s8.position_m is not None and s8.chi2 is not None
    share = _unexplained(locator, s8)
    assert share < locator.options.off_sphere_schedule.screen_unexplained
    assert screen(s8.status, s8.chi2, s8.position_m,
                  base_m=np.asarray(office.base_position_m, dtype=float),
                  room_m=np.asarray(office.room.size_m, dtype=float),
                  resolution_m=_resolution(locator),
                  sch=locator.options.off_sphere_schedule, unexplained=share) is None
    assert locator.options.off_sphere_schedule.screen  # the default since round 2, session 5
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert "off_sphere" not in r.timings_s
    assert r.status == "ok" and r.position_m is not None
    np.testing.assert_allclose(r.position_m, s8.position_m)
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.05
    # without the screen stage 9 runs on it all the same
    unscreened = locator.with_options(off_sphere_schedule=dataclasses.replace(
        locator.options.off_sphere_schedule, screen=False))
    assert "off_sphere" in unscreened.locate(cap.samples, t0_s=cap.t0_s).timings_s


def _foreign_holder_set(world: World, seed: int, n: int) -> list[ForeignCapture]:
    """``benchmarks/bench_foreign.py``'s set e-h drawn the way it draws it (its ``holder``
    maker, the same calls on the same generator): the holder's body 0.45 m behind the
    receiver, facing a random direction."""
    rng = np.random.default_rng(seed)
    size, base = np.asarray(world.room_m), np.asarray(world.base_position_m)
    out = []
    for _ in range(n):
        while True:
            p = random_positions(world, 1, rng)[0]
            phi = rng.uniform(0.0, 2 * np.pi)
            f = np.array([np.cos(phi), np.sin(phi)])
            c = p[:2] - 0.45 * f
            body = person(float(c[0]), float(c[1]), facing="y" if abs(f[1]) >= abs(f[0]) else "x",
                          name="holder")
            if np.all(c > 0.3) and np.all(c < size[:2] - 0.3) and not body.contains(base):
                break
        out.append(world.capture(p, snr_db=float(rng.uniform(24.0, 30.0)), seed=rng,
                                 extra_obstacles=(body,)))
    return out


def test_foreign_e_h_1707_4_holder_beside_is_not_ok_33_cm_off(world: World, office: Scene,
                                                            locator: Locator) -> None:
    """Regression, held-out ``bench_foreign.py --reseed 700`` set e-h (seed 1707) capture 4:
    ``ok`` 33 cm off with the LoS clear (the holder's body on the receiver's +x side). Its
    answer was a local optimum on the LoS sphere (chi^2 0.74); the truth, 33 cm away, fits
    better (0.64) but lies inside the answer's 0.5 m mode separation, so no mode started
    there. The inner modes (``RefineSchedule.inner_modes``, stage 6d) refine it: located."""
    cap = _foreign_holder_set(world, 1707, 5)[4]
    assert not cap.los_blocked
    no_inner = LocateOptions(off_sphere=False, schedule=RefineSchedule(inner_modes=0))
    old = Locator(office, no_inner).locate(cap.samples, t0_s=cap.t0_s)
    assert old.status == "ok" and old.position_m is not None  # the case reproduces
    assert np.linalg.norm(old.position_m - cap.position_m) > 0.30
    r = locator.locate(cap.samples, t0_s=cap.t0_s)  # the default: inner modes, stage 9
    assert r.status == "ok" and r.position_m is not None, (r.status, r.message)
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.05
    assert r.chi2 is not None and old.chi2 is not None and r.chi2 < old.chi2


def test_inner_modes_are_validated_and_can_be_switched_off(office: Scene) -> None:
    with pytest.raises(ParameterError):
        Locator(office, LocateOptions(schedule=RefineSchedule(inner_modes=-1)))
    with pytest.raises(ParameterError):
        Locator(office, LocateOptions(schedule=RefineSchedule(inner_separation_m=0.0)))
    Locator(office, LocateOptions(schedule=RefineSchedule(inner_modes=0)))


def test_unexplained_share_against_a_hand_enumerated_case() -> None:
    """s = (3, 0, 1), e = (1, 1, 0), unit weights: the WLS gain is 1.5, the residuals
    s - g e are (1.5, -1.5, 1): 2.25 + 1 of the 5.5 is measured energy the model lacks. The
    share does not depend on the model's scale (the gain is fitted)."""
    s, e, w = np.array([3.0, 0.0, 1.0]), np.array([1.0, 1.0, 0.0]), np.ones(3)
    assert unexplained_share(s, w, e) == pytest.approx(3.25 / 5.5)
    assert unexplained_share(s, w, 7.0 * e) == pytest.approx(3.25 / 5.5)
    # weights: the unexplained sample counts 4 times as much
    w2 = np.array([1.0, 1.0, 4.0])
    assert unexplained_share(s, w2, e) == pytest.approx((2.25 + 4.0) / (4.5 + 4.0))
    assert unexplained_share(s, w, s) == 0.0  # a perfect fit: no misfit at all


def test_screen_sends_foreign_e_h_1907_4_a_far_fit_within_the_errors(
        world: World, office: Scene, locator: Locator) -> None:
    """Regression, held-out ``bench_foreign.py --reseed 900`` set e-h (seed 1907) capture 4:
    with the screen on, ``ok`` 1.81 m off (chi^2 0.66, no merged paths: the screen's three
    first conditions skipped it). 88 % of its misfit is measured energy the answer's model
    lacks, so the fourth sends it to stage 9, whose side test makes it ``ambiguous``."""
    cap = _foreign_holder_set(world, 1907, 5)[4]
    assert not cap.los_blocked
    s8 = locator.with_options(off_sphere=False).locate(cap.samples, t0_s=cap.t0_s)
    assert s8.status == "ok" and s8.position_m is not None and s8.chi2 is not None
    assert np.linalg.norm(s8.position_m - cap.position_m) > 1.0 and s8.chi2 < 1.0
    kw = dict(base_m=np.asarray(office.base_position_m, dtype=float),
              room_m=np.asarray(office.room.size_m, dtype=float),
              resolution_m=_resolution(locator), sch=locator.options.off_sphere_schedule)
    assert screen(s8.status, s8.chi2, s8.position_m, **kw) is None  # the old screen's miss
    why = screen(s8.status, s8.chi2, s8.position_m, unexplained=_unexplained(locator, s8), **kw)
    assert why is not None and "does not predict" in why, why
    screened = locator.with_options(off_sphere_schedule=dataclasses.replace(
        locator.options.off_sphere_schedule, screen=True))
    r = screened.locate(cap.samples, t0_s=cap.t0_s)
    assert "off_sphere" in r.timings_s
    assert r.status != "ok", (r.status, r.message)


def test_foreign_e_h_1802_2_side_fit_takes_the_bodys_direction(world: World,
                                                              locator: Locator) -> None:
    """Regression, held-out ``bench_foreign.py --reseed 795`` set e-h (seed 1802) capture 2:
    ``ok`` 2.07 m off with the LoS clear (the body on the receiver's -x side, the answer at the
    x = 0 wall). The side test's fit near the truth kept the coarse grid's direction (45 deg,
    chi^2 1.00 against the answer's 0.71): clearly worse, no rival. Its refinement now fits
    the direction with the gap (180 deg, the body's): a rival, ``ambiguous``, the alternative
    near the truth."""
    cap = _foreign_holder_set(world, 1802, 3)[2]
    assert not cap.los_blocked
    sch = locator.options.off_sphere_schedule
    old = locator.with_options(off_sphere_schedule=dataclasses.replace(
        sch, side_refit_direction=False, doubt=False)).locate(cap.samples, t0_s=cap.t0_s)
    assert old.status == "ok" and old.position_m is not None  # the case reproduces
    assert np.linalg.norm(old.position_m - cap.position_m) > 1.5
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ambiguous", (r.status, r.message)
    assert "body beside it" in r.message
    assert min(np.linalg.norm(a - cap.position_m) for a in r.alternatives_m) < 0.10
