"""The foreign capture simulator (workbench.testing): its geometry, its timing, its obstacles,
and a cross-check of the project's locator against it (two independent implementations)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh
from scipy import signal as ssig

from workbench.errors import ParameterError
from workbench.match.locate import Locator
from workbench.scene import SURFACES, Scene
from workbench.testing import (
    BoxObstacle,
    MeshObstacle,
    World,
    capture_set,
    furnished_office,
    mismatched_office,
    person,
    random_axis_in_cone,
    random_positions,
    random_world,
    walk,
)
from workbench.testing import _acoustics as ac
from workbench.testing._geometry import unfold

GAMMAS = (0.9, 0.8, 0.7, 0.6, 0.5, 0.4)  # distinct per surface, to check the bookkeeping


@pytest.fixture(scope="module")
def world(office: Scene) -> World:
    return World.from_scene(office)


@pytest.fixture(scope="module")
def lossy(office: Scene) -> World:
    return World.from_scene(office, reflection=GAMMAS)


def test_first_order_images_agree_with_hand_enumeration(lossy: World) -> None:
    s = np.asarray(lossy.base_position_m)
    size = np.asarray(lossy.room_m)
    im = lossy.images
    first = im.order == 1
    assert first.sum() == 6
    for k, name in enumerate(SURFACES):
        axis, high = divmod(k, 2)
        mirrored = s.copy()
        mirrored[axis] = 2 * size[axis] - s[axis] if high else -s[axis]
        hit = np.flatnonzero(np.all(np.abs(im.positions - mirrored) < 1e-5, axis=1))
        assert hit.size == 1, name
        assert im.order[hit[0]] == 1
        assert im.gamma[hit[0]] == pytest.approx(GAMMAS[k], rel=1e-6), name
    # the source itself, order 0, no reflection loss
    direct = np.flatnonzero(im.order == 0)
    assert direct.size == 1 and np.allclose(im.positions[direct[0]], s, atol=1e-6)
    assert im.gamma[direct[0]] == pytest.approx(1.0)


def test_image_set_is_complete_for_the_path_length(lossy: World) -> None:
    """Brute-force lattice enumeration (x = 2lL +- s per axis) of every image within 15 m of the room."""
    s = np.asarray(lossy.base_position_m)
    size = np.asarray(lossy.room_m)
    per_axis = []
    for k in range(3):
        coords = [2 * lv * size[k] + sg * s[k] for lv in range(-6, 7) for sg in (1, -1)]
        per_axis.append(np.array(coords))
    pts = np.array(list(itertools.product(*per_axis)))
    gap = np.maximum(np.maximum(-pts, pts - size), 0)
    want = pts[np.sqrt((gap ** 2).sum(1)) <= lossy.max_distance_m]
    got = lossy.images.positions
    assert len(got) == len(want)
    d = np.linalg.norm(want[:, None, :] - got[None, :, :], axis=2)
    assert np.all(d.min(axis=1) < 1e-5)


def test_unfolded_paths_reflect_specularly_and_count_surfaces(lossy: World) -> None:
    x = np.array([2.1, 4.3, 1.1])
    size = np.asarray(lossy.room_m)
    rays = lossy.rays(x)
    assert len(rays.length_m) > 100
    for i in range(len(rays.length_m)):
        pts, walls = unfold(rays.source_m[i], x, size)
        poly = np.vstack([lossy.base_position_m, pts, x])
        # the polyline is as long as the straight image-receiver line
        assert np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)) == pytest.approx(rays.length_m[i],
                                                                                    abs=1e-6)
        # every point on its wall, and the mirror law there
        for j, w in enumerate(walls):
            k = w // 2
            assert poly[j + 1, k] == pytest.approx(0.0 if w % 2 == 0 else size[k], abs=1e-9)
            a, b = poly[j + 1] - poly[j], poly[j + 2] - poly[j + 1]
            a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
            flip = np.ones(3)
            flip[k] = -1
            assert np.allclose(b, a * flip, atol=1e-7)
        # pra's reflection bookkeeping equals the product over the unfolded surfaces
        assert rays.gamma[i] == pytest.approx(np.prod(np.asarray(GAMMAS) ** rays.wall_counts[i]), rel=1e-5)


def _lsim_pulse(world: World, t: np.ndarray) -> np.ndarray:
    """The LoS waveform by time-domain simulation (scipy.signal.lsim of the two resonators)."""
    fc = world.carrier_hz
    b = np.array([1.0])
    a = np.array([1.0])
    gain_c = 1.0
    for r in (world.transmitter, world.receiver):
        w0 = 2 * np.pi * r.center_hz
        bb, aa = [w0 / r.q, 0.0], [1.0, w0 / r.q, w0 * w0]
        b, a = np.polymul(b, bb), np.polymul(a, aa)
        gain_c *= abs(ssig.freqs(bb, aa, worN=[2 * np.pi * fc])[1][0])
    fs_hi = 8e6
    th = np.arange(int(3e-3 * fs_hi)) / fs_hi
    u = np.where(th < world.burst_cycles / fc, np.sin(2 * np.pi * fc * th), 0.0)
    _, y, _ = ssig.lsim((b, a), u, th)
    return np.interp(t, th, y / gain_c, left=0.0, right=0.0)


def test_los_arrival_time_and_waveform(office: Scene) -> None:
    """An anechoic world: the capture is the LoS pulse at d / c, as a time-domain simulation has it."""
    w = World.from_scene(office, reflection=(0.0,) * 6, narrowband=True)
    x = np.array([1.8, 3.5, 1.2])
    t0 = 120e-6
    y, rays = w.clean_capture(x, t0_s=t0)
    assert len(rays.length_m) == 1 and rays.order[0] == 0
    d = float(np.linalg.norm(x - np.asarray(w.base_position_m)))
    c = 343.2 * np.sqrt((office.air.temperature_c + 273.15) / 293.15)
    assert rays.length_m[0] == pytest.approx(d, abs=1e-6)
    tn = t0 + np.arange(y.size) / w.adc_rate_hz
    pulse = _lsim_pulse(w, tn - d / c)
    u = (x - np.asarray(w.base_position_m)) / d
    gain = (ac.piston_casing_pattern(u @ np.asarray(w.base_axis), 2 * np.pi * w.carrier_hz / c * 0.005)
            * ac.piston_casing_pattern(-u @ np.asarray(w.receiver_axis), 2 * np.pi * w.carrier_hz / c * 0.005)
            / d * 10 ** (-ac.iso9613_alpha_db_per_m(w.carrier_hz, temperature_c=20.0, humidity_pct=50.0,
                                                    pressure_kpa=101.325) * d / 20))
    ref = gain * pulse
    assert np.max(np.abs(y - ref)) < 2e-3 * np.max(np.abs(ref))
    onset = int(np.ceil((d / c - t0) * w.adc_rate_hz))
    assert np.max(np.abs(y[: onset - 3])) < 2e-3 * np.max(np.abs(y))
    # shifting the sampling start shifts the samples
    y0, _ = w.clean_capture(x, t0_s=t0 - 40e-6)
    assert np.max(np.abs(y0[10:] - y[:-10])) < 1e-9 * np.max(np.abs(y))


def test_iso9613_absorption_against_reference_values() -> None:
    # the standard's table: 4.66 dB/km at 1 kHz, 20 C, 50 %; 40 kHz from an independent implementation
    a1 = float(ac.iso9613_alpha_db_per_m(1e3, temperature_c=20, humidity_pct=50, pressure_kpa=101.325))
    a40 = float(ac.iso9613_alpha_db_per_m(40e3, temperature_c=20, humidity_pct=50, pressure_kpa=101.325))
    assert a1 == pytest.approx(0.00466, abs=5e-6)
    assert a40 == pytest.approx(1.318, abs=5e-4)


def test_obstacle_between_receiver_and_base_blocks_the_los(world: World) -> None:
    x = np.array([1.5, 3.0, 1.2])
    s = np.asarray(world.base_position_m)
    mid = 0.5 * (x + s)
    box = BoxObstacle(tuple(mid - 0.15), tuple(mid + 0.15), reflection=0.5, name="blocker")
    clear = world.rays(x)
    blocked = world.rays(x, extra_obstacles=(box,))
    assert not clear.los_blocked and clear.order[0] == 0
    assert blocked.los_blocked
    assert not np.any(blocked.order == 0)
    assert blocked.length_m[0] > clear.length_m[0]
    assert np.any(np.abs(blocked.blocked_m - np.linalg.norm(x - s)) < 1e-9)
    cap = world.capture(x, extra_obstacles=(box,), snr_db=None, seed=0)
    assert cap.los_blocked


def test_obstacle_face_reflection_geometry_and_mesh_equals_box(office: Scene, world: World) -> None:
    """A table top under the LoS: one specular reflection off its top face, at the mirror distance."""
    table = BoxObstacle((1.0, 2.0, 0.72), (2.6, 4.2, 0.76), reflection=0.6, name="table")
    x = np.array([1.8, 4.0, 1.3])
    rays = World.from_scene(office, obstacles=(table,)).rays(x)
    obs = [i for i, lab in enumerate(rays.label) if lab == "obstacle:table"]
    s = np.asarray(world.base_position_m)
    mirror = s.copy()
    mirror[2] = 2 * 0.76 - s[2]
    assert len(obs) == 1
    assert rays.length_m[obs[0]] == pytest.approx(np.linalg.norm(x - mirror), abs=1e-9)
    assert rays.gamma[obs[0]] == pytest.approx(0.6)
    # the floor reflection passes through the table top: blocked
    floor = s.copy()
    floor[2] = -s[2]
    assert np.any(np.abs(rays.blocked_m - np.linalg.norm(x - floor)) < 1e-9)
    # the same box as a trimesh mesh gives the same rays (trimesh ray queries vs slab tests)
    mesh = trimesh.creation.box(bounds=np.array([table.min_m, table.max_m]))
    rays_m = World.from_scene(office, obstacles=(MeshObstacle(mesh, 0.6, "table"),)).rays(x)
    assert rays_m.label == rays.label
    assert np.allclose(rays_m.length_m, rays.length_m, atol=1e-9)
    assert np.allclose(rays_m.blocked_m, rays.blocked_m, atol=1e-9)


def test_project_locator_finds_clean_foreign_captures(office: Scene, world: World) -> None:
    """Cross-check of two independent implementations: noise-free, exact world, 3 positions."""
    loc = Locator(office)
    rng = np.random.default_rng(5)
    for p in random_positions(world, 3, rng):
        cap = world.capture(p, snr_db=None, seed=rng)
        res = loc.locate(cap.samples, t0_s=cap.t0_s)
        assert res.status == "ok", (p, res.message)
        assert np.linalg.norm(res.position_m - p) < 0.03, (p, res.position_m)


def test_capture_format_matches_the_project_synthesiser(office: Scene, world: World) -> None:
    from workbench.physics.synth import synthesise_capture

    cap = world.capture([2.0, 3.0, 1.2], snr_db=24.0, seed=3, t0_s=(0.0, 200e-6))
    ref = synthesise_capture(office, [2.0, 3.0, 1.2], snr_db=24.0, rng=3)
    assert cap.samples.dtype == ref.dtype and cap.samples.shape == ref.shape
    assert cap.sample_rate_hz == office.signal.adc_rate_hz
    assert 0.0 <= cap.t0_s <= 200e-6
    assert cap.samples.max() <= 2047 and cap.samples.min() >= -2048


def test_worlds_random_and_mismatched(office: Scene) -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        w = random_world(office, rng)
        assert abs(w.temperature_c - 20.0) <= 1.5
        assert np.all(np.abs(np.subtract(w.room_m, office.room.size_m)) <= 0.01)
        assert all(0 <= g <= 1 for g in w.reflection)
        assert abs(w.transmitter.center_hz / 40000.0 - 1) <= 0.01 and abs(w.receiver.q - 12) <= 2
        tilt = np.degrees(np.arccos(np.clip(np.dot(w.base_axis, office.base_axis), -1, 1)))
        assert 0.5 - 1e-9 <= tilt <= 1.5 + 1e-9
    m = mismatched_office(office)
    assert (m.temperature_c, m.humidity_pct, m.room_m) == (21.5, 35.0, (3.74, 7.69, 2.975))
    assert m.reflection[4] == 0.7 and m.transmitter.center_hz == 40400.0 and m.receiver.q == 10.0
    sc = m.as_scene(office)
    back = World.from_scene(sc)
    assert back.room_m == m.room_m and back.reflection == m.reflection
    assert back.transmitter == m.transmitter and back.receiver == m.receiver
    assert sc.air.temperature_c == 21.5
    with pytest.raises(ParameterError):
        World.from_scene(office, no_such_field=1)


def test_axis_cone_and_walk(world: World) -> None:
    rng = np.random.default_rng(1)
    ax = np.array([0.0, -1.0, 0.0])
    angles = [np.degrees(np.arccos(np.clip(random_axis_in_cone(ax, 30, rng) @ ax, -1, 1)))
              for _ in range(500)]
    assert max(angles) <= 30 + 1e-9 and np.median(angles) > 15
    pos = walk(world, 200, 10.0, 0.8, rng)
    speed = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1) * 10.0
    assert np.all((pos > 0) & (pos < np.asarray(world.room_m)))
    assert np.median(speed) == pytest.approx(0.8, rel=0.05)
    assert np.all(np.abs(np.diff(pos, axis=0)) < 0.1)


def test_narrowband_foreign_capture_agrees_with_the_project_synthesiser(office: Scene) -> None:
    """With the beampattern and absorption taken at the carrier (the project's model), the two
    independent synthesisers agree to a few 1e-4 of the signal; broadband they differ by about 6 %."""
    from workbench.physics.rays import arrivals
    from workbench.physics.synth import clean_capture
    from workbench.physics.transducer import ray_waveform

    x = [2.0, 3.0, 1.2]
    arr = arrivals(office, x)
    ref = clean_capture(arr.delay_s, arr.amplitude, template=ray_waveform(office), adc_rate_hz=250000,
                        n_samples=12500)
    for narrow, lo, hi in ((True, 0.0, 1e-3), (False, 0.02, 0.15)):
        y, rays = World.from_scene(office, narrowband=narrow).clean_capture(x)
        assert np.allclose(rays.length_m, arr.distance_m, atol=1e-9)
        g = (y @ ref) / (ref @ ref)
        rel = np.linalg.norm(y - g * ref) / np.linalg.norm(y)
        assert lo <= rel < hi, (narrow, rel)


def test_furnished_office_and_person(office: Scene) -> None:
    furn = furnished_office(office)
    assert [ob.name for ob in furn.obstacles] == ["table", "cabinet", "shelf"]
    shelf = furn.obstacles[2]
    assert isinstance(shelf, MeshObstacle)
    assert shelf.contains(np.array([0.2, 4.9, 0.4])) and not shelf.contains(np.array([0.2, 4.9, 0.9]))
    with pytest.raises(ParameterError, match="inside obstacle"):
        furn.rays([0.2, 4.9, 0.4])
    rng = np.random.default_rng(2)
    pts = random_positions(furn, 50, rng)
    assert not any(ob.contains(p) for p in pts for ob in furn.obstacles)
    for p in walk(furn, 300, 10.0, 0.8, rng):
        assert not any(ob.contains(p) for ob in furn.obstacles)
    body = person(2.0, 2.0)
    assert np.allclose(np.subtract(body.max_m, body.min_m), (0.45, 0.30, 1.80))
    # a body right in front of the receiver towards the base station blocks the LoS
    x = np.array([2.0, 4.0, 1.2])
    h = np.asarray(office.base_position_m)[:2] - x[:2]
    c = x[:2] + 0.25 * h / np.linalg.norm(h)
    assert World.from_scene(office).rays(x, extra_obstacles=(person(*c, facing="y"),)).los_blocked


def test_carrier_amplitudes_agree_with_the_project_ray_model(office: Scene, world: World) -> None:
    """Per-ray narrow-band amplitudes: the same eqs. 1-2, implemented twice, agree to 1e-6."""
    from workbench.physics.rays import arrivals

    x = [1.2, 5.5, 1.4]
    axis = np.array([0.3, -0.9, 0.2])
    arr = arrivals(office, x, receiver_axis=axis)
    rays = world.rays(x)
    amp = world.carrier_amplitudes(rays, axis=axis)
    assert np.allclose(amp, arr.amplitude, rtol=1e-6, atol=1e-12)


def test_capture_set_is_reproducible(world: World) -> None:
    a = capture_set(world, 2, 11, axis_spread_deg=30.0, t0_s=(0.0, 200e-6))
    b = capture_set(world, 2, 11, axis_spread_deg=30.0, t0_s=(0.0, 200e-6))
    for ca, cb in zip(a, b, strict=True):
        assert np.array_equal(ca.samples, cb.samples) and ca.t0_s == cb.t0_s
        assert np.degrees(np.arccos(ca.axis @ np.asarray(world.receiver_axis))) <= 30.0


def test_interpolated_ray_amplitudes_match_the_direct_evaluation(world: World) -> None:
    """The fast path (amplitudes on every 16th bin, interpolated) against every bin evaluated."""
    x = [0.6, 6.8, 1.0]
    y_direct, _ = world.clean_capture(x, amp_step=1)
    y_fast, _ = world.clean_capture(x)
    assert np.max(np.abs(y_fast - y_direct)) < 1e-4 * np.max(np.abs(y_direct))
