"""The viewer without a browser: its scene handles hold the right geometry.

A recording made with ``workbench simulate`` is replayed into a viewer on a free
loopback port; the handles are checked after start-up and after a capture was
located.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from workbench.app import state
from workbench.app.panels import match_map_image
from workbench.app.viewer import Viewer
from workbench.capture import ReplaySource
from workbench.cli import main as cli_main
from workbench.scene import Scene, load_scene

RX = (2.6, 1.7, 1.27)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "office.usig"
    rc = cli_main(["simulate", "dijk2003-office", "--rx", *map(str, RX), "--frames", "3",
                   "--seed", "1", "-o", str(path)])
    assert rc == 0 and path.exists()
    return path


@pytest.fixture()
def viewer(recording: Path) -> Iterator[Viewer]:
    scene = load_scene("dijk2003-office")
    src = ReplaySource(recording, rate_hz=None)
    # no browser here: locate without one (the default waits for a browser)
    v = Viewer(scene, source=src, source_kind="replay", port=free_port(), receiver_m=RX,
               require_client=False)
    v.replay_control(paused=True)  # nothing arrives until the test steps
    v.start()
    try:
        assert v.wait_idle(60)
        yield v
    finally:
        v.stop()


def wait_for(cond: object, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if callable(cond) and cond():
            return True
        time.sleep(0.05)
    return False


def test_handles_after_start_up(viewer: Viewer) -> None:
    scene: Scene = viewer.scene
    size = np.asarray(scene.room.size_m)
    base = np.asarray(scene.base_position_m)
    assert viewer.url.startswith("http://127.0.0.1:")
    np.testing.assert_allclose(viewer.h_room.points, state.room_edges(size), atol=1e-6)
    fv, _ = state.floor_quad(size)
    np.testing.assert_allclose(viewer.h_floor.vertices, fv, atol=1e-6)
    np.testing.assert_allclose(viewer.h_base.position, base)
    np.testing.assert_allclose(viewer.h_receiver.position, RX)
    # the LoS sphere before any capture: through the receiver, inside the room
    v, f = viewer.sphere_mesh
    assert f.shape[0] > 100 and viewer.h_sphere.visible
    assert viewer.h_sphere.glb_data[:4] == b"glTF"
    r = np.linalg.norm(v[np.unique(f)] - base, axis=1)
    d_rx = np.linalg.norm(np.asarray(RX) - base)
    assert np.all(r <= d_rx + 1e-6) and np.all(r >= 0.99 * d_rx)
    # image sources: the visible classes hold the arrivals selected for display, but
    # order 0 (the base station itself, drawn as its box)
    pv = viewer.last_pose
    assert pv is not None and viewer.pose_updates >= 1
    shown = sum(len(h.points) for h in viewer.h_images if h.visible)
    mask = state.select_arrivals(pv.arrivals.distance_m, pv.arrivals.order,
                                 max_distance_m=10.0, max_order=3) & (pv.arrivals.order > 0)
    assert shown == int(mask.sum()) > 1
    np.testing.assert_allclose(
        sorted(np.linalg.norm(np.concatenate([h.points for h in viewer.h_images if h.visible])
                              - np.asarray(RX), axis=1)),
        sorted(pv.arrivals.distance_m[mask]), rtol=1e-5)
    # paths: the first starts at the base station, every path ends at the receiver
    segs = viewer.h_paths.points
    assert segs.shape[1:] == (2, 3) and len(segs) >= 6
    ends = np.isclose(segs[:, 1], np.asarray(RX), atol=1e-5).all(axis=1)
    assert ends.sum() == 6
    # the signature plot: distance axis and two curves of one length
    data = viewer.panels.g_plot.data if viewer.panels is not None else ()
    assert len(data) == 3 and len(data[0]) > 100 and len(data[0]) == len(data[2])
    assert np.all(np.diff(data[0]) > 0)


def test_drag_updates_the_prediction(viewer: Viewer) -> None:
    before = viewer.last_pose
    assert before is not None
    viewer.set_receiver([1.5, 3.0, 1.0])
    assert viewer.wait_idle(30)
    after = viewer.last_pose
    assert after is not None and after is not before
    np.testing.assert_allclose(after.position_m, [1.5, 3.0, 1.0])
    assert not np.allclose(after.predicted.values, before.predicted.values)
    # a model change (temperature) re-runs the prediction with the new sound speed
    assert viewer.session is not None and viewer.panels is not None
    c0 = viewer.session.chain.speed_m_s
    viewer.panels.g_temp.value = "35"
    assert wait_for(lambda: viewer.session is not None
                    and viewer.session.chain.speed_m_s > c0 + 5)
    assert viewer.wait_idle(30)


def test_handles_after_a_capture(viewer: Viewer) -> None:
    viewer.replay_control(step=True)
    assert wait_for(lambda: viewer.captures_shown >= 1 or len(viewer.errors) > 1)
    assert viewer.wait_idle(60)
    assert viewer.captures_shown >= 1, viewer.errors
    cv = viewer.last_capture
    assert cv is not None and cv.truth_m is not None
    np.testing.assert_allclose(cv.truth_m, RX, atol=1e-6)
    res = cv.result
    assert res.status in ("ok", "ambiguous", "no_los", "bad_capture")
    if res.d_los_m is not None:
        base = np.asarray(viewer.scene.base_position_m)
        v, f = viewer.sphere_mesh
        r = np.linalg.norm(v[np.unique(f)] - base, axis=1)
        assert np.all(r <= res.d_los_m + 1e-6) and np.all(r >= 0.99 * res.d_los_m)
        assert viewer.sphere_values is not None
        assert np.isfinite(viewer.sphere_values).mean() > 0.5  # painted by the candidates
    if res.position_m is not None:
        assert viewer.h_estimate.visible
        np.testing.assert_allclose(viewer.h_estimate.position, res.position_m, atol=1e-6)
    assert viewer.h_truth.visible
    np.testing.assert_allclose(viewer.h_truth.position, RX, atol=1e-6)
    # the plot now carries the measured signature, and the pose has a match value
    pv = viewer.last_pose
    assert pv is not None and pv.score is not None and np.isfinite(pv.score)
    data = viewer.panels.g_plot.data if viewer.panels is not None else ()
    assert np.any(np.asarray(data[1]) != 0)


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
