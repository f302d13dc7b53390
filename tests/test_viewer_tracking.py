"""Tracking in the viewer, in Chromium: the default ``workbench view`` (the emulator walking
the shipped path) is tracked, its trail grows, the ellipsoid and the prediction are drawn,
and the GUI's "track the receiver" box switches tracking off and on again (issue 12,
section 3). The viewer is made exactly as ``workbench view`` makes it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from playwright.sync_api import Browser, Page
from test_viewer_browser import (
    free_port,
    open_page,
    wait_for,
)

from workbench.app.tracking import ellipsoid_pose
from workbench.app.viewer import Viewer
from workbench.cli import build_parser
from workbench.commands.view import build_viewer

TRACKED_WORDS = ("tracked", "acquired", "re-acquired", "coasted", "ambiguous")


@pytest.fixture(scope="module")
def viewer(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Viewer]:
    args = build_parser().parse_args(["view", "--port", str(free_port()), "--export-dir",
                                      str(tmp_path_factory.mktemp("figures"))])
    v = build_viewer(args)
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


def test_the_walk_is_tracked_and_its_trail_grows(page: Page, viewer: Viewer) -> None:
    tr = viewer.tracking
    assert tr is not None and tr.enabled
    assert page.get_by_label("track the receiver").is_checked()
    # the first captures compile the locator's kernels (about 10 s)
    assert wait_for(lambda: tr.stats.tracked >= 3, 180), viewer.errors
    n0, t0 = len(tr.trail), tr.stats.tracked
    # five more tracked captures; the trail grows with them up to its length (50 by
    # default: a viewer fast enough to track 46 captures before this line filled it)
    grown = min(n0 + 5, tr.trail.length)
    assert wait_for(lambda: tr.stats.tracked >= t0 + 5 and len(tr.trail) >= grown, 120), (
        len(tr.trail), tr.stats.tracked, viewer.errors)
    assert viewer.slow is not None
    with viewer.slow.lock:  # between two captures: what is drawn is the last update's
        upd = tr.last_update
        assert upd is not None and upd.position_m is not None and upd.covariance is not None
        # the estimate shown is the tracker's filtered position
        np.testing.assert_allclose(viewer.h_estimate.position, upd.position_m, atol=1e-6)
        cv = viewer.last_capture
        assert cv is not None and cv.seq == upd.seq
        assert cv.result.message.split(" ")[0] in TRACKED_WORDS
        # the trail: one segment per pair of consecutive estimates of one track
        pts, ids = tr.trail.arrays()
        joined = int(np.sum(ids[1:] == ids[:-1]))
        assert tr.h_trail.visible and tr.h_trail.points.shape == (joined, 2, 3)
        np.testing.assert_allclose(tr.h_trail.points[-1, 1], upd.position_m, atol=1e-5)
        # the 1-sigma ellipsoid and the prediction
        wxyz, scale = ellipsoid_pose(upd.covariance)
        assert tr.h_ellipsoid.visible
        np.testing.assert_allclose(tr.h_ellipsoid.position, upd.position_m, atol=1e-6)
        np.testing.assert_allclose(tr.h_ellipsoid.scale, scale, rtol=1e-6)
        assert abs(abs(float(np.dot(tr.h_ellipsoid.wxyz, wxyz))) - 1.0) < 1e-6
        assert tr.h_prediction.visible and tr.prediction_m is not None
        v = upd.velocity_mps if upd.velocity_mps is not None else np.zeros(3)
        np.testing.assert_allclose(tr.h_prediction.position, upd.position_m + 0.1 * v,
                                   atol=1e-6)
    # the walk moves the estimate (and the emulated device's box with its truth)
    assert float(np.ptp(pts, axis=0).max()) > 0.05
    assert viewer.h_device_body is not None
    # the status in the page says so
    assert wait_for(lambda: page.get_by_text("tracking:", exact=False).count() >= 1, 30)
    assert page.locator("text=/tracking: (tracked|acquired|re-acquired|coasted|ambiguous)/")\
        .count() >= 1


def test_the_toggle_switches_tracking_off_and_on(page: Page, viewer: Viewer) -> None:
    tr = viewer.tracking
    assert tr is not None
    box = page.get_by_label("track the receiver")
    box.uncheck()
    assert wait_for(lambda: not tr.enabled, 20)
    n_untracked = tr.stats.untracked
    tracked = tr.stats.tracked
    assert wait_for(lambda: tr.stats.untracked >= n_untracked + 3, 120), viewer.errors
    assert viewer.slow is not None
    with viewer.slow.lock:
        # located one by one: the locator's own estimate, nothing of the tracker drawn
        cv = viewer.last_capture
        assert cv is not None and cv.result.message.split(" ")[0] not in TRACKED_WORDS
        assert cv.result.candidates_m.shape[0] > 100  # a full grid search
        if cv.result.position_m is not None:
            np.testing.assert_allclose(viewer.h_estimate.position, cv.result.position_m,
                                       atol=1e-6)
        assert not tr.h_trail.visible and not tr.h_ellipsoid.visible
        assert not tr.h_prediction.visible
        assert tr.stats.tracked == tracked  # the tracker saw none of them
    assert page.get_by_text("tracking: off", exact=False).count() >= 1
    # on again: a new track, a new trail
    box.check()
    assert wait_for(lambda: tr.enabled, 20)
    assert wait_for(lambda: tr.stats.tracked >= tracked + 3 and len(tr.trail) >= 3, 120), \
        viewer.errors
    with viewer.slow.lock:
        assert tr.h_trail.visible and tr.h_ellipsoid.visible
    time.sleep(0.5)
