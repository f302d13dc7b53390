"""The Synthesiser: the same samples as the hand-built path it replaced, and a Capture's truth.

The emulator and ``make_set`` used to build ``RayModel.build`` and
``oversampled_template(ray_waveform(...))`` themselves and call
``synthesise_capture``; the reference functions below are those old code
paths, copied, so that the Synthesiser is checked sample for sample against
what it replaced (fixed seeds, with a perturbed world and tilted axes).
"""

from __future__ import annotations

import numpy as np
import pytest

import workbench as wb
from workbench.device import Emulator
from workbench.errors import ParameterError
from workbench.match.evaluate import MISMATCH, _tilted, make_set, perturbed_scene
from workbench.physics.rays import RayModel
from workbench.physics.synth import OVERSAMPLE, oversampled_template, synthesise_capture
from workbench.physics.transducer import ray_waveform

RX = [2.6, 1.7, 1.27]


def old_make_set(scene, n, *, seed, perturb, snr_db=(24.0, 30.0), heights_m=(1.0, 1.6),
                 margin_m=0.2, n_samples=12500):
    """``make_set`` before the Synthesiser (copied from the commit before it)."""
    world = perturbed_scene(scene, perturb)
    rng = np.random.default_rng(seed)
    model = RayModel.build(world)
    table = oversampled_template(ray_waveform(world), factor=OVERSAMPLE)
    size = np.asarray(scene.room.size_m)
    out = []
    for _ in range(n):
        x = np.array([rng.uniform(margin_m, size[0] - margin_m),
                      rng.uniform(margin_m, size[1] - margin_m), rng.uniform(*heights_m)])
        axis = _tilted(np.asarray(scene.receiver_axis), perturb.get("tilt_deg", 0.0), rng)
        snr = float(rng.uniform(*snr_db))
        headroom = float(rng.uniform(0.2, 0.9))
        out.append(synthesise_capture(world, x, receiver_axis=axis, snr_db=snr, headroom=headroom,
                                      rng=rng, model=model, table=table, n_samples=n_samples))
    return out


@pytest.mark.parametrize("perturb", [{}, MISMATCH], ids=["nominal", "mismatch"])
def test_make_set_samples_identical_to_the_hand_built_path(office, perturb):
    new = make_set(office, 4, seed=11, perturb=perturb)
    old = old_make_set(office, 4, seed=11, perturb=perturb)
    for a, b in zip(new, old, strict=True):
        assert a.samples.dtype == b.dtype
        np.testing.assert_array_equal(a.samples, b)


def test_emulator_samples_identical_to_the_hand_built_path(office):
    emu = Emulator(office, receiver_m=RX, receiver_axis=[0.1, -1.0, 0.05], seed=5, t0_s=0.001,
                   snr_db=25.0)
    # the old next_frames: one running generator, model rebuilt on set_air, table built once
    rng = np.random.default_rng(5)
    table = oversampled_template(ray_waveform(office), factor=OVERSAMPLE)
    axis = np.array([0.1, -1.0, 0.05]) / np.linalg.norm([0.1, -1.0, 0.05])
    scene, model = office, RayModel.build(office)
    for k in range(4):
        if k == 2:
            emu.set_air(temperature_c=24.0, humidity_pct=30.0)
            scene = office.with_air(temperature_c=24.0, humidity_pct=30.0)
            model = RayModel.build(scene)
        want = synthesise_capture(scene, np.asarray(RX), n_samples=12500, t0_s=0.001,
                                  receiver_axis=axis, snr_db=25.0, gain=None, rng=rng, model=model,
                                  table=table)
        _, frame = emu.next_frames()
        np.testing.assert_array_equal(frame.samples, want)


def test_capture_carries_its_truth_and_remakes_from_its_seed(office):
    synth = wb.Synthesiser(office)
    cap = synth.capture(RX, axis=[0.0, -2.0, 0.0], snr_db=27.0, t0_s=0.0005)
    assert isinstance(cap, wb.Capture)
    assert cap.sample_rate_hz == 250000 and cap.t0_s == 0.0005 and cap.snr_db == 27.0
    np.testing.assert_array_equal(cap.position_m, RX)
    np.testing.assert_allclose(cap.axis, [0.0, -1.0, 0.0])
    assert cap.scene == "dijk2003-office" and cap.temperature_c == office.air.temperature_c
    assert isinstance(cap.seed, int)  # fresh entropy, recorded
    again = synth.capture(RX, axis=[0.0, -2.0, 0.0], snr_db=27.0, t0_s=0.0005, seed=cap.seed)
    np.testing.assert_array_equal(again.samples, cap.samples)
    other = synth.capture(RX, axis=[0.0, -2.0, 0.0], snr_db=27.0, t0_s=0.0005, seed=cap.seed + 1)
    assert not np.array_equal(other.samples, cap.samples)
    with pytest.raises(ValueError):
        cap.samples[0] = 1  # read-only


def test_capture_equals_synthesise_capture_with_the_same_seed(office):
    cap = wb.Synthesiser(office).capture(RX, snr_db=30.0, seed=1)
    want = synthesise_capture(office, RX, snr_db=30.0, rng=1)
    np.testing.assert_array_equal(cap.samples, want)


def test_noise_free_capture_and_exact_synthesis_agree(office):
    fast = wb.Synthesiser(office).capture(RX, snr_db=None, seed=0)
    exact = wb.Synthesiser(office, exact=True).capture(RX, snr_db=None, seed=0)
    assert fast.snr_db is None
    # both put the peak at 70 % of full scale; the table is within a tenth of a count
    assert np.max(np.abs(fast.samples.astype(int) - exact.samples)) <= 1


def test_with_air_changes_only_the_air(office):
    synth = wb.Synthesiser(office)
    warm = synth.with_air(temperature_c=30.0)
    assert warm.scene.air.temperature_c == 30.0 and synth.scene.air.temperature_c == 20.0
    want = wb.Synthesiser(office.with_air(temperature_c=30.0)).capture(RX, seed=3).samples
    np.testing.assert_array_equal(warm.capture(RX, seed=3).samples, want)


@pytest.mark.parametrize("kwargs, match", [
    ({"rx": [5.0, 1.0, 1.0]}, "outside the room"),
    ({"rx": [1.0, 1.0]}, "3 finite numbers"),
    ({"rx": [0.95, 0.04, 2.95]}, "base station"),
    ({"rx": RX, "axis": [0, 0, 0]}, "zero vector"),
    ({"rx": RX, "seed": -1}, "seed"),
    ({"rx": RX, "seed": 1.5}, "seed"),
    ({"rx": RX, "snr_db": float("nan")}, "snr_db"),
])
def test_bad_arguments_raise_parameter_error(office, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        wb.Synthesiser(office).capture(**kwargs)


def test_bad_construction_raises_parameter_error(office):
    with pytest.raises(ParameterError, match="n_samples"):
        wb.Synthesiser(office, n_samples=0)
    with pytest.raises(ParameterError, match="Scene"):
        wb.Synthesiser("dijk2003-office")  # type: ignore[arg-type]
