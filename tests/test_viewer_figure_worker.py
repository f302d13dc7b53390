"""The viewer's capture path without its figures (app/figure_worker.py, issue 12 item 4).

The 10 Hz soak of the tracking viewer answered 363 of 1200 captures: the capture job
tracked a capture and drew its figures before the next, and the latest-wins runner
replaced the captures that came meanwhile, so the tracker never saw them. Now every
capture is queued and tracked in order, and the figures are drawn on a thread of their
own, the newest capture's, at most once per interval. Captures come through a real pty
(SerialSource, as ``workbench view --serial``) from ``workbench simulate``'s recording.
"""

from __future__ import annotations

import base64
import io
import os
import threading
import time
import tty
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Browser
from test_viewer_browser import open_page, wait_for

from workbench.app.figure_worker import CaptureQueue, FigureWorker
from workbench.app.panels import match_map_image
from workbench.app.session import CaptureView
from workbench.app.viewer import Viewer
from workbench.capture import (
    AnnotationFrame,
    CaptureFrame,
    ReplaySource,
    SerialSource,
    SourceState,
    encode_frame,
)
from workbench.capture.decoder import read_usig
from workbench.cli import main as cli_main
from workbench.scene import Scene

N_CAPTURES = 24


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A still receiver's recording (``workbench simulate``), N_CAPTURES captures."""
    rec = tmp_path_factory.mktemp("rec") / "still.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames",
                     str(N_CAPTURES), "--seed", "12", "-o", str(rec)]) == 0
    return rec


@pytest.fixture(scope="module")
def wire(recording: Path) -> list[bytes]:
    """Each capture of the recording, with its annotation, as wire bytes."""
    frames, _ = read_usig(recording)
    out: list[bytes] = []
    note = b""
    for f in frames:
        if isinstance(f, AnnotationFrame):
            note = encode_frame(f)
        elif isinstance(f, CaptureFrame):
            out.append(note + encode_frame(f))
            note = b""
    assert len(out) == N_CAPTURES
    return out


class RecordingViewer(Viewer):
    """The viewer, keeping the seq of every capture it tracked and each capture's view."""

    def __init__(self, *args: object, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.seqs: list[int] = []
        self.views: list[CaptureView] = []

    def on_capture(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> None:
        super().on_capture(frame, annotation)
        self.seqs.append(frame.seq)
        assert self.last_capture is not None
        self.views.append(self.last_capture)


class Pty:
    """A pseudo-terminal: the viewer's SerialSource reads one side, ``write`` the other."""

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.slave = slave
        self.name = os.ttyname(slave)

    def write(self, chunks: list[bytes], period_s: float = 0.0) -> threading.Thread:
        def run() -> None:
            for c in chunks:
                view = memoryview(c)
                while view:
                    view = view[os.write(self.master, view):]
                if period_s:
                    time.sleep(period_s)

        th = threading.Thread(target=run, daemon=True)
        th.start()
        return th

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


def serial_viewer(office: Scene, *, require_client: bool) -> tuple[RecordingViewer, Pty]:
    """A tracking viewer reading a new pty, started, its port open. pyserial flushes the
    port's input when it opens it: bytes written before the viewer's reader has the port
    open are lost (CI's loaded run lost the first capture of a burst)."""
    pty = Pty()
    v = RecordingViewer(office, source=SerialSource(pty.name), source_kind="serial", port=0,
                        require_client=require_client, track=True)
    v.start()
    if v.source is None or not v.source.wait_for_state(SourceState.CONNECTED, 60):
        v.stop()
        pty.close()
        raise AssertionError("the viewer's serial source did not open the pty in 60 s")
    return v, pty


# ---------------------------------------------------------------------------- the pieces


def test_figure_worker_draws_the_newest_request_once_its_interval_is_up() -> None:
    fw = FigureWorker()
    ran: list[int] = []
    try:
        fw.request("map", lambda: ran.append(0), min_interval_s=0.5)
        assert fw.wait_idle(5) and ran == [0]
        t0 = time.monotonic()
        for k in range(1, 6):  # inside the interval: only the newest is kept
            fw.request("map", lambda k=k: ran.append(k), min_interval_s=0.5)
        assert ran == [0]  # not yet: the interval is not up
        assert fw.wait_idle(5)
        assert ran == [0, 5] and time.monotonic() - t0 >= 0.4
        assert fw.drawn["map"] == 2 and len(fw.seconds["map"]) == 2
    finally:
        fw.stop()


def test_figure_worker_waits_while_held_but_not_past_its_max_hold() -> None:
    from workbench.app import figure_worker

    behind = [True]
    fw = FigureWorker(hold=lambda: behind[0])
    ran: list[float] = []
    try:
        fw.request("sphere", lambda: ran.append(time.monotonic()))  # the first: not held
        assert fw.wait_idle(5) and len(ran) == 1 and fw.held == 0
        t0 = time.monotonic()
        fw.request("sphere", lambda: ran.append(time.monotonic()))
        time.sleep(0.5)
        assert len(ran) == 1 and fw.held >= 2  # the tracker is behind: the figure waits
        behind[0] = False
        assert fw.wait_idle(5) and len(ran) == 2
        assert ran[1] - t0 < figure_worker.MAX_HOLD_S
        behind[0] = True  # held for good: drawn at the latest MAX_HOLD_S after the last
        fw.request("sphere", lambda: ran.append(time.monotonic()))
        assert fw.wait_idle(figure_worker.MAX_HOLD_S + 5) and len(ran) == 3
        assert ran[2] - ran[1] >= figure_worker.MAX_HOLD_S - 0.3
    finally:
        fw.stop()


def test_capture_queue_hands_on_every_capture_in_order_and_drops_only_past_its_backlog() -> None:
    handled: list[int] = []
    jobs: list[tuple[str, Callable[[], None]]] = []
    skipped: list[int] = []
    keep_all = [True]

    def handle(frame: CaptureFrame, ann: AnnotationFrame | None) -> None:
        handled.append(frame.seq)

    def run_jobs() -> None:  # the slow runner, by hand: each job posts the next
        while jobs:
            key, job = jobs.pop(0)
            assert key == "capture"
            job()

    q = CaptureQueue(handle, lambda key, job: jobs.append((key, job)), max_backlog=5,
                     on_skip=lambda: skipped.append(1), keep_all=lambda: keep_all[0])

    def frame(k: int) -> CaptureFrame:
        return CaptureFrame(seq=k, sample_rate_hz=250_000, t0_ns=0,
                            samples=np.zeros(4, np.int16))

    for k in range(4):
        q.post(frame(k), None)
    run_jobs()
    assert handled == [0, 1, 2, 3] and q.handled == 4 and len(q) == 0
    for k in range(4, 8):  # a backlog of 4: nothing dropped
        q.post(frame(k), None)
    run_jobs()
    assert handled == list(range(8)) and q.skipped == 0 and not skipped
    for k in range(8):  # 8 into a backlog of 5: the 3 oldest go, and are counted
        q.post(frame(10 + k), None)
    run_jobs()
    assert handled[8:] == [13, 14, 15, 16, 17] and q.skipped == 3 and len(skipped) == 3
    assert q.received == 16 and len(q.latency_s) == 13
    keep_all[0] = False  # tracking off: only the newest waits, as before
    for k in range(3):
        q.post(frame(20 + k), None)
    run_jobs()
    assert handled[13:] == [22] and q.skipped == 5 and len(skipped) == 5
    keep_all[0] = True
    q.post(frame(30), None)
    q.close()  # the viewer stops: the queued capture is forgotten, no more are taken
    q.post(frame(31), None)
    run_jobs()
    assert handled[-1] == 22 and len(q) == 0 and q.received == 20


# ---------------------------------------------------------------------------- the viewer


def test_captures_skipped_by_the_viewer_under_load_every_capture_is_tracked(
        office: Scene, wire: list[bytes]) -> None:
    """Regression (issue 12, the viewer's soak): captures coming faster than the viewer
    tracks and draws them (here all at once) were replaced in its latest-wins runner and
    counted as 'skipped by the viewer'; the tracker must see every one, in order."""
    v, pty = serial_viewer(office, require_client=False)
    try:
        th = pty.write(wire)  # a burst: 24 captures as fast as the pty takes them
        th.join(60)
        assert wait_for(lambda: len(v.seqs) >= N_CAPTURES or bool(v.errors), 240), (
            len(v.seqs), v.errors)
        assert v.wait_idle(120)
        tr, q = v.tracking, v.capture_queue
        assert tr is not None and q is not None and v.source is not None
        assert v.seqs == list(range(N_CAPTURES)), v.seqs
        assert tr.stats.tracked == N_CAPTURES and v.captures_skipped == 0 and q.skipped == 0
        assert v.source.stats.dropped_captures == 0 and v.captures_shown == N_CAPTURES
        assert q.max_seen > 1  # they did come faster than they were tracked
        # the tracker saw no gap: each update's seq follows the one before it
        assert tr.last_update is not None and tr.last_update.seq == N_CAPTURES - 1
        assert tr.last_update.gap == 0 and "coasted" not in tr.stats.words
        # drawing was coalesced (fewer spheres than captures), and shows the last capture
        assert v.figures is not None and 1 <= v.figures.drawn["sphere"] <= N_CAPTURES
        assert v.sphere_radius == pytest.approx(float(v.views[-1].result.d_los_m))
        assert v.errors == []
    finally:
        v.stop()
        pty.close()


def test_a_fast_replay_waits_for_the_tracker_and_none_is_skipped(office: Scene,
                                                                 recording: Path) -> None:
    """A replay at 5 x 10 Hz, faster than the viewer tracks: the replay waits (a file can),
    every capture is tracked in order."""
    v = RecordingViewer(office, source=ReplaySource(recording, rate_hz=None),
                        source_kind="replay", port=0, require_client=False, track=True)
    v.replay_control(speed=5.0)
    with v:
        assert wait_for(lambda: len(v.seqs) >= N_CAPTURES or bool(v.errors), 240), (
            len(v.seqs), v.errors)
        assert v.wait_idle(120)
        assert v.seqs == list(range(N_CAPTURES)) and v.captures_skipped == 0, v.seqs
        assert v.tracking is not None and v.tracking.stats.tracked == N_CAPTURES
        assert v.errors == []


@pytest.fixture(scope="module")
def live(office: Scene) -> Iterator[tuple[RecordingViewer, Pty]]:
    v, pty = serial_viewer(office, require_client=True)
    try:
        yield v, pty
    finally:
        v.stop()
        pty.close()


def _shown_image(page: object, width: int) -> np.ndarray:
    """The pixels of the visible <img> ``width`` px wide, as the browser decoded them."""
    png = page.evaluate(  # type: ignore[attr-defined]
        """(w) => { const img = [...document.querySelectorAll('img')].filter(
                        e => e.offsetParent !== null && e.naturalWidth === w)[0];
                    const c = document.createElement('canvas');
                    c.width = img.naturalWidth; c.height = img.naturalHeight;
                    c.getContext('2d').drawImage(img, 0, 0);
                    return c.toDataURL('image/png'); }""", width)
    data = base64.b64decode(png.split(",", 1)[1])
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_the_match_map_off_the_capture_path_is_still_drawn(
        browser: Browser, live: tuple[RecordingViewer, Pty], wire: list[bytes]) -> None:
    """Live at 10 Hz with a browser open: the match map, drawn on the figure worker, is
    the newest full search's, and the Match map tab shows it."""
    v, pty = live
    page = open_page(browser, v)
    try:
        assert wait_for(lambda: v.clients > 0)
        pty.write(wire, period_s=0.1).join(60)
        assert wait_for(lambda: len(v.seqs) >= N_CAPTURES or bool(v.errors), 240), v.errors
        assert v.wait_idle(120) and v.errors == []
        assert v.seqs == list(range(N_CAPTURES)) and v.captures_skipped == 0
        full = [cv for cv in v.views if cv.result.theta.size]
        assert full, "no full search among the captures"
        assert v.panels is not None and v.figures is not None
        assert v.figures.drawn["match map"] >= 1
        step = float(v.session.options.grid_step_rad or 0.017)  # type: ignore[union-attr]
        want, *_ = match_map_image(full[-1], scale=v.panels.colour_scale(), step_rad=step,
                                   center=np.asarray(v.scene.base_position_m, float))
        got = v.panels.g_heatmap.image
        assert want is not None and got is not None
        np.testing.assert_array_equal(got, want)  # the newest full search's map
        page.get_by_role("tab", name="Match map").click()
        page.wait_for_timeout(500)
        shown = _shown_image(page, int(want.shape[1]))
        assert shown.shape == want.shape
        assert np.mean(np.abs(shown.astype(int) - want.astype(int))) < 2.0
    finally:
        page.close()


def test_the_figures_are_drawn_on_their_own_thread(live: tuple[RecordingViewer, Pty]) -> None:
    v, _ = live
    assert v.figures is not None and v.slow is not None
    names: list[str] = []
    v.figures.submit("probe", lambda: names.append(threading.current_thread().name))
    assert v.figures.wait_idle(10)
    assert names == ["workbench-view-figures"]

