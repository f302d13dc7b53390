"""The public API: ``import workbench as wb`` is cheap and gives every documented name."""

from __future__ import annotations

import doctest
import subprocess
import sys

import numpy as np
import pytest

import workbench as wb


def test_every_exported_name_resolves_and_is_documented():
    for name in wb.__all__:
        obj = getattr(wb, name)
        if name != "__version__":
            assert obj.__doc__ and obj.__doc__.strip(), f"wb.{name} has no docstring"
    assert set(wb.__all__) <= set(dir(wb))
    assert sorted(wb.__all__) == sorted(["__version__", *wb._EXPORTS])
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = wb.nope


def test_names_are_the_package_objects():
    from workbench.capture import ReplaySource, read_usig
    from workbench.device import EmulatorSource
    from workbench.match import LocateOptions, LocateResult, Locator
    from workbench.scene import Scene, load_scene

    assert (wb.Locator, wb.LocateOptions, wb.LocateResult) == (Locator, LocateOptions, LocateResult)
    assert (wb.Scene, wb.load_scene, wb.read_usig) == (Scene, load_scene, read_usig)
    assert (wb.ReplaySource, wb.EmulatorSource) == (ReplaySource, EmulatorSource)


def test_import_loads_nothing_heavy():
    code = ("import sys, workbench; heavy = [m for m in ('numba', 'scipy', 'numpy', 'serial', "
            "'viser', 'workbench.match', 'workbench.app') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_package_docstring_example_runs():
    """The doctest in ``workbench/__init__.py`` really runs (simulate, locate, score)."""
    failures, tried = doctest.testmod(wb, optionflags=doctest.ELLIPSIS)
    assert tried >= 4 and failures == 0


def test_issue_9_snippet_with_raw_samples():
    scene = wb.load_scene("dijk2003-office")
    cap = wb.Synthesiser(scene).capture([2.6, 1.7, 1.27], snr_db=30.0, seed=1)
    res = wb.Locator(scene).locate(cap.samples, t0_s=cap.t0_s)
    assert res.status == "ok"
    assert np.linalg.norm(res.position_m - cap.position_m) < 0.02


def test_issue_9_snippet_as_written():
    scene = wb.load_scene("dijk2003-office")
    cap = wb.Synthesiser(scene).capture([2.6, 1.7, 1.27], snr_db=30.0, seed=1)
    res = wb.Locator(scene).locate(cap)
    assert res.status == "ok"
    assert np.linalg.norm(res.position_m - cap.position_m) < 0.02


def test_the_module_doctests_run():
    """Doctests of the synthesiser, the scene loader and the kernel decorator (no skips)."""
    import workbench._jit
    import workbench.physics.synthesiser
    import workbench.scene

    total = 0
    for module in (workbench.physics.synthesiser, workbench.scene, workbench._jit):
        failures, tried = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert failures == 0, module.__name__
        total += tried
    assert total >= 12


def test_orientation_names_for_a_researcher():
    """Issue 11 from ``wb`` alone: a capture held 20 degrees off the scene's axis, the IMU's
    reading of it, the locator fitting the axis under that prior, and the match over axes."""
    from workbench.capture import ImuOrientation
    from workbench.device.imu import ImuModel
    from workbench.match.axis_map import orientation_map

    assert (wb.ImuOrientation, wb.ImuModel, wb.orientation_map) == (
        ImuOrientation, ImuModel, orientation_map)
    scene = wb.load_scene("dijk2003-office").replace(receiver_axis_spread_deg=30.0)
    rng = np.random.default_rng(8)
    axis = wb.random_axis_in_cone(scene.receiver_axis, 25.0, rng)
    cap = wb.Synthesiser(scene).capture([2.2, 3.1, 1.3], axis=axis, snr_db=30.0, seed=2)
    imu = wb.ImuModel(noise_deg=1.0, seed=3).reading(axis)
    assert isinstance(imu, wb.ImuOrientation)
    assert wb.angle_deg(wb.axis_from_quaternion(imu.quaternion), axis) < 5.0
    loc = wb.Locator(scene)
    res = loc.locate(cap, orientation=imu)
    assert res.status == "ok" and res.axis_prior == "imu"
    assert wb.angle_deg(res.axis, axis) < 3.0
    amap = wb.orientation_map(loc, res, n=11)
    assert isinstance(amap, wb.AxisMap) and amap.values.shape == (11, 11)
    np.testing.assert_allclose(
        wb.match_over_axes(loc, res, res.position_m, [res.axis]),
        [loc.score(res, res.position_m, receiver_axis=res.axis)])
    q = wb.quaternion_from_axis(axis)
    np.testing.assert_allclose(wb.axis_from_quaternion(q), axis, atol=1e-12)
