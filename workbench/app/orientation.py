"""The receiver's orientation in the viewer (issue 11, section 4; paper section 4.4).

* **The receiver gizmo rotates** (its rings), when the Orientation tab's
  "rotate the receiver" box is ticked, as it is by default when the axis is not
  known (the scene's ``axis_spread_deg`` above 0, or ``workbench view
  --axis-spread`` / ``--imu``). The receiver axis is then the gizmo's
  rotation applied to the scene's axis (:meth:`Viewer.receiver_axis
  <workbench.app.viewer.Viewer.receiver_axis>`), and the predicted signature
  and the match value follow it. Unticked, the gizmo translates only (its
  rings caught drags meant for the arrows: issue 14 item 3) and the axis is
  the scene's again.
* **The estimated axis**: an arrow on the estimate along ``LocateResult.axis``
  and a semi-transparent cone of half-angle ``axis_error_deg`` (1 sigma)
  about it, when the axis was fitted (``axis_prior`` not ``"fixed"``); a thin
  arrow for the true axis when the capture's annotation gives one.
* **Match over orientation**: the match value over axis directions at the
  estimate (:func:`workbench.match.axis_map.orientation_map`), as an image
  in azimuth / elevation about the scene's axis, with the estimate (+), its
  1-sigma circle, the prior's cone, the IMU's axis and the truth (x) marked.

:func:`arrow_mesh`, :func:`cone_mesh` and :func:`axis_map_figure` are pure
(tested without a browser); :class:`OrientationLayer` holds the viser handles.
Everything here runs on the viewer's workers (the map with the capture, on the
slow one); nothing computes physics: the values come from the match layer.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from ..errors import ParameterError
from ..match.axis_map import AxisMap, angles_of_axes, orientation_map
from ..physics.orientation import angle_deg, axis_from_quaternion, tangent_basis, tilt, unit
from . import figures, state
from .images import ImageSlot

if TYPE_CHECKING:
    from ..match import Locator
    from .session import CaptureView
    from .viewer import Viewer

__all__ = ["arrow_mesh", "cone_mesh", "signed_volume", "MapMark", "map_marks",
           "axis_map_figure", "OrientationLayer", "ARROW_LENGTH_M", "MAP_INTERVAL_S"]

#: length of the estimate's axis arrow and of its uncertainty cone, m
ARROW_LENGTH_M = 0.4

#: with a live source the orientation map is redrawn at most this often, s
MAP_INTERVAL_S = 1.0
#: For a live source whose capture's axis was not fitted (known axis): the map is a check
#: of the scene's axis, not an estimate, and its 41 x 41 scores and figure cost about
#: 0.27 s, which once a second was most of what kept the tracking viewer from 10 Hz.
KNOWN_AXIS_MAP_INTERVAL_S = 10.0

#: the cone is drawn with at least this half-angle (thinner hides in the arrow), degrees
MIN_CONE_DEG = 0.5

_ESTIMATE_RGB = (20, 200, 60)
_TRUTH_RGB = (220, 0, 200)


def _frame(direction: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = unit(direction).reshape(3)
    e1, e2 = tangent_basis(d)
    return d, e1, e2


def arrow_mesh(origin: ArrayLike, direction: ArrayLike, length: float, *,
               shaft_radius: float = 0.01, head_length: float = 0.08,
               head_radius: float = 0.025, n: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """A closed arrow: a shaft (an n-sided prism) and a head (an n-sided pyramid).

    From ``origin (3,)`` along ``direction (3,)`` (normalised), tip at
    ``origin + length * direction``, the head ``head_length`` long (at most
    the whole length). Returns vertices (2 + 3n, 3) and faces (F, 3), wound
    counter-clockwise seen from outside (positive :func:`signed_volume`).
    """
    for name, v in (("length", length), ("shaft_radius", shaft_radius),
                    ("head_length", head_length), ("head_radius", head_radius)):
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"{name} must be positive, got {v}")
    if n < 3:
        raise ParameterError(f"n must be >= 3, got {n}")
    d, e1, e2 = _frame(direction)
    o = np.asarray(origin, dtype=float).reshape(3)
    h = min(head_length, length)
    phi = 2 * np.pi * np.arange(n) / n
    ring = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2  # (n, 3)
    neck = o + (length - h) * d
    verts = np.concatenate([o[None], o + shaft_radius * ring, neck + shaft_radius * ring,
                            neck + head_radius * ring, (o + length * d)[None]])
    b, s, r, tip = 1, 1 + n, 1 + 2 * n, 1 + 3 * n  # first index of each ring; the tip
    k = np.arange(n)
    k1 = (k + 1) % n
    faces = np.concatenate([
        np.stack([np.zeros(n, int), b + k1, b + k], 1),  # the bottom, facing -d
        np.stack([b + k, b + k1, s + k1], 1), np.stack([b + k, s + k1, s + k], 1),  # shaft
        np.stack([s + k, s + k1, r + k1], 1), np.stack([s + k, r + k1, r + k], 1),  # the step
        np.stack([r + k, r + k1, np.full(n, tip)], 1)])  # the head
    return verts, faces.astype(np.int64)


def cone_mesh(apex: ArrayLike, axis: ArrayLike, half_angle_deg: float, length: float, *,
              n_around: int = 48, n_rings: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """The directions within ``half_angle_deg`` of ``axis`` from ``apex``, as a closed solid.

    A spherical sector: the cone's side (slant length ``length``) closed by the
    cap of the sphere of radius ``length`` about the apex, in ``n_rings`` rings
    of ``n_around`` vertices. Every side vertex is at exactly ``half_angle_deg``
    from ``axis``. ``half_angle_deg`` in (0, 180). Returns vertices
    (2 + n_rings * n_around, 3) and faces (F, 3), wound counter-clockwise seen
    from outside (positive :func:`signed_volume`).
    """
    if not (math.isfinite(half_angle_deg) and 0.0 < half_angle_deg < 180.0):
        raise ParameterError(f"half_angle_deg must be in (0, 180), got {half_angle_deg}")
    if not (math.isfinite(length) and length > 0):
        raise ParameterError(f"length must be positive, got {length}")
    if n_around < 3 or n_rings < 1:
        raise ParameterError(f"n_around must be >= 3 and n_rings >= 1, got {n_around}, {n_rings}")
    d, e1, e2 = _frame(axis)
    p = np.asarray(apex, dtype=float).reshape(3)
    t = np.radians(half_angle_deg) * np.arange(1, n_rings + 1) / n_rings  # ring tilts
    phi = 2 * np.pi * np.arange(n_around) / n_around
    dirs = (np.cos(t)[:, None, None] * d
            + np.sin(t)[:, None, None] * (np.cos(phi)[None, :, None] * e1
                                          + np.sin(phi)[None, :, None] * e2))
    verts = np.concatenate([p[None], (p + length * d)[None],
                            (p + length * dirs).reshape(-1, 3)])
    k = np.arange(n_around)
    k1 = (k + 1) % n_around

    def ring(j: int) -> int:  # first vertex index of ring j (0-based)
        return 2 + j * n_around

    parts = [np.stack([np.ones(n_around, int), ring(0) + k, ring(0) + k1], 1)]  # the pole
    for j in range(n_rings - 1):
        a, b = ring(j), ring(j + 1)
        parts += [np.stack([a + k, b + k, b + k1], 1), np.stack([a + k, b + k1, a + k1], 1)]
    last = ring(n_rings - 1)
    parts.append(np.stack([np.zeros(n_around, int), last + k1, last + k], 1))  # the side
    return verts, np.concatenate(parts).astype(np.int64)


def signed_volume(vertices: ArrayLike, faces: ArrayLike) -> float:
    """Volume enclosed by a closed triangle mesh, positive when its faces are wound
    counter-clockwise seen from outside (the divergence theorem: sum of det / 6)."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


# ---------------------------------------------------------------------- the map


@dataclass(frozen=True)
class MapMark:
    """A point or a circle on the orientation map.

    azimuth_deg, elevation_deg : (K,) the point (K = 1) or the closed curve's
    vertices. label, kind : ``"estimate"``, ``"truth"``, ``"imu"``,
    ``"scene"``, ``"prior"`` (the prior's cone), ``"sigma"`` (the estimate's
    1-sigma circle), ``"imu-accuracy"``.
    """

    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    label: str
    kind: str


def _circle(centre_map: np.ndarray, about: np.ndarray, radius_deg: float, label: str,
            kind: str) -> MapMark | None:
    if not 0.0 < radius_deg < 179.0:
        return None
    pts = tilt(about, np.full(121, radius_deg), np.linspace(0.0, 2 * np.pi, 121))
    az, el = angles_of_axes(centre_map, pts)
    # the azimuth wraps at +-180: break the line there (NaN) instead of across the map
    jump = np.abs(np.diff(az)) > 180.0
    if jump.any():
        az, el = az.astype(float), el.astype(float)
        cut = np.flatnonzero(jump) + 1
        az, el = np.insert(az, cut, np.nan), np.insert(el, cut, np.nan)
    return MapMark(np.asarray(az), np.asarray(el), label, kind)


def _point(centre_map: np.ndarray, v: ArrayLike, label: str, kind: str) -> MapMark:
    az, el = angles_of_axes(centre_map, v)
    return MapMark(np.atleast_1d(az), np.atleast_1d(el), label, kind)


def map_marks(amap: AxisMap, *, estimate: ArrayLike | None, error_deg: float | None,
              prior_spread_deg: float, truth: ArrayLike | None = None,
              imu: ArrayLike | None = None, imu_accuracy_deg: float | None = None
              ) -> list[MapMark]:
    """What the orientation map marks: the scene's axis (the map's centre) and its prior
    cone, the IMU's axis and accuracy, the estimate and its 1-sigma circle, the truth."""
    c = amap.centre
    marks = [_point(c, c, "scene axis", "scene")]
    cone = _circle(c, c, prior_spread_deg, f"prior {prior_spread_deg:g}°", "prior")
    if cone is not None:
        marks.append(cone)
    if imu is not None:
        marks.append(_point(c, imu, "IMU", "imu"))
        if imu_accuracy_deg:
            m = _circle(c, unit(imu), float(imu_accuracy_deg), "", "imu-accuracy")
            if m is not None:
                marks.append(m)
    if estimate is not None:
        marks.append(_point(c, estimate, "estimate", "estimate"))
        if error_deg:
            m = _circle(c, unit(estimate), max(float(error_deg), 0.05), "", "sigma")
            if m is not None:
                marks.append(m)
    if truth is not None:
        marks.append(_point(c, truth, "truth", "truth"))
    return marks


_POINT_STYLE: dict[str, dict[str, Any]] = {
    "estimate": dict(marker="+", color="white", markersize=14, mew=2.5),
    "truth": dict(marker="x", color="#dc00c8", markersize=11, mew=2.5),
    "imu": dict(marker="s", color="#ff8c00", markersize=8, mew=1.5, markerfacecolor="none"),
    "scene": dict(marker="o", color="#cccccc", markersize=6, mew=1.2, markerfacecolor="none")}
_LINE_STYLE: dict[str, dict[str, Any]] = {
    "prior": dict(color="#eeeeee", lw=1.2, ls="--"),
    "sigma": dict(color="white", lw=1.2),
    "imu-accuracy": dict(color="#ff8c00", lw=1.0, ls=":")}


def axis_map_figure(amap: AxisMap, values: ArrayLike, *, vmin: float, vmax: float,
                    scale_label: str, marks: Sequence[MapMark] = (),
                    size_px: tuple[int, int] = (400, 330), dpi: int = 100) -> Figure:
    """The orientation map: ``values (H, W)`` (scaled for colour, like the match map's)
    over the map's azimuth (x) and elevation (y) in degrees about the scene's axis."""
    vals = np.asarray(values, dtype=float).reshape(amap.values.shape)
    fig = Figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.15, 0.27, 0.68, 0.63))
    az, el = amap.azimuth_deg, amap.elevation_deg
    daz = 0.5 * (az[1] - az[0]) if az.size > 1 else 0.5
    delv = 0.5 * (el[1] - el[0]) if el.size > 1 else 0.5
    extent = (az[0] - daz, az[-1] + daz, el[0] - delv, el[-1] + delv)
    im = ax.imshow(np.ma.masked_invalid(vals), origin="lower", extent=extent, aspect="equal",
                   cmap=figures._cmap(), vmin=vmin, vmax=vmax, interpolation="nearest")
    for m in marks:
        if m.kind in _LINE_STYLE:
            ax.plot(m.azimuth_deg, m.elevation_deg, **_LINE_STYLE[m.kind])
        else:
            style = _POINT_STYLE.get(m.kind, _POINT_STYLE["scene"])
            ax.plot(m.azimuth_deg, m.elevation_deg, linestyle="none", **style)
            if m.kind in ("estimate", "truth", "imu"):
                ax.annotate(m.label, (float(m.azimuth_deg[0]), float(m.elevation_deg[0])),
                            xytext=(6, -13 if m.kind == "truth" else 5),
                            textcoords="offset points", fontsize=8, color=style["color"],
                            fontweight="bold",
                            bbox=dict(boxstyle="round,pad=0.1", fc=(0, 0, 0, 0.45), ec="none"))
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel("axis azimuth about the scene's axis (deg)")
    ax.set_ylabel("axis elevation (deg)")
    ax.tick_params(labelsize=8)
    cax = fig.add_axes((0.85, 0.27, 0.03, 0.63))
    fig.colorbar(im, cax=cax).ax.tick_params(labelsize=7)
    fig.text(0.02, 0.02, scale_label + "\n+ estimate (ring: 1σ), × truth, □ IMU, "
             "○ scene axis, dashed: the prior's cone", fontsize=7, va="bottom")
    return fig


# ---------------------------------------------------------------------- the layer


def _annotation_axis(annotation: Any) -> np.ndarray | None:
    data = getattr(annotation, "data", None)
    a = data.get("axis") if isinstance(data, dict) else None
    if isinstance(a, list) and len(a) == 3:
        try:
            return unit(np.asarray(a, dtype=float))
        except (ParameterError, ValueError, TypeError):
            return None
    return None


def _fmt(v: ArrayLike) -> str:
    return "(" + ", ".join(f"{float(x):.3f}" for x in np.asarray(v).reshape(-1)) + ")"


class OrientationLayer:
    """The viewer's orientation handles and its Orientation tab.

    Made by :meth:`Viewer.start <workbench.app.viewer.Viewer.start>` after the
    panels. ``h_arrow`` / ``h_cone`` / ``h_truth_arrow`` are the 3D handles,
    ``g_*`` the GUI's; ``last_map`` the last :class:`AxisMap` computed and
    ``maps_drawn`` how many were painted.
    """

    def __init__(self, viewer: Viewer) -> None:
        assert viewer.server is not None and viewer.panels is not None
        self.viewer = viewer
        sc, gui = viewer.server.scene, viewer.server.gui
        v0, f0 = arrow_mesh(np.zeros(3), [0, 0, 1], ARROW_LENGTH_M)
        self.h_arrow = sc.add_mesh_simple("/estimate_axis/arrow", v0, f0, color=_ESTIMATE_RGB,
                                          cast_shadow=False, receive_shadow=False,
                                          visible=False)
        c0, cf0 = cone_mesh(np.zeros(3), [0, 0, 1], 10.0, ARROW_LENGTH_M)
        self.h_cone = sc.add_mesh_simple("/estimate_axis/cone", c0, cf0, color=_ESTIMATE_RGB,
                                         opacity=0.3, side="double", cast_shadow=False,
                                         receive_shadow=False, visible=False)
        t0, tf0 = arrow_mesh(np.zeros(3), [0, 0, 1], ARROW_LENGTH_M, shaft_radius=0.005,
                             head_radius=0.015, head_length=0.05)
        self.h_truth_arrow = sc.add_mesh_simple("/truth_axis/arrow", t0, tf0, color=_TRUTH_RGB,
                                                cast_shadow=False, receive_shadow=False,
                                                visible=False)
        self.last_map: AxisMap | None = None
        self.maps_drawn = 0
        #: set by the viewer: runs the map's job off the capture path (app/figure_worker.py)
        self.defer: Callable[[str, Callable[[], None]], None] | None = None
        self._map_at = -math.inf
        with viewer.panels.g_tabs.add_tab("Orientation"):
            self.g_rotate = gui.add_checkbox(
                "rotate the receiver", viewer.rotatable_receiver,
                hint="rings on the receiver's gizmo turn its axis; off: the scene's axis")
            self.g_rotate.on_update(lambda _e: self.set_rotatable(bool(self.g_rotate.value)))
            self.g_reset = gui.add_button("receiver axis back to the scene's")
            self.g_reset.on_click(lambda _e: self.reset_axis())
            self.g_pose = gui.add_markdown("")
            self.g_estimate = gui.add_markdown("no capture yet")
            self.g_map = gui.add_image(np.full((330, 400, 3), 150, np.uint8),
                                       label="match over the receiver axis", format="png")
            self.map_slot = ImageSlot(self.g_map)  # sent only when its pixels change
            self.g_map_text = gui.add_markdown("")

    # ------------------------------------------------------------------ receiver rotation

    def set_rotatable(self, on: bool) -> None:
        """Rings on the receiver gizmo (on), or translation only and the scene's axis (off)."""
        v = self.viewer
        v.rotatable_receiver = bool(on)
        v.h_receiver.disable_rotations = not on
        if not on:
            self.reset_axis()
        else:
            v.request_pose()

    def reset_axis(self) -> None:
        """The receiver's axis back to the scene's (the gizmo unrotated)."""
        v = self.viewer
        v.h_receiver.wxyz = (1.0, 0.0, 0.0, 0.0)
        v.h_receiver_body.wxyz = (1.0, 0.0, 0.0, 0.0)
        v.request_pose()

    def show_pose(self, axis: ArrayLike) -> None:
        """The receiver's axis, and how far it is turned from the scene's (a fast job)."""
        rest = unit(self.viewer.rest_axis)
        az, el = angles_of_axes(rest, axis)
        self.g_pose.content = (f"receiver axis {_fmt(axis)}: {float(angle_deg(axis, rest)):.1f}° "
                               f"from the scene's (azimuth {float(az):+.1f}°, elevation "
                               f"{float(el):+.1f}°)")

    # ------------------------------------------------------------------ captures

    def show_capture(self, cv: CaptureView, *, live: bool = False) -> None:
        """Arrow, cone, texts and (at most once per :data:`MAP_INTERVAL_S` for a live
        source) the orientation map of a located capture (a slow job)."""
        v = self.viewer
        session = v.session
        assert session is not None
        res = cv.result
        frame, annotation = session.last_capture or (None, None)
        if frame is None or getattr(frame, "seq", None) != cv.seq:
            frame, annotation = None, None
        truth = _annotation_axis(annotation)
        imu = getattr(frame, "orientation", None)
        imu_axis = axis_from_quaternion(imu.quaternion) if imu is not None else None
        pos = res.position_m
        fitted = pos is not None and res.axis is not None and res.axis_prior != "fixed"
        if fitted:
            assert pos is not None and res.axis is not None
            p, a = np.asarray(pos, float), np.asarray(res.axis, float)
            self.h_arrow.vertices, self.h_arrow.faces = arrow_mesh(p, a, ARROW_LENGTH_M)
            half = min(max(float(res.axis_error_deg or 0.0), MIN_CONE_DEG), 179.0)
            self.h_cone.vertices, self.h_cone.faces = cone_mesh(p, a, half, ARROW_LENGTH_M)
        self.h_arrow.visible = fitted
        self.h_cone.visible = fitted
        if truth is not None and cv.truth_m is not None:
            tv, tf = arrow_mesh(cv.truth_m, truth, ARROW_LENGTH_M, shaft_radius=0.005,
                                head_radius=0.015, head_length=0.05)
            self.h_truth_arrow.vertices, self.h_truth_arrow.faces = tv, tf
            self.h_truth_arrow.visible = True
        else:
            self.h_truth_arrow.visible = False
        self.g_estimate.content = self._estimate_text(cv, truth, imu, imu_axis)
        if pos is None or res.context is None:
            self.g_map_text.content = (f"capture {cv.seq} has no position: the map above is "
                                       "an earlier capture's" if self.maps_drawn else "")
            return
        now = time.monotonic()
        interval = MAP_INTERVAL_S if fitted else KNOWN_AXIS_MAP_INTERVAL_S
        if live and now - self._map_at < interval:
            return
        self._map_at = now
        loc = session.locator
        if self.defer is not None:
            self.defer("orientation map", lambda: self._draw_map(cv, loc, truth, imu, imu_axis))
        else:
            self._draw_map(cv, loc, truth, imu, imu_axis)

    def _draw_map(self, cv: CaptureView, loc: Locator, truth: np.ndarray | None, imu: Any,
                  imu_axis: np.ndarray | None) -> None:
        """The orientation map of a capture (its scores and figure: 0.1-0.3 s)."""
        v = self.viewer
        res = cv.result
        amap = orientation_map(loc, res)
        self.last_map = amap
        scale = v.panels.colour_scale() if v.panels is not None else state.SCALES[0]
        values, vmin, vmax, legend = state.scale_values(amap.values.reshape(-1), scale)
        marks = map_marks(amap, estimate=res.axis, error_deg=res.axis_error_deg,
                          prior_spread_deg=float(loc.axis_prior.spread_deg), truth=truth,
                          imu=imu_axis, imu_accuracy_deg=None if imu is None
                          else float(imu.accuracy_deg))
        fig = axis_map_figure(amap, values, vmin=vmin, vmax=vmax,
                              scale_label=f"capture {cv.seq}: {legend}", marks=marks)
        self.map_slot.show(figures.to_rgb(fig))
        best = amap.best_axis()
        self.g_map_text.content = (
            f"at the estimate, {amap.values.size} axes {amap.step_deg:.2g}° apart; "
            f"the best {_fmt(best)}, {float(angle_deg(best, amap.centre)):.1f}° from the "
            f"scene's axis")
        self.maps_drawn += 1

    @staticmethod
    def _estimate_text(cv: CaptureView, truth: np.ndarray | None, imu: Any,
                       imu_axis: np.ndarray | None) -> str:
        res = cv.result
        lines = [f"**capture {cv.seq}**: axis prior **{res.axis_prior}**"]
        if res.axis is not None and res.position_m is not None:
            if res.axis_prior == "fixed":
                lines.append(f"axis {_fmt(res.axis)} (known, not fitted)")
            else:
                lines.append(f"estimated axis {_fmt(res.axis)} ± "
                             f"{float(res.axis_error_deg or 0.0):.2f}° (1σ, conditional on "
                             "the position)")
        if imu is not None and imu_axis is not None:
            lines.append(f"IMU axis {_fmt(imu_axis)}, stated accuracy {imu.accuracy_deg:g}°")
        if res.imu_disagrees:
            lines.append("**warning: the IMU orientation disagrees with the signature**; "
                         "located without it")
        elif res.imu_disagrees is False:
            lines.append("the signature agrees with the IMU")
        if truth is not None and res.axis is not None:
            lines.append(f"true axis {_fmt(truth)}: error "
                         f"**{float(angle_deg(res.axis, truth)):.2f}°**")
        return "  \n".join(lines)
