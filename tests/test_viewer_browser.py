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
from playwright.sync_api import Browser, Page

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


def open_page(browser: Browser, viewer: Viewer, *, height: int = 850) -> Page:
    """A page on the viewer: its canvas drawn, the client connected, the software-rendering
    notice closed (the ``browser`` fixture is in conftest.py)."""
    pg = browser.new_page(viewport={"width": 1400, "height": height})
    pg.goto(viewer.url)
    pg.wait_for_selector(CANVAS, timeout=60_000)
    assert wait_for(lambda: not_blank(canvas_pixels(pg)), timeout=60, every=0.5)
    assert wait_for(lambda: viewer.clients > 0)
    close = pg.locator("#webgl-software-rendering .mantine-Notification-closeButton")
    if close.count():
        close.first.click()
    time.sleep(1.0)
    return pg


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    rec = tmp_path_factory.mktemp("rec") / "office.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", *map(str, RX), "--frames", "3",
                     "--seed", "1", "-o", str(rec)]) == 0
    v = Viewer(load_scene("dijk2003-office"), source=ReplaySource(rec, rate_hz=None),
               source_kind="replay", port=free_port(), receiver_m=RX,
               export_dir=tmp_path_factory.mktemp("figures"))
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


def set_camera(viewer: Viewer, position: Any, look_at: Any) -> Any:
    assert viewer.server is not None
    client = list(viewer.server.get_clients().values())[0]
    client.camera.position = tuple(np.asarray(position, float))
    client.camera.look_at = tuple(np.asarray(look_at, float))
    assert wait_for(lambda: np.allclose(client.camera.position, position, atol=1e-3), 20)
    time.sleep(1.5)  # rendered
    return client.camera


def legend_palette(page: Page, viewer: Viewer, cam: Any, n: int = 64) -> np.ndarray:
    """(n, 3) the colours of the 3D colour legend as rendered, low to high."""
    img = canvas_pixels(page).astype(int)
    h, w = img.shape[:2]
    c = viewer.legend_center
    half = 0.5 * viewer.legend_width_m * 0.94
    ax = viewer.legend_axis
    ends = project(cam, np.stack([c - half * ax, c + half * ax]), w, h)
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.rint(ends[0] + t * (ends[1] - ends[0])).astype(int)
    return img[pts[:, 1], pts[:, 0]]


def sphere_pixels(page: Page, viewer: Viewer, cam: Any) -> tuple[np.ndarray, np.ndarray]:
    """The front-most sphere vertices on screen: (pixel colours (M, 3), their values (M,))."""
    img = canvas_pixels(page).astype(int)
    v, _ = viewer.sphere_mesh
    values = viewer.sphere_values
    assert values is not None
    h, w = img.shape[:2]
    px = project(cam, v, w, h)
    r = _quat_matrix(np.asarray(cam.wxyz, float))
    depth = ((v - np.asarray(cam.position, float)) @ r)[:, 2]
    ok = (depth > 0.05) & (px[:, 0] >= 2) & (px[:, 0] < w - 2) & (px[:, 1] >= 2) & \
        (px[:, 1] < h - 2)
    cell = 20
    best: dict[tuple[int, int], int] = {}
    for i in np.flatnonzero(ok):  # the front-most vertex of each 20 px cell
        key = (int(px[i, 0]) // cell, int(px[i, 1]) // cell)
        if key not in best or depth[i] < depth[best[key]]:
            best[key] = i
    idx = np.array(sorted(best.values()))
    # not at the outline, where a pixel blends with the background behind the sphere
    fg = img.sum(axis=2) < 720
    inner = fg.copy()
    for dy in (-3, 0, 3):
        for dx in (-3, 0, 3):
            inner &= np.roll(np.roll(fg, dy, axis=0), dx, axis=1)
    idx = idx[np.isfinite(values[idx]) & inner[px[idx, 1].astype(int), px[idx, 0].astype(int)]]
    assert idx.size > 50, "the sphere is not on screen"
    return img[px[idx, 1].astype(int), px[idx, 0].astype(int)], values[idx]


def test_sphere_colours_labels_match_map_and_export(browser: Browser, viewer: Viewer) -> None:
    """Issue 14 items 5, 9, 10 and 16 in the browser: the LoS sphere shows the colours
    of its legend from every angle (it rendered as yellow and black blotches: doubled
    reversed triangles z-fought and the default material was fully metallic); the 3D
    view has labels; the match map fits the panel; the figures can be exported."""
    page = browser.new_page(viewport={"width": 1400, "height": 850})
    page.goto(viewer.url)
    page.wait_for_selector(CANVAS, timeout=60_000)
    assert wait_for(lambda: viewer.clients > 0)
    if viewer.captures_shown == 0:
        viewer.replay_control(step=True)
    assert wait_for(lambda: viewer.captures_shown >= 1, 90)
    assert viewer.wait_idle(60)
    assert viewer.sphere_values is not None and np.isfinite(viewer.sphere_values).mean() > 0.5
    # labels of the room, the base station and the modes (drawn in WebGL, not in the DOM:
    # checked on their handles; the screenshot shows them)
    size = viewer.room_size
    texts = {k: h.text for k, h in {**viewer.h_labels, **viewer.h_mode_labels}.items()
             if h.visible}
    assert texts["x"] == f"x = {size[0]:.2f} m" and texts["y"] == f"y = {size[1]:.2f} m"
    assert texts["z"] == f"z = {size[2]:.2f} m" and texts["base"] == "base station"
    assert texts["estimate"] == "estimate" and texts["truth"] == "truth"
    assert viewer.h_legend.visible and viewer.h_legend_labels["high"].text == "best"

    # the sphere alone (labels are drawn over everything), from three angles: every pixel
    # of it has a colour of the 3D legend as the same renderer draws it; at the default
    # camera also the legend's colour for the vertex's value. (From the cameras set from
    # the server, the projection here does not line up with the render closely enough
    # to name each pixel's vertex: there only "a legend colour, never black" is checked.)
    others = [*viewer.h_images, viewer.h_paths, viewer.h_receiver, viewer.h_receiver_body,
              viewer.h_room, viewer.h_axes, viewer.h_base, viewer.h_base_axis,
              viewer.h_estimate, viewer.h_truth, viewer.h_error, viewer.h_alternatives,
              *viewer.h_labels.values(), *viewer.h_mode_labels.values(),
              *viewer.h_legend_labels.values()]
    shown = [h.visible for h in others]
    for h in others:
        h.visible = False
    try:
        base = np.asarray(viewer.scene.base_position_m)
        rx = np.asarray(viewer.last_capture.result.position_m)  # type: ignore[union-attr]
        default = (size * [2.2, -0.6, 2.0], size * 0.5)
        palette = legend_palette(page, viewer, set_camera(viewer, *default))
        assert np.ptp(palette.sum(axis=1)) > 200  # the bar runs dark to bright
        lo, hi = viewer.sphere_range
        views = [default,
                 (rx + [1.2, -1.0, 0.6], rx),  # zoomed in, outside the sphere
                 (base + [0.4, 0.8, -0.9], rx)]  # inside the sphere: its back faces
        for position, look in views:
            got, values = sphere_pixels(page, viewer, set_camera(viewer, position, look))
            d = np.abs(got[:, None, :] - palette[None, :, :]).max(axis=2)  # (M, 64)
            nearest = d.min(axis=1)
            place = d.argmin(axis=1) / (len(palette) - 1)
            t = np.clip((values - lo) / (hi - lo), 0, 1)
            off_palette = float(np.mean(nearest > 30))
            assert off_palette < 0.1, (position, off_palette)  # no black, no blotches
            if position is default[0]:  # (see below)
                assert np.median(np.abs(place - t)) < 0.1, (position, np.abs(place - t))
    finally:
        for h, vis in zip(others, shown, strict=True):
            h.visible = vis

    # the match map fits the panel
    assert viewer.panels is not None
    page.get_by_role("tab", name="Match map").click()
    img = viewer.panels.g_heatmap.image
    assert img is not None and img.shape[0] <= 400 and img.shape[1] <= 420
    panel = page.get_by_role("tab", name="Match map").bounding_box()
    assert panel is not None
    shown_img = page.locator("img:visible").first
    box = shown_img.bounding_box()
    assert box is not None and box["height"] < 0.6 * 850 and box["width"] < 450

    # export: the button writes both PNGs to the export folder
    before = len(viewer.exported)
    page.get_by_role("button", name="export figures (PNG)").click()
    assert wait_for(lambda: len(viewer.exported) >= before + 2, 60)
    for p in viewer.exported[before:]:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    names = sorted(p.name for p in viewer.exported[before:])
    assert names[0].startswith("match-map-capture") and names[1].startswith("signature-capture")
    page.close()
