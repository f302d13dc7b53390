"""``workbench view --refine-room`` in Chromium: the Model tab shows the online fit and saves it;
the captures are tracked (the default) and the track is kept through the fitted revision.

The replay is a walk through issue 10's mismatched office from the foreign simulator
(seed 51, not looked at before this test was written), stepped one capture at a time.
The viewer is made as ``workbench view`` makes it (``build_viewer``).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Browser
from test_viewer_browser import CANVAS, free_port, model_field, wait_for

from workbench.app.viewer import Viewer
from workbench.capture import AnnotationFrame, CaptureFrame, encode_annotation, encode_capture
from workbench.cli import build_parser
from workbench.commands.view import build_viewer
from workbench.scene import load_scene
from workbench.testing import mismatched_office, tilted, walk

N = 22


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    stated = load_scene("dijk2003-office")
    world = mismatched_office(stated)
    rng = np.random.default_rng(51)
    path = tmp_path_factory.mktemp("rec") / "walk.usig"
    with open(path, "wb") as f:
        for i, p in enumerate(walk(world, N, 10.0, 0.8, rng)):
            c = world.capture(p, axis=tilted(stated.receiver_axis, 6.0, rng), snr_db=24.0,
                              seed=rng, t0_s=(0.0, 200e-6))
            f.write(encode_capture(CaptureFrame(seq=i, sample_rate_hz=250000,
                                                t0_ns=int(round(c.t0_s * 1e9)),
                                                samples=c.samples)))
            f.write(encode_annotation(AnnotationFrame(seq=i, data={
                "seq": i, "truth_m": [float(v) for v in p]})))
    return path


@pytest.fixture(scope="module")
def viewer(recording: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    args = build_parser().parse_args([
        "view", "--replay", str(recording), "--port", str(free_port()), "--export-dir",
        str(tmp_path_factory.mktemp("figures")), "--refine-room", "--refine-every", "10",
        "--refine-window", "12"])
    v = build_viewer(args)
    v.replay_control(paused=True)
    v.start()
    try:
        assert v.wait_idle(120)
        yield v
    finally:
        v.stop()


def test_model_tab_shows_the_fit_and_saves_a_loadable_scene(browser: Browser,  # noqa: F811
                                                            viewer: Viewer, tmp_path: Path) -> None:
    ref = viewer.refinement
    assert ref is not None and viewer.panels is not None and viewer.session is not None
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(viewer.url)
    page.wait_for_selector(CANVAS, timeout=60_000)
    assert wait_for(lambda: viewer.clients > 0)
    page.get_by_role("tab", name="Model").click()
    assert wait_for(lambda: page.get_by_text("room refinement").count() >= 1, 30)
    assert page.get_by_text("no fit yet").count() >= 1

    # the captures, one step at a time (each located before the next)
    for k in range(N):
        shown = viewer.captures_shown
        viewer.replay_control(step=True)
        assert wait_for(lambda s=shown: viewer.captures_shown > s, 120), (k, viewer.errors)
    assert viewer.wait_idle(120)
    assert ref.calibrator.seen == N
    assert wait_for(lambda: not ref.thread.busy, 1500)
    if ref.calibrator.current is None:  # what came since the last due refit
        ref.thread.poke(force=True)
        assert wait_for(lambda: not ref.thread.busy, 1500)
    cur = ref.calibrator.current
    assert cur is not None, ref.calibrator.last and ref.calibrator.last.reason
    assert viewer.wait_idle(120)

    # tracked by default with --refine-room (issue 12: "the two together"): one track
    # through the whole walk, and the tracker was told to keep it with the fitted
    # revision's room and air, the model in force (it measures the next capture with it)
    tr = viewer.tracking
    assert tr is not None and tr.enabled and tr.stats.tracked == N
    assert tr.stats.words.get("acquired", 0) == 1, tr.stats.words
    assert tr._kept_model == (viewer.session.scene.room, viewer.session.scene.air)

    # the model in force is the fitted revision: room size and temperature
    fitted = cur.scene
    assert viewer.session.scene.room.size_m == fitted.room.size_m
    if "temperature_c" not in cur.undetermined:
        assert viewer.session.scene.air.temperature_c == pytest.approx(
            fitted.air.temperature_c, abs=1e-3)

    # the Model tab, in the browser: the fit with its uncertainty and the captures used
    assert wait_for(lambda: page.get_by_text(f"revision {cur.revision};").count() >= 1, 30)
    assert page.get_by_text("temperature_c (degC)").count() >= 1
    assert page.get_by_text(f"{len(cur.used)} captures used").count() >= 1
    assert page.get_by_text("+-").count() >= 1

    # save: the path typed into the field, then the button
    out = tmp_path / "fitted.toml"
    field = model_field(page, "fitted scene file")
    field.fill(str(out))
    field.press("Enter")
    assert wait_for(lambda: ref.g_path is not None and ref.g_path.value == str(out), 30)
    page.get_by_role("button", name="save fitted scene").click()
    assert wait_for(out.exists, 60)
    s = load_scene(out)
    assert s.room.size_m == fitted.room.size_m
    assert s.air.temperature_c == pytest.approx(fitted.air.temperature_c)
    assert out.read_text().startswith("# Calibrated online (revision")
    assert wait_for(lambda: page.get_by_text(f"wrote revision {cur.revision} to").count() >= 1, 30)

    # a path that cannot be written: one line in the error banner, nothing written
    bad = tmp_path / "no-such-folder" / "fitted.toml"
    field.fill(str(bad))
    field.press("Enter")
    assert wait_for(lambda: ref.g_path is not None and ref.g_path.value == str(bad), 30)
    page.get_by_role("button", name="save fitted scene").click()
    assert wait_for(lambda: "save fitted scene" in viewer.panels.errors(), 60)  # type: ignore[union-attr]
    assert wait_for(lambda: page.get_by_text("cannot write the scene").count() >= 1, 30)
    assert "\n" not in viewer.panels.errors()["save fitted scene"]
    assert not bad.exists()
    page.close()
