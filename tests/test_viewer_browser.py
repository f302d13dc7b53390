"""The viewer in a real browser: Debian's Chromium driven by Playwright, headless.

Needs ``/usr/bin/chromium`` (``apt-get install -y chromium``) and the Python
packages ``playwright`` and ``pillow``. They are not optional: without them this
test fails, it is never skipped. WebGL runs through SwiftShader (software), so
the viewer's environment map and shadows are off.

The screenshot goes to the test's temporary folder; with
``WORKBENCH_UPDATE_SCREENSHOT=1`` it also replaces the shipped
``assets/screenshot.png`` (on purpose only: a test run leaves the tree clean).
"""

from __future__ import annotations

import hashlib
import io
import os
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Browser, Page, sync_playwright

from workbench.app import state
from workbench.app.viewer import GIZMO_SCALE_PX, Viewer
from workbench.capture import ReplaySource
from workbench.cli import main as cli_main
from workbench.scene import load_scene

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]
CANVAS = 'canvas[data-engine^="three.js"]'
SCREENSHOT = Path(__file__).resolve().parents[1] / "assets" / "screenshot.png"
RX = (2.6, 1.7, 1.27)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(cond: Callable[[], bool], timeout: float = 60.0, every: float = 0.1) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(every)
    return False


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    assert Path(CHROMIUM).exists(), f"{CHROMIUM} is missing: apt-get install -y chromium"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    rec = tmp_path_factory.mktemp("rec") / "office.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", *map(str, RX), "--frames", "3",
                     "--seed", "1", "-o", str(rec)]) == 0
    v = Viewer(load_scene("dijk2003-office"), source=ReplaySource(rec, rate_hz=None),
               source_kind="replay", port=free_port(), receiver_m=RX)
    v.replay_control(paused=True)
    v.start()
    try:
        assert v.wait_idle(60)
        yield v
    finally:
        v.stop()


def canvas_pixels(page: Page) -> np.ndarray:
    """The canvas as RGB. A page screenshot clipped to the canvas: an element screenshot
    waits for the element to be 'stable' over two frames, which a software renderer busy
    with a live source may not give within its timeout."""
    box = page.locator(CANVAS).first.bounding_box(timeout=60_000)
    assert box is not None
    png = page.screenshot(clip=box, timeout=60_000)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def not_blank(img: np.ndarray) -> bool:
    flat = img.reshape(-1, 3)
    return bool(np.any(flat != flat[0]))


def project(cam: Any, points: np.ndarray, width: float, height: float) -> np.ndarray:
    """Pixel coordinates of world points for viser's camera (OpenCV frame, vertical fov)."""
    r = _quat_matrix(np.asarray(cam.wxyz, float))
    p_cam = (np.atleast_2d(points) - np.asarray(cam.position, float)) @ r
    f = 0.5 * height / np.tan(0.5 * float(cam.fov))
    return np.stack([width / 2 + f * p_cam[:, 0] / p_cam[:, 2],
                     height / 2 + f * p_cam[:, 1] / p_cam[:, 2]], axis=1)


def gizmo_length_m(cam: Any, origin: np.ndarray, height: float) -> float:
    """World length of a gizmo arrow at ``origin``: its scale is in pixels (``fixed``)."""
    r = _quat_matrix(np.asarray(cam.wxyz, float))
    z = float(((np.asarray(origin, float) - np.asarray(cam.position, float)) @ r)[2])
    f = 0.5 * height / np.tan(0.5 * float(cam.fov))
    return GIZMO_SCALE_PX * z / f


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def drag_gizmo(page: Page, viewer: Viewer) -> bool:
    """Drag the receiver gizmo with the mouse; True if the server saw the receiver move."""
    assert viewer.server is not None
    clients = list(viewer.server.get_clients().values())
    assert clients, "no browser connected"
    cam = clients[0].camera
    box = page.locator(CANVAS).first.bounding_box()
    assert box is not None
    start = np.asarray(viewer.h_receiver.position, float).copy()
    scale = gizmo_length_m(cam, start, box["height"])
    for axis in np.eye(3):
        for frac in (0.75, 0.55, 0.9, 0.4):
            a, b = project(cam, np.stack([start + frac * scale * axis,
                                          start + (frac + 0.5) * scale * axis]),
                           box["width"], box["height"])
            x0, y0 = box["x"] + a[0], box["y"] + a[1]
            dx, dy = b - a
            page.mouse.move(x0, y0)
            page.mouse.down()
            page.mouse.move(x0 + dx * 0.5, y0 + dy * 0.5, steps=6)
            page.mouse.move(x0 + dx, y0 + dy, steps=6)
            page.mouse.up()
            if wait_for(lambda: not np.allclose(viewer.h_receiver.position, start, atol=1e-3),
                        timeout=1.5):
                return True
    return False


def model_field(page: Page, label: str) -> Any:
    """A text field of the GUI by its label (viser's text inputs are not linked to it)."""
    return page.locator("label", has_text=label).locator("xpath=following::input[1]")


def test_viewer_in_chromium(browser: Browser, viewer: Viewer, tmp_path: Path) -> None:
    shipped = SCREENSHOT.read_bytes() if SCREENSHOT.exists() else b""
    page = browser.new_page(viewport={"width": 1400, "height": 850})
    page.goto(viewer.url)
    page.wait_for_selector(CANVAS, timeout=60_000)
    assert wait_for(lambda: not_blank(canvas_pixels(page)), timeout=60, every=0.5), \
        "the three.js canvas stayed blank"
    assert wait_for(lambda: len(viewer.server.get_clients()) > 0 if viewer.server else False)

    # the scene on the server: room, sphere, image sources, paths; the GUI in the page
    size = np.asarray(viewer.scene.room.size_m)
    np.testing.assert_allclose(viewer.h_room.points, state.room_edges(size), atol=1e-6)
    assert viewer.h_sphere.visible and len(viewer.sphere_mesh[1]) > 100
    assert any(h.visible for h in viewer.h_images)
    page.wait_for_selector(".uplot", timeout=30_000)
    assert page.get_by_text("signature (compensated envelope").count() >= 1
    for tab in ("Receiver", "Match map", "Source", "Model", "Display"):
        assert page.get_by_role("tab", name=tab).count() == 1

    # a capture arrives (replay step): the match map is painted on the sphere
    viewer.replay_control(step=True)
    assert wait_for(lambda: viewer.captures_shown >= 1 or len(viewer.errors) > 1, 90)
    assert viewer.wait_idle(60)
    assert viewer.captures_shown >= 1, viewer.errors
    assert viewer.sphere_values is not None and np.isfinite(viewer.sphere_values).any()
    page.get_by_role("tab", name="Match map").click()
    # the flat (theta, phi) map, with its colour bar, is an image in the GUI panel
    assert wait_for(lambda: page.locator("img:visible").count() >= 1, 30)
    assert page.get_by_text("colour scale").count() >= 1

    # a GUI control: the model's air temperature, typed into the Model tab
    assert viewer.session is not None and viewer.panels is not None
    c0 = viewer.session.chain.speed_m_s
    page.get_by_role("tab", name="Model").click()
    field = model_field(page, "air temperature (C)")
    field.fill("35")
    field.press("Enter")
    assert wait_for(lambda: viewer.panels is not None and viewer.panels.g_temp.value == "35",
                    30), "the temperature typed in the browser did not reach the server"
    assert wait_for(lambda: viewer.session is not None
                    and viewer.session.chain.speed_m_s > c0 + 5, 60)
    assert viewer.wait_idle(60)
    # and back: the capture was simulated at the scene's temperature, so the model
    # (and the screenshot) should use it again
    t_scene = viewer.scene.air.temperature_c
    field.fill(f"{t_scene:g}")
    field.press("Enter")
    assert wait_for(lambda: viewer.session is not None
                    and abs(viewer.session.chain.speed_m_s - c0) < 1e-6, 60)
    assert viewer.wait_idle(60)

    # drag the receiver gizmo: the predicted signature follows
    page.get_by_role("tab", name="Receiver").click()
    before = viewer.last_pose
    assert before is not None
    updates = viewer.pose_updates
    dragged = drag_gizmo(page, viewer)
    if not dragged:  # the same code path a drag's callback takes
        pytest.fail("a mouse drag on the receiver gizmo did not move the receiver")
    assert wait_for(lambda: viewer.pose_updates > updates, 30)
    assert viewer.wait_idle(60)
    after = viewer.last_pose
    assert after is not None and not np.allclose(after.position_m, before.position_m)
    assert not np.allclose(after.predicted.values, before.predicted.values)
    np.testing.assert_allclose(after.position_m, viewer.h_receiver.position, atol=1e-6)

    # viser's notice that WebGL runs in software (SwiftShader here) would cover the
    # README screenshot: close it
    close = page.locator("#webgl-software-rendering .mantine-Notification-closeButton")
    if close.count():
        close.first.click()
    time.sleep(1.0)  # let the last handle updates render
    shot = tmp_path / "screenshot.png"
    page.screenshot(path=str(shot))
    assert not_blank(np.asarray(Image.open(shot).convert("RGB")))
    page.close()
    if os.environ.get("WORKBENCH_UPDATE_SCREENSHOT") == "1":
        SCREENSHOT.parent.mkdir(exist_ok=True)
        SCREENSHOT.write_bytes(shot.read_bytes())
    else:  # regression (issue 14 item 14): the test run rewrote the tracked file
        now = SCREENSHOT.read_bytes() if SCREENSHOT.exists() else b""
        assert hashlib.sha256(now).digest() == hashlib.sha256(shipped).digest()
