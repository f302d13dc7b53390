"""The browser viewer: viser handles over a :class:`~.session.Session`.

Every callback only posts a job to a :class:`~.worker.LatestWins` runner (so
drags coalesce and the server's event loop never blocks); the jobs call the
session (the model) and the pure functions of :mod:`.state`, and assign the
results to viser handles. Errors of a job are shown in the GUI.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np
import viser
import viser.uplot

from ..capture import AnnotationFrame, CaptureFrame, CaptureSource
from ..scene import Scene
from . import state
from .panels import Panels
from .session import CaptureView, PoseView, Session
from .worker import LatestWins

__all__ = ["Viewer", "SourceKind"]

SourceKind = Literal["emulator", "serial", "replay", "none"]

#: capture period of the device (10 Hz); a replay at speed 1 is paced at it
DEVICE_PERIOD_S = 0.1


class Viewer:
    """The viewer of one scene and one capture source.

    ``start()`` binds the server (``host``/``port``; ``port=0`` picks a free
    one), draws the scene and starts reading the source; ``stop()`` undoes it.
    Attributes named ``h_*`` are the viser handles (tests read them).
    """

    def __init__(self, scene: Scene, *, source: CaptureSource | None = None,
                 source_kind: SourceKind = "none", host: str = "127.0.0.1", port: int = 8080,
                 receiver_m: tuple[float, float, float] | None = None,
                 options: Any | None = None, verbose: bool = False) -> None:
        self.scene = scene
        self.source = source
        self.source_kind: SourceKind = source_kind if source is not None else "none"
        self.host = host
        self.port = port
        self.verbose = verbose
        size = np.asarray(scene.room.size_m)
        rx = np.asarray(receiver_m if receiver_m is not None else (2.6, 1.7, 1.27), float)
        self.receiver_m = state.clamp_to_room(rx, size, margin=0.05)
        self.rest_axis = np.asarray(scene.receiver_axis, dtype=float)
        self._options = options
        self.session: Session | None = None
        self.server: viser.ViserServer | None = None
        self.worker: LatestWins | None = None
        self.panels: Panels | None = None
        self.last_pose: PoseView | None = None
        self.last_capture: CaptureView | None = None
        self.pose_updates = 0
        self.captures_shown = 0
        self.captures_skipped = 0
        self.errors: list[str] = []
        self.sphere_mesh: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)),
                                                          np.zeros((0, 3), np.int64))
        self.sphere_values: np.ndarray | None = None
        self._unit_sphere: tuple[np.ndarray, np.ndarray] | None = None
        self.sphere_radius = 0.0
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

    def start(self) -> Viewer:
        if self.server is not None:
            return self
        self.session = Session(self.scene, options=self._options)
        self.worker = LatestWins(on_error=self._show_error)
        self.server = viser.ViserServer(host=self.host, port=self.port, verbose=self.verbose)
        self._build_scene()
        self.panels = Panels(self)
        self.submit("pose", self._update_pose)
        self.submit("sphere", self._predicted_sphere)
        if self.session.locator_error:
            self._show_error("locator", RuntimeError(self.session.locator_error))
        if self.source is not None:
            self.source.start()
            self._reader = threading.Thread(target=self._read_source, daemon=True,
                                            name="workbench-view-source")
            self._reader.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self.source is not None:
            self.source.stop()
        if self._reader is not None:
            self._reader.join(5.0)
        if self.worker is not None:
            self.worker.stop()
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> Viewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def submit(self, key: str, job: Callable[[], None]) -> None:
        if self.worker is not None:
            self.worker.submit(key, job)

    def wait_idle(self, timeout: float | None = 10.0) -> bool:
        """Wait until every posted job ran (tests and benchmarks)."""
        return self.worker is not None and self.worker.wait_idle(timeout)

    def _show_error(self, key: str, exc: BaseException) -> None:
        text = f"{key}: {type(exc).__name__}: {exc}"
        self.errors.append(text)
        print(f"workbench view: {text}", file=sys.stderr)
        if self.panels is not None:
            self.panels.show_error(text)

    # ------------------------------------------------------------------ scene

    def _build_scene(self) -> None:
        assert self.server is not None and self.session is not None
        sc = self.server.scene
        s = self.scene
        size = np.asarray(s.room.size_m)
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
        base = np.asarray(s.base_position_m)
        self.h_base = sc.add_box("/base/body", color=(40, 40, 40), dimensions=(0.08,) * 3,
                                 position=tuple(base), cast_shadow=False,
                                 receive_shadow=False)
        tip = base + 0.5 * np.asarray(s.base_axis)
        self.h_base_axis = sc.add_line_segments("/base/axis", np.stack([[base, tip]]),
                                                (20, 20, 20), thickness=0.015)
        self.h_receiver = sc.add_transform_controls(
            "/receiver", scale=0.45, position=tuple(self.receiver_m), depth_test=False)
        self.h_receiver_body = sc.add_icosphere("/receiver/body", radius=0.04,
                                                color=(30, 110, 230), cast_shadow=False,
                                                receive_shadow=False)
        self.h_receiver_axis = sc.add_line_segments(
            "/receiver/axis", np.stack([[np.zeros(3), 0.3 * self.rest_axis]]), (30, 110, 230),
            thickness=0.015)
        self.h_images: list[viser.PointCloudHandle] = [
            sc.add_point_cloud(f"/images/class{k}", np.zeros((1, 3)), (0, 0, 0),
                               point_size=0.04 + 0.04 * k, point_shape="circle",
                               precision="float32")
            for k in range(4)]
        self.h_paths = sc.add_line_segments("/paths", np.zeros((1, 2, 3)), (0, 0, 0),
                                            thickness=0.008)
        self.h_sphere = sc.add_glb("/los/sphere", b"", cast_shadow=False,
                                   receive_shadow=False, visible=False)
        self.h_estimate = sc.add_icosphere("/estimate", radius=0.05, color=(20, 200, 60),
                                           visible=False, cast_shadow=False)
        self.h_alternatives = sc.add_point_cloud("/alternatives", np.zeros((1, 3)),
                                                 (255, 140, 0), point_size=0.09,
                                                 point_shape="diamond", visible=False)
        self.h_truth = sc.add_icosphere("/truth", radius=0.04, color=(220, 0, 200),
                                        visible=False, cast_shadow=False)
        self.h_error = sc.add_line_segments("/truth/error", np.zeros((1, 2, 3)),
                                            (220, 0, 200), thickness=0.01, visible=False)
        self.h_receiver.on_update(self._on_receiver_drag)
        self.h_sphere.on_click(self._on_sphere_click)
        self.h_device: viser.TransformControlsHandle | None = None
        if self.source_kind == "emulator":
            self.h_device = sc.add_transform_controls(
                "/emulator/device", scale=0.3, position=tuple(self.receiver_m),
                disable_rotations=True, depth_test=False)
            sc.add_box("/emulator/device/body", color=(200, 30, 30), dimensions=(0.05,) * 3,
                       cast_shadow=False, receive_shadow=False)
            self.h_device.on_update(self._on_device_drag)

    # ------------------------------------------------------------------ callbacks

    def _on_receiver_drag(self, event: viser.TransformControlsEvent) -> None:
        self.submit("pose", self._update_pose)
        if event.phase == "end" and self.last_capture is None:
            self.submit("sphere", self._predicted_sphere)

    def _on_device_drag(self, event: viser.TransformControlsEvent) -> None:
        handle = self.h_device
        if handle is None or not hasattr(self.source, "set_receiver"):
            return
        pos = state.clamp_to_room(handle.position, self.scene.room.size_m)
        self.submit("device", lambda: self.source.set_receiver(pos))  # type: ignore[union-attr]

    def _on_sphere_click(self, event: viser.SceneNodePointerEvent[Any]) -> None:
        self.submit("pick", lambda: self._pick(event.ray_origin, event.ray_direction))

    def set_receiver(self, position_m: Any, axis: Any | None = None) -> None:
        """Move the receiver gizmo, then update as a drag does (same job, same coalescing)."""
        p = state.clamp_to_room(position_m, self.scene.room.size_m)
        self.h_receiver.position = tuple(p)
        if axis is not None:
            self.h_receiver.wxyz = tuple(state.quat_from_vectors(self.rest_axis, axis))
        self.submit("pose", self._update_pose)

    def _pick(self, origin: Any, direction: Any) -> None:
        cap = self.last_capture
        radius = self.sphere_radius
        if radius <= 0:
            return
        p = state.pick_on_sphere(origin, direction, self.scene.base_position_m, radius,
                                 self.scene.room.size_m)
        if p is None:
            return
        cands = getattr(cap.result, "candidates_m", None) if cap is not None else None
        if cands is not None and len(cands):
            p = np.asarray(cands)[state.nearest_index(p, cands)]
        self.set_receiver(p)

    # ------------------------------------------------------------------ jobs (worker thread)

    def receiver_axis(self) -> np.ndarray:
        return state.quat_rotate(self.h_receiver.wxyz, self.rest_axis)

    def _update_pose(self) -> None:
        assert self.session is not None and self.server is not None
        pv = self.session.pose(np.asarray(self.h_receiver.position), self.receiver_axis())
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
        from ..physics.images import reflection_paths

        lines = reflection_paths(self.scene.base_position_m, self.scene.room.size_m,
                                 arr.image_m[top], pv.position_m)
        seg, seg_col = state.path_segments(lines, colors[top])
        with self.server.atomic():
            for k, h in enumerate(self.h_images):
                sel = mask & (cls == k)
                if sel.any():
                    h.points = arr.image_m[sel].astype(np.float32)
                    h.colors = colors[sel]
                    h.visible = True
                else:
                    h.visible = False
            self.h_paths.points = seg
            self.h_paths.colors = seg_col
            if panels is not None:
                panels.show_pose(pv, mask)
        self.pose_updates += 1

    def _predicted_sphere(self) -> None:
        """Before any capture: the sphere through the receiver, uncoloured."""
        if self.last_capture is not None:
            return
        base = np.asarray(self.scene.base_position_m)
        r = float(np.linalg.norm(np.asarray(self.h_receiver.position) - base))
        self._paint_sphere(r)

    def _paint_sphere(self, radius: float, cand: np.ndarray | None = None,
                      match: np.ndarray | None = None, vmin: float | None = None,
                      vmax: float | None = None, step_rad: float = 0.017) -> None:
        """The LoS sphere of ``radius``, painted with the candidates' match values if given."""
        if self._unit_sphere is None:
            self._unit_sphere = state.unit_icosphere(5)
        v, f = state.los_sphere(self.scene.base_position_m, radius, self.scene.room.size_m,
                                unit=self._unit_sphere)
        values = None
        if cand is not None and match is not None and cand.size:
            values = state.paint_sphere(v, self.scene.base_position_m, cand, match,
                                        max_angle_rad=3.0 * step_rad)
        self.sphere_mesh = (v, f)
        self.sphere_values = values
        self.sphere_radius = radius
        if len(f) == 0:
            self.h_sphere.visible = False
            return
        colors = (np.broadcast_to(np.array([200, 200, 210], np.uint8), v.shape)
                  if values is None else state.colormap(values, vmin=vmin, vmax=vmax))
        self.h_sphere.glb_data = state.mesh_glb(v, f, colors)
        self.h_sphere.visible = True

    def on_capture(self, frame: CaptureFrame, annotation: AnnotationFrame | None) -> None:
        """Locate a capture and show it (a worker job)."""
        assert self.session is not None
        if self.session.locator is None:  # already shown once as an error
            if self.panels is not None:
                self.panels.g_status.content = (f"**capture {frame.seq}: not located** "
                                                f"({self.session.locator_error})")
            return
        cv = self.session.locate(frame, annotation)
        self._show_capture(cv)
        self._update_pose()

    def _show_capture(self, cv: CaptureView) -> None:
        assert self.server is not None
        res = cv.result
        self.last_capture = cv
        cand = np.asarray(getattr(res, "candidates_m", np.zeros((0, 3))), float).reshape(-1, 3)
        match = np.asarray(getattr(res, "match", np.zeros(0)), float).reshape(-1)
        d_los = getattr(res, "d_los_m", None)
        finite = match[np.isfinite(match)]
        vmin = float(finite.min()) if finite.size else None
        vmax = float(finite.max()) if finite.size else None
        with self.server.atomic():
            if d_los is not None and math.isfinite(d_los) and d_los > 0:
                opts = self.session.options if self.session is not None else None
                step = float(getattr(opts, "grid_step_rad", 0.017) or 0.017)
                self._paint_sphere(float(d_los), cand, match, vmin, vmax, step)
            else:
                self.h_sphere.visible = False
            pos = getattr(res, "position_m", None)
            if pos is not None:
                self.h_estimate.position = tuple(np.asarray(pos, float))
                self.h_estimate.visible = True
            else:
                self.h_estimate.visible = False
            alts = [np.asarray(a, float) for a in getattr(res, "alternatives_m", []) or []]
            if alts:
                self.h_alternatives.points = np.stack(alts).astype(np.float16)
                self.h_alternatives.visible = True
            else:
                self.h_alternatives.visible = False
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
                self.panels.show_capture(cv, cand, match, vmin, vmax)
        self.captures_shown += 1

    def apply_model(self) -> None:
        """The model panel changed: rebuild the model, re-run the match and the prediction."""
        assert self.session is not None and self.panels is not None
        self.session.apply(self.panels.model_settings())
        cv = self.session.relocate()
        if cv is not None:
            self._show_capture(cv)
        self._update_pose()
        self.panels.show_model_status()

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

    def _read_source(self) -> None:
        src = self.source
        assert src is not None
        notes: dict[int, AnnotationFrame] = {}
        last_stats = 0.0
        while not self._stop.is_set():
            if self.source_kind == "replay" and self._replay_paused and not self._replay_steps:
                self._wake.wait(0.2)
                self._wake.clear()
                self._post_stats()
                continue
            frame = src.get(timeout=0.2)
            now = time.monotonic()
            if now - last_stats > 0.5:
                last_stats = now
                self._post_stats()
            if frame is None:
                if self.source_kind == "replay" and src.state.value == "closed":
                    self._stop.wait(0.2)
                continue
            if isinstance(frame, AnnotationFrame):
                notes = {frame.seq: frame}
                continue
            ann = notes.pop(frame.seq, None)
            if self.worker is not None and "capture" in self.worker.pending_keys():
                self.captures_skipped += 1
            self.submit("capture", _bind(self.on_capture, frame, ann))
            if self.source_kind == "replay":
                if self._replay_steps:
                    self._replay_steps -= 1
                self._wake.clear()
                self._wake.wait(DEVICE_PERIOD_S / self._replay_speed)

    def _post_stats(self) -> None:
        panels, source = self.panels, self.source
        if panels is not None and source is not None:
            stats = source.stats

            def show() -> None:
                panels.show_stats(stats)

            self.submit("stats", show)


def _bind(fn: Callable[[CaptureFrame, AnnotationFrame | None], None], frame: CaptureFrame,
          ann: AnnotationFrame | None) -> Callable[[], None]:
    def job() -> None:
        fn(frame, ann)

    return job
