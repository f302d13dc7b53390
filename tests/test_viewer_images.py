"""The viewer's map images are sent to the browser only when their pixels change.

A browser keeps the decoded bitmap of every image it showed, up to a cache of about
500 MB (benchmarks/results/browser_memory.txt), so an unchanged map must not be sent
again (app/images.py). A real viser server, no browser: what would be sent is what
the handle is assigned.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import viser

from workbench.app.images import ImageSlot
from workbench.app.panels import match_map_image
from workbench.app.viewer import Viewer
from workbench.capture import ReplaySource
from workbench.cli import main as cli_main
from workbench.scene import load_scene

RX = (2.6, 1.7, 1.27)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(cond: object, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if callable(cond) and cond():
            return True
        time.sleep(0.05)
    return False


def test_an_image_slot_assigns_only_new_pixels() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        first = np.full((33, 40, 3), 150, np.uint8)
        h = server.gui.add_image(first, format="png")
        slot = ImageSlot(h)
        data0 = h._data  # the encoded PNG the page has
        same = first.copy()
        assert not slot.show(same)  # equal pixels, another array: not sent
        assert h.image is first and h._data is data0
        other = first.copy()
        other[5, 7] = (0, 0, 0)  # one pixel differs
        assert slot.show(other)
        np.testing.assert_array_equal(h.image, other)
        assert h._data != data0
        other[5, 7] = (1, 2, 3)  # the caller changes its array afterwards ...
        assert slot.show(other)  # ... and it is new pixels again (the slot kept a copy)
        assert not slot.show(other.copy())
        bigger = np.full((34, 40, 3), 150, np.uint8)
        assert slot.show(bigger)  # another shape
        assert (slot.sent, slot.skipped) == (3, 2)
    finally:
        server.stop()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "office.usig"
    rc = cli_main(["simulate", "dijk2003-office", "--rx", *map(str, RX), "--frames", "2",
                   "--seed", "3", "-o", str(path)])
    assert rc == 0 and path.exists()
    return path


@pytest.fixture()
def viewer(recording: Path) -> Iterator[Viewer]:
    scene = load_scene("dijk2003-office")
    src = ReplaySource(recording, rate_hz=None)
    v = Viewer(scene, source=src, source_kind="replay", port=free_port(), receiver_m=RX,
               require_client=False)
    v.replay_control(paused=True)
    v.start()
    try:
        assert v.wait_idle(60)
        yield v
    finally:
        v.stop()


def test_the_viewer_does_not_resend_an_unchanged_match_map(viewer: Viewer) -> None:
    """A repaint of the same capture draws the same map: it is not sent again; a new
    colour scale is new pixels and is sent."""
    assert viewer.panels is not None and viewer.session is not None
    slot = viewer.panels.heatmap
    viewer.replay_control(step=True)
    assert wait_for(lambda: viewer.captures_shown >= 1 or bool(viewer.errors))
    assert viewer.wait_idle(60) and viewer.errors == []
    cv = viewer.last_capture
    assert cv is not None and cv.result.theta.size  # a full search: a map
    assert viewer.figures is not None and viewer.figures.drawn.get("match map", 0) == 1
    assert slot.sent == 1 and slot.skipped == 0
    shown = viewer.panels.g_heatmap.image
    data = viewer.panels.g_heatmap._data
    step = float(viewer.session.options.grid_step_rad or 0.017)
    want, *_ = match_map_image(cv, scale=viewer.panels.colour_scale(), step_rad=step,
                               center=np.asarray(viewer.scene.base_position_m, float))
    assert want is not None
    np.testing.assert_array_equal(shown, want)  # the capture's map is the one shown

    viewer.request_repaint()  # the same capture drawn again: the same pixels
    assert wait_for(lambda: viewer.figures is not None
                    and viewer.figures.drawn.get("match map", 0) >= 2)
    assert viewer.wait_idle(60) and viewer.errors == []
    assert slot.sent == 1 and slot.skipped == 1
    assert viewer.panels.g_heatmap.image is shown and viewer.panels.g_heatmap._data is data

    other = next(s for s in viewer.panels.g_scale.options if s != viewer.panels.colour_scale())
    viewer.panels.g_scale.value = other  # another colour scale: another picture
    assert wait_for(lambda: slot.sent >= 2)
    assert viewer.wait_idle(60) and viewer.errors == []
    assert slot.sent == 2
    assert not np.array_equal(viewer.panels.g_heatmap.image, shown)
