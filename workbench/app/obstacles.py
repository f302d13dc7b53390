"""Obstacles in the viewer: meshes, labels, a gizmo to move one, and their rays (issue 13).

The pure functions (no viser) make what is drawn: :func:`obstacle_mesh` (the
vertices and faces of a box or a mesh obstacle), :func:`translate_obstacle`
and :func:`moved_scene` (a frozen scene with one obstacle moved, by
``dataclasses.replace``), :func:`clamp_translation` (inside the room, the
receiver and the base station kept outside), :func:`dash_segments` (a blocked
path drawn as dashes) and :func:`blocked_selection`.

:class:`ObstacleLayer` owns the viser handles: one semi-transparent mesh and one
label per obstacle, one translation gizmo attached to the obstacle picked in the
"Obstacles" GUI folder, and two line sets: reflections off obstacle faces in
their own colour (:data:`OBSTACLE_RAY_RGB`), and blocked paths as grey dashes.
A drag moves the mesh at once and posts the moved scene to the viewer
(``on_moved``), which rebuilds the model on its slow worker: the predicted
signature then follows. Physics stays in :mod:`workbench.physics.paths`.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import viser
from numpy.typing import ArrayLike

from ..physics.paths import RayPaths, path_polylines
from ..physics.rays import Arrivals
from ..scene import Obstacle, Scene

__all__ = ["ObstacleLayer", "obstacle_mesh", "translate_obstacle", "moved_scene",
           "clamp_translation", "dash_segments", "blocked_selection", "OBSTACLE_RAY_RGB",
           "BLOCKED_RGB", "NO_SELECTION"]

#: colour of the reflections off obstacle faces (the walls' paths are coloured by order)
OBSTACLE_RAY_RGB = (0, 170, 170)
#: colour of the dashes of a blocked path
BLOCKED_RGB = (150, 150, 150)
#: the obstacles' colour, and their opacity (the one picked for moving is more opaque)
OBSTACLE_RGB = (176, 132, 92)
OPACITY = 0.35
OPACITY_PICKED = 0.6
#: the GUI choice that moves no obstacle (and hides the gizmo)
NO_SELECTION = "(none)"


# ---------------------------------------------------------------------------
# pure functions


def obstacle_mesh(ob: Obstacle) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of an obstacle, room coordinates.

    A box: its 8 corners (corner ``i`` takes ``max_m`` on axis k where bit k of
    i is set) and 12 triangles, counter-clockwise from outside. A mesh: its own.
    """
    if ob.kind == "mesh" and ob.vertices is not None and ob.faces is not None:
        return np.asarray(ob.vertices, dtype=float), np.asarray(ob.faces, dtype=np.int64)
    lo, hi = np.asarray(ob.min_m, dtype=float), np.asarray(ob.max_m, dtype=float)
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
    v = np.where(bits == 1, hi[None, :], lo[None, :])
    quads = np.array([(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1),
                      (4, 5, 7, 6)])  # x0, x1, y0, y1, z0, z1 (as Obstacle.triangles)
    f = np.stack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=1).reshape(12, 3)
    return v, f.astype(np.int64)


def obstacle_center(ob: Obstacle) -> np.ndarray:
    """(3,) the centre of the obstacle's bounds."""
    return 0.5 * (np.asarray(ob.min_m, dtype=float) + np.asarray(ob.max_m, dtype=float))


def translate_obstacle(ob: Obstacle, delta_m: ArrayLike) -> Obstacle:
    """``ob`` moved by ``delta_m [shape=(3,)]`` (a new frozen Obstacle: :meth:`Obstacle.moved`)."""
    return ob.moved(delta_m)


def moved_scene(scene: Scene, name: str, delta_m: ArrayLike) -> Scene:
    """``scene`` with obstacle ``name`` moved by ``delta_m`` (``dataclasses.replace``)."""
    names = [o.name for o in scene.obstacles]
    if name not in names:
        raise KeyError(f"no obstacle {name!r} in scene {scene.name!r} (has {names})")
    obs = tuple(translate_obstacle(o, delta_m) if o.name == name else o for o in scene.obstacles)
    return dataclasses.replace(scene, obstacles=obs)


def clamp_translation(ob: Obstacle, delta_m: ArrayLike, room_m: ArrayLike, *,
                      keep_out: Sequence[ArrayLike] = (),
                      fallback_m: ArrayLike = (0.0, 0.0, 0.0)) -> np.ndarray:
    """The translation (3,) nearest ``delta_m`` that keeps ``ob`` in the room, and the
    points ``keep_out`` (the receiver, the base station) outside it.

    Each axis is clipped so the moved bounds stay within ``[0, room_m]``; if a
    point of ``keep_out`` would then be inside the moved obstacle, ``fallback_m``
    (the last good translation) is returned instead.
    """
    d = np.asarray(delta_m, dtype=float).reshape(3)
    lo, hi = np.asarray(ob.min_m, dtype=float), np.asarray(ob.max_m, dtype=float)
    size = np.asarray(room_m, dtype=float).reshape(3)
    d = np.clip(d, -lo, size - hi)
    if keep_out:
        moved = translate_obstacle(ob, d)
        pts = np.asarray([np.asarray(p, dtype=float).reshape(3) for p in keep_out])
        if np.any(moved.contains(pts)):
            return np.asarray(fallback_m, dtype=float).reshape(3).copy()
    return d


def dash_segments(polylines: Sequence[np.ndarray], *, dash_m: float = 0.08,
                  gap_m: float = 0.06) -> np.ndarray:
    """Polylines (each (K, 3)) as dashes: (S, 2, 3) segments of ``dash_m`` every ``dash_m + gap_m``.

    Each segment of a polyline starts with a dash; the last dash ends at the
    segment's end. With nothing to draw, one zero-length segment (viser needs one).
    """
    out: list[np.ndarray] = []
    period = dash_m + gap_m
    for p in polylines:
        p = np.asarray(p, dtype=float)
        if len(p) < 2:
            continue
        a, b = p[:-1], p[1:]
        length = np.linalg.norm(b - a, axis=1)
        for k in np.flatnonzero(length > 0):  # a handful of drawn paths, not a hot path
            t0 = np.arange(0.0, length[k], period) / length[k]
            t1 = np.minimum(t0 + dash_m / length[k], 1.0)
            seg = a[k] + np.stack([t0, t1], axis=1)[:, :, None] * (b[k] - a[k])
            out.append(seg)
    if not out:
        return np.zeros((1, 2, 3))
    return np.concatenate(out)


def blocked_selection(paths: RayPaths, *, max_distance_m: float, max_order: int,
                      n: int) -> np.ndarray:
    """Indices of the blocked paths among the ``n`` strongest (unblocked amplitude) paths
    within the display limits, strongest first."""
    keep = (paths.distance_m <= max_distance_m) & (paths.order <= max_order)
    idx = np.flatnonzero(keep)
    idx = idx[np.argsort(-np.abs(paths.amplitude[idx]), kind="stable")][: max(int(n), 0)]
    return idx[paths.blocked[idx]]


def obstacle_reflection_polylines(arr: Arrivals, index: ArrayLike, base_m: ArrayLike,
                                  receiver_m: ArrayLike) -> list[np.ndarray]:
    """Base station -> point on the face -> receiver of each obstacle reflection ``arr[index]``."""
    idx = np.asarray(index, dtype=np.int64).reshape(-1)
    b = np.asarray(base_m, dtype=float).reshape(3)
    x = np.asarray(receiver_m, dtype=float).reshape(3)
    return [np.stack([b, arr.reflection_m[i], x]) for i in idx]


def _colored(segments: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(rgb, np.uint8), segments.shape))


# ---------------------------------------------------------------------------
# the layer of viser handles


class ObstacleLayer:
    """The scene's obstacles in the viewer (see the module docstring).

    ``receiver_m()`` gives the receiver's position now (kept outside a moved
    obstacle); ``on_moved(scene)`` gets the scene with the moved obstacle (the
    viewer rebuilds its model on a worker). Handles: ``h_meshes``,
    ``h_labels`` (by obstacle name), ``h_gizmo``, ``h_reflections``,
    ``h_blocked``; GUI: ``g_pick``, ``g_legend``, ``g_status``.
    """

    def __init__(self, server: viser.ViserServer, scene: Scene, *,
                 receiver_m: Callable[[], np.ndarray], on_moved: Callable[[Scene], None],
                 gizmo_scale_px: float = 150.0) -> None:
        self.server = server
        self.scene0 = scene  # as loaded: translations are relative to it
        self.scene = scene
        self._receiver_m = receiver_m
        self._on_moved = on_moved
        self.room_m = np.asarray(scene.room.size_m, dtype=float)
        self.base_m = np.asarray(scene.base_position_m, dtype=float)
        self.obstacles = {o.name: o for o in scene.obstacles}
        self.center0 = {o.name: obstacle_center(o) for o in scene.obstacles}
        self.offset = {o.name: np.zeros(3) for o in scene.obstacles}
        self.picked: str | None = None
        self._lock = threading.Lock()  # drags come on viser's thread pool, concurrently
        self.moves = 0  # translations posted to on_moved
        self.last_blocked = np.zeros(0, dtype=np.int64)  # indices into the last RayPaths drawn
        self.last_reflections = np.zeros(0, dtype=np.int64)  # into the last Arrivals drawn
        sc = server.scene
        self.h_meshes: dict[str, viser.MeshHandle] = {}
        self.h_labels: dict[str, viser.LabelHandle] = {}
        for i, o in enumerate(scene.obstacles):
            v, f = obstacle_mesh(o)
            c = self.center0[o.name]
            node = f"/obstacles/{i}"
            # vertices about the centre: a move sets the node's position only
            self.h_meshes[o.name] = sc.add_mesh_simple(
                node, v - c[None, :], f, color=OBSTACLE_RGB, opacity=OPACITY, side="double",
                flat_shading=True, cast_shadow=False, receive_shadow=False, position=tuple(c))
            # at the top's (min x, min y) corner: off the gizmo's arrows (+x, +y, +z from the
            # centre; a label is picked like an object and would take the drag)
            corner = np.array([o.min_m[0], o.min_m[1], o.max_m[2] + 0.03]) - c
            self.h_labels[o.name] = sc.add_label(f"{node}/label", o.name,
                                                 position=tuple(corner), anchor="bottom-right")
        self.h_gizmo = sc.add_transform_controls(
            "/obstacles/gizmo", scale=gizmo_scale_px, fixed=True, line_width=5.0,
            disable_rotations=True, depth_test=False, visible=False)
        self.h_gizmo.on_update(self._on_drag)
        self.h_reflections = sc.add_line_segments("/obstacles/rays/reflections",
                                                  np.zeros((1, 2, 3)), OBSTACLE_RAY_RGB,
                                                  thickness=0.012, visible=False)
        self.h_blocked = sc.add_line_segments("/obstacles/rays/blocked", np.zeros((1, 2, 3)),
                                              BLOCKED_RGB, thickness=0.008, visible=False)
        gui = server.gui
        with gui.add_folder("Obstacles"):
            self.g_pick = gui.add_dropdown("move obstacle", (NO_SELECTION, *self.obstacles),
                                           initial_value=NO_SELECTION,
                                           hint="pick one: its gizmo moves it (the model's "
                                                "obstacle; the predicted signature follows)")
            self.g_pick.on_update(lambda _e: self.pick(str(self.g_pick.value)))
            self.g_legend = gui.add_markdown(
                "rays: colour = reflection order (as the image sources); "
                "**teal**: a reflection off an obstacle face; **grey dashes**: a path an "
                "obstacle blocks (one of the strongest were nothing in the way)")
            self.g_status = gui.add_markdown(self._status())
        for name, h in self.h_meshes.items():  # a click on an obstacle picks it, too
            h.on_click(self._click_handler(name))

    @classmethod
    def create(cls, server: viser.ViserServer, scene: Scene, **kwargs: object
               ) -> ObstacleLayer | None:
        """The layer of ``scene``'s obstacles, or None for an empty room."""
        if not scene.obstacles:
            return None
        return cls(server, scene, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ moving

    def _status(self) -> str:
        rows = []
        for name, ob in self.obstacles.items():
            lo = np.asarray(ob.min_m) + self.offset[name]
            hi = np.asarray(ob.max_m) + self.offset[name]
            rows.append(f"{name} ({ob.kind}): "
                        f"{', '.join(f'{a:.2f}' for a in lo)} .. "
                        f"{', '.join(f'{b:.2f}' for b in hi)} m")
        return "  \n".join(rows)

    def pick(self, name: str) -> None:
        """Attach the gizmo to obstacle ``name`` (:data:`NO_SELECTION`: hide it)."""
        self.picked = name if name in self.obstacles else None
        for n, h in self.h_meshes.items():
            h.opacity = OPACITY_PICKED if n == self.picked else OPACITY
        if self.picked is None:
            self.h_gizmo.visible = False
            return
        self.h_gizmo.position = tuple(self.center0[self.picked] + self.offset[self.picked])
        self.h_gizmo.visible = True

    def _click_handler(self, name: str) -> Callable[[viser.SceneNodePointerEvent[Any]], None]:
        def clicked(_event: viser.SceneNodePointerEvent[Any]) -> None:
            self.g_pick.value = name  # type: ignore[misc]  # (a settable property in viser)
            self.pick(name)

        return clicked

    def _on_drag(self, _event: viser.TransformControlsEvent) -> None:
        if self.picked is None:
            return
        c0 = self.center0[self.picked]
        want = np.asarray(self.h_gizmo.position, dtype=float) - c0
        got = self.move(self.picked, want)
        if not np.allclose(got, want, atol=1e-9):  # clamped: the gizmo snaps back
            self.h_gizmo.position = tuple(c0 + got)

    def move(self, name: str, delta_m: ArrayLike) -> np.ndarray:
        """Move obstacle ``name`` by ``delta_m`` from where the scene file put it (clamped:
        :func:`clamp_translation`); post the moved scene. Returns the translation applied."""
        ob = self.obstacles[name]
        with self._lock:
            d = clamp_translation(ob, delta_m, self.room_m,
                                  keep_out=(self._receiver_m(), self.base_m),
                                  fallback_m=self.offset[name])
            if np.allclose(d, self.offset[name], atol=1e-9):
                return d
            self.offset[name] = d
            self.h_meshes[name].position = tuple(self.center0[name] + d)
            scene = self.scene0
            for n, off in self.offset.items():
                if np.any(off != 0):
                    scene = moved_scene(scene, n, off)
            self.scene = scene
            self.g_status.content = self._status()
            self.moves += 1
        self._on_moved(scene)
        return d

    # ------------------------------------------------------------------ rays

    def show_rays(self, paths: RayPaths, arr: Arrivals, top: np.ndarray, *,
                  max_distance_m: float, max_order: int, n: int) -> np.ndarray:
        """Draw the obstacle reflections among ``top`` (indices into ``arr``, the clear paths
        drawn) in their colour and the blocked paths of ``paths`` as dashes. Returns the
        entries of ``top`` that are wall paths, for the viewer's own drawing."""
        top = np.asarray(top, dtype=np.int64)
        is_ob = arr.obstacle[top] >= 0
        refl = obstacle_reflection_polylines(arr, top[is_ob], self.base_m, paths.receiver_m)
        if refl:
            segs = np.concatenate([np.stack([p[:-1], p[1:]], axis=1) for p in refl])
            self.h_reflections.points = segs
            self.h_reflections.colors = _colored(segs, OBSTACLE_RAY_RGB)
            self.h_reflections.visible = True
        else:
            self.h_reflections.visible = False
        blocked = blocked_selection(paths, max_distance_m=max_distance_m, max_order=max_order,
                                    n=n)
        if blocked.size:
            segs = dash_segments(path_polylines(paths, blocked))
            self.h_blocked.points = segs
            self.h_blocked.colors = _colored(segs, BLOCKED_RGB)
            self.h_blocked.visible = True
        else:
            self.h_blocked.visible = False
        self.last_blocked = blocked
        self.last_reflections = top[is_ob]
        return top[~is_ob]
