"""The receiver's orientation in the viewer (issue 11, section 4), in Chromium with real mouse input.

The viewer is made as ``workbench view --replay FILE --axis-spread 30`` makes it
(``build_viewer``), on a recording of ``workbench simulate --axis-spread 30 --imu``:
the receiver's gizmo has rotation rings, and a located capture has a fitted axis.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from playwright.sync_api import Browser, Page
from test_viewer_browser import (
    CANVAS,
    canvas_pixels,
    free_port,
    gizmo_length_m,
    open_page,
    project,
    set_camera,
    wait_for,
)

from workbench.app.viewer import Viewer
from workbench.cli import build_parser
from workbench.cli import main as cli_main
from workbench.commands.view import build_viewer
from workbench.physics.orientation import angle_deg

RX = ("2.2", "3.1", "1.3")


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    rec = tmp_path_factory.mktemp("rec") / "tilted.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", *RX, "--frames", "2", "--seed", "4",
                     "--axis-spread", "30", "--imu", "-o", str(rec)]) == 0
    args = build_parser().parse_args(["view", "--replay", str(rec), "--axis-spread", "30",
                                      "--rx", *RX, "--port", str(free_port()),
                                      "--export-dir", str(tmp_path_factory.mktemp("fig"))])
    v = build_viewer(args)
    assert v.rotatable_receiver and v.scene.receiver_axis_spread_deg == 30.0
    v.replay_control(paused=True)
    v.start()
    try:
        assert v.wait_idle(60)
        yield v
    finally:
        v.stop()


@pytest.fixture(scope="module")
def page(browser: Browser, viewer: Viewer) -> Iterator[Page]:
    pg = open_page(browser, viewer)
    viewer.replay_control(step=True)  # one capture: a measured signature to match against
    assert wait_for(lambda: viewer.captures_shown >= 1, 120), viewer.errors
    assert viewer.wait_idle(60)
    try:
        yield pg
    finally:
        pg.close()


def rotate_about_z(page: Page, viewer: Viewer, degrees: float) -> None:
    """Press on the gizmo's ring about z (the quarter arc from +x to +y, radius 0.65 of an
    arrow, as drei's PivotControls draws it) at 45 degrees and move along the arc."""
    assert viewer.server is not None
    cam = list(viewer.server.get_clients().values())[0].camera
    box = page.locator(CANVAS).first.bounding_box()
    assert box is not None
    origin = np.asarray(viewer.h_receiver.position, float)
    r = 0.65 * gizmo_length_m(cam, origin, box["height"])
    angles = np.radians(45.0 + np.linspace(0.0, degrees, 16))
    pts = origin + r * np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1)
    px = project(cam, pts, box["width"], box["height"])
    page.mouse.move(box["x"] + px[0, 0], box["y"] + px[0, 1])
    page.mouse.down()
    for x, y in px[1:]:
        page.mouse.move(box["x"] + x, box["y"] + y)
        time.sleep(0.03)
    page.mouse.up()


def test_rotating_the_receiver_gizmo_turns_the_prediction_and_the_match_value(
        page: Page, viewer: Viewer) -> None:
    assert viewer.last_pose is not None and viewer.last_pose.score is not None
    rest = viewer.rest_axis / np.linalg.norm(viewer.rest_axis)
    np.testing.assert_allclose(viewer.last_pose.axis, rest, atol=1e-9)
    before = viewer.last_pose
    rx = np.asarray(viewer.h_receiver.position, float).copy()
    # from the default camera (after a camera set from the server, the gizmo did not take
    # the mouse in this headless Chromium), where the ring about z is an arc on screen
    rotate_about_z(page, viewer, 35.0)
    assert wait_for(lambda: angle_deg(viewer.receiver_axis(), rest) > 5.0, 10), \
        "a mouse drag on the ring about z did not turn the receiver"
    assert viewer.worker is not None and viewer.worker.wait_idle(30)
    after = viewer.last_pose
    assert after is not None
    turned = float(angle_deg(after.axis, rest))
    assert 15.0 < turned < 60.0, turned  # about the 35 degrees dragged (foreshortened)
    assert abs(after.axis[2]) < 0.05  # a turn about z keeps the axis horizontal
    np.testing.assert_allclose(after.axis, viewer.receiver_axis(), atol=1e-9)
    np.testing.assert_allclose(after.position_m, rx, atol=1e-6)  # a rotation does not move it
    assert not np.allclose(after.predicted.values, before.predicted.values)
    assert after.score is not None and abs(after.score - before.score) > 1e-3
    # the body (and its axis line) turns with the gizmo; the Orientation tab says how far
    np.testing.assert_allclose(viewer.h_receiver_body.wxyz, viewer.h_receiver.wxyz)
    assert viewer.orientation is not None
    assert f"{turned:.1f}° from the scene's" in viewer.orientation.g_pose.content
    # back to the scene's axis from the GUI: the same prediction as before the turn
    page.get_by_role("tab", name="Orientation").click()
    page.get_by_role("button", name="receiver axis back to the scene's").click()
    assert wait_for(lambda: viewer.last_pose is not None
                    and float(angle_deg(viewer.last_pose.axis, rest)) < 1e-6, 10)
    assert viewer.worker.wait_idle(30)
    assert viewer.last_pose.score == pytest.approx(before.score, abs=1e-9)
    # unticked, the gizmo has no rings: the same drag turns nothing
    page.get_by_label("rotate the receiver").uncheck()
    assert wait_for(lambda: viewer.h_receiver.disable_rotations, 10)
    time.sleep(1.0)  # the client re-renders the gizmo
    rotate_about_z(page, viewer, 35.0)
    time.sleep(1.5)
    np.testing.assert_allclose(viewer.h_receiver.wxyz, (1, 0, 0, 0), atol=1e-9)
    np.testing.assert_allclose(viewer.receiver_axis(), rest, atol=1e-12)
    page.get_by_label("rotate the receiver").check()
    assert wait_for(lambda: not viewer.h_receiver.disable_rotations, 10)


def test_a_fitted_axis_shows_its_arrow_cone_and_the_orientation_map(
        page: Page, viewer: Viewer, tmp_path: Path) -> None:
    layer = viewer.orientation
    assert layer is not None and viewer.last_capture is not None
    res = viewer.last_capture.result
    assert res.status == "ok" and res.axis_prior in ("imu", "scene")
    assert layer.h_arrow.visible and layer.h_cone.visible and layer.h_truth_arrow.visible
    tip = np.asarray(layer.h_arrow.vertices, float)[-1]
    np.testing.assert_allclose(tip, res.position_m + 0.4 * res.axis, atol=1e-5)
    assert layer.maps_drawn >= 1 and layer.last_map is not None
    assert "estimated axis" in layer.g_estimate.content

    # the arrow and its cone on screen: their pixels change when they are hidden
    pos = np.asarray(res.position_m, float)
    cam = set_camera(viewer, pos + np.array([1.0, -0.4, 0.5]), pos + 0.2 * res.axis)
    shown = canvas_pixels(page).astype(int)
    layer.h_arrow.visible = layer.h_cone.visible = False
    time.sleep(1.5)
    hidden = canvas_pixels(page).astype(int)
    layer.h_arrow.visible = layer.h_cone.visible = True
    h, w = shown.shape[:2]
    along = project(cam, pos + np.outer(np.linspace(0.1, 0.35, 8), res.axis), w, h)
    changed = [np.abs(shown[int(y) - 2:int(y) + 3, int(x) - 2:int(x) + 3]
                      - hidden[int(y) - 2:int(y) + 3, int(x) - 2:int(x) + 3]).max() > 30
               for x, y in along]
    assert sum(changed) >= 6, changed

    # the map is an image in the Orientation tab, and fits the panel
    page.get_by_role("tab", name="Orientation").click()
    assert wait_for(lambda: page.get_by_text("match over the receiver axis").count() >= 1, 30)
    img = page.locator("img:visible").first
    box = img.bounding_box()
    assert box is not None and 100 < box["width"] < 450 and box["height"] < 0.6 * 850
    assert page.get_by_text("estimated axis", exact=False).count() >= 1
    page.screenshot(path=str(tmp_path / "orientation.png"))
