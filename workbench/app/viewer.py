"""The browser viewer: viser handles over a :class:`~.session.Session`.

Every callback only posts a job to one of two :class:`~.worker.LatestWins`
runners, so drags coalesce and the server's event loop never blocks:

* the *fast* runner does what a hand on the mouse waits for: the receiver's
  pose (arrivals, predicted signature, match value, paths), picks, the
  emulator's controls, the source statistics;
* the *slow* runner locates captures, rebuilds the model and draws the match
  map and the figures.

Since issue 12's soak every capture of a source is queued and tracked in order,
and the LoS sphere, the match map and the orientation map are drawn on a third
thread, latest-wins (:mod:`.figure_worker`).

A drag therefore gets its prediction while a capture is being located. With no
browser connected nothing is located or painted (captures of a live source
are dropped and counted, a replay waits), and a replay without ``loop`` stops
at its end. An error of a job is shown in the GUI under the job's key, and
cleared when a job of that key next succeeds.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import viser
from numpy.typing import ArrayLike

from ..capture import AnnotationFrame, CaptureFrame, CaptureSource
from ..match import LocateOptions
from ..physics.images import reflection_paths
from ..scene import Scene
from . import figures, state
from .figure_worker import CaptureQueue, FigureWorker
from .obstacles import ObstacleLayer
from .orientation import OrientationLayer
from .panels import Panels, match_map_image
from .session import CaptureView, PoseView, Session
from .tracking import TrackingLayer
from .worker import LatestWins

if TYPE_CHECKING:
    from ..study.online import OnlineOptions
    from .calibration import RoomRefinement

__all__ = ["Viewer", "SourceKind", "GIZMO_SCALE_PX"]

SourceKind = Literal["emulator", "serial", "replay", "none"]

#: capture period of the device (10 Hz); a replay at speed 1 is paced at it
DEVICE_PERIOD_S = 0.1

#: length of the gizmos' arrows on screen, px (the same at any zoom)
GIZMO_SCALE_PX = 150.0

#: a live source's match map (a matplotlib figure, ~0.1 s) is redrawn at most this often
MAP_INTERVAL_S = 1.0

#: a live source's LoS sphere (a mesh clipped to the room and its colours, ~20 ms, a few
#: hundred kB to each browser) is repainted at most this often; the estimate is per capture.
#: Once a second (was 0.25 s): a user needs no more, and headless Chromium's memory grew
#: about 0.2 MB per repainted sphere in a viser-only experiment (viser 1.1.1 disposes the
#: old one). The browser's growth in the soak did not fall with it (bench_track_viewer:
#: 46 MB a minute at 0.25 s over 10 minutes, 70 MB a minute at 1 s over 3): in the same
#: experiment each GUI image update (the match and orientation maps) grew it by its decoded
#: bitmap, 0.5 MB (viser revokes the image's URL), and line, mesh and markdown updates not
SPHERE_INTERVAL_S = 1.0

#: keys of the jobs that run on the slow runner
_SLOW = ("capture", "model", "repaint", "export", "obstacles")

_RECEIVER_RGB = (30, 110, 230)
_DEVICE_RGB = (200, 30, 30)
_ESTIMATE_RGB = (20, 200, 60)
_ALT_RGB = (255, 140, 0)
_TRUTH_RGB = (220, 0, 200)
_MAX_ALT_LABELS = 6


class Viewer:
    """The viewer of one scene and one capture source.

    ``start()`` binds the server (``host``/``port``; ``port=0`` picks a free
    one, a busy port is an ``OSError``), draws the scene and starts reading the
    source; ``stop()`` undoes it. Attributes named ``h_*`` are the viser
    handles (tests read them). ``rotatable_receiver`` adds rotation rings to
    the receiver's gizmo (translation only by default). ``require_client``:
    locate and paint only while a browser is connected. Figures go to
    ``export_dir``.
    """

    def __init__(self, scene: Scene, *, source: CaptureSource | None = None,
                 source_kind: SourceKind = "none", host: str = "127.0.0.1", port: int = 8080,
                 receiver_m: tuple[float, float, float] | None = None,
                 options: LocateOptions | None = None, verbose: bool = False,
                 rotatable_receiver: bool = False, require_client: bool = True,
                 export_dir: str | Path | None = None, track: bool = True,
                 refine_room: OnlineOptions | None = None,
                 range_scale: bool | None = None) -> None:
        self.scene = scene
        self.track = track  # captures go through the tracker (the GUI's toggle: tracking)
        #: the tracker's range scale (None: on unless the room is refined online)
        self.range_scale = refine_room is None if range_scale is None else bool(range_scale)
        self.tracking: TrackingLayer | None = None
        self.refine_room = refine_room  # online refinement of the room (app/calibration.py)
        self.refinement: RoomRefinement | None = None
        self.source = source
        self.source_kind: SourceKind = source_kind if source is not None else "none"
        self.host = host
        self.port = port
        self.verbose = verbose
        self.rotatable_receiver = rotatable_receiver
        self.require_client = require_client
        self.export_dir = Path(export_dir) if export_dir is not None else Path.cwd() / "figures"
        self.room_size = np.asarray(scene.room.size_m, dtype=float)
        rx = np.asarray(receiver_m if receiver_m is not None else (2.6, 1.7, 1.27), float)
        self.receiver_m = state.clamp_to_room(rx, self.room_size, margin=0.05)
        self.device_m = self.receiver_m.copy()
        self.rest_axis = np.asarray(scene.receiver_axis, dtype=float)
        self._options = options
        self.session: Session | None = None
        self.server: viser.ViserServer | None = None
        self.worker: LatestWins | None = None  # fast: poses, picks, source controls
        self.slow: LatestWins | None = None  # captures, model, match map, figures
        self.figures: FigureWorker | None = None  # sphere, match map, orientation map
        self.capture_queue: CaptureQueue | None = None  # every capture, tracked in order
        self.panels: Panels | None = None
        self.orientation: OrientationLayer | None = None  # arrow, cone, orientation map
        self.obstacle_layer: ObstacleLayer | None = None
        self.last_pose: PoseView | None = None
        self.last_capture: CaptureView | None = None
        self.pose_updates = 0
        self.captures_shown = 0
        self.captures_skipped = 0
        self.captures_without_client = 0
        self.exported: list[Path] = []
        self.errors: list[str] = []
        self.sphere_mesh: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)),
                                                          np.zeros((0, 3), np.int64))
        self.sphere_values: np.ndarray | None = None
        self.sphere_glb = b""
        self.sphere_colors: np.ndarray | None = None  # (V, 3) uint8 sRGB of the vertices
        self.sphere_range = (0.0, 1.0)  # the values at the legend's two ends
        self._unit_sphere: tuple[np.ndarray, np.ndarray] | None = None
        self.sphere_radius = 0.0
        self._clients: set[int] = set()
        self._client_event = threading.Event()
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None
        self._replay_paused = False
        self._replay_steps = 0
        self._replay_speed = 1.0
        self._wake = threading.Event()

    # ------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        port = self.server.get_port() if self.server is not None else self.port
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{port}"

    @property
    def clients(self) -> int:
        """Browsers connected now."""
        return len(self._clients)

    def start(self) -> Viewer:
        if self.server is not None:
            return self
        self.session = Session(self.scene, options=self._options)
        self.worker = LatestWins(on_error=self._job_failed, on_success=self._job_done,
                                 name="workbench-view-fast")
        self.slow = LatestWins(on_error=self._job_failed, on_success=self._job_done,
                               name="workbench-view-slow")
        self.figures = FigureWorker(on_error=self._job_failed, on_success=self._job_done,
                                    hold=self._tracker_behind)
        self.capture_queue = CaptureQueue(self.on_capture, self.submit,
                                          on_skip=self._capture_skipped,
                                          keep_all=lambda: self.tracking is None
                                          or self.tracking.enabled)
        self.server = viser.ViserServer(host=self.host, port=self.port, verbose=self.verbose)
        if self.port and self.server.get_port() != self.port:  # viser moved to another port
            bound = self.server.get_port()
            self.server.stop()
            self.server = None
            self.worker.stop()
            self.slow.stop()
            self.figures.stop()
            raise OSError(f"port {self.port} is in use (the next free one was {bound})")
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        self._build_scene()
        emu_t = self.scene.air.temperature_c
        if self.refine_room is not None:
            from .calibration import RoomRefinement

            self.refinement = RoomRefinement(self, self.refine_room)
        self.panels = Panels(self.server, self.session, self, source_kind=self.source_kind,
                             emulator_temperature_c=emu_t,
                             model_extra=None if self.refinement is None
                             else self.refinement.build_gui)
        self.tracking = TrackingLayer(self.server, self.session, enabled=self.track,
                                      device=self._follow_device, range_scale=self.range_scale)
        self.orientation = OrientationLayer(self)
        self.orientation.defer = self.figures.submit  # its map off the capture path
        self.obstacle_layer = ObstacleLayer.create(  # None in an empty room
            self.server, self.scene, receiver_m=lambda: self.receiver_m,
            on_moved=self.request_obstacles, gizmo_scale_px=GIZMO_SCALE_PX)
        self.request_pose()
        self.submit("sphere", self._predicted_sphere)
        if self.source is not None:
            self.source.start()
            self._reader = threading.Thread(target=self._read_source, daemon=True,
                                            name="workbench-view-source")
            self._reader.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._client_event.set()
        if self.capture_queue is not None:
            self.capture_queue.close()
        if self.source is not None:
            self.source.stop()
        if self._reader is not None:
            self._reader.join(5.0)
        for w in (self.worker, self.slow):
            if w is not None:
                w.stop()
        if self.figures is not None:
            self.figures.stop()
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> Viewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _client_connected(self, client: viser.ClientHandle) -> None:
        self._clients.add(client.client_id)
        self._client_event.set()

    def _client_disconnected(self, client: viser.ClientHandle) -> None:
        self._clients.discard(client.client_id)
        if not self._clients:
            self._client_event.clear()

    def submit(self, key: str, job: Callable[[], None]) -> None:
        """Post a job: the keys of :data:`_SLOW` to the slow runner, others to the fast one."""
        w = self.slow if key in _SLOW else self.worker
        if w is not None:
            w.submit(key, job)

    def wait_idle(self, timeout: float | None = 10.0) -> bool:
        """Wait until every posted job ran on both runners (tests and benchmarks)."""
        end = time.monotonic() + (timeout if timeout is not None else 1e9)
        if self.worker is None or self.slow is None:
            return False
        for _ in range(3):  # a slow job posts a fast one, and the other way round
            for w in (self.slow, self.figures, self.worker):
                if w is not None and not w.wait_idle(max(0.0, end - time.monotonic())):
                    return False
        return True

    # ------------------------------------------------------------------ errors (Controls)

    def report(self, key: str, error: str | None) -> None:
        """Show (or clear, with None) an error under ``key`` in the banner and on stderr."""
        if error is not None:
            text = f"{key}: {error}"
            self.errors.append(text)
            print(f"workbench view: {text}", file=sys.stderr)
        if self.panels is not None:
            self.panels.set_error(key, error)

    def _job_failed(self, key: str, exc: BaseException) -> None:
        self.report(key, f"{type(exc).__name__}: {exc}")

    def _job_done(self, key: str) -> None:
        if self.panels is not None and key in self.panels.errors():
            self.panels.set_error(key, None)

    # ------------------------------------------------------------------ scene

    def _build_scene(self) -> None:
        assert self.server is not None and self.session is not None
        sc = self.server.scene
        s = self.scene
        size = self.room_size
        sc.set_up_direction("+z")
        sc.configure_environment_map(None)
        sc.configure_default_lights(True, cast_shadow=False)
        cam = self.server.initial_camera
        cam.position = (size[0] * 2.2, -size[1] * 0.6, size[2] * 2.0)
        cam.look_at = tuple(size * 0.5)
        self.h_room = sc.add_line_segments("/room/edges", state.room_edges(size),
                                           (60, 60, 60), thickness=0.012)
        fv, ff = state.floor_quad(size)
        self.h_floor = sc.add_mesh_simple("/room/floor", fv, ff, color=(235, 232, 225),
                                          side="double", cast_shadow=False,
                                          receive_shadow=False)
        self.h_axes = sc.add_frame("/axes", axes_length=0.5, axes_radius=0.012)
        # the room's size at the ends of the three edges from the origin (corners: away
        # from where a receiver usually is)
        self.h_labels = {
            "x": sc.add_label("/labels/x", f"x = {size[0]:.2f} m", position=(size[0], 0, 0),
                              anchor="top-left"),
            "y": sc.add_label("/labels/y", f"y = {size[1]:.2f} m", position=(0, size[1], 0),
                              anchor="bottom-left"),
            "z": sc.add_label("/labels/z", f"z = {size[2]:.2f} m", position=(0, 0, size[2]),
                              anchor="bottom-right"),
            "origin": sc.add_label("/labels/origin", "(0, 0, 0)", position=(0, 0, 0),
                                   anchor="top-right"),
        }
        base = np.asarray(s.base_position_m)
        self.h_base = sc.add_box("/base/body", color=(90, 90, 90), dimensions=(0.14,) * 3,
                                 position=tuple(base), cast_shadow=False,
                                 receive_shadow=False)
        self.h_labels["base"] = sc.add_label("/base/label", "base station",
                                             position=tuple(base + [0, 0, 0.1]),
                                             anchor="bottom-center")
        tip = base + 0.5 * np.asarray(s.base_axis)
        self.h_base_axis = sc.add_line_segments("/base/axis", np.stack([[base, tip]]),
                                                (20, 20, 20), thickness=0.015)
        self.h_receiver = sc.add_transform_controls(
            "/receiver", scale=GIZMO_SCALE_PX, fixed=True, line_width=5.0, position=tuple(self.receiver_m),
            disable_rotations=not self.rotatable_receiver, depth_test=False)
        self.h_receiver_body = sc.add_icosphere("/rx/body", radius=0.05, color=_RECEIVER_RGB,
                                                position=tuple(self.receiver_m),
                                                cast_shadow=False, receive_shadow=False)
        self.h_receiver_axis = sc.add_line_segments(
            "/rx/body/axis", np.stack([[np.zeros(3), 0.3 * self.rest_axis]]), _RECEIVER_RGB,
            thickness=0.015)
        # labels are drawn over everything and picked like objects: none where a gizmo's
        # arrows (+x, +y, +z) are
        self.h_labels["receiver"] = sc.add_label("/rx/body/label", "receiver",
                                                 position=(-0.08, -0.08, -0.08),
                                                 anchor="top-right")
        self.h_images: list[viser.PointCloudHandle] = [
            sc.add_point_cloud(f"/images/class{k}", np.zeros((1, 3)), (0, 0, 0),
                               point_size=0.04 + 0.04 * k, point_shape="circle",
                               precision="float32")
            for k in range(4)]
        self.h_paths = sc.add_line_segments("/paths", np.zeros((1, 2, 3)), (0, 0, 0),
                                            thickness=0.008)
        # never an empty GLB: the browser's loader fails on one, and the canvas goes
        self.h_sphere = sc.add_glb("/los/sphere", self._sphere_glb(self._predicted_radius()),
                                   cast_shadow=False, receive_shadow=False, visible=False)
        self.h_estimate = sc.add_icosphere("/estimate", radius=0.05, color=_ESTIMATE_RGB,
                                           visible=False, cast_shadow=False)
        self.h_alternatives = sc.add_point_cloud("/alternatives", np.zeros((1, 3)), _ALT_RGB,
                                                 point_size=0.09, point_shape="diamond",
                                                 visible=False)
        self.h_truth = sc.add_icosphere("/truth", radius=0.04, color=_TRUTH_RGB,
                                        visible=False, cast_shadow=False)
        self.h_error = sc.add_line_segments("/truth/error", np.zeros((1, 2, 3)),
                                            _TRUTH_RGB, thickness=0.01, visible=False)
        # mode labels sit left of their points on screen (anchored right), off the
        # gizmo's arrows: a label is picked like any object and would take the drag
        self.h_mode_labels = {
            "estimate": sc.add_label("/modes/estimate", "estimate", visible=False,
                                     anchor="bottom-right"),
            "truth": sc.add_label("/modes/truth", "truth", visible=False, anchor="top-right"),
            **{f"alt{i}": sc.add_label(f"/modes/alt{i}", f"{i}", visible=False,
                                       anchor="bottom-right")
               for i in range(1, _MAX_ALT_LABELS + 1)}}
        # the colour legend of the sphere: a bar above the room facing the default
        # camera, low values on the left (a mesh drawn like the sphere: same colours)
        eye, look = np.asarray(cam.position, float), size * 0.5
        view = (look - eye) / np.linalg.norm(look - eye)
        right = np.cross(view, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, view)
        legend_w = self.legend_width_m = min(2.0, 0.5 * float(size[1]))
        c = np.array([0.5 * size[0], 0.5 * size[1], size[2] + 0.45])
        self.legend_center = c
        self.legend_axis = right
        strip = state.legend_strip(c - 0.5 * legend_w * right, c + 0.5 * legend_w * right,
                                   0.15 * up)
        self.h_legend = sc.add_glb("/legend/bar", state.mesh_glb(*strip), cast_shadow=False,
                                   receive_shadow=False, visible=False)
        self.h_legend_labels = {
            "title": sc.add_label("/legend/title", "LoS sphere colour", visible=False,
                                  position=tuple(c + 0.12 * up), anchor="bottom-center"),
            "low": sc.add_label("/legend/low", "", visible=False,
                                position=tuple(c - 0.5 * legend_w * right - 0.12 * up),
                                anchor="top-left"),
            "high": sc.add_label("/legend/high", "", visible=False,
                                 position=tuple(c + 0.5 * legend_w * right - 0.12 * up),
                                 anchor="top-right")}
        self.h_receiver.on_update(self._on_receiver_drag)
        self.h_sphere.on_click(self._on_sphere_click)
        self.h_device: viser.TransformControlsHandle | None = None
        self.h_device_body: viser.BoxHandle | None = None
        if self.source_kind == "emulator":
            self.h_device = sc.add_transform_controls(
                "/emulator/device", scale=GIZMO_SCALE_PX, fixed=True, line_width=5.0,
                position=tuple(self.device_m), disable_rotations=True, depth_test=False,
                visible=False)
            self.h_device_body = sc.add_box("/emulator/body", color=_DEVICE_RGB,
                                            dimensions=(0.12,) * 3, opacity=0.45,
                                            position=tuple(self.device_m), cast_shadow=False,
                                            receive_shadow=False)
            self.h_labels["device"] = sc.add_label("/emulator/body/label", "emulated device",
                                                   position=(-0.08, -0.08, -0.08),
                                                   anchor="bottom-right")
            self.h_device.on_update(self._on_device_drag)

    # ------------------------------------------------------------------ callbacks

    def _on_receiver_drag(self, event: viser.TransformControlsEvent) -> None:
        p = np.asarray(self.h_receiver.position, float)
        c = state.clamp_to_room(p, self.room_size)
        if not np.allclose(p, c, atol=1e-9):  # out of the room: the gizmo snaps back
            self.h_receiver.position = tuple(c)
        self._move_receiver(c)
        if event.phase == "end" and self.last_capture is None:
            self.submit("sphere", self._predicted_sphere)

    def _move_receiver(self, p: np.ndarray) -> None:
        self.receiver_m = p
        self.h_receiver_body.position = tuple(p)
        if self.rotatable_receiver:
            self.h_receiver_body.wxyz = self.h_receiver.wxyz
        self.request_pose()

    def _on_device_drag(self, event: viser.TransformControlsEvent) -> None:
        handle, source = self.h_device, self.source
        if handle is None or source is None or not hasattr(source, "set_receiver"):
            return
        p = np.asarray(handle.position, float)
        c = state.clamp_to_room(p, self.room_size)
        if not np.allclose(p, c, atol=1e-9):
            handle.position = tuple(c)
        self.device_m = c
        if self.h_device_body is not None:
            self.h_device_body.position = tuple(c)
        self.submit("device", lambda: source.set_receiver(c))

    def _follow_device(self, truth_m: np.ndarray) -> None:
        """The emulated device's box follows its truth (a walking device), unless its gizmo
        is out for a drag."""
        if self.h_device_body is None or (self.h_device is not None and self.h_device.visible):
            return
        self.device_m = np.asarray(truth_m, float).copy()
        self.h_device_body.position = tuple(self.device_m)

    def _on_sphere_click(self, event: viser.SceneNodePointerEvent[Any]) -> None:
        self.submit("pick", lambda: self._pick(event.ray_origin, event.ray_direction))

    def set_receiver(self, position_m: ArrayLike, axis: ArrayLike | None = None) -> None:
        """Move the receiver gizmo, then update as a drag does (same job, same coalescing)."""
        p = state.clamp_to_room(position_m, self.room_size)
        self.h_receiver.position = tuple(p)
        if axis is not None:
            self.h_receiver.wxyz = tuple(state.quat_from_vectors(self.rest_axis, axis))
            self.h_receiver_body.wxyz = self.h_receiver.wxyz
        self._move_receiver(p)

    def set_device_mode(self, on: bool) -> None:
        """Controls: the gizmo moves the emulated device (on) or the receiver (off)."""
        if self.h_device is None:
            return
        if on:
            self.h_device.position = tuple(self.device_m)
        self.h_device.visible = on
        self.h_receiver.visible = not on

    def set_source(self, **changes: float) -> None:
        """Controls: the emulator's SNR (``snr_db``) or air (``temperature_c``)."""
        src = self.source

        def job() -> None:
            if "snr_db" in changes:
                src.set_snr(changes["snr_db"])  # type: ignore[union-attr]
            if "temperature_c" in changes:
                src.set_air(temperature_c=changes["temperature_c"])  # type: ignore[union-attr]

        if src is not None and hasattr(src, "set_air"):
            self.submit("source", job)

    def _pick(self, origin: ArrayLike, direction: ArrayLike) -> None:
        cap = self.last_capture
        radius = self.sphere_radius
        if radius <= 0:
            return
        p = state.pick_on_sphere(origin, direction, self.scene.base_position_m, radius,
                                 self.room_size)
        if p is None:
            return
        if cap is not None and len(cap.result.candidates_m):
            cands = np.asarray(cap.result.candidates_m)
            p = cands[state.nearest_index(p, cands)]
        self.set_receiver(p)

    def request_pose(self) -> None:
        self.submit("pose", self._update_pose)

    def request_model(self) -> None:
        self.submit("model", self.apply_model)

    def request_repaint(self) -> None:
        self.submit("repaint", self._repaint)

    def request_export(self, client: viser.ClientHandle | None) -> None:
        def job() -> None:
            self.export_figures(client)

        self.submit("export", job)

    # ------------------------------------------------------------------ fast jobs

    def receiver_axis(self) -> np.ndarray:
        if not self.rotatable_receiver:
            return self.rest_axis / np.linalg.norm(self.rest_axis)
        return state.quat_rotate(self.h_receiver.wxyz, self.rest_axis)

    def _update_pose(self) -> None:
        assert self.session is not None and self.server is not None
        session = self.session
        pv = session.pose(self.receiver_m, self.receiver_axis())
        self.last_pose = pv
        panels = self.panels
        arr = pv.arrivals
        max_d, max_o, n_paths = (panels.display_limits() if panels is not None
                                 else (10.0, 3, 6))
        mask = state.select_arrivals(arr.distance_m, arr.order, max_distance_m=max_d,
                                     max_order=max_o)
        cls = state.size_classes(arr.amplitude)
        colors = state.order_colors(arr.order)
        top = state.strongest(arr.amplitude, mask, n_paths)
        if self.obstacle_layer is not None:  # obstacle reflections and blocked paths: its own
            top = self.obstacle_layer.show_rays(session.paths(pv.position_m, pv.axis), arr, top,
                                                max_distance_m=max_d, max_order=max_o, n=n_paths)
        lines = reflection_paths(self.scene.base_position_m, self.room_size,
                                 arr.image_m[top], pv.position_m)
        seg, seg_col = state.path_segments(lines, colors[top])
        meas = session.measured
        measured = None
        if meas is not None:
            measured = (meas.distance_m, np.asarray(meas.values, float).reshape(-1))
        with self.server.atomic():
            for k, h in enumerate(self.h_images):
                # order 0 is the base station itself: its box stands there
                sel = mask & (cls == k) & (arr.order > 0)
                if sel.any():
                    h.points = arr.image_m[sel].astype(np.float32)
                    h.colors = colors[sel]
                    h.visible = True
                else:
                    h.visible = False
            self.h_paths.points = seg
            self.h_paths.colors = seg_col
            if panels is not None:
                panels.show_pose(pv, mask, measured)
            if self.orientation is not None:
                self.orientation.show_pose(pv.axis)
        self.pose_updates += 1

    def _predicted_radius(self) -> float:
        base = np.asarray(self.scene.base_position_m)
        return float(np.linalg.norm(self.receiver_m - base))

    def _sphere_glb(self, radius: float) -> bytes:
        """The uncoloured sphere of ``radius`` (or a tiny one when none is in the room)."""
        if self._unit_sphere is None:
            self._unit_sphere = state.unit_icosphere(5)
        v, f = state.los_sphere(self.scene.base_position_m, radius, self.room_size,
                                unit=self._unit_sphere)
        if len(f) == 0:
            v, f = state.unit_icosphere(0)
            v = 1e-3 * v + np.asarray(self.scene.base_position_m)
        return state.mesh_glb(v, f, np.full(v.shape, 200, np.uint8))

    def _predicted_sphere(self) -> None:
        """Before any capture: the sphere through the receiver, uncoloured."""
        if self.last_capture is not None:
            return
        self._paint_sphere(self._predicted_radius())

    def _paint_sphere(self, radius: float, cand: np.ndarray | None = None,
                      values: np.ndarray | None = None, vmin: float = 0.0, vmax: float = 1.0,
                      step_rad: float = 0.017) -> None:
        """The LoS sphere of ``radius``, painted with the candidates' scaled values if given."""
        if self._unit_sphere is None:
            self._unit_sphere = state.unit_icosphere(5)
        v, f = state.los_sphere(self.scene.base_position_m, radius, self.room_size,
                                unit=self._unit_sphere)
        painted = None
        if cand is not None and values is not None and cand.size:
            painted = state.paint_sphere(v, self.scene.base_position_m, cand, values,
                                         max_angle_rad=3.0 * step_rad)
        self.sphere_mesh = (v, f)
        self.sphere_values = painted
        self.sphere_radius = radius
        if len(f) == 0:
            self.h_sphere.visible = False
            return
        colors = (np.broadcast_to(np.array([200, 200, 210], np.uint8), v.shape)
                  if painted is None else state.colormap(painted, vmin=vmin, vmax=vmax))
        self.sphere_colors = np.asarray(colors)
        self.sphere_range = (vmin, vmax)
        self.sphere_glb = state.mesh_glb(v, f, colors)
        self.h_sphere.glb_data = self.sphere_glb
        self.h_sphere.visible = True

    # ------------------------------------------------------------------ slow jobs

    def on_capture(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> None:
        """Locate a capture and show it (a slow job)."""
        assert self.session is not None
        cv = (self.tracking.locate(frame, annotation) if self.tracking is not None
              else self.session.locate(frame, annotation))
        if self.refinement is not None:
            self.refinement.on_located(frame, cv)
        self._show_capture(cv)
        if self.tracking is not None:
            self.tracking.show()
        self.request_pose()

    def _repaint(self) -> None:
        if self.last_capture is not None:
            self._show_capture(self.last_capture, count=False)

    def _show_capture(self, cv: CaptureView, *, count: bool = True) -> None:
        """The capture's numbers now (estimate, alternatives, truth, texts); its sphere, match
        map and orientation map on the figure worker (:mod:`.figure_worker`)."""
        if self.server is None or self.session is None:  # stopped meanwhile
            return
        res = cv.result
        self.last_capture = cv
        live = count and self.source_kind in ("emulator", "serial")
        pos = res.position_m
        with self.server.atomic():
            if pos is not None:
                self.h_estimate.position = tuple(np.asarray(pos, float))
                self.h_estimate.visible = True
            else:
                self.h_estimate.visible = False
            alts = [np.asarray(a, float) for a in res.alternatives_m]
            if alts:
                self.h_alternatives.points = np.stack(alts).astype(np.float32)
                self.h_alternatives.visible = True
            else:
                self.h_alternatives.visible = False
            self._label_modes(cv)
            if cv.truth_m is not None:
                self.h_truth.position = tuple(cv.truth_m)
                self.h_truth.visible = True
                if pos is not None:
                    self.h_error.points = np.stack([[np.asarray(pos, float), cv.truth_m]])
                    self.h_error.visible = True
            else:
                self.h_truth.visible = False
                self.h_error.visible = False
            if self.panels is not None:
                self.panels.show_capture(cv, None, self.panels.g_legend_text.content)
        if self.orientation is not None:
            self.orientation.show_capture(cv, live=live)
        if count:
            self.captures_shown += 1
        if self.figures is not None:  # per figure the newest capture's wins
            self.figures.request("sphere", lambda: self._draw_sphere(cv),
                                 min_interval_s=SPHERE_INTERVAL_S if live else 0.0)
            if cv.result.theta.size:  # a grid (a full search): its map; a local one keeps it
                self.figures.request("match map", lambda: self._draw_match_map(cv),
                                     min_interval_s=MAP_INTERVAL_S if live else 0.0)

    def _draw_sphere(self, cv: CaptureView) -> None:
        """The LoS sphere of a capture painted with its candidates' values, and its legend
        (a figure job)."""
        if self.server is None or self.session is None:  # stopped meanwhile
            return
        res = cv.result
        cand = np.asarray(res.candidates_m, float).reshape(-1, 3)
        scale = self.panels.colour_scale() if self.panels is not None else state.SCALES[0]
        step = float(self.session.options.grid_step_rad or 0.017)
        values, vmin, vmax, legend = state.scale_values(res.match, scale)
        d_los = res.d_los_m
        with self.server.atomic():
            if d_los is not None and math.isfinite(d_los) and d_los > 0:
                self._paint_sphere(float(d_los), cand, values, vmin, vmax, step)
                self._show_legend(scale, vmin, vmax)
            else:
                self.h_sphere.visible = False
            if self.panels is not None:
                self.panels.g_legend_text.content = legend

    def _draw_match_map(self, cv: CaptureView) -> None:
        """The match map of a capture with a grid of candidates (a figure job, at most once
        per :data:`MAP_INTERVAL_S` for a live source)."""
        if self.server is None or self.session is None or not cv.result.theta.size:
            return  # a local search has no grid: the map keeps the last full search's
        scale = self.panels.colour_scale() if self.panels is not None else state.SCALES[0]
        step = float(self.session.options.grid_step_rad or 0.017)
        image, _, _, _, _, _ = match_map_image(cv, scale=scale, step_rad=step,
                                               center=np.asarray(self.scene.base_position_m,
                                                                 float))
        if image is not None and self.panels is not None:
            self.panels.heatmap.show(image)  # app/images.py: only new pixels are sent

    def _show_legend(self, scale: str, vmin: float, vmax: float) -> None:
        lab = self.h_legend_labels
        if scale == "rank":
            lab["low"].text, lab["high"].text = "worst", "best"
            lab["title"].text = "LoS sphere: rank of the match value"
        else:
            lab["low"].text, lab["high"].text = f"{vmin:.3g}", f"{vmax:.3g} (best)"
            lab["title"].text = "LoS sphere: match value minus the best"
        self.h_legend.visible = True
        for h in lab.values():
            h.visible = True

    def _label_modes(self, cv: CaptureView) -> None:
        res = cv.result
        labels = self.h_mode_labels
        for h in labels.values():
            h.visible = False
        lift = np.array([-0.06, -0.06, 0.06])
        if res.position_m is not None:
            labels["estimate"].position = tuple(np.asarray(res.position_m, float) + lift)
            labels["estimate"].visible = True
        for i, a in enumerate(res.alternatives_m[:_MAX_ALT_LABELS], start=1):
            h = labels[f"alt{i}"]
            text = f"alternative {i}"
            ratios = list(res.alternatives_likelihood_ratio)
            if len(ratios) >= i:
                text += f" (likelihood ratio {ratios[i - 1]:.2g})"
            elif len(cv.scores) > i:
                text += f" ({cv.scores[i] - cv.scores[0]:+.2f})"
            h.text = text
            h.position = tuple(np.asarray(a, float) + lift)
            h.visible = True
        if cv.truth_m is not None:
            labels["truth"].position = tuple(np.asarray(cv.truth_m, float) - [0.06, 0.06, 0.06])
            labels["truth"].visible = True

    def apply_model(self) -> None:
        """The model panel changed: rebuild the model, re-run the match and the prediction."""
        assert self.session is not None and self.panels is not None
        self.session.apply(self.panels.model_settings())
        self.panels.show_model_status()
        self.request_pose()
        cv = self.session.relocate()
        if cv is not None:
            self._show_capture(cv)
            self.request_pose()

    def request_obstacles(self, scene: Scene) -> None:
        self.submit("obstacles", lambda: self.apply_obstacles(scene))

    def apply_obstacles(self, scene: Scene) -> None:
        """An obstacle was moved: rebuild the model with ``scene``, re-run prediction and match."""
        assert self.session is not None
        self.session.set_base_scene(scene)
        self.request_pose()
        cv = self.session.relocate()
        if cv is not None:
            self._show_capture(cv)
            self.request_pose()

    def export_figures(self, client: viser.ClientHandle | None = None) -> list[Path]:
        """Write the signature and the match map as PNGs to ``export_dir`` (and offer them
        to ``client`` as downloads). Returns the files written."""
        assert self.session is not None
        self.export_dir.mkdir(parents=True, exist_ok=True)
        out: dict[str, bytes] = {}
        cv, pv = self.last_capture, self.last_pose
        tag = f"capture{cv.seq}" if cv is not None else "model"
        if pv is not None:
            meas = self.session.measured
            x = pv.predicted.distance_m
            y_meas = (np.interp(x, meas.distance_m, np.asarray(meas.values, float).reshape(-1))
                      if meas is not None else None)
            title = (f"receiver at ({', '.join(f'{v:.2f}' for v in pv.position_m)}) m"
                     + (f", match value {pv.score:.3f}" if pv.score is not None else ""))
            out[f"signature-{tag}.png"] = figures.to_png(
                figures.signature_figure(x, pv.predicted.values, y_meas, title=title))
        if cv is not None and cv.result.theta.size:
            scale = self.panels.colour_scale() if self.panels is not None else state.SCALES[0]
            res = cv.result
            values, vmin, vmax, legend = state.scale_values(res.match, scale)
            _, _, _, _, _, marks = match_map_image(
                cv, scale=scale, step_rad=float(self.session.options.grid_step_rad or 0.017),
                center=np.asarray(self.scene.base_position_m, float))
            fig = figures.match_map_figure(
                res.theta, res.phi, values, vmin=vmin, vmax=vmax, scale_label=legend,
                marks=marks, step_rad=float(self.session.options.grid_step_rad or 0.017),
                size_px=(800, 660), dpi=150)
            out[f"match-map-{tag}.png"] = figures.to_png(fig)
        paths = []
        for name, data in out.items():
            p = self.export_dir / name
            p.write_bytes(data)
            paths.append(p)
            if client is not None:
                client.send_file_download(name, data)
        self.exported.extend(paths)
        if self.panels is not None:
            self.panels.show_export("wrote " + ", ".join(str(p) for p in paths) if paths
                                    else "nothing to export yet")
        return paths

    # ------------------------------------------------------------------ source thread

    def replay_control(self, *, paused: bool | None = None, step: bool = False,
                       speed: float | None = None, seek: int | None = None) -> None:
        """Replay pacing: pause/play, one step, speed factor, seek by seq."""
        if paused is not None:
            self._replay_paused = paused
        if step:
            self._replay_steps += 1
        if speed is not None and speed > 0:
            self._replay_speed = float(speed)
        if seek is not None and hasattr(self.source, "seek"):
            self.source.seek(seek)  # type: ignore[union-attr]
        self._wake.set()

    def _wanted(self) -> bool:
        return not self.require_client or bool(self._clients)

    def _read_source(self) -> None:
        src = self.source
        assert src is not None
        notes: dict[int, AnnotationFrame] = {}
        last_stats = 0.0
        replay = self.source_kind == "replay"
        while not self._stop.is_set():
            if replay and (not self._wanted()
                           or (self._replay_paused and not self._replay_steps)):
                # a replay waits: for a browser, or for play / step
                self._wake.wait(0.5)
                self._wake.clear()
                continue
            frame = src.get(timeout=0.25)
            now = time.monotonic()
            if now - last_stats > 0.5 and self._wanted():
                last_stats = now
                self._post_stats()
            if frame is None:
                if src.state.value == "closed":  # the end of a replay (or a closed port)
                    self._post_stats()
                    self._stop.wait(0.5)
                continue
            if isinstance(frame, AnnotationFrame):
                notes = {frame.seq: frame}
                continue
            ann = notes.pop(frame.seq, None)
            if not self._wanted():  # nobody looks: drop it, count it
                self.captures_without_client += 1
                continue
            if self.capture_queue is not None:  # every capture tracked, in order
                self.capture_queue.post(frame, ann)
                while replay and len(self.capture_queue) > 1 and not self._stop.is_set():
                    self._stop.wait(0.02)  # a replay waits for the tracker: none dropped
            if replay:
                if self._replay_steps:
                    self._replay_steps -= 1
                self._wake.clear()
                self._wake.wait(DEVICE_PERIOD_S / self._replay_speed)

    def _tracker_behind(self) -> bool:
        """Captures are waiting to be tracked: the figures wait (app/figure_worker.py)."""
        return self.capture_queue is not None and len(self.capture_queue) > 1

    def _capture_skipped(self) -> None:
        self.captures_skipped += 1  # the capture queue's backlog dropped its oldest

    def _post_stats(self) -> None:
        panels, source = self.panels, self.source
        if panels is not None and source is not None:
            stats = source.stats
            skipped, without = self.captures_skipped, self.captures_without_client

            def show() -> None:
                panels.show_stats(stats, skipped, without)

            self.submit("stats", show)
