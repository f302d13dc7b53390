"""Stage 9c (:mod:`workbench.match.furniture`; issue 13): a table the scene does not know of,
under the receiver.

The plate's model is tested against the physics layer's own obstacle code (the compiled
occlusion and face-reflection kernels of :mod:`workbench.physics.obstacles`, written
separately): the same plate put in the scene as a box obstacle must give the same match
values. The regression case is built by bench_foreign.py's generator for set ``e`` (the
furnished office, furniture unknown to the locator) at its seed 1605 (``--reseed 600``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.errors import ParameterError
from workbench.match import Locator
from workbench.match import _kernels as K
from workbench.match.decide import Decision
from workbench.match.furniture import TableFit, TableSchedule, judge_table, table_scores
from workbench.match.refine import ModeFit
from workbench.match.score import scores
from workbench.physics.rays import RayModel
from workbench.scene import Scene, box_obstacle
from workbench.testing import ForeignCapture, furnished_office, random_positions


def _bench_e(office: Scene, seed: int, i: int) -> ForeignCapture:
    """Capture i of bench_foreign.py's set ``e`` at ``seed``: its maker, draw for draw (the
    SNR, then the position, then the capture's noise, from one generator)."""
    world = furnished_office(office)
    rng = np.random.default_rng(seed)
    for _ in range(i + 1):
        snr = float(rng.uniform(24.0, 30.0))
        p = random_positions(world, 1, rng)[0]
        cap = world.capture(p, seed=rng, snr_db=snr)
    return cap


@pytest.fixture(scope="module")
def e1605_8(office: Scene) -> ForeignCapture:
    return _bench_e(office, 1605, 8)


def test_unknown_table_under_the_receiver_no_longer_gives_a_far_off_ok(
        office: Scene, e1605_8: ForeignCapture) -> None:
    """Regression (issue 13, "never an ok that is far off"): bench_foreign e 1605 #8, the
    receiver 0.24 m above the table top the scene does not know of. The table blocks the
    floor echo and adds its own, so the LoS sphere's best fit sat 0.24 m above the floor,
    ``ok`` 1.15 m off (chi^2 1.40; the truth 3.75 without the table). Stage 9c fits a table
    under the receiver: the truth region fits clearly better, the answer is ``ambiguous`` at
    that fit, the sphere's answer its alternative."""
    cap = e1605_8
    truth = cap.position_m
    assert np.allclose(truth, [1.6131, 3.9521, 1.0028], atol=1e-3)  # the benchmark's #8
    loc = Locator(office)
    off = loc.with_options(table_schedule=TableSchedule(enabled=False))
    r0 = off.locate(cap.samples, t0_s=cap.t0_s)
    assert r0.status == "ok" and r0.position_m is not None
    assert np.linalg.norm(r0.position_m - truth) > 1.0  # as before stage 9c
    r = loc.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "ambiguous", (r.status, r.message)
    assert "table top" in r.message
    assert r.position_m is not None and np.linalg.norm(r.position_m - truth) < 0.10
    assert r.chi2 is not None and r0.chi2 is not None and r.chi2 < r0.chi2
    assert len(r.alternatives_m) == 1 and np.allclose(r.alternatives_m[0], r0.position_m)


def test_plate_scores_match_the_physics_of_the_same_box(office: Scene,
                                                        e1605_8: ForeignCapture) -> None:
    """table_scores' plate (paths through it removed, its top's echo added where the
    reflection point lies on it) against the same plate as a box obstacle in the scene,
    scored by the ordinary ray model (the physics layer's occlusion and face reflections)."""
    loc = Locator(office)
    r = loc.locate(e1605_8.samples, t0_s=e1605_8.t0_s)
    assert r.context is not None
    sch = TableSchedule()
    base = np.asarray(office.base_position_m, dtype=float)
    room = np.asarray(office.room.size_m, dtype=float)
    rng = np.random.default_rng(3)
    checked = echoes = 0
    for _ in range(10):
        x = np.array([rng.uniform(0.7, room[0] - 0.7), rng.uniform(0.7, room[1] - 0.7),
                      rng.uniform(0.9, 1.6)])
        gap = float(rng.uniform(0.1, 0.5))
        top = x[2] - gap
        plate = box_obstacle("plate", (x[0] - sch.half_m, x[1] - sch.half_m, top - sch.thickness_m),
                             (x[0] + sch.half_m, x[1] + sch.half_m, top),
                             reflection=sch.reflection)
        ref_model = RayModel.build(office.with_obstacles(plate), max_distance=loc.model.max_distance)
        want = scores(ref_model, x[None], np.array([loc.model.speed_m_s]), r.context, loc.table,
                      K.WLS, axis=loc.receiver_axis)[0]
        got = table_scores(loc.model, x[None], np.array([gap]), loc.model.speed_m_s, r.context,
                           loc.table, axis=loc.receiver_axis, base_m=base, room_m=room, sch=sch,
                           interp=True)[0]
        empty = scores(loc.model, x[None], np.array([loc.model.speed_m_s]), r.context, loc.table,
                       K.WLS, axis=loc.receiver_axis)[0]
        assert got == pytest.approx(want, rel=2e-3, abs=2e-3), (x, gap)
        checked += 1
        echoes += abs(want - empty) > 0.05  # the plate changed the fit
    assert checked == 10 and echoes >= 5


def test_judge_table_needs_a_clear_win_away_from_the_answer() -> None:
    """Hand-enumerated: k_eff 50, evidence 100 (2 ln 100 = 9.2); the answer chi^2 1.4."""
    ans = ModeFit(np.array([1.0, 3.0, 0.3]), 343.0, -1.4, chi2=1.4)
    dec = Decision(status="ok", best=ans)
    kw = dict(k_eff=50.0, evidence=100.0, separation_m=0.5)
    far = np.array([1.6, 3.9, 1.0])
    # (1.4 - 1.0) * 50 / 1.0 = 20 > 9.2: ambiguous at the table fit, the answer its alternative
    out = judge_table(dec, [TableFit(far, 0.24, 1.0)], **kw)  # type: ignore[arg-type]
    assert out.status == "ambiguous" and np.allclose(out.best.position_m, far)
    assert out.alternatives == [ans] and out.likelihood_ratios[0] == pytest.approx(np.exp(10.0))
    # (1.4 - 1.25) * 50 / 1.25 = 6 < 9.2: not clearly better, unchanged
    assert judge_table(dec, [TableFit(far, 0.24, 1.25)], **kw) is dec  # type: ignore[arg-type]
    # a table fit near the answer confirms it, even a better one; the far one is then judged
    near = TableFit(ans.position_m + 0.1, 0.2, 0.5)
    assert judge_table(dec, [near], **kw) is dec  # type: ignore[arg-type]
    assert judge_table(dec, [near, TableFit(far, 0.24, 1.25)], **kw) is dec  # type: ignore[arg-type]
    # only an ok is judged
    amb = dataclasses.replace(dec, status="ambiguous")
    assert judge_table(amb, [TableFit(far, 0.24, 0.5)], **kw) is amb  # type: ignore[arg-type]


def test_table_schedule_is_validated() -> None:
    TableSchedule().validated()
    for bad in (dict(half_m=0.0), dict(reflection=1.5), dict(gaps_m=()), dict(min_top_m=0.01),
                dict(coarse_stride=0), dict(lattices=((0.1, 0.0, False),))):
        with pytest.raises(ParameterError):
            TableSchedule(**bad).validated()  # type: ignore[arg-type]


def test_plate_blocking_kernel_gives_stage_9s_answer(office: Scene) -> None:
    """Stage 9c's own blocking kernel (the copies listed per image, the z slab once per z cell,
    early exits) zeroes exactly the rays stage 9's kernel zeroes, and both agree with the
    numpy slab test written separately (offsphere.blocked_by_body); receivers up to the walls,
    so plates that stick out of the room are in the cases."""
    from workbench.match.furniture import _copy_lists, _remove_blocked_early
    from workbench.match.offsphere import _copies, _remove_blocked, blocked_by_body

    model = RayModel.build(office)
    room = np.asarray(office.room.size_m, dtype=float)
    src = np.ascontiguousarray(model.source_positions(), dtype=float)
    cell = np.floor(src / room[None, :]).astype(np.int64)
    copies = _copies(2).astype(np.int64)
    gptr, gkz, cptr, which = _copy_lists(cell, copies)
    rng = np.random.default_rng(11)
    x = np.column_stack([rng.uniform(0.01, room[0] - 0.01, 300), rng.uniform(0.01, room[1] - 0.01, 300),
                         rng.uniform(0.5, 2.0, 300)])
    top = x[:, 2] - rng.uniform(0.08, 0.5, 300)
    lo = np.column_stack([x[:, :2] - 0.5, top - 0.04])
    hi = np.column_stack([x[:, :2] + 0.5, top])
    amp = np.ascontiguousarray(model.rays(x).amplitude)
    a_ref, a_new = amp.copy(), amp.copy()
    _remove_blocked(x, src, cell, lo, hi, room, copies, a_ref)
    _remove_blocked_early(x, src, gptr, gkz, cptr, which, lo, hi, room, copies, a_new)
    assert np.array_equal(a_ref, a_new)
    cut = (amp != 0) & (a_new == 0)
    assert 0.05 < cut.mean() < 0.95  # the plates block many paths, not all
    slow = blocked_by_body(x[:40], src, lo[:40], hi[:40], room, copy_order=2)
    assert np.array_equal(cut[:40], slow[:40] & (amp[:40] != 0))


def test_grid_scores_and_floor_ray_give_table_scores_values(office: Scene,
                                                            e1605_8: ForeignCapture) -> None:
    """grid_scores (each receiver's rays once for all gaps) gives table_scores' values row by
    row (-inf where the plate's top is below min_top_m), and _floor_ray the ray model's floor
    column."""
    from workbench.match.furniture import _FLOOR, _floor_ray, grid_scores

    loc = Locator(office)
    r = loc.locate(e1605_8.samples, t0_s=e1605_8.t0_s)
    assert r.context is not None
    sch = TableSchedule()
    kw = dict(axis=loc.receiver_axis, base_m=np.asarray(office.base_position_m, dtype=float),
              room_m=np.asarray(office.room.size_m, dtype=float), sch=sch, interp=True)
    rng = np.random.default_rng(5)
    x = np.column_stack([rng.uniform(0.2, 3.0, 30), rng.uniform(0.2, 4.0, 30), rng.uniform(0.35, 1.5, 30)])
    gaps = np.array([0.1, 0.25, 0.6])
    got = grid_scores(loc.model, x, gaps, loc.model.speed_m_s, r.context, loc.table, **kw)  # type: ignore[arg-type]
    for k, g in enumerate(gaps):
        ok = x[:, 2] - g >= sch.min_top_m
        want = table_scores(loc.model, x[ok], np.full(int(ok.sum()), g), loc.model.speed_m_s,
                            r.context, loc.table, **kw)  # type: ignore[arg-type]
        assert np.array_equal(got[ok, k], want) and np.all(got[~ok, k] == -np.inf)
    assert np.isfinite(got).sum() > 30 and np.isinf(got).sum() > 0
    floor = int(np.flatnonzero(np.all(loc.model.images.wall_counts == _FLOOR, axis=1))[0])
    d, a = _floor_ray(loc.model, x, loc.receiver_axis, floor)
    full = loc.model.rays(x, receiver_axis=loc.receiver_axis)
    assert np.allclose(d, full.distance[:, floor], rtol=1e-6, atol=0)
    assert np.allclose(a, full.amplitude[:, floor], rtol=1e-5, atol=0)


def test_table_search_skips_only_modes_that_cannot_end_far(office: Scene,
                                                           e1605_8: ForeignCapture) -> None:
    """With the answer given, table_search drops modes that cannot end more than far_m from it:
    the fits farther than far_m, and so judge_table's verdict, are those of the full search."""
    from workbench.match.furniture import table_search

    loc = Locator(office)
    seen: list[tuple] = []
    orig = loc._table

    def hook(dec, grid, ctx_coarse, ctx, axis, k_eff):  # type: ignore[no-untyped-def]
        seen.append((dec, grid.positions, grid.index, ctx_coarse, ctx, axis, k_eff))
        return orig(dec, grid, ctx_coarse, ctx, axis, k_eff)

    loc._table = hook  # type: ignore[method-assign]
    loc.locate(e1605_8.samples, t0_s=e1605_8.t0_s)
    assert len(seen) == 1
    dec, pos, index, ctx_coarse, ctx, axis, k_eff = seen[0]
    kw = dict(base_m=np.asarray(office.base_position_m, dtype=float),
              room_m=np.asarray(office.room.size_m, dtype=float), speed_m_s=dec.best.speed_m_s,
              ctx_coarse=ctx_coarse, ctx=ctx, table_coarse=loc.table_coarse, table=loc.table,
              axis=axis, sch=TableSchedule())
    sep = loc.options.separation_m
    full = table_search(loc.model, pos, index, **kw)  # type: ignore[arg-type]
    cut = table_search(loc.model, pos, index, answer_m=dec.best.position_m, far_m=sep, **kw)  # type: ignore[arg-type]

    def far(fits: list[TableFit]) -> list[tuple[list[float], float, float]]:
        return [(f.position_m.tolist(), f.gap_m, f.chi2) for f in fits
                if np.linalg.norm(f.position_m - dec.best.position_m) > sep]

    assert far(full) and far(cut) == far(full) and len(cut) <= len(full)
    jk = dict(k_eff=k_eff, evidence=loc.options.ambiguity_evidence, separation_m=sep)
    a, b = judge_table(dec, full, **jk), judge_table(dec, cut, **jk)  # type: ignore[arg-type]
    assert a.status == b.status == "ambiguous" and a.message == b.message
