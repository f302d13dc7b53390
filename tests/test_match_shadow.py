"""Stage 8b (:mod:`workbench.match.shadow`; issue 13): a clear LoS with an unknown person in
the room, whose body shadows some echoes, is located, not called ``los_blocked``.

The captures come from the foreign simulator (pyroomacoustics image sources, its own
occlusion and obstacle reflections), with a person box the locator's scene does not know
of. The geometry is that of ``benchmarks/bench_obstacles_foreign.py``'s person set 2161
(development set since it was looked at), captures #8 and #18, with the noise drawn anew.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.match import LocateOptions, Locator
from workbench.match.decide import Decision
from workbench.match.refine import ModeFit
from workbench.match.shadow import ShadowFit, ShadowSchedule, body_offsets, judge_shadow
from workbench.scene import Scene
from workbench.testing import ForeignCapture, World, person


@pytest.fixture(scope="module")
def locator(office: Scene) -> Locator:
    return Locator(office)


def _person_2161(office: Scene, i: int) -> ForeignCapture:
    """Person set 2161's capture i (8 or 18): the receiver at the far end of the room, the
    person 2.7-3.2 m from it towards the base station (the LoS passes over the head, the
    floor echo and other low paths do not), facing x."""
    x, c, snr = {8: ((3.2449, 6.8645, 1.459), (2.4764, 4.5013), 28.4),
                 18: ((2.3008, 6.7396, 1.2389), (3.2244, 3.8354), 27.6)}[i]
    cap = World.from_scene(office).capture(np.array(x), snr_db=snr, seed=1,
                                           extra_obstacles=(person(*c, facing="x"),))
    assert not cap.los_blocked
    return cap


def test_a_clear_los_beside_an_unknown_person_is_not_called_blocked(office: Scene,
                                                                    locator: Locator) -> None:
    """Regression: 2161 #8 was ``los_blocked`` without a position (stage 8: the sphere's best
    fit, 1.86 m off, chi^2 4.85 over 44 independent samples, p = 5e-24; stage 9's H1 did not
    fit better). The truth fits the empty model *worse* (7.8), since the person shadows the
    floor echo; with a body's shadow fitted (stage 8b) it is found within 5 cm, ``ok``."""
    cap = _person_2161(office, 8)
    off = locator.with_options(shadow_schedule=dataclasses.replace(
        locator.options.shadow_schedule, enabled=False)).locate(cap.samples, t0_s=cap.t0_s)
    assert off.status == "los_blocked" and off.position_m is None, (off.status, off.chi2)
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ok", (r.status, r.message)
    assert r.position_m is not None
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.05
    assert "shadow" in r.message and r.timings_s["shadow"] > 0
    assert r.chi2 is not None and r.chi2 < 2.0


def test_a_clear_los_whose_answer_was_right_but_rejected_is_ok(office: Scene,
                                                               locator: Locator) -> None:
    """2161 #18: the sphere's answer was 2 cm off but rejected (chi^2 2.68, p = 5e-9: two
    groups of four shadowed paths at 9.0 and 11.0 m hold half of the misfit)."""
    cap = _person_2161(office, 18)
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ok", (r.status, r.message)
    assert r.position_m is not None and np.linalg.norm(r.position_m - cap.position_m) < 0.05


def test_body_offsets_against_a_hand_enumerated_case() -> None:
    d, g = body_offsets((0.5, 2.0), 0.45)
    # 2 pi 0.5 / 0.45 = 6.98 -> at least 8; 2 pi 2 / 0.45 = 27.9 -> 28
    assert g.tolist() == [0.5] * 8 + [2.0] * 28
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    np.testing.assert_allclose(d[0], [1.0, 0.0])
    np.testing.assert_allclose(d[2], [0.0, 1.0], atol=1e-15)  # 8 directions: 90 deg at #2
    np.testing.assert_allclose(d[8 + 7], [np.cos(2 * np.pi * 7 / 28), np.sin(2 * np.pi * 7 / 28)])


def _rejected(chi2: float) -> Decision:
    x = np.array([1.0, 5.0, 1.2])
    return Decision(status="los_blocked", best=ModeFit(x, 343.0, -chi2, chi2=chi2),
                    message="stage 8")


def _fit(x: tuple[float, float, float], chi2: float) -> ShadowFit:
    return ShadowFit(position_m=np.array(x), direction=np.array([0.0, -1.0]), gap_m=2.0,
                     chi2=chi2)


def test_judge_shadow_needs_a_clear_win_and_a_good_fit() -> None:
    k = 50.0  # threshold 2 ln 100 = 9.2 on (h0 - h2) k / max(1, min)
    dec = _rejected(3.0)
    won = judge_shadow(dec, [_fit((1.0, 5.02, 1.2), 0.8)], k_eff=k, evidence=100.0,
                       false_alarm=1e-3, separation_m=0.5)
    assert won.status == "ok" and won.best.chi2 == 0.8 and "shadow" in won.message
    np.testing.assert_allclose(won.best.position_m, [1.0, 5.02, 1.2])
    # not clearly better: (3.0 - 2.9) * 50 / 2.9 = 1.7 < 9.2
    assert judge_shadow(dec, [_fit((1.0, 5.0, 1.2), 2.9)], k_eff=k, evidence=100.0,
                        false_alarm=1e-3, separation_m=0.5) is dec
    # clearly better but fails the test at 1e-3: chi^2 1.9 over 50 (p = 1.4e-4)
    assert judge_shadow(_rejected(6.0), [_fit((1.0, 5.0, 1.2), 1.9)], k_eff=k, evidence=100.0,
                        false_alarm=1e-3, separation_m=0.5).status == "los_blocked"
    # a second H2 mode 2 m away within the ratio: ambiguous, listed
    amb = judge_shadow(dec, [_fit((1.0, 5.0, 1.2), 0.8), _fit((1.0, 3.0, 1.2), 0.9)], k_eff=k,
                       evidence=100.0, false_alarm=1e-3, separation_m=0.5)
    assert amb.status == "ambiguous" and len(amb.alternatives) == 1
    assert amb.likelihood_ratios[0] == pytest.approx(np.exp(0.5 * 0.1 * k))
    assert judge_shadow(dec, [], k_eff=k, evidence=100.0, false_alarm=1e-3,
                        separation_m=0.5) is dec


def test_shadow_schedule_is_validated() -> None:
    for bad in (ShadowSchedule(gaps_m=()), ShadowSchedule(coarse_gaps_m=(0.5, -1.0)),
                ShadowSchedule(spacing_m=0.0), ShadowSchedule(coarse_stride=0),
                ShadowSchedule(lattices=((0.1, 0.0, False),))):
        with pytest.raises(ParameterError, match="shadow"):
            LocateOptions(shadow_schedule=bad).validated()
    assert LocateOptions().validated().shadow_schedule.enabled


@pytest.mark.parametrize("pull", [0.0, 1000.0], ids=["real", "pulled-to-the-walls"])
def test_no_searched_body_stands_closer_to_a_wall_than_half_its_width(
        office: Scene, locator: Locator, monkeypatch: pytest.MonkeyPatch, pull: float) -> None:
    """Regression: ``shadow_search``'s room test for a body read ``half``, the body's
    half-width (0.225 m), and the lattice loop rebound that name to each lattice's
    half-width (0.16 m down to 2.5 mm). So from the first lattice on, and for every later
    mode from its start, the bodies fitted about a mode were tested against the lattice's
    half-width: a body's centre could stand 0.0025 m from a wall, its box through it.
    Second regression (round 2, seventh session): the lattices move the receiver with its
    body, and those moved bodies were not tested at all (0.16 m per axis towards a wall
    while the first lattice is scored; the reported body up to 5.25 cm closer than allowed).

    Every call of the scorer that places bodies (the coarse grid, the body fits and the
    lattices' moved bodies) is recorded through the real scorer, on person set 2161's
    capture #8, where stage 8b runs. Its winning bodies stand well inside the room, so the
    moved ones never came near a wall there; ``pull`` adds a bonus to every score for a body
    near a wall (``pull`` per metre closer), so that the search drives the bodies it fits
    against the walls, and the lattices then try to move them further (the old code failed
    this case with a body's centre 0.065 m from a wall). The property holds whatever the
    scores are."""
    from workbench.match import shadow

    real = shadow.h1_scores
    centres: list[np.ndarray] = []
    room = np.asarray(office.room.size_m)[:2]

    def recording(model, x, gaps, *args, direction=None, **kw):  # type: ignore[no-untyped-def]
        v = real(model, x, gaps, *args, direction=direction, **kw)
        if direction is not None:  # every body scored, the lattices' moved ones too
            c = np.asarray(x)[:, :2] + np.asarray(gaps)[:, None] * direction
            centres.append(c)
            v = v - pull * np.minimum(c, room - c).min(axis=1)
        return v

    monkeypatch.setattr(shadow, "h1_scores", recording)
    cap = _person_2161(office, 8)
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert "shadow" in r.timings_s and len(centres) > 2  # the grid and several body fits
    c = np.vstack(centres)
    half = 0.5 * max(ShadowSchedule().body_size_m[:2])
    margin = np.minimum(c, room - c).min()
    assert margin > half, f"a body's centre {margin:.4f} m from a wall (half-width {half} m)"
