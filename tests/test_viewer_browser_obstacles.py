"""Obstacles in the viewer, in Chromium (issue 13 section 5), on the shipped furnished office.

The obstacle meshes are on the server and render in the page (pixels inside each
obstacle's projected outline change when the meshes are hidden); the "move
obstacle" dropdown, used in the page, attaches a gizmo to the table; a mouse drag
on it moves the table and the predicted signature follows (the model is rebuilt
on the viewer's slow worker). Blocked paths and obstacle reflections are drawn.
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
    open_page,
    project,
    wait_for,
)
from test_viewer_browser_emulator import mouse_drag

from workbench.app.obstacles import NO_SELECTION, OBSTACLE_RAY_RGB, obstacle_mesh
from workbench.app.viewer import Viewer
from workbench.capture import ReplaySource
from workbench.cli import main as cli_main
from workbench.scene import load_scene

SCENE = "dijk2003-office-furnished"
#: a receiver that hears the table (its top and sides): every move of it changes the signature
RX = (2.0, 4.8, 1.3)


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    rec = tmp_path_factory.mktemp("rec") / "furnished.usig"
    assert cli_main(["simulate", SCENE, "--rx", *map(str, RX), "--frames", "2", "--seed", "5",
                     "-o", str(rec)]) == 0
    v = Viewer(load_scene(SCENE), source=ReplaySource(rec, rate_hz=None), source_kind="replay",
               port=free_port(), receiver_m=RX, export_dir=tmp_path_factory.mktemp("figures"))
    v.replay_control(paused=True)
    v.start()
    try:
        assert v.wait_idle(120)
        yield v
    finally:
        v.stop()


@pytest.fixture(scope="module")
def page(browser: Browser, viewer: Viewer) -> Iterator[Page]:
    pg = open_page(browser, viewer)
    try:
        yield pg
    finally:
        pg.close()


def outline_mask(viewer: Viewer, name: str, shape: tuple[int, int]) -> np.ndarray:
    """Pixels inside the projected bounding rectangle of obstacle ``name``'s vertices."""
    assert viewer.server is not None and viewer.obstacle_layer is not None
    cam = list(viewer.server.get_clients().values())[0].camera
    ob = viewer.obstacle_layer.obstacles[name]
    v, _ = obstacle_mesh(ob)
    px = project(cam, v, shape[1], shape[0])
    lo = np.floor(px.min(axis=0)).astype(int)
    hi = np.ceil(px.max(axis=0)).astype(int)
    mask = np.zeros(shape, dtype=bool)
    mask[max(lo[1], 0):max(hi[1], 0), max(lo[0], 0):max(hi[0], 0)] = True
    return mask


def test_obstacle_meshes_are_drawn_with_labels(page: Page, viewer: Viewer) -> None:
    layer = viewer.obstacle_layer
    assert layer is not None
    scene = viewer.scene
    assert sorted(layer.h_meshes) == sorted(o.name for o in scene.obstacles)
    for ob in scene.obstacles:
        h = layer.h_meshes[ob.name]
        v, _ = obstacle_mesh(ob)
        # the mesh's vertices about its node's position are the obstacle's own
        np.testing.assert_allclose(np.asarray(h.vertices) + np.asarray(h.position), v,
                                   atol=1e-6)
        assert h.visible and h.opacity is not None and 0 < h.opacity < 1
        assert layer.h_labels[ob.name].text == ob.name
    # in the page: each obstacle's pixels change when the meshes are hidden
    shown = canvas_pixels(page).astype(int)
    for h in layer.h_meshes.values():
        h.visible = False
    try:
        time.sleep(1.5)
        hidden = canvas_pixels(page).astype(int)
    finally:
        for h in layer.h_meshes.values():
            h.visible = True
        time.sleep(1.0)
    changed = np.abs(shown - hidden).sum(axis=2) > 30
    for ob in scene.obstacles:
        inside = outline_mask(viewer, ob.name, changed.shape)
        assert inside.any(), f"{ob.name} is off screen"
        n_in = int((changed & inside).sum())
        assert n_in > 50, f"{ob.name}: only {n_in} pixels changed in its outline"
    outside = ~np.any([outline_mask(viewer, o.name, changed.shape) for o in scene.obstacles],
                      axis=0)
    # the labels (above each obstacle) may change a few pixels outside the outlines
    assert (changed & outside).sum() < 0.25 * changed.sum()


def test_blocked_paths_and_obstacle_reflections_are_drawn(viewer: Viewer) -> None:
    layer = viewer.obstacle_layer
    assert layer is not None and viewer.session is not None
    try:
        # beside the shelf it blocks strong paths: they are dashed
        viewer.set_receiver((0.6, 2.4, 0.6))
        assert viewer.wait_idle(60)
        pv = viewer.last_pose
        assert pv is not None
        np.testing.assert_allclose(pv.position_m, (0.6, 2.4, 0.6))
        paths = viewer.session.paths(pv.position_m, pv.axis)
        assert layer.last_blocked.size >= 1 and np.all(paths.blocked[layer.last_blocked])
        assert layer.h_blocked.visible
        assert len(layer.h_blocked.points) > 2 * layer.last_blocked.size  # dashes
        # over the table its top reflection is among the strongest: drawn in its colour
        viewer.set_receiver((2.0, 3.9, 1.0))
        assert viewer.wait_idle(60)
        pv = viewer.last_pose
        assert pv is not None and layer.last_reflections.size >= 1
        assert layer.h_reflections.visible
        names = [pv.arrivals.obstacle_names[i] for i in pv.arrivals.obstacle[layer.last_reflections]]
        assert "table" in names
        np.testing.assert_array_equal(np.asarray(layer.h_reflections.colors)[0, 0],
                                      OBSTACLE_RAY_RGB)
    finally:
        viewer.set_receiver(RX)
        assert viewer.wait_idle(60)


def pick_in_page(page: Page, name: str) -> None:
    """Choose ``name`` in the "move obstacle" dropdown of the page (a Mantine select)."""
    field = page.locator("label", has_text="move obstacle").locator("xpath=following::input[1]")
    field.click()
    page.get_by_role("option", name=name, exact=True).click()


def test_dragging_the_table_moves_it_and_the_prediction_follows(page: Page,
                                                                 viewer: Viewer) -> None:
    layer = viewer.obstacle_layer
    assert layer is not None and viewer.session is not None
    pick_in_page(page, "table")
    assert wait_for(lambda: layer.picked == "table" and layer.h_gizmo.visible, 10)
    before = viewer.last_pose
    assert before is not None
    start = np.asarray(layer.h_gizmo.position, float).copy()
    table0 = viewer.session.scene.obstacles[0]
    moved = False
    for axis in (np.array([-1.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0]),
                 np.array([0.0, 0.0, 1.0])):
        mouse_drag(page, viewer, start, axis, 0.3)
        if wait_for(lambda: not np.allclose(layer.h_gizmo.position, start, atol=1e-3), 3.0):
            moved = True
            break
    assert moved, "a mouse drag on the table's gizmo did not move it"
    assert viewer.wait_idle(120)
    delta = layer.offset["table"]
    assert np.linalg.norm(delta) > 0.05
    # the mesh, the model's scene and the prediction followed
    np.testing.assert_allclose(layer.h_meshes["table"].position,
                               layer.center0["table"] + delta, atol=1e-9)
    table = next(o for o in viewer.session.scene.obstacles if o.name == "table")
    np.testing.assert_allclose(np.subtract(table.min_m, table0.min_m), delta, atol=1e-9)
    after = viewer.last_pose
    assert after is not None
    np.testing.assert_allclose(after.position_m, before.position_m)  # the receiver stayed
    assert not np.allclose(after.predicted.values, before.predicted.values), \
        "the predicted signature did not change when the table moved"
    # the other obstacles did not move
    for o0, o1 in zip(viewer.scene.obstacles[1:], viewer.session.scene.obstacles[1:],
                      strict=True):
        assert o0.min_m == o1.min_m and o0.max_m == o1.max_m
    pick_in_page(page, NO_SELECTION)
    assert wait_for(lambda: layer.picked is None and not layer.h_gizmo.visible, 10)


def test_a_click_on_an_obstacle_picks_it(page: Page, viewer: Viewer) -> None:
    layer = viewer.obstacle_layer
    assert layer is not None and viewer.server is not None
    cam = list(viewer.server.get_clients().values())[0].camera
    box = page.locator(CANVAS).first.bounding_box()
    assert box is not None
    ob = layer.obstacles["cabinet"]
    # low on its face towards the camera (x = max x): off its label (at the top) and off the
    # receiver gizmo's x arrow (which crosses the cabinet's upper half on screen)
    at = np.array([ob.max_m[0], 0.5 * (ob.min_m[1] + ob.max_m[1]), 0.15 * ob.max_m[2]])
    px = project(cam, at[None, :], box["width"], box["height"])[0]
    rx = np.asarray(viewer.h_receiver.position, float).copy()
    # the LoS sphere is clickable too (it moves the receiver) and lies in front of every
    # obstacle from the default camera: out of the way for this click
    viewer.h_sphere.visible = False
    try:
        time.sleep(1.0)
        page.mouse.click(box["x"] + px[0], box["y"] + px[1])
        assert wait_for(lambda: layer.picked == "cabinet" and layer.h_gizmo.visible, 10)
    finally:
        viewer.h_sphere.visible = True
    assert layer.g_pick.value == "cabinet"
    np.testing.assert_allclose(viewer.h_receiver.position, rx)
    np.testing.assert_allclose(layer.h_gizmo.position,
                               layer.center0["cabinet"] + layer.offset["cabinet"])
    pick_in_page(page, NO_SELECTION)
    assert wait_for(lambda: layer.picked is None, 10)


def test_a_drag_cannot_push_the_table_out_of_the_room(page: Page, viewer: Viewer,
                                                      tmp_path: Path) -> None:
    layer = viewer.obstacle_layer
    assert layer is not None
    layer.move("table", (0.0, 0.0, 0.0))  # back where the scene file has it (the last test
    assert viewer.wait_idle(120)  # moved it), whichever way that drag went
    pick_in_page(page, "table")
    assert wait_for(lambda: layer.h_gizmo.visible, 10)
    start = np.asarray(layer.h_gizmo.position, float).copy()
    np.testing.assert_allclose(start, layer.center0["table"])
    for grab in (0.75, 0.55, 0.9, 0.4):  # where on the arrow: one spot may be under a label
        mouse_drag(page, viewer, start, np.array([1.0, 0.0, 0.0]), 5.0, grab=grab, steps=20)
        if wait_for(lambda: float(layer.h_gizmo.position[0]) > start[0] + 0.1, 10.0):
            break
    else:
        pytest.fail("no mouse drag on the table gizmo's x arrow moved it")
    assert viewer.wait_idle(120)
    table = layer.obstacles["table"]
    hi_x = table.max_m[0] + layer.offset["table"][0]
    assert hi_x == pytest.approx(viewer.room_size[0], abs=1e-9)  # at the wall, not past it
    assert float(layer.h_gizmo.position[0]) == pytest.approx(
        layer.center0["table"][0] + layer.offset["table"][0], abs=1e-9)  # snapped back
    page.screenshot(path=str(tmp_path / "obstacles.png"))
    pick_in_page(page, NO_SELECTION)
