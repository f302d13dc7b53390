"""The search off the LoS sphere (issue 13, deliverable 3; :mod:`workbench.match.offsphere`).

The body mask is tested against the physics layer's own occlusion (the compiled obstacle
kernels of :mod:`workbench.physics.obstacles`, written separately): the same box put in
the scene as an obstacle must remove the same wall-image paths.
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.match.offsphere import (
    OffSphereFit,
    OffSphereSchedule,
    blocked_by_body,
    body_boxes,
    image_candidates,
    judge,
)
from workbench.physics.rays import RayModel
from workbench.scene import Scene, box_obstacle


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
