"""The default ``workbench view`` (the built-in emulator) in Chromium, with real mouse input.

Regressions of issue 14: drags on the receiver's gizmo moved the emulated device
or tilted the receiver (item 3); a drag left the room (item 4); the error banner
never cleared (item 6); bad model values were applied or mangled (item 7). The
viewer is made exactly as ``workbench view`` makes it (``build_viewer``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Browser, Page
from playwright.sync_api import Error as PlaywrightError
from test_viewer_browser import (
    CANVAS,
    free_port,
    gizmo_length_m,
    model_field,
    open_page,
    project,
    wait_for,
)

from workbench.app.panels import REVERT_AFTER_S
from workbench.app.viewer import Viewer
from workbench.cli import build_parser
from workbench.commands.view import build_viewer


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    # --rx holds the emulated device still (by default it walks: test_viewer_tracking.py),
    # so that "the drag did not move the device" means something
    args = build_parser().parse_args(["view", "--rx", "2.6", "1.7", "1.27", "--port",
                                      str(free_port()), "--export-dir",
                                      str(tmp_path_factory.mktemp("figures"))])
    v = build_viewer(args)
    assert v.source_kind == "emulator"
    v.start()
    try:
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


def fast_idle(viewer: Viewer) -> bool:
    """The fast runner (poses) is idle; the slow one locates the live captures forever."""
    return viewer.worker is not None and viewer.worker.wait_idle(30)


def device_position(viewer: Viewer) -> np.ndarray:
    return np.asarray(viewer.source.emulator.receiver()[0], float)  # type: ignore[union-attr]


def mouse_drag(page: Page, viewer: Viewer, origin: np.ndarray, axis: np.ndarray,
               metres: float, *, grab: float = 0.75, steps: int = 12) -> None:
    """Press on the gizmo's arrow along +-``axis`` at ``grab`` of its length, move ``metres``
    along ``axis`` slowly."""
    assert viewer.server is not None
    cam = list(viewer.server.get_clients().values())[0].camera
    box = page.locator(CANVAS).first.bounding_box()
    assert box is not None
    length = gizmo_length_m(cam, origin, box["height"])
    arrow = np.abs(axis)  # the arrows point along +x, +y, +z; a drag may go either way
    a, b = project(cam, np.stack([origin + grab * length * arrow,
                                  origin + grab * length * arrow + metres * axis]),
                   box["width"], box["height"])
    x0, y0 = box["x"] + a[0], box["y"] + a[1]
    page.mouse.move(x0, y0)
    page.mouse.down()
    for k in range(1, steps + 1):  # a slow drag, as a hand does it
        page.mouse.move(x0 + (b[0] - a[0]) * k / steps, y0 + (b[1] - a[1]) * k / steps)
        time.sleep(0.03)
    page.mouse.up()


def test_five_of_five_drags_move_the_receiver_and_nothing_else(page: Page,
                                                                viewer: Viewer) -> None:
    """Issue 14 item 3: the receiver's and the device's gizmos sat on one spot; drags moved
    the device or caught a rotation ring. Now the receiver's gizmo is the only one shown
    (translation only), so every drag on its arrows moves the receiver."""
    page.get_by_role("tab", name="Receiver").click()
    axes = [np.array(v, float) for v in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0],
                                         [0, -1, 0])]
    moved = 0
    for axis in axes:
        before = np.asarray(viewer.h_receiver.position, float).copy()
        dev = device_position(viewer)
        mouse_drag(page, viewer, before, axis, 0.3)
        ok = wait_for(lambda b=before, a=axis: float(np.dot(
            np.asarray(viewer.h_receiver.position) - b, a)) > 0.1, timeout=3.0)
        assert fast_idle(viewer)
        np.testing.assert_allclose(device_position(viewer), dev, atol=1e-9)  # not the device
        np.testing.assert_allclose(viewer.h_receiver.wxyz, (1, 0, 0, 0), atol=1e-9)  # no tilt
        np.testing.assert_allclose(viewer.receiver_axis(),
                                   viewer.rest_axis / np.linalg.norm(viewer.rest_axis))
        moved += ok
    assert moved == 5, f"only {moved} of 5 drags moved the receiver"
    # the model followed the last drag
    assert viewer.last_pose is not None
    np.testing.assert_allclose(viewer.last_pose.position_m, viewer.h_receiver.position,
                               atol=1e-6)


def test_a_drag_out_of_the_room_is_clamped_and_the_gizmo_snaps_back(page: Page,
                                                                      viewer: Viewer) -> None:
    """Issue 14 item 4: a drag put the receiver at x = 8.9 m in a 3.73 m room."""
    size = viewer.room_size
    start = np.asarray(viewer.h_receiver.position, float).copy()
    mouse_drag(page, viewer, start, np.array([1.0, 0.0, 0.0]), 6.0, steps=20)
    assert wait_for(lambda: float(viewer.h_receiver.position[0]) > start[0] + 0.1, 3.0)
    assert fast_idle(viewer)
    p = np.asarray(viewer.h_receiver.position, float)
    assert np.all(p > 0) and np.all(p < size), p  # the gizmo itself is back in the room
    assert p[0] == pytest.approx(size[0] - 0.01, abs=1e-6)
    assert viewer.last_pose is not None
    assert np.all(viewer.last_pose.position_m < size)


def test_the_device_gizmo_moves_the_device_when_asked(page: Page, viewer: Viewer) -> None:
    page.get_by_role("tab", name="Source").click()
    box = page.get_by_label("drag the emulated device")
    for _ in range(3):  # under load the first click can land while the tab still renders
        try:
            box.check(timeout=10_000)
            break
        except PlaywrightError:
            time.sleep(1.0)
    else:
        box.check()
    assert wait_for(lambda: viewer.h_device is not None and viewer.h_device.visible, 10)
    assert not viewer.h_receiver.visible
    rx = np.asarray(viewer.h_receiver.position, float).copy()
    dev = device_position(viewer)
    for k in (0, 1):  # along x, then along y
        dev = device_position(viewer)
        for _ in range(3):  # under load a drag can start before the gizmo's arrow is drawn
            mouse_drag(page, viewer, device_position(viewer), np.eye(3)[k], 0.4)
            if wait_for(lambda k=k, d=dev: device_position(viewer)[k] > d[k] + 0.1, 5.0):
                break
        assert device_position(viewer)[k] > dev[k] + 0.1, k
    np.testing.assert_allclose(viewer.h_receiver.position, rx)
    page.get_by_label("drag the emulated device").uncheck()
    assert wait_for(lambda: viewer.h_receiver.visible, 10)


def banner(page: Page) -> str:
    loc = page.locator("text=/\\*?error\\*?/")
    return " ".join(loc.all_inner_texts()) if loc.count() else ""


def test_bad_model_values_are_refused_with_the_scene_message_and_the_banner_clears(
        page: Page, viewer: Viewer) -> None:
    """Issue 14 items 6 and 7: -100 + Enter was applied, "1e9" became 19, "abc" emptied
    the field, and the error banner never cleared."""
    assert viewer.session is not None and viewer.panels is not None
    page.get_by_role("tab", name="Model").click()
    temp = model_field(page, "air temperature (C)")
    hum = model_field(page, "humidity (%)")
    c0 = viewer.session.chain.speed_m_s
    err = viewer.panels.errors

    def typed(field: Any, text: str) -> None:
        # one input event with the whole text (typing key by key applies "-10" on the way
        # to "-100" whenever the machine is slow enough that the keys come 0.6 s apart)
        field.fill(text)
        field.press("Enter")

    for bad, words in (("-100", "must be in [-50.0, 60.0]"), ("1e9", "must be in"),
                       ("abc", "expected a number")):
        typed(temp, bad)
        assert wait_for(lambda w=words: w in err().get("model temperature", ""), 10), err()
        assert wait_for(lambda w=words: page.get_by_text(w, exact=False).count() >= 1,
                        10)  # shown in the page
        assert fast_idle(viewer)
        assert viewer.session.chain.speed_m_s == c0  # the last good value is kept
    # a field left bad is set back to the value in use
    assert wait_for(lambda: temp.input_value() == "20", REVERT_AFTER_S + 10), temp.input_value()
    # a good value is applied and clears the banner
    typed(temp, "30")
    assert wait_for(lambda: "model temperature" not in err(), 10), err()
    assert wait_for(lambda: viewer.session is not None
                    and viewer.session.chain.speed_m_s > c0 + 5, 60)
    assert wait_for(lambda: not page.locator("text=must be in").count(), 10)
    # humidity 150, then 50: the old error goes away (item 6)
    for bad in ("150", "-5"):
        typed(hum, bad)
        assert wait_for(lambda: "must be in [0.0, 100.0]" in err().get("model humidity", ""),
                        10), err()
    typed(hum, "50")
    assert wait_for(lambda: not err(), 10), err()
    assert wait_for(lambda: not viewer.panels.g_error.visible, 10)
    typed(temp, "20")
    assert wait_for(lambda: viewer.session is not None
                    and abs(viewer.session.chain.speed_m_s - c0) < 1e-9, 60)
