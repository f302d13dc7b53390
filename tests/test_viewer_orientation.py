"""The viewer's orientation geometry and map figure (``workbench.app.orientation``), no browser.

The meshes are checked against closed-form volumes: an n-sided prism and pyramid
(the arrow, exactly) and the spherical sector (2 pi / 3) L^3 (1 - cos a) (the
cone, to the polygon's accuracy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from workbench.app import state
from workbench.app.figures import to_rgb
from workbench.app.orientation import (
    arrow_mesh,
    axis_map_figure,
    cone_mesh,
    map_marks,
    signed_volume,
)
from workbench.errors import ParameterError
from workbench.match.axis_map import AxisMap, axes_from_angles
from workbench.physics.orientation import angle_deg


def _closed(faces: np.ndarray) -> bool:
    """Every edge is shared by exactly two faces, once in each direction."""
    edges: dict[tuple[int, int], int] = {}
    for a, b, c in faces:
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = edges.get(e, 0) + 1
    return all(n == 1 and edges.get((b, a)) == 1 for (a, b), n in edges.items())


def _polygon_area(r: float, n: int) -> float:
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


@pytest.mark.parametrize("direction", [(0, 0, 1), (0, -1, 0), (0.3, -0.8, 0.5), (-1, 0, 0)])
def test_arrow_is_closed_with_the_prism_and_pyramid_volume(direction):
    origin = np.array([1.0, 2.0, 1.5])
    L, r, h, R, n = 0.4, 0.01, 0.08, 0.025, 16
    v, f = arrow_mesh(origin, direction, L, shaft_radius=r, head_length=h, head_radius=R, n=n)
    assert v.shape == (2 + 3 * n, 3) and f.max() < len(v) and f.min() >= 0
    assert _closed(f)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    np.testing.assert_allclose(v[-1], origin + L * d, atol=1e-12)  # the tip
    np.testing.assert_allclose(v[0], origin, atol=1e-12)
    want = _polygon_area(r, n) * (L - h) + _polygon_area(R, n) * h / 3
    assert signed_volume(v, f) == pytest.approx(want, rel=1e-9)
    # nothing sticks out sideways beyond the head
    rel = v - origin
    radial = np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)
    assert radial.max() == pytest.approx(R)


@pytest.mark.parametrize("half", [2.0, 15.0, 45.0, 100.0, 170.0])
def test_cone_is_the_spherical_sector_of_its_half_angle(half):
    apex, axis, L = np.array([2.0, 3.0, 1.2]), np.array([0.2, -1.0, 0.3]), 0.4
    v, f = cone_mesh(apex, axis, half, L, n_around=256, n_rings=64)
    assert _closed(f)
    rel = v[1:] - apex
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), L, rtol=1e-12)  # the cap
    ang = np.asarray(angle_deg(rel, axis))
    assert ang.max() == pytest.approx(half, abs=1e-9)
    np.testing.assert_allclose(ang[-256:], half, atol=1e-9)  # the rim: exactly the half-angle
    sector = 2 * math.pi / 3 * L**3 * (1 - math.cos(math.radians(half)))
    assert signed_volume(v, f) == pytest.approx(sector, rel=2e-3)


def test_a_coarse_cone_is_still_closed_and_outward():
    v, f = cone_mesh([0, 0, 0], [0, 0, 1], 1.0, 0.3)
    assert _closed(f) and signed_volume(v, f) > 0


def test_bad_geometry_is_a_parameter_error():
    with pytest.raises(ParameterError, match="half_angle_deg"):
        cone_mesh([0, 0, 0], [0, 0, 1], 0.0, 1.0)
    with pytest.raises(ParameterError, match="half_angle_deg"):
        cone_mesh([0, 0, 0], [0, 0, 1], 180.0, 1.0)
    with pytest.raises(ParameterError, match="length"):
        arrow_mesh([0, 0, 0], [0, 0, 1], -1.0)
    with pytest.raises(ParameterError):
        arrow_mesh([0, 0, 0], [0, 0, 0], 1.0)


def _map(centre=(0.0, -1.0, 0.0), hw=30.0, n=21) -> AxisMap:
    az = np.linspace(-hw, hw, n)
    el = np.linspace(-hw, hw, n)
    true = axes_from_angles(centre, 12.0, -6.0)
    a = axes_from_angles(centre, *np.meshgrid(az, el))
    values = -np.asarray(angle_deg(a, true)) ** 2 / 100.0
    return AxisMap(np.asarray(centre), az, el, values, np.zeros(3), float(az[1] - az[0]))


def test_marks_sit_where_their_axes_are():
    amap = _map()
    est = axes_from_angles(amap.centre, 12.0, -6.0)
    truth = axes_from_angles(amap.centre, 13.0, -5.0)
    marks = {m.kind: m for m in map_marks(amap, estimate=est, error_deg=2.0,
                                         prior_spread_deg=30.0, truth=truth)}
    assert set(marks) == {"scene", "prior", "estimate", "sigma", "truth"}
    assert marks["estimate"].azimuth_deg[0] == pytest.approx(12.0)
    assert marks["estimate"].elevation_deg[0] == pytest.approx(-6.0)
    assert marks["scene"].azimuth_deg[0] == pytest.approx(0.0)
    # the prior's circle: every point 30 degrees from the centre
    pts = axes_from_angles(amap.centre, marks["prior"].azimuth_deg, marks["prior"].elevation_deg)
    np.testing.assert_allclose(angle_deg(pts, amap.centre), 30.0, atol=1e-9)
    pts = axes_from_angles(amap.centre, marks["sigma"].azimuth_deg, marks["sigma"].elevation_deg)
    np.testing.assert_allclose(angle_deg(pts, est), 2.0, atol=1e-9)
    # a fixed axis (spread 0) has no cone to draw
    kinds = [m.kind for m in map_marks(amap, estimate=est, error_deg=0.0, prior_spread_deg=0.0)]
    assert kinds == ["scene", "estimate"]


def test_a_circle_across_the_azimuth_seam_is_broken_not_drawn_across():
    amap = _map(hw=180.0)
    back = axes_from_angles(amap.centre, 179.0, 0.0)
    marks = map_marks(amap, estimate=back, error_deg=5.0, prior_spread_deg=0.0)
    sigma = [m for m in marks if m.kind == "sigma"][0]
    assert np.isnan(sigma.azimuth_deg).any()
    finite = sigma.azimuth_deg[np.isfinite(sigma.azimuth_deg)]
    assert np.all(np.abs(np.diff(finite)[np.abs(np.diff(finite)) < 90]) < 5)


def test_map_figure_renders_with_the_peak_where_the_values_peak():
    amap = _map()
    values, vmin, vmax, legend = state.scale_values(amap.values.reshape(-1), "relative")
    est = axes_from_angles(amap.centre, 12.0, -6.0)
    fig = axis_map_figure(amap, values, vmin=vmin, vmax=vmax, scale_label=legend,
                          marks=map_marks(amap, estimate=est, error_deg=2.0,
                                          prior_spread_deg=30.0))
    img = to_rgb(fig)
    assert img.shape == (330, 400, 3) and np.ptp(img) > 100
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("axis azimuth") and ax.get_ylabel().startswith("axis elev")
    assert ax.get_xlim() == pytest.approx((-31.5, 31.5))


# ---------------------------------------------------------------------- the app's plumbing


def _frames(source, n: int, timeout: float = 60.0) -> list:
    """The first ``n`` (annotation, capture) pairs a started source delivers."""
    import time

    from workbench.capture import AnnotationFrame, CaptureFrame

    out, notes = [], {}
    end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        f = source.get(timeout=1.0)
        if isinstance(f, AnnotationFrame):
            notes[f.seq] = f
        elif isinstance(f, CaptureFrame):
            out.append((notes.pop(f.seq, None), f))
    return out


def test_view_passes_axis_spread_and_imu_to_its_emulator_and_the_locator():
    """``workbench view --axis-spread 30 --imu``: tilted captures carrying an IMU reading,
    the locator told the spread, the receiver gizmo rotatable from the start."""
    from workbench.cli import build_parser
    from workbench.commands.view import build_viewer

    args = build_parser().parse_args(["view", "--axis-spread", "30", "--imu", "--seed", "3",
                                      "--imu-bias-deg", "5", "--port", "0"])
    viewer = build_viewer(args)
    assert viewer.rotatable_receiver and viewer.scene.receiver_axis_spread_deg == 30.0
    src = viewer.source
    src.start()
    try:
        pairs = _frames(src, 3)
    finally:
        src.stop()
    assert len(pairs) == 3
    rest = viewer.scene.receiver_axis
    tilts = []
    for ann, cap in pairs:
        assert cap.orientation is not None and cap.orientation.accuracy_deg == 1.0
        true_axis = ann.data["axis"]
        tilts.append(float(angle_deg(true_axis, rest)))
        assert tilts[-1] <= 30.0 + 1e-9
        from workbench.physics.orientation import axis_from_quaternion
        # the IMU: 5 degrees of bias and about 1 of noise from the true axis
        assert 2.0 < angle_deg(axis_from_quaternion(cap.orientation.quaternion), true_axis) < 9.0
    assert max(tilts) > 1.0  # drawn, not the scene's axis
    # without the options: the scene's axis, no IMU, translation only (issue 14 item 3)
    plain = build_viewer(build_parser().parse_args(["view", "--port", "0"]))
    assert not plain.rotatable_receiver and plain.scene.receiver_axis_spread_deg == 0.0


def test_view_refuses_imu_for_a_recording(tmp_path):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "workbench", "view", "--replay",
                          str(tmp_path / "x.usig"), "--imu", "--port", "0"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "--imu is an option of the built-in emulator" in lines[0]


def test_session_locates_with_the_frame_imu_and_scores_at_the_fitted_axis(tmp_path, office):
    """The viewer's Session hands the frame's IMU orientation to the locator (as ``locate``
    does), and the estimate's match value is that of its fitted axis."""
    from workbench.app.session import Session
    from workbench.capture import AnnotationFrame, CaptureFrame, read_usig
    from workbench.cli import main as cli_main

    rec = tmp_path / "imu.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", "2.2", "3.1", "1.3", "--frames", "1",
                     "--seed", "4", "--axis-spread", "30", "--imu", "-o", str(rec)]) == 0
    frames, _ = read_usig(rec)
    cap = next(f for f in frames if isinstance(f, CaptureFrame))
    ann = next(f for f in frames if isinstance(f, AnnotationFrame))
    assert cap.orientation is not None
    session = Session(office.replace(receiver_axis_spread_deg=30.0))
    cv = session.locate(cap, ann)
    res = cv.result
    assert res.status == "ok" and res.axis_prior == "imu" and res.imu_disagrees is False
    assert angle_deg(res.axis, ann.data["axis"]) < 3.0
    assert cv.scores[0] == pytest.approx(session.locator.score(res, res.position_m,
                                                               receiver_axis=res.axis))
    assert cv.scores[0] > session.locator.score(res, res.position_m)  # the scene's axis


def test_a_known_axis_draws_no_arrow_but_still_maps_the_match_over_axes(tmp_path, office):
    """A scene with a known axis (spread 0): the capture's axis was not fitted, so no arrow
    and no cone; the map is there (is the known axis where the signature says?)."""
    import time

    from workbench.app.viewer import Viewer
    from workbench.capture import ReplaySource
    from workbench.cli import main as cli_main

    rec = tmp_path / "plain.usig"
    assert cli_main(["simulate", "dijk2003-office", "--rx", "2.6", "1.7", "1.27", "--frames", "1",
                     "--seed", "1", "-o", str(rec)]) == 0
    v = Viewer(office, source=ReplaySource(rec, rate_hz=None), source_kind="replay", port=0,
               require_client=False, export_dir=tmp_path)
    v.start()
    try:
        end = time.monotonic() + 120
        while v.captures_shown < 1 and time.monotonic() < end:
            time.sleep(0.2)
        assert v.wait_idle(60) and v.captures_shown == 1, v.errors
        layer = v.orientation
        assert layer is not None and v.last_capture is not None
        assert v.last_capture.result.axis_prior == "fixed"
        assert not layer.h_arrow.visible and not layer.h_cone.visible
        assert layer.h_truth_arrow.visible  # simulate's annotation gives the axis
        assert layer.maps_drawn == 1 and layer.last_map is not None
        assert angle_deg(layer.last_map.best_axis(), office.receiver_axis) < 3.0
        assert "(known, not fitted)" in layer.g_estimate.content
        assert not v.rotatable_receiver and v.h_receiver.disable_rotations
        # live, a known axis: the map is redrawn every 10 s, not every second (it cost
        # most of the tracking viewer's time per capture in the 10 Hz soak)
        from workbench.app.orientation import KNOWN_AXIS_MAP_INTERVAL_S, MAP_INTERVAL_S

        layer._map_at = time.monotonic() - 2 * MAP_INTERVAL_S
        layer.show_capture(v.last_capture, live=True)
        assert v.wait_idle(60) and layer.maps_drawn == 1  # (drawn on the figure worker)
        layer._map_at = time.monotonic() - KNOWN_AXIS_MAP_INTERVAL_S - 1.0
        layer.show_capture(v.last_capture, live=True)
        assert v.wait_idle(60) and layer.maps_drawn == 2
    finally:
        v.stop()
