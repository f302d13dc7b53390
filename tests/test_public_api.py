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
