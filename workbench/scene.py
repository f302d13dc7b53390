"""Scene files: the room, the air, the transducers and the signal, validated once.

A scene is a TOML file (see ``workbench/data/scenes/dijk2003-office.toml``); its key names are a
public contract::

    name = "..."
    [room]
    size_m = [3.73, 7.70, 2.97]       # box with one corner at the origin
    [room.reflection]                  # pressure reflection factor per surface
    x0 = 1.0                           # ... x1 y0 y1 z0 (floor) z1 (ceiling)
    [air]
    temperature_c = 20.0
    humidity_pct = 50.0
    pressure_kpa = 101.325             # optional
    [base_station]
    position_m = [0.95, 0.04, 2.95]
    axis = [0.0, 0.8, -0.6]            # normalised on load
    [receiver]
    axis = [0.0, -1.0, 0.0]
    axis_spread_deg = 0.0              # optional: 0 = axis known; 30 = within 30 deg
                                       # of axis; 180 = unknown (the locator fits it)
    [transducers.transmitter]          # and [transducers.receiver]
    kind = "resonator"                 # or "file" (path, sample_rate_hz)
    center_hz = 40000.0
    q = 12.0
    piston_radius_m = 0.005
    [signal]
    carrier_hz = 40000.0
    burst_cycles = 10
    adc_rate_hz = 250000
    signature_rate_hz = 50000
    [[obstacles]]                      # optional, any number (docs/obstacles.md)
    name = "table"
    kind = "box"                       # axis-aligned: min_m, max_m
    min_m = [1.4, 3.2, 0.72]
    max_m = [2.6, 4.0, 0.76]
    reflection = 0.6                   # pressure reflection factor of its faces
    [[obstacles]]
    name = "cabinet"
    kind = "mesh"                      # file: relative to the scene file; any
    file = "cabinet.stl"               # format trimesh loads; must be watertight
    reflection = 0.5

:func:`load_scene` reads and validates such a file into the frozen dataclasses
below, raising one :class:`~workbench.errors.SceneError` that names the file,
the dotted key and the bad value. Everything downstream trusts these objects and
does not validate again.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from .errors import SceneError

__all__ = [
    "SURFACES",
    "Room",
    "Air",
    "Transducer",
    "Signal",
    "Obstacle",
    "Scene",
    "PERSON_MESH",
    "box_obstacle",
    "mesh_obstacle",
    "person_obstacle",
    "holder_obstacle",
    "check_obstacle",
    "check_receiver",
    "load_scene",
    "parse_scene",
    "find_scene",
    "shipped_scenes",
    "shipped_scene_dir",
]

#: The six surfaces of the box, in the order used by every ``(..., 6)`` array:
#: x = 0, x = Lx, y = 0, y = Ly, z = 0 (floor), z = Lz (ceiling).
SURFACES: tuple[str, ...] = ("x0", "x1", "y0", "y1", "z0", "z1")

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Room:
    """A box room with one corner at the origin.

    size_m : (Lx, Ly, Lz) in metres.
    reflection : pressure reflection factor Gamma of the surfaces, in
        :data:`SURFACES` order, each in [0, 1].
    """

    size_m: Vec3
    reflection: tuple[float, float, float, float, float, float]

    def contains(self, points: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of ``points [shape=(..., 3)]`` inside the box, ``margin`` metres in."""
        p = np.asarray(points, dtype=float)
        size = np.asarray(self.size_m)
        return np.all((p >= margin) & (p <= size - margin), axis=-1)


@dataclass(frozen=True)
class Air:
    """Air state: temperature (deg C), relative humidity (%), static pressure (kPa)."""

    temperature_c: float = 20.0
    humidity_pct: float = 50.0
    pressure_kpa: float = 101.325


@dataclass(frozen=True)
class Transducer:
    """An ultrasonic transducer: its impulse response and its aperture.

    kind : ``"resonator"`` (second-order band-pass at ``center_hz`` with
        quality factor ``q``) or ``"file"`` (a measured impulse response,
        ``response`` sampled at ``sample_rate_hz``).
    piston_radius_m : radius of the ideal circular piston of the beampattern.
    """

    kind: Literal["resonator", "file"]
    piston_radius_m: float
    center_hz: float = 40000.0
    q: float = 12.0
    path: str | None = None
    sample_rate_hz: float | None = None
    response: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Signal:
    """The emitted burst and the sampling of the capture."""

    carrier_hz: float = 40000.0
    burst_cycles: int = 10
    adc_rate_hz: int = 250000
    signature_rate_hz: int = 50000

    @property
    def decimation(self) -> int:
        """Integer factor from the ADC rate to the signature rate."""
        return self.adc_rate_hz // self.signature_rate_hz


@dataclass(frozen=True)
class Obstacle:
    """An obstacle in the room: furniture or a person (docs/obstacles.md).

    kind : ``"box"`` (axis-aligned, exactly ``min_m`` .. ``max_m``) or ``"mesh"``
        (a closed triangle mesh; ``min_m`` / ``max_m`` are its bounds).
    reflection : pressure reflection factor Gamma of every face, in [0, 1].
    vertices, faces : (V, 3) float64 metres and (F, 3) int64 of a mesh (None
        for a box); outward-facing, watertight. Not part of equality or hash.
    file : the mesh file it was read from, if any.
    """

    name: str
    kind: Literal["box", "mesh"]
    reflection: float
    min_m: Vec3
    max_m: Vec3
    file: str | None = None
    vertices: np.ndarray | None = field(default=None, compare=False, hash=False, repr=False)
    faces: np.ndarray | None = field(default=None, compare=False, hash=False, repr=False)
    #: a mesh's planar faces: (outward normal (3,), indices into faces) per plane, merged
    #: once at load with trimesh's coplanar ``facets``
    planes: tuple[tuple[np.ndarray, np.ndarray], ...] | None = field(
        default=None, compare=False, hash=False, repr=False)

    def triangles(self) -> np.ndarray:
        """(T, 3, 3) triangles of the surface, counter-clockwise seen from outside."""
        if self.vertices is not None and self.faces is not None:
            return np.asarray(self.vertices, dtype=float)[np.asarray(self.faces)]
        lo, hi = np.asarray(self.min_m), np.asarray(self.max_m)
        c = np.array([[hi[0] if i & 1 else lo[0], hi[1] if i & 2 else lo[1],
                       hi[2] if i & 4 else lo[2]] for i in range(8)])
        quads = ((0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1),
                 (4, 5, 7, 6))  # x0, x1, y0, y1, z0, z1, each counter-clockwise from outside
        return np.array([c[list(t)] for a, b, cc, d in quads for t in ((a, b, cc), (a, cc, d))])

    def moved(self, delta_m: ArrayLike) -> Obstacle:
        """A copy translated by ``delta_m [shape=(3,)]`` metres (a mesh's planes keep their
        normals and faces; no room check: :meth:`Scene.with_obstacles` does that)."""
        d = np.asarray(delta_m, dtype=float).reshape(3)
        lo, hi = np.asarray(self.min_m) + d, np.asarray(self.max_m) + d
        changes: dict[str, Any] = {"min_m": (float(lo[0]), float(lo[1]), float(lo[2])),
                                   "max_m": (float(hi[0]), float(hi[1]), float(hi[2]))}
        if self.vertices is not None:
            changes["vertices"] = np.asarray(self.vertices, dtype=float) + d[None, :]
        return dataclasses.replace(self, **changes)

    def contains(self, points: ArrayLike) -> np.ndarray:
        """Boolean mask of ``points [shape=(..., 3)]`` strictly inside the obstacle.

        A box by its bounds; a mesh by the generalised winding number
        (Jacobson et al. 2013: solid angles of its triangles, 4 pi inside, 0 outside).
        """
        p = np.asarray(points, dtype=float)
        lo, hi = np.asarray(self.min_m), np.asarray(self.max_m)
        inside = np.all((p > lo) & (p < hi), axis=-1)
        if self.kind == "box" or not np.any(inside):
            return inside
        q = p.reshape(-1, 3)
        idx = np.flatnonzero(inside.reshape(-1))
        tri = self.triangles()
        a, b, c = (tri[None, :, k, :] - q[idx, None, :] for k in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        num = np.einsum("ptk,ptk->pt", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ptk,ptk->pt", a, b) * lc
               + np.einsum("ptk,ptk->pt", b, c) * la + np.einsum("ptk,ptk->pt", c, a) * lb)
        winding = np.sum(2.0 * np.arctan2(num, den), axis=1) / (4.0 * np.pi)
        out = np.zeros(q.shape[0], dtype=bool)
        out[idx] = winding > 0.5
        return out.reshape(p.shape[:-1])


@dataclass(frozen=True)
class Scene:
    """Everything the model needs to know about one set-up."""

    name: str
    room: Room
    air: Air
    base_position_m: Vec3
    base_axis: Vec3
    receiver_axis: Vec3
    transmitter: Transducer
    receiver: Transducer
    signal: Signal
    source: str = "<memory>"
    #: How far the receiver's true axis may be from ``receiver_axis``, degrees
    #: (``[receiver] axis_spread_deg``): 0 = known (fixed by design, paper
    #: section 4.4, first option); up to 180 = unknown. Above 0 the locator
    #: fits the axis with the position under a prior over this cone.
    receiver_axis_spread_deg: float = 0.0
    obstacles: tuple[Obstacle, ...] = ()

    def replace(self, **changes: Any) -> Scene:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def with_air(self, **changes: float) -> Scene:
        """A copy with some air fields changed, e.g. ``temperature_c=21.5``."""
        return dataclasses.replace(self, air=dataclasses.replace(self.air, **changes))

    def with_obstacles(self, *extra: Obstacle) -> Scene:
        """A copy with more obstacles (validated like the scene file's: :func:`check_obstacle`)."""
        for ob in extra:
            check_obstacle(self, ob)
        return dataclasses.replace(self, obstacles=self.obstacles + tuple(extra))

    def obstacle_at(self, point: ArrayLike) -> str | None:
        """The name of the first obstacle that holds ``point [shape=(3,)]``, or None."""
        p = np.asarray(point, dtype=float).reshape(3)
        for ob in self.obstacles:
            if bool(ob.contains(p)):
                return ob.name
        return None


# ---------------------------------------------------------------------------
# loading and validation


class _Reader:
    """Typed access to a TOML table that raises :class:`SceneError` with the dotted key."""

    def __init__(self, source: str, table: dict[str, Any], prefix: str = "") -> None:
        self.source = source
        self.table = table
        self.prefix = prefix

    def key(self, name: str) -> str:
        return f"{self.prefix}{name}"

    def fail(self, name: str | None, message: str) -> SceneError:
        return SceneError(self.source, self.key(name) if name else self.prefix.rstrip(".") or None,
                          message)

    def sub(self, name: str, *, required: bool = True) -> _Reader:
        value = self.table.get(name)
        if value is None:
            if required:
                raise self.fail(name, "missing table")
            value = {}
        if not isinstance(value, dict):
            raise self.fail(name, f"expected a table, got {value!r}")
        return _Reader(self.source, value, f"{self.key(name)}.")

    def raw(self, name: str, default: Any = ...) -> Any:
        if name not in self.table:
            if default is ...:
                raise self.fail(name, "missing key")
            return default
        return self.table[name]

    def number(self, name: str, default: Any = ..., *, positive: bool = False,
               lo: float | None = None, hi: float | None = None) -> float:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(name, f"expected a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(name, f"expected a finite number, got {value!r}")
        if positive and x <= 0:
            raise self.fail(name, f"must be positive, got {value!r}")
        if lo is not None and x < lo or hi is not None and x > hi:
            raise self.fail(name, f"must be in [{lo}, {hi}], got {value!r}")
        return x

    def integer(self, name: str, default: Any = ..., *, positive: bool = False) -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"expected an integer, got {value!r}")
        if positive and value <= 0:
            raise self.fail(name, f"must be positive, got {value!r}")
        return int(value)

    def string(self, name: str, default: Any = ...) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str):
            raise self.fail(name, f"expected a string, got {value!r}")
        return value

    def vector(self, name: str, default: Any = ..., *, nonzero: bool = False,
               positive: bool = False) -> Vec3:
        value = self.raw(name, default)
        if (not isinstance(value, list | tuple) or len(value) != 3
                or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)):
            raise self.fail(name, f"expected a list of three numbers, got {value!r}")
        v = tuple(float(x) for x in value)
        if not all(math.isfinite(x) for x in v):
            raise self.fail(name, f"expected finite numbers, got {value!r}")
        if positive and min(v) <= 0:
            raise self.fail(name, f"every component must be positive, got {value!r}")
        if nonzero:
            norm = math.sqrt(sum(x * x for x in v))
            if norm < 1e-12:
                raise self.fail(name, f"must not be the zero vector, got {value!r}")
            v = tuple(x / norm for x in v)
        return (v[0], v[1], v[2])

    def unknown_keys(self, allowed: set[str]) -> None:
        extra = sorted(set(self.table) - allowed)
        if extra:
            raise self.fail(extra[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")


def _transducer(r: _Reader, base_dir: Path) -> Transducer:
    kind = r.string("kind", "resonator")
    radius = r.number("piston_radius_m", 0.005, positive=True)
    if kind == "resonator":
        r.unknown_keys({"kind", "center_hz", "q", "piston_radius_m"})
        return Transducer(kind="resonator", piston_radius_m=radius,
                          center_hz=r.number("center_hz", 40000.0, positive=True),
                          q=r.number("q", 12.0, positive=True))
    if kind == "file":
        r.unknown_keys({"kind", "path", "sample_rate_hz", "piston_radius_m"})
        rel = r.string("path")
        rate = r.number("sample_rate_hz", positive=True)
        path = (base_dir / rel) if not Path(rel).is_absolute() else Path(rel)
        if not path.exists():
            # Scenes refer to assets relative to the project root or the scene's folder.
            alt = base_dir.parent / rel
            path = alt if alt.exists() else path
        try:
            data = np.load(path) if path.suffix == ".npy" else np.loadtxt(path, delimiter=",",
                                                                           ndmin=1)
        except (OSError, ValueError) as exc:
            raise r.fail("path", f"cannot read impulse response {str(path)!r}: {exc}") from None
        h = np.asarray(data, dtype=float).reshape(-1)
        if h.size < 2 or not np.all(np.isfinite(h)) or not np.any(h):
            raise r.fail("path", f"impulse response {str(path)!r} must hold >= 2 finite, "
                         "not all zero samples")
        return Transducer(kind="file", piston_radius_m=radius, path=str(path),
                          sample_rate_hz=rate, response=tuple(float(x) for x in h))
    raise r.fail("kind", f"expected 'resonator' or 'file', got {kind!r}")


#: The mesh of a standing person shipped in ``assets/`` (0.45 x 0.30 x 1.80 m, feet at z = 0,
#: centred on x = y = 0; made by scripts/make_obstacle_meshes.py).
PERSON_MESH = "person.stl"


def _room_check(scene_size: Vec3, ob: Obstacle) -> str | None:
    lo, hi = np.asarray(ob.min_m), np.asarray(ob.max_m)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return "has non-finite coordinates"
    if np.any(lo < -1e-6) or np.any(hi > np.asarray(scene_size) + 1e-6):  # 1 um: float32 files
        return (f"extends outside the room {list(scene_size)}: bounds "
                f"{[round(float(v), 4) for v in lo]} .. {[round(float(v), 4) for v in hi]}")
    return None


def check_obstacle(scene: Scene, ob: Obstacle) -> None:
    """Raise :class:`SceneError` unless ``ob`` lies in the room and leaves the base station free."""
    problem = _room_check(scene.room.size_m, ob)
    if problem is None and bool(ob.contains(np.asarray(scene.base_position_m))):
        problem = f"holds the base station {list(scene.base_position_m)}"
    if problem is None and any(o.name == ob.name for o in scene.obstacles):
        problem = "is a duplicate name"
    if problem is not None:
        raise SceneError(scene.source, f"obstacle {ob.name!r}", problem)


def check_receiver(scene: Scene, position_m: ArrayLike, *, what: str = "receiver") -> None:
    """Raise :class:`SceneError` if ``position_m`` lies inside one of the scene's obstacles."""
    p = np.asarray(position_m, dtype=float).reshape(3)
    name = scene.obstacle_at(p)
    if name is not None:
        raise SceneError(scene.source, f"obstacle {name!r}",
                         f"the {what} {[round(float(v), 4) for v in p]} is inside it")


def box_obstacle(name: str, min_m: ArrayLike, max_m: ArrayLike, *,
                 reflection: float = 0.5) -> Obstacle:
    """An axis-aligned box obstacle (room checks: :meth:`Scene.with_obstacles`)."""
    lo = np.asarray(min_m, dtype=float).reshape(3)
    hi = np.asarray(max_m, dtype=float).reshape(3)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise SceneError("<memory>", f"obstacle {name!r}",
                         f"max_m {hi.tolist()} must exceed min_m {lo.tolist()} in every axis")
    if not 0.0 <= reflection <= 1.0:
        raise SceneError("<memory>", f"obstacle {name!r}", f"reflection {reflection} not in [0, 1]")
    return Obstacle(name=name, kind="box", reflection=float(reflection),
                    min_m=(float(lo[0]), float(lo[1]), float(lo[2])),
                    max_m=(float(hi[0]), float(hi[1]), float(hi[2])))


def mesh_obstacle(name: str, path: str | Path, *, reflection: float = 0.5,
                  offset_m: ArrayLike = (0.0, 0.0, 0.0), source: str = "<memory>",
                  key: str | None = None) -> Obstacle:
    """A mesh obstacle read with trimesh from ``path`` (any format it loads), moved by ``offset_m``.

    Raises :class:`SceneError` (naming ``source`` and ``key``) if the file is
    missing or unreadable, or the mesh is empty, not finite or not watertight.
    """
    import trimesh  # heavy import, only for scenes with meshes

    key = key or f"obstacle {name!r}"
    path = Path(path)
    if not path.is_file():
        raise SceneError(source, key, f"mesh file {str(path)!r} does not exist")
    if not 0.0 <= reflection <= 1.0:
        raise SceneError(source, key, f"reflection {reflection} not in [0, 1]")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for bad files
        raise SceneError(source, key, f"cannot read mesh {str(path)!r}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                         ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise SceneError(source, key, f"mesh {str(path)!r} holds no triangles")
    v = np.asarray(mesh.vertices, dtype=float) + np.asarray(offset_m, dtype=float).reshape(1, 3)
    if not np.all(np.isfinite(v)):
        raise SceneError(source, key, f"mesh {str(path)!r} has non-finite vertices")
    if not mesh.is_watertight:
        raise SceneError(source, key, f"mesh {str(path)!r} is not watertight (closed)")
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if mesh.volume < 0:  # inside out: make the faces point outward
        faces = faces[:, ::-1].copy()
    lo, hi = v.min(axis=0), v.max(axis=0)
    merged = trimesh.Trimesh(vertices=v, faces=faces, process=False)
    planes: list[tuple[np.ndarray, np.ndarray]] = []
    grouped = np.zeros(len(faces), dtype=bool)
    for facet, n in zip(merged.facets, merged.facets_normal, strict=True):
        grouped[facet] = True
        planes.append((np.asarray(n, dtype=float), np.asarray(facet, dtype=np.int64)))
    for f in np.flatnonzero(~grouped):
        planes.append((np.asarray(merged.face_normals[f], dtype=float), np.array([f])))
    return Obstacle(name=name, kind="mesh", reflection=float(reflection),
                    min_m=(float(lo[0]), float(lo[1]), float(lo[2])),
                    max_m=(float(hi[0]), float(hi[1]), float(hi[2])), file=str(path),
                    vertices=v, faces=faces, planes=tuple(planes))


def person_obstacle(x_m: float, y_m: float, *, name: str = "person",
                    reflection: float = 0.5) -> Obstacle:
    """The shipped person mesh (:data:`PERSON_MESH`) standing on the floor at (x, y)."""
    path = Path(__file__).resolve().parent / "data" / "assets" / PERSON_MESH
    return mesh_obstacle(name, path, reflection=reflection, offset_m=(x_m, y_m, 0.0))


def holder_obstacle(base_m: ArrayLike, receiver_m: ArrayLike, *, gap_m: float = 0.25,
                    name: str = "holder") -> Obstacle:
    """The person holding the receiver, standing ``gap_m`` behind it as seen from the base station.

    The shipped person mesh stands on the floor with its centre ``gap_m`` from
    the receiver in plan view, on the side of the base station: the body is
    between the two (it blocks the LoS where the LoS passes through it).
    """
    b = np.asarray(base_m, dtype=float).reshape(3)
    r = np.asarray(receiver_m, dtype=float).reshape(3)
    u = b[:2] - r[:2]
    n = float(np.linalg.norm(u))
    if not n > 1e-9:
        raise SceneError("<memory>", f"obstacle {name!r}",
                         "the receiver is right under the base station: no side to stand on")
    c = r[:2] + gap_m * u / n
    return person_obstacle(float(c[0]), float(c[1]), name=name)


def _obstacles(top: _Reader, room: Room, base_dir: Path) -> tuple[Obstacle, ...]:
    raw = top.raw("obstacles", [])
    if not isinstance(raw, list) or not all(isinstance(t, dict) for t in raw):
        raise top.fail("obstacles", "expected an array of tables ([[obstacles]])")
    out: list[Obstacle] = []
    names: set[str] = set()
    for i, table in enumerate(raw):
        r = _Reader(top.source, table, f"obstacles[{i}].")
        name = r.string("name", f"obstacle{i}")
        if name in names:
            raise r.fail("name", f"duplicate obstacle name {name!r}")
        names.add(name)
        kind = r.string("kind")
        gamma = r.number("reflection", 0.5, lo=0.0, hi=1.0)
        if kind == "box":
            r.unknown_keys({"name", "kind", "min_m", "max_m", "reflection"})
            lo, hi = r.vector("min_m"), r.vector("max_m")
            if not all(b > a for a, b in zip(lo, hi, strict=True)):
                raise r.fail("max_m", f"{list(hi)} must exceed min_m {list(lo)} in every axis")
            ob = Obstacle(name=name, kind="box", reflection=gamma, min_m=lo, max_m=hi)
        elif kind == "mesh":
            r.unknown_keys({"name", "kind", "file", "reflection"})
            rel = Path(r.string("file"))
            ob = mesh_obstacle(name, rel if rel.is_absolute() else base_dir / rel,
                               reflection=gamma, source=top.source, key=r.key("file"))
        else:
            raise r.fail("kind", f"expected 'box' or 'mesh', got {kind!r}")
        problem = _room_check(room.size_m, ob)
        if problem is not None:
            raise r.fail(None, f"{name!r} {problem}")
        out.append(ob)
    return tuple(out)


def parse_scene(data: dict[str, Any], *, source: str = "<memory>",
                base_dir: Path | None = None) -> Scene:
    """Validate a scene given as a parsed TOML dictionary.

    Raises :class:`~workbench.errors.SceneError` naming ``source``, the key and
    the value at the first problem found.
    """
    base_dir = base_dir or Path.cwd()
    top = _Reader(source, data)
    top.unknown_keys({"name", "room", "air", "base_station", "receiver", "transducers",
                      "signal", "obstacles"})
    name = top.string("name", Path(source).stem)

    room_r = top.sub("room")
    room_r.unknown_keys({"size_m", "reflection"})
    size = room_r.vector("size_m", positive=True)
    refl_r = room_r.sub("reflection", required=False)
    refl_r.unknown_keys(set(SURFACES))
    gammas = tuple(refl_r.number(s, 1.0, lo=0.0, hi=1.0) for s in SURFACES)
    room = Room(size_m=size, reflection=gammas)  # type: ignore[arg-type]

    air_r = top.sub("air", required=False)
    air_r.unknown_keys({"temperature_c", "humidity_pct", "pressure_kpa"})
    air = Air(temperature_c=air_r.number("temperature_c", 20.0, lo=-50.0, hi=60.0),
              humidity_pct=air_r.number("humidity_pct", 50.0, lo=0.0, hi=100.0),
              pressure_kpa=air_r.number("pressure_kpa", 101.325, positive=True))

    bs_r = top.sub("base_station")
    bs_r.unknown_keys({"position_m", "axis"})
    pos = bs_r.vector("position_m")
    if not all(0.0 < p < s for p, s in zip(pos, size, strict=True)):
        raise bs_r.fail("position_m", f"{list(pos)} is not inside the room {list(size)}")
    base_axis = bs_r.vector("axis", nonzero=True)

    rx_r = top.sub("receiver")
    rx_r.unknown_keys({"axis", "axis_spread_deg"})
    rx_axis = rx_r.vector("axis", nonzero=True)
    rx_spread = rx_r.number("axis_spread_deg", 0.0, lo=0.0, hi=180.0)

    tr_r = top.sub("transducers", required=False)
    tr_r.unknown_keys({"transmitter", "receiver"})
    tx = _transducer(tr_r.sub("transmitter", required=False), base_dir)
    rx = _transducer(tr_r.sub("receiver", required=False), base_dir)

    sig_r = top.sub("signal", required=False)
    sig_r.unknown_keys({"carrier_hz", "burst_cycles", "adc_rate_hz", "signature_rate_hz"})
    adc = sig_r.integer("adc_rate_hz", 250000, positive=True)
    sig_rate = sig_r.integer("signature_rate_hz", 50000, positive=True)
    if adc % sig_rate:
        raise sig_r.fail("signature_rate_hz",
                         f"{sig_rate} does not divide adc_rate_hz = {adc}")
    carrier = sig_r.number("carrier_hz", 40000.0, positive=True)
    if carrier >= adc / 2:
        raise sig_r.fail("carrier_hz", f"{carrier} is not below the ADC Nyquist rate {adc / 2}")
    signal = Signal(carrier_hz=carrier,
                    burst_cycles=sig_r.integer("burst_cycles", 10, positive=True),
                    adc_rate_hz=adc, signature_rate_hz=sig_rate)

    obstacles = _obstacles(top, room, base_dir)
    for i, ob in enumerate(obstacles):
        if bool(ob.contains(np.asarray(pos))):
            raise SceneError(source, f"obstacles[{i}]",
                             f"{ob.name!r} holds the base station {list(pos)}")
    return Scene(name=name, room=room, air=air, base_position_m=pos, base_axis=base_axis,
                 receiver_axis=rx_axis, transmitter=tx, receiver=rx, signal=signal,
                 source=source, obstacles=obstacles, receiver_axis_spread_deg=rx_spread)


def shipped_scene_dir() -> Path:
    """The folder of the scenes shipped with the package (``workbench/data/scenes``)."""
    return Path(__file__).resolve().parent / "data" / "scenes"


def shipped_scenes() -> list[str]:
    """Names of the shipped scenes, sorted (e.g. ``["dijk2003-office"]``)."""
    return sorted(p.stem for p in shipped_scene_dir().glob("*.toml"))


def find_scene(name_or_path: str | Path) -> Path:
    """Resolve a scene argument: a shipped scene's name, or a path.

    A string without a folder part that names a shipped scene
    (``"dijk2003-office"`` or ``"dijk2003-office.toml"``) always resolves to
    the file shipped inside the package, whatever the working directory holds;
    a local file of the same name is loaded by giving it as a path
    (``"./dijk2003-office.toml"``, or a :class:`~pathlib.Path` to an existing
    file). Anything else is a path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path

    Returns
    -------
    pathlib.Path
        An existing file.

    Raises
    ------
    SceneError
        If there is no such file; the message lists the shipped scenes.

    Examples
    --------
    >>> find_scene("dijk2003-office").relative_to(shipped_scene_dir()).as_posix()
    'dijk2003-office.toml'
    """
    def shipped(name: str) -> Path | None:
        stem = name[:-5] if name.endswith(".toml") else name
        path = shipped_scene_dir() / f"{stem}.toml"
        return path if stem and path.is_file() else None

    if isinstance(name_or_path, str) and "/" not in name_or_path and os.sep not in name_or_path:
        found = shipped(name_or_path)
        if found is not None:
            return found
    p = Path(name_or_path)
    if p.is_file():
        return p
    if len(p.parts) == 1 and (found := shipped(p.name)) is not None:  # Path("dijk2003-office")
        return found
    raise SceneError(str(name_or_path), None,
                     f"no such scene file (shipped scenes: {', '.join(shipped_scenes()) or 'none'})")


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene: a shipped scene's name or a TOML file.

    Parameters
    ----------
    path : str or pathlib.Path
        A shipped scene's name (see :func:`find_scene`: it loads the packaged
        file from any folder) or the path of a scene file.

    Returns
    -------
    Scene
        Validated and frozen; nothing downstream validates it again.

    Raises
    ------
    SceneError
        Naming the file, the dotted key and the bad value, for a missing or
        unreadable file, bad TOML, or the first invalid value.

    Examples
    --------
    >>> scene = load_scene("dijk2003-office")
    >>> scene.room.size_m, scene.base_position_m
    ((3.73, 7.7, 2.97), (0.95, 0.04, 2.95))
    """
    resolved = find_scene(path)
    source = str(path)
    try:
        text = resolved.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(source, None, f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(source, None, f"not valid TOML: {exc}") from None
    return parse_scene(data, source=source, base_dir=resolved.parent)
