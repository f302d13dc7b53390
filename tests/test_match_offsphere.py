"""The search off the LoS sphere (issue 13, deliverable 3; :mod:`workbench.match.offsphere`).

The body mask is tested against the physics layer's own occlusion (the compiled obstacle
kernels of :mod:`workbench.physics.obstacles`, written separately): the same box put in
the scene as an obstacle must remove the same wall-image paths.
"""

from __future__ import annotations

import dataclasses
import importlib

import numpy as np
import pytest

from workbench.match import Locator
from workbench.match.blocked import fit_p_value
from workbench.match.decide import Decision
from workbench.match.furniture import TableSchedule
from workbench.match.offsphere import (
    OffSphereFit,
    OffSphereSchedule,
    _refine,
    at_surface,
    blocked_by_body,
    body_boxes,
    doubt,
    image_candidates,
    judge,
    judge_side,
    merged_paths,
    quasi_delta,
    rivals,
    screen,
    side_configurations,
    side_move,
    side_starts,
)
from workbench.match.refine import ModeFit
from workbench.physics.rays import RayModel
from workbench.scene import Scene, box_obstacle, load_scene
from workbench.testing import ForeignCapture, World, furnished_office, person, random_positions


def test_body_mask_matches_the_physics_occlusion_of_the_same_box(office: Scene,
                                                                  office_model: RayModel) -> None:
    rng = np.random.default_rng(7)
    base = np.asarray(office.base_position_m)
    room = np.asarray(office.room.size_m)
    size = OffSphereSchedule().body_size_m
    im = office_model.images
    checked = 0
    for _ in range(12):
        x = np.array([rng.uniform(0.6, room[0] - 0.6), rng.uniform(1.0, room[1] - 0.6),
                      rng.uniform(0.9, 1.6)])
        gap = float(rng.uniform(0.3, 0.6))
        lo, hi = body_boxes(x[None], base, np.array([gap]), size)
        if np.any(lo[0, :2] <= 0.01) or np.any(hi[0, :2] >= room[:2] - 0.01):
            continue
        scene = office.with_obstacles(box_obstacle("body", lo[0], hi[0], reflection=0.0))
        truth = RayModel.build(scene).rays(x[None]).amplitude[0, :len(im)] == 0
        free = office_model.rays(x[None]).amplitude[0] != 0  # paths without any body
        mine = blocked_by_body(x[None], im.positions, lo, hi, room, copy_order=2)[0]
        low = (im.order <= 2) & free
        # paths of order <= 2 cross only copies within two reflections: exact there
        assert np.array_equal(mine[low], truth[low])
        # higher orders are tested against fewer copies: what it removes is removed
        assert not np.any(mine[free & ~low] & ~truth[free & ~low])
        checked += int(low.sum())
    assert checked > 100


def test_body_stands_between_receiver_and_base_station() -> None:
    base = np.array([1.0, 0.0, 2.9])
    x = np.array([[1.0, 3.0, 1.2], [3.0, 0.0, 1.2]])
    lo, hi = body_boxes(x, base, np.array([0.5, 0.4]), (0.45, 0.30, 1.80))
    np.testing.assert_allclose((lo[0] + hi[0]) / 2, [1.0, 2.5, 0.9])  # towards -y, faces y
    np.testing.assert_allclose(hi[0] - lo[0], [0.45, 0.30, 1.80])
    np.testing.assert_allclose((lo[1] + hi[1]) / 2, [2.6, 0.0, 0.9])  # towards -x, faces x
    np.testing.assert_allclose(hi[1] - lo[1], [0.30, 0.45, 1.80])


def test_candidates_lie_on_image_spheres_inside_the_los_sphere(office: Scene,
                                                              office_model: RayModel) -> None:
    base = np.asarray(office.base_position_m)
    room = np.asarray(office.room.size_m)
    sch = OffSphereSchedule()
    d = 3.5
    x = image_candidates(office_model, base, room, d, sch)
    assert len(x) > 100
    assert np.all(np.linalg.norm(x - base, axis=1) < d - sch.inside_m)
    assert np.all((x > 0) & (x < room))
    im = office_model.images
    sel = (im.order >= 1) & (im.order <= sch.max_order)
    dist = np.linalg.norm(x[:, None, :] - im.positions[sel][None], axis=2)
    assert np.allclose(np.min(np.abs(dist - d), axis=1), 0.0, atol=1e-9)


def _fit(x: float, chi2: float, gap: float = 0.4) -> OffSphereFit:
    return OffSphereFit(position_m=np.array([x, 1.0, 1.2]), gap_m=gap, chi2=chi2)


def test_judge_by_hand() -> None:
    kw = dict(k_eff=60.0, evidence=100.0, fit_false_alarm=1e-3, near_m=0.5)
    # H1 no better than H0 by the likelihood ratio, and H0 not clearly better either: the
    # H1 position is a rival (ambiguous) unless it is H0's own position
    v = judge(0.8, [_fit(1.0, 0.75)], **kw, h0_position_m=np.array([3.0, 1.0, 1.2]))
    assert not v.blocked and v.located is None and v.rival is not None
    assert v.rival_ratio == pytest.approx(np.exp(-0.05 * 60 / 2))
    v = judge(0.8, [_fit(1.0, 0.75)], **kw, h0_position_m=np.array([1.1, 1.0, 1.2]))
    assert not v.blocked and v.rival is None
    # H0 clearly better: it stands, no rival
    v = judge(0.5, [_fit(1.0, 0.9)], **kw, h0_position_m=np.array([3.0, 1.0, 1.2]))
    assert not v.blocked and v.rival is None and v.message == ""
    # clearly better and a good fit: located
    v = judge(1.6, [_fit(1.0, 0.5), _fit(2.0, 1.4)], **kw)
    assert v.blocked and v.located is not None and v.located.position_m[0] == 1.0
    assert "located" in v.message
    # clearly better, but the fit itself is bad (p < 1e-3): blocked, no position
    v = judge(5.0, [_fit(1.0, 2.0)], **kw)
    assert v.blocked and v.located is None and "goodness-of-fit" in v.message
    # a rival H1 mode far away fits as well: blocked, no position
    v = judge(1.6, [_fit(1.0, 0.5), _fit(2.0, 0.52)], **kw)
    assert v.blocked and v.located is None and "other position" in v.message
    # ... but a near one is the same position
    v = judge(1.6, [_fit(1.0, 0.5), _fit(1.2, 0.52)], **kw)
    assert v.located is not None
    assert not judge(np.nan, [_fit(1.0, 0.5)], **kw).blocked
    # no candidate on the LoS sphere (H0 impossible): H1 judged on its own fit
    v = judge(np.inf, [_fit(1.0, 0.5)], **kw)
    assert v.blocked and v.located is not None and "holds no point" in v.message
    assert judge(np.inf, [_fit(1.0, 2.0)], **kw).located is None
    assert not judge(1.0, [], **kw).blocked


@pytest.mark.parametrize("k", [0, 1])
def test_parallel_segments_are_handled(k: int) -> None:
    # a segment parallel to an axis, passing through the box or beside it
    x = np.array([[0.5, 0.5, 1.0]])
    src = np.array([[0.5, 3.0, 1.0], [2.0, 3.0, 1.0]])
    lo = np.array([[0.3, 1.0, 0.0]])
    hi = np.array([[0.7, 1.3, 1.8]])
    room = np.array([4.0, 8.0, 3.0])
    b = blocked_by_body(x, src, lo, hi, room, copy_order=k)[0]
    assert b[0] and not b[1]


def test_compiled_mask_equals_the_numpy_one(office: Scene, office_model: RayModel) -> None:
    from workbench.match.offsphere import _copies, _remove_blocked

    rng = np.random.default_rng(3)
    base = np.asarray(office.base_position_m)
    room = np.asarray(office.room.size_m, dtype=float)
    x = rng.uniform([0.3, 0.8, 0.9], room - [0.3, 0.3, 1.3], size=(64, 3))
    lo, hi = body_boxes(x, base, rng.uniform(0.25, 0.7, 64), (0.45, 0.30, 1.80))
    src = np.ascontiguousarray(office_model.source_positions(), dtype=float)
    amp = np.ones((64, src.shape[0]), dtype=np.float32)
    _remove_blocked(x, src, np.floor(src / room).astype(np.int64), lo, hi, room,
                    _copies(2).astype(np.int64), amp)
    ref = blocked_by_body(x, src, lo, hi, room, copy_order=2)
    assert ref.any() and not ref.all()
    assert np.array_equal(amp == 0, ref)


def _delays(x: np.ndarray, base: np.ndarray, room: np.ndarray) -> dict[str, float]:
    """Echo path minus LoS path of the six first-order walls, written out by hand."""
    los = float(np.sqrt(np.sum((x - base) ** 2)))
    out = {}
    for a, (w0, w1) in enumerate((("x0", "xL"), ("y0", "yL"), ("z0", "zL"))):
        for name, wall in ((w0, 0.0), (w1, room[a])):
            im = base.copy()
            im[a] = 2 * wall - base[a]
            out[name] = float(np.sqrt(np.sum((x - im) ** 2))) - los
    return out


def test_merged_paths_by_hand(office: Scene) -> None:
    """The office's base station sits 4 cm from y = 0 and 2 cm under the ceiling: those two
    walls' echoes merge with every LoS and are left out; the x walls and the floor count."""
    base = np.asarray(office.base_position_m, dtype=float)
    room = np.asarray(office.room.size_m, dtype=float)
    sep = OffSphereSchedule().min_image_sep_m
    res = 0.115
    # at the x = 0 wall: its echo 2 cm behind the LoS
    x = np.array([0.01, 3.0, 1.2])
    assert _delays(x, base, room)["x0"] < res
    assert merged_paths(x, base, room, within_m=res, min_image_sep_m=sep) == \
        "the echo off the x = 0 wall with the LoS"
    # where the two x walls' images are equidistant (x = Lx - x_T): their echoes coincide
    x = np.array([room[0] - base[0], 3.0, 1.2])
    d = _delays(x, base, room)
    assert abs(d["x0"] - d["xL"]) < 1e-9 and d["x0"] > res
    assert "x = 0 and x = Lx" in str(merged_paths(x, base, room, within_m=res,
                                                  min_image_sep_m=sep))
    # mid-room: every counted echo well apart; y = 0 and the ceiling merge but are left out
    x = np.array([1.5, 3.0, 1.2])
    d = _delays(x, base, room)
    assert d["y0"] < res and d["zL"] < res
    assert min(d["x0"], d["xL"], d["yL"], d["z0"], abs(d["x0"] - d["xL"])) > res
    assert merged_paths(x, base, room, within_m=res, min_image_sep_m=sep) is None


def test_screen_reasons(office: Scene) -> None:
    base = np.asarray(office.base_position_m, dtype=float)
    room = np.asarray(office.room.size_m, dtype=float)
    sch = OffSphereSchedule()
    mid = np.array([1.5, 3.0, 1.2])
    kw = dict(base_m=base, room_m=room, resolution_m=0.115, sch=sch)
    assert screen("ok", 0.6, mid, **kw) is None
    assert screen("ambiguous", 0.6, mid, **kw) is None
    assert "los_blocked" in str(screen("los_blocked", 0.6, mid, **kw))
    assert "above 1" in str(screen("ok", 1.2, mid, **kw))
    assert screen("ok", float("nan"), mid, **kw) is not None
    assert "one peak" in str(screen("ok", 0.6, np.array([0.01, 3.0, 1.2]), **kw))


def test_side_starts_are_mirror_images_on_the_los_sphere(office: Scene) -> None:
    base = np.asarray(office.base_position_m, dtype=float)
    room = np.asarray(office.room.size_m, dtype=float)
    x = np.array([[0.02, 2.4, 1.26], [2.5, 5.0, 1.1]])
    s = side_starts(x, base, room)
    # every start keeps its distance to the base station (the LoS sphere's radius)
    r = np.linalg.norm(x - base, axis=1)
    rs = np.linalg.norm(s - base, axis=1)
    assert np.all(np.min(np.abs(rs[:, None] - r[None]), axis=1) < 1e-9)
    assert np.all((s > 0) & (s < room))
    # the mirror of the first in x = x_T is there; y mirrors (y -> 0.08 - y) leave the room
    assert np.any(np.all(np.isclose(s, [2 * base[0] - 0.02, 2.4, 1.26]), axis=1))
    assert len(s) == 3  # the two and one x mirror (2.5 -> 2 x_T - 2.5 = -0.6 leaves the room)


def test_judge_side_by_hand() -> None:
    kw = dict(k_eff=60.0, evidence=100.0, near_m=0.5)
    h0 = np.array([3.0, 1.0, 1.2])
    # a side fit far away, better by more than the likelihood ratio: a rival, "fits better"
    v = judge_side(0.8, h0, [_fit(1.0, 0.5)], **kw)
    assert not v.blocked and v.rival is not None and "fits better" in v.message
    assert v.rival_ratio == pytest.approx(np.exp(-0.3 * 60 / 2))
    # not clearly worse (0.05 x 60 = 3 < 2 ln 100): a rival, "nearly as well"
    v = judge_side(0.8, h0, [_fit(1.0, 0.85)], **kw)
    assert v.rival is not None and "nearly as well" in v.message
    # clearly worse: no rival
    assert judge_side(0.5, h0, [_fit(1.0, 0.9)], **kw).rival is None
    # a side fit near the answer confirms it: no rival even where it fits better
    assert judge_side(0.8, h0, [_fit(2.8, 0.4)], **kw).rival is None
    assert judge_side(0.8, h0, [], **kw).rival is None


def test_judge_side_moves_the_answer_only_for_a_clear_win_with_a_good_fit() -> None:
    """With ``fit_false_alarm``, where the answer fits worse than ``move_chi2``, a far side
    fit clearly better than it that passes the goodness-of-fit test is its new position
    (``moved``), not a rival; one clearly better that fails the test, one only nearly as
    good, or any where the answer fits within ``move_chi2``, stays a rival as before."""
    kw = dict(k_eff=60.0, evidence=100.0, near_m=0.5, fit_false_alarm=1e-3, move_chi2=0.7)
    h0 = np.array([3.0, 1.0, 1.2])
    assert fit_p_value(0.5, 60.0) >= 1e-3 and fit_p_value(2.0, 60.0) < 1e-3
    v = judge_side(0.8, h0, [_fit(1.0, 0.5)], **kw)  # 0.3 x 60 = 18 > 2 ln 100 = 9.2
    assert v.moved is not None and v.rival is None and not v.blocked
    assert v.moved.chi2 == 0.5 and "fits better" in v.message
    # clearly better but a bad fit (p < 1e-3): a rival, not moved
    v = judge_side(3.0, h0, [_fit(1.0, 2.0)], **kw)  # (3 - 2) x 60 / 2 = 30
    assert v.moved is None and v.rival is not None
    # nearly as good: a rival, not moved
    v = judge_side(0.8, h0, [_fit(1.0, 0.85)], **kw)
    assert v.moved is None and v.rival is not None
    # near the answer: a confirmation, neither
    v = judge_side(0.8, h0, [_fit(2.8, 0.4)], **kw)
    assert v.moved is None and v.rival is None
    # the answer explained by its weights (chi^2 0.8 <= move_chi2 = 1): a rival, not moved
    v = judge_side(0.8, h0, [_fit(1.0, 0.5)], **dict(kw, move_chi2=1.0))
    assert v.moved is None and v.rival is not None
    # a gain (18) below the move's own evidence (2 ln 1e6 = 27.6; the side test's trials):
    # a rival, not moved
    v = judge_side(0.8, h0, [_fit(1.0, 0.5)], **dict(kw, move_evidence=1e6))
    assert v.moved is None and v.rival is not None
    # without the level (as before): never moved
    assert judge_side(0.8, h0, [_fit(1.0, 0.5)], k_eff=60.0, evidence=100.0,
                      near_m=0.5).moved is None


def test_side_move_by_hand() -> None:
    """The moved answer is ``ok`` unless a competitor far from it is not clearly worse (the
    same quasi-likelihood ratio); competitors near it or clearly worse are dropped."""
    dec = Decision(status="ambiguous", best=ModeFit(np.array([3.0, 1.0, 1.2]), 343.0, -1.7,
                                                     chi2=1.7))
    moved = _fit(1.0, 0.5)
    kw = dict(message="m", k_eff=60.0, evidence=100.0, near_m=0.5)
    d = side_move(dec, moved, [], **kw)
    assert d.status == "ok" and np.allclose(d.best.position_m, moved.position_m)
    assert d.best.chi2 == 0.5 and d.best.speed_m_s == 343.0 and d.message == "m"
    # clearly worse (0.3 x 60 = 18 > 9.2), near it (0.2 m), or not finite: still ok
    far, close = np.array([2.0, 1.0, 1.2]), np.array([1.2, 1.0, 1.2])
    assert side_move(dec, moved, [(far, 0.8), (close, 0.5), (far, float("inf"))],
                     **kw).status == "ok"
    # not clearly worse (0.1 x 60 = 6 < 9.2): ambiguous with it, its likelihood ratio e^3
    d = side_move(dec, moved, [(far, 0.6), (far + 0.01, 0.55)], **kw)
    assert d.status == "ambiguous" and len(d.alternatives) == 1  # the second is the first
    assert d.likelihood_ratios[0] == pytest.approx(np.exp(0.5 * 0.1 * 60))
    assert np.allclose(d.alternatives[0].position_m, far)


def test_quasi_delta_and_rivals_by_hand() -> None:
    """The one quasi-likelihood ratio stages 8b and 9 judge with (and the ambiguity test's):
    chi^2 difference x k_eff over max(1, the smaller chi^2)."""
    assert quasi_delta(3.0, 0.8, 50.0) == pytest.approx(2.2 * 50)  # dispersion 1 (0.8 < 1)
    assert quasi_delta(3.0, 2.0, 50.0) == pytest.approx(1.0 * 50 / 2.0)  # the better's 2.0
    assert quasi_delta(2.0, 3.0, 50.0) == pytest.approx(-1.0 * 50 / 2.0)  # either order
    fits = [_fit(1.0, 0.8), _fit(1.1, 0.81), _fit(3.0, 0.9), _fit(3.0, 1.2)]
    # 0.1 m from the best: the same position; 0.1 x 60 = 6 < 2 ln 100 = 9.2: a rival;
    # 0.4 x 60 = 24: clearly worse
    got = rivals(fits, k_eff=60.0, evidence=100.0, near_m=0.5)
    assert [f for f, _ in got] == [fits[2]]
    assert got[0][1] == pytest.approx(0.1 * 60)
    assert rivals(fits[:1], k_eff=60.0, evidence=100.0, near_m=0.5) == []


def test_at_surface_by_hand(office: Scene) -> None:
    """Within ``within_m`` of a wall's plane; the base station's own walls (y = 0, 4 cm from
    it, and the ceiling, 2 cm) are left out like in merged_paths."""
    base = np.asarray(office.base_position_m, dtype=float)
    room = np.asarray(office.room.size_m, dtype=float)
    kw = dict(within_m=0.0576, min_image_sep_m=OffSphereSchedule().min_image_sep_m)
    assert at_surface(np.array([2.2, 2.7, 0.006]), base, room, **kw) == "the floor"
    assert at_surface(np.array([room[0] - 0.05, 2.7, 1.2]), base, room, **kw) == "the x = Lx wall"
    assert at_surface(np.array([0.01, 2.7, 1.2]), base, room, **kw) == "the x = 0 wall"
    assert at_surface(np.array([2.2, room[1] - 0.03, 1.2]), base, room, **kw) == "the y = Ly wall"
    assert at_surface(np.array([2.2, 0.01, 1.2]), base, room, **kw) is None  # base's wall
    assert at_surface(np.array([2.2, 2.7, room[2] - 0.01]), base, room, **kw) is None  # ceiling
    assert at_surface(np.array([2.2, 2.7, 0.06]), base, room, **kw) is None
    assert at_surface(np.array([1.5, 3.0, 1.2]), base, room, **kw) is None


def test_doubt_reasons(office: Scene) -> None:
    base = np.asarray(office.base_position_m, dtype=float)
    room = np.asarray(office.room.size_m, dtype=float)
    kw = dict(k_eff=60.0, base_m=base, room_m=room, resolution_m=0.115,
              sch=OffSphereSchedule(), false_alarm=1e-3)
    mid = np.array([1.5, 3.0, 1.2])
    merged = np.array([room[0] - base[0], 3.0, 1.2])  # the two x walls' echoes coincide
    # chi^2 per sample with p just either side of 1e-3 over 60 independent samples
    bad, fine = 1.75, 1.35
    assert fit_p_value(bad, 60.0) < 1e-3 < fit_p_value(fine, 60.0)
    assert doubt("ok", 0.6, mid, **kw) is None
    assert doubt("ok", bad, mid, **kw) is None  # a bad fit alone: stage 8's business
    assert doubt("ok", fine, merged, **kw) is None  # merged, the fit explained
    assert "one peak" in str(doubt("ok", bad, merged, **kw))
    assert "floor" in str(doubt("ok", 0.6, np.array([1.5, 3.0, 0.01]), **kw))
    # only an ok is doubted
    assert doubt("ambiguous", 0.6, np.array([1.5, 3.0, 0.01]), **kw) is None
    assert doubt("los_blocked", bad, merged, **kw) is None


def test_an_answer_that_unknown_furniture_drove_to_the_floor_is_not_ok(office: Scene) -> None:
    """Foreign e 1805 #18 (issue 13): the receiver 0.37 m above a table the scene does not know
    of. The table blocks the floor echo; the answer on the LoS sphere went to the floor, where
    the floor echo arrives with the LoS, and was ``ok`` 1.4 m off. A capture of the same pose
    from the foreign simulator (seed 2) does the same without the check, and is not ``ok``
    with it (the position kept). Stage 9c (an unknown table under the receiver,
    :mod:`workbench.match.furniture`) now locates this capture before the check sees it, so
    it is turned off here to test the check alone; with it, the answer is not ``ok`` either."""
    world = furnished_office(office)
    truth = np.array([2.207, 3.55, 1.131])
    cap = world.capture(truth, seed=2, snr_db=27.0)
    default = Locator(office)
    with_table = default.locate(cap.samples, t0_s=cap.t0_s)
    assert with_table.status != "ok", (with_table.status, with_table.message)
    loc = default.with_options(table_schedule=TableSchedule(enabled=False))
    without = loc.with_options(off_sphere_schedule=OffSphereSchedule(doubt=False))
    r0 = without.locate(cap.samples, t0_s=cap.t0_s)
    assert r0.status == "ok" and r0.position_m is not None
    assert np.linalg.norm(r0.position_m - truth) > 1.0 and r0.position_m[2] < 0.06
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ambiguous" and "floor" in r.message
    assert r.position_m is not None and np.allclose(r.position_m, r0.position_m)
    assert r.alternatives_m == []


def test_a_side_fit_clearly_better_than_the_answer_is_the_answer(office: Scene) -> None:
    """Regression (round 2, sixth session): a clear LoS, the holder's body beside the
    receiver blocking some echoes; the side test's fit near the truth beat the sphere's
    answer (without a body) clearly, but was only listed as an alternative, so the answer
    stayed ``ambiguous`` 0.8-1 m off. The geometry of dev set bench_foreign e-h 2207 #12
    (``--reseed 1200``: ``ambiguous`` 84 cm off, the side fit 0.7 cm from the truth, chi^2
    0.69 against 1.36), the noise drawn anew. The move (``OffSphereSchedule.side_moves``)
    is on by default since the seventh session (docs/blocked-los.md); without it, the
    answer is the sphere's, far off."""
    x = np.array([0.957937063496082, 4.998646572186263, 1.5088158993059944])
    body = person(0.6655474881670292, 4.656581759264945, facing="y", name="holder")
    cap = World.from_scene(office).capture(x, snr_db=28.2, seed=2, extra_obstacles=(body,))
    assert not cap.los_blocked
    loc = Locator(office)
    assert loc.options.off_sphere_schedule.side_moves
    before = loc.with_options(off_sphere_schedule=dataclasses.replace(
        loc.options.off_sphere_schedule, side_moves=False)).locate(cap.samples, t0_s=cap.t0_s)
    assert before.status == "ambiguous" and before.position_m is not None  # only a rival
    assert np.linalg.norm(before.position_m - x) > 0.5  # the sphere's answer, far off
    assert any(np.linalg.norm(a - x) < 0.05 for a in before.alternatives_m)
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ok", (r.status, r.message)
    assert r.position_m is not None and np.linalg.norm(r.position_m - x) < 0.05
    assert "beside the receiver" in r.message


def _holder_capture(seed: int, index: int) -> tuple[np.ndarray, ForeignCapture]:
    """Capture ``index`` of bench_foreign's set e-h (the holder's body 0.45 m behind the
    receiver, facing a random way; benchmarks/bench_foreign.py ``holder``) drawn from
    ``seed``: the same draws in the same order, so the same capture, noise and all."""
    world = World.from_scene(load_scene("dijk2003-office"))
    size, base = np.asarray(world.room_m), np.asarray(world.base_position_m)
    rng = np.random.default_rng(seed)
    for _ in range(index + 1):
        while True:
            p = random_positions(world, 1, rng)[0]
            phi = rng.uniform(0.0, 2 * np.pi)
            f = np.array([np.cos(phi), np.sin(phi)])
            c = p[:2] - 0.45 * f
            facing = "y" if abs(f[1]) >= abs(f[0]) else "x"
            body = person(float(c[0]), float(c[1]), facing=facing, name="holder")
            if np.all(c > 0.3) and np.all(c < size[:2] - 0.3) and not body.contains(base):
                break
        cap = world.capture(p, snr_db=float(rng.uniform(24.0, 30.0)), seed=rng,
                            extra_obstacles=(body,))
    return p, cap


def test_held_out_e_h_2307_12_is_not_ok_1_m_off_with_side_moves_on(office: Scene) -> None:
    """Regression (round 2, sixth session): the side move's first form (the ambiguity
    test's likelihood ratio alone) made held-out bench_foreign e-h 2307 #12 (``--reseed
    1300``, the LoS clear) ``ok`` 1.03 m off: the side fit 3.5 m from the sphere's answer
    gained only e^6 (chi^2 1.18 against 1.35), the best of about 2000 side hypotheses. With
    the move on by default since the seventh session, the bound on those trials
    (``side_move_trials``) refuses it: the answer is not ``ok`` far off. The exact capture."""
    truth, cap = _holder_capture(2307, 12)
    assert not cap.los_blocked
    loc = Locator(office)
    sch = loc.options.off_sphere_schedule
    assert sch.side_moves and sch.side_move_trials
    first = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, side_move_trials=False))
    r0 = first.locate(cap.samples, t0_s=cap.t0_s)
    assert r0.status == "ok" and r0.position_m is not None  # what broke
    assert np.linalg.norm(r0.position_m - truth) > 0.9
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert r.position_m is not None
    assert r.status != "ok" or np.linalg.norm(r.position_m - truth) < 0.30, (r.status, r.message)
    assert r.status == "ambiguous"  # the side fit stays a rival (as with the move off)


def test_judge_side_counts_the_side_fits_body_configurations_against_it_as_a_rival() -> None:
    """A far side fit is the best of ``freedom`` body configurations at its position, so its
    likelihood ratio is divided by that number before it can make the answer ``ambiguous``
    (round 2, eighth session); a rival that fits better stays one, and the move is judged as
    before (its own bound)."""
    kw = dict(k_eff=60.0, evidence=100.0, near_m=0.5)
    h0 = np.array([3.0, 1.0, 1.2])
    # worse by 0.1 x 60 = 6 (< 2 ln 100 = 9.2): a rival without the count ...
    assert judge_side(0.8, h0, [_fit(1.0, 0.9)], **kw).rival is not None
    assert judge_side(0.8, h0, [_fit(1.0, 0.9)], **kw, freedom=1.0).rival is not None
    # ... and with 80 configurations (6 + 2 ln 80 = 14.8 > 9.2) clearly worse: none
    assert judge_side(0.8, h0, [_fit(1.0, 0.9)], **kw, freedom=80.0).rival is None
    # worse by 0.02 x 60 = 1.2 (1.2 + 8.8 = 10.0 > 9.2 with 80; 1.2 + 6.4 = 7.6 with 25)
    assert judge_side(0.8, h0, [_fit(1.0, 0.82)], **kw, freedom=80.0).rival is None
    assert judge_side(0.8, h0, [_fit(1.0, 0.82)], **kw, freedom=25.0).rival is not None
    # a side fit that fits better stays a rival, with the same ratio as before
    v = judge_side(0.8, h0, [_fit(1.0, 0.6)], **kw, freedom=80.0)
    assert v.rival is not None and "fits better" in v.message
    assert v.rival_ratio == pytest.approx(np.exp(-0.2 * 60 / 2))
    # the move: the same with or without the count
    mk = dict(kw, fit_false_alarm=1e-3, move_chi2=0.7)
    assert judge_side(0.8, h0, [_fit(1.0, 0.5)], **mk, freedom=80.0).moved is not None
    assert side_configurations(OffSphereSchedule()) == 80
    assert side_configurations(OffSphereSchedule(side_refit_direction=False)) == 10


def _record_side_freedom(monkeypatch: pytest.MonkeyPatch) -> list[float]:
    """The ``freedom`` the locator passes to each :func:`judge_side` call, in order."""
    loc_mod = importlib.import_module("workbench.match.locate")
    seen: list[float] = []
    real = loc_mod.judge_side

    def recording(*a: object, **kw: object) -> object:
        seen.append(float(kw["freedom"]))  # type: ignore[arg-type]
        return real(*a, **kw)

    monkeypatch.setattr(loc_mod, "judge_side", recording)
    return seen


def test_dev_e_h_3207_10_near_the_truth_is_not_ambiguous_by_a_worse_side_fit(
        office: Scene, monkeypatch: pytest.MonkeyPatch) -> None:
    """Regression (round 2, eighth session): dev bench_foreign e-h 3207 #10 (``--reseed
    2200``, the LoS clear, the sphere's answer 5 cm from the truth) was ``ambiguous``: a side
    fit 1.03 m away, with a body beside it, fitted worse (chi^2 0.94 against 0.85 over 83
    independent samples, e^-3.5) but not clearly worse, though it was the best of 80 body
    configurations. With ``side_rival_freedom`` (the default) it is no rival: ``ok``. The
    answer is not at a wall, so the locator counts the configurations (``freedom`` 80)."""
    seen = _record_side_freedom(monkeypatch)
    truth, cap = _holder_capture(3207, 10)
    assert not cap.los_blocked
    loc = Locator(office)
    assert loc.options.off_sphere_schedule.side_rival_freedom
    before = loc.with_options(off_sphere_schedule=dataclasses.replace(
        loc.options.off_sphere_schedule, side_rival_freedom=False)).locate(cap.samples,
                                                                            t0_s=cap.t0_s)
    assert before.status == "ambiguous" and "beside it" in before.message  # what broke
    assert seen == [1.0]
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert seen == [1.0, 80.0]
    assert r.status == "ok", (r.status, r.message)
    assert r.position_m is not None and np.linalg.norm(r.position_m - truth) < 0.06


def test_an_answer_at_a_wall_keeps_the_side_fits_full_ratio(
        office: Scene, monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the sphere's answer sits at a wall (its echo off it arrives with its LoS:
    :func:`merged_paths`), a missing echo costs it nothing, so its fit is no evidence
    against a body that blocks that echo: the side fit's configurations are not counted
    (``freedom`` 1). Dev e-h 3407 #8 (``--reseed 2400``): the answer 1.3 cm from the x = 0
    wall, 1.01 m off, a side fit 8 cm from the truth; it stays ``ambiguous``."""
    seen = _record_side_freedom(monkeypatch)
    truth, cap = _holder_capture(3407, 8)
    assert not cap.los_blocked
    r = Locator(office).locate(cap.samples, t0_s=cap.t0_s)
    assert seen == [1.0]
    assert r.status == "ambiguous" and r.position_m is not None
    assert r.position_m[0] < 0.06
    assert any(np.linalg.norm(np.asarray(a) - truth) < 0.15 for a in r.alternatives_m)


def test_h1_refinement_fits_the_bodys_direction_turned_from_the_base_station() -> None:
    """H1's refinement fits its body's plan direction with its gap: the base-station direction
    turned by each of ``h1_turns_deg`` (round 2, eighth session). With a scorer that is best
    for the body turned 20 deg at gap 0.45 m, the fit finds that body; with the turns off
    (``(0,)``) the body stays towards the base station (direction None)."""
    base = np.array([0.95, 0.04, 2.95])
    room = np.array([3.73, 7.7, 2.97])
    x0 = np.array([1.57, 5.26, 1.58])
    u = (base[:2] - x0[:2]) / np.linalg.norm(base[:2] - x0[:2])
    t = np.deg2rad(20.0)
    want = np.array([u[0] * np.cos(t) - u[1] * np.sin(t), u[0] * np.sin(t) + u[1] * np.cos(t)])

    def h(x: np.ndarray, g: np.ndarray, d: np.ndarray | None, full: bool, interp: bool
          ) -> np.ndarray:
        d = np.repeat(u[None], len(x), axis=0) if d is None else d
        return -(np.linalg.norm(x - x0, axis=1) + 5.0 * np.abs(g - 0.45)
                 + 10.0 * np.linalg.norm(d - want, axis=1))

    sch = OffSphereSchedule()
    assert 20.0 in sch.h1_turns_deg and 0.0 in sch.h1_turns_deg
    f = _refine(h, x0 + 0.01, None, room, sch, base_m=base)
    assert f.direction is not None and np.allclose(f.direction, want, atol=0.01)
    assert f.gap_m == pytest.approx(0.45)
    straight = _refine(h, x0 + 0.01, None, room, dataclasses.replace(sch, h1_turns_deg=(0.0,)),
                       base_m=base)
    assert straight.direction is None
    assert straight.chi2 > f.chi2 + 1.0


def test_held_out_e_h_7407_14_blocked_by_the_holder_is_not_ok_far_off(office: Scene) -> None:
    """Regression (round 2, eighth session): held-out bench_foreign e-h 7407 #14 (``--reseed
    6400``; a development capture since): the holder's body blocks the LoS, and the answer was
    ``ok`` 1.56 m off, 8.9 cm from the x = 0 wall. H1's mode 6 cm from the truth fitted chi^2
    2.26 with its body towards the base station against the answer's 1.33; the true body is
    turned 21 deg from it (0.57 turned 20 deg). With H1's body direction fitted
    (``h1_turns_deg``): ``los_blocked``, located near the truth."""
    truth, cap = _holder_capture(7407, 14)
    assert cap.los_blocked
    loc = Locator(office)
    straight = loc.with_options(off_sphere_schedule=dataclasses.replace(
        loc.options.off_sphere_schedule, h1_turns_deg=(0.0,)))
    r0 = straight.locate(cap.samples, t0_s=cap.t0_s)
    assert r0.status == "ok" and r0.position_m is not None  # what broke
    assert np.linalg.norm(r0.position_m - truth) > 1.0
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked", (r.status, r.message)
    assert r.position_m is not None and np.linalg.norm(r.position_m - truth) < 0.10


def test_dev_e_h_3207_5_clear_is_not_los_blocked_by_a_turned_h1_body(office: Scene) -> None:
    """Regression (round 2, eighth session): with H1's body direction fitted
    (``h1_turns_deg``) alone, dev e-h 3207 #5 (``--reseed 2200``, the LoS clear) became
    ``los_blocked`` 1.27 m off: H1 (chi^2 1.53) beat the sphere's answer 66 cm off (1.91),
    while the side test, which H1's win skipped, moves that answer to the truth. H1 must beat
    the side fit too (``h1_against_side``, the default): ``ok`` within 5 cm, as before."""
    truth, cap = _holder_capture(3207, 5)
    assert not cap.los_blocked
    loc = Locator(office)
    sch = loc.options.off_sphere_schedule
    assert sch.h1_against_side and len(sch.h1_turns_deg) > 1
    alone = loc.with_options(off_sphere_schedule=dataclasses.replace(sch, h1_against_side=False))
    r0 = alone.locate(cap.samples, t0_s=cap.t0_s)
    assert r0.status == "los_blocked"  # what broke
    assert r0.position_m is not None and np.linalg.norm(r0.position_m - truth) > 1.0
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ok", (r.status, r.message)
    assert r.position_m is not None and np.linalg.norm(r.position_m - truth) < 0.05
