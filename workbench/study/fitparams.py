"""The room-wide parameters calibration can fit, as offsets in natural units.

Each parameter has a dotted name (the scene file's key, see
:mod:`workbench.study.params`), a unit, a *scale* (the fit works on the
dimensionless offset (value - stated) / scale, and finite differences step a
twentieth of it) and a *resolution*: the largest 1-sigma uncertainty at which the
fit is trusted. A parameter whose uncertainty after the fit is larger is
reported as not determined by the recording and left as stated.

Each parameter also has a *prior*: a Gaussian about its stated value, the
installation tolerance of the stated number (a tape measure is good to about a
centimetre, :data:`PRIOR_SIGMA`). The fit adds it as one residual row per
parameter, (value - stated) / prior_sigma. Where the recording determines a
parameter well (a room size in a survey: 0.1 mm) the prior changes nothing; where
the recording cannot tell two parameters apart (self mode: the sound speed and the
far walls, see :mod:`workbench.study.calibrate`) it is what makes the answer
unique. The temperature has no prior (``inf``): it is the parameter in doubt.

The transmitter and receiver responses enter the model only through their
product h_T * h_R (paper eq. 3), which is symmetric in the two: a recording
cannot tell a transmitter 400 Hz high from a receiver 400 Hz high. When both
transducers' ``center_hz`` (or ``q``) are fitted they are therefore *tied*: one
offset is applied to both, and the report says so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..scene import SURFACES, Room, Scene

__all__ = ["FitParameter", "FIT_PARAMETERS", "GROUPS", "expand_fit", "apply_offsets",
           "tilt_basis", "DEFAULT_FIT", "PRIOR_SIGMA"]

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class FitParameter:
    name: str
    unit: str
    scale: float
    resolution: float
    lower: float = -np.inf  # bounds on the value itself
    upper: float = np.inf
    prior_sigma: float = np.inf  # the stated value's installation tolerance (1 sigma)


def _params() -> list[FitParameter]:
    ps = PRIOR_SIGMA
    out = [FitParameter("temperature_c", "degC", 1.0, 0.5, -50.0, 60.0, ps["temperature_c"])]
    out += [FitParameter(f"room.size_m.{a}", "m", 0.01, 0.01, 0.1, prior_sigma=ps["room.size_m"])
            for a in _AXES]
    out += [FitParameter(f"room.reflection.{s}", "1", 0.1, 0.1, 0.0, 1.0, ps["room.reflection"])
            for s in SURFACES]
    for t in ("transmitter", "receiver"):
        out += [FitParameter(f"transducers.{t}.center_hz", "Hz", 200.0, 200.0, 1000.0,
                             prior_sigma=ps["center_hz"]),
                FitParameter(f"transducers.{t}.q", "1", 1.0, 2.0, 0.5, prior_sigma=ps["q"])]
    out += [FitParameter(f"base_station.position_m.{a}", "m", 0.01, 0.01,
                         prior_sigma=ps["base_station.position_m"]) for a in _AXES]
    out += [FitParameter(f"base_station.axis.{k}", "deg", 1.0, 2.0,
                         prior_sigma=ps["base_station.axis"]) for k in ("u", "v")]
    return out


#: The stated values' installation tolerances (1 sigma of each parameter's prior):
#: a room measured with a tape (1 cm), reflection factors guessed from the material
#: (0.3), a transducer's resonance within its datasheet's tolerance (+-1 kHz as 2
#: sigma, Q +-3), a base station placed to 1 cm and aimed to 3 degrees. The air
#: temperature has none: it changes by the hour, and is what the fit is for.
PRIOR_SIGMA: dict[str, float] = {
    "temperature_c": np.inf, "room.size_m": 0.01, "room.reflection": 0.3,
    "center_hz": 500.0, "q": 3.0, "base_station.position_m": 0.01, "base_station.axis": 3.0}


#: Every fittable parameter, in report order.
FIT_PARAMETERS: dict[str, FitParameter] = {p.name: p for p in _params()}

#: Group names accepted by ``--fit`` besides the single names.
GROUPS: dict[str, list[str]] = {
    "room.size_m": [f"room.size_m.{a}" for a in _AXES],
    "room.reflection": [f"room.reflection.{s}" for s in SURFACES],
    "transducers": [n for n in FIT_PARAMETERS if n.startswith("transducers.")],
    "transducers.transmitter": [n for n in FIT_PARAMETERS if n.startswith("transducers.transmitter")],
    "transducers.receiver": [n for n in FIT_PARAMETERS if n.startswith("transducers.receiver")],
    "base_station.position_m": [f"base_station.position_m.{a}" for a in _AXES],
    "base_station.axis": ["base_station.axis.u", "base_station.axis.v"],
    "base_station": [n for n in FIT_PARAMETERS if n.startswith("base_station.")],
    "all": list(FIT_PARAMETERS),
}


#: Fitted when ``--fit`` is not given: the air, the room and the transducers. The base
#: station's position and axis trade against the room's size in the box's frame (a
#: survey of 10 captures moved it 6.5 mm and the far wall with it), so they are fitted
#: only when asked for (``--fit all`` or ``--fit base_station``).
DEFAULT_FIT: tuple[str, ...] = tuple(n for n in FIT_PARAMETERS if not n.startswith("base_station."))


def expand_fit(names: Sequence[str] | None) -> list[str]:
    """``--fit`` names (single names or :data:`GROUPS`) to parameter names, in report order."""
    if not names:
        return list(DEFAULT_FIT)
    chosen: set[str] = set()
    for n in names:
        if n in GROUPS:
            chosen.update(GROUPS[n])
        elif n in FIT_PARAMETERS:
            chosen.add(n)
        else:
            raise ParameterError(f"--fit: unknown parameter {n!r} (known: "
                                 f"{', '.join([*GROUPS, *FIT_PARAMETERS])})")
    return [n for n in FIT_PARAMETERS if n in chosen]


def tilt_basis(axis: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to ``axis`` and to each other (u horizontal when possible)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    ref = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(ref, a)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def tilt(axis: Sequence[float], du_deg: float, dv_deg: float) -> np.ndarray:
    """``axis`` turned by small angles (degrees) towards its :func:`tilt_basis` vectors."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    u, v = tilt_basis(a)
    b = a + np.tan(np.radians(du_deg)) * u + np.tan(np.radians(dv_deg)) * v
    return b / np.linalg.norm(b)


def stated_value(scene: Scene, name: str) -> float:
    """The value of a fittable parameter in ``scene`` (0 for the axis tilts)."""
    if name == "temperature_c":
        return scene.air.temperature_c
    if name.startswith("room.size_m."):
        return scene.room.size_m[_AXES.index(name[-1])]
    if name.startswith("room.reflection."):
        return scene.room.reflection[SURFACES.index(name.rsplit(".", 1)[1])]
    if name.startswith("transducers."):
        _, which, field = name.split(".")
        return float(getattr(getattr(scene, which), field))
    if name.startswith("base_station.position_m."):
        return scene.base_position_m[_AXES.index(name[-1])]
    return 0.0


def apply_offsets(scene: Scene, values: dict[str, float]) -> Scene:
    """``scene`` with some parameters set to absolute ``values`` (tilts in degrees from the stated axis)."""
    s = scene
    if "temperature_c" in values:
        s = s.with_air(temperature_c=float(values["temperature_c"]))
    size = list(s.room.size_m)
    gam = list(s.room.reflection)
    pos = list(s.base_position_m)
    for i, a in enumerate(_AXES):
        size[i] = float(values.get(f"room.size_m.{a}", size[i]))
        pos[i] = float(values.get(f"base_station.position_m.{a}", pos[i]))
    for i, n in enumerate(SURFACES):
        gam[i] = float(np.clip(values.get(f"room.reflection.{n}", gam[i]), 0.0, 1.0))
    s = s.replace(room=Room(size_m=(size[0], size[1], size[2]), reflection=tuple(gam)),  # type: ignore[arg-type]
                  base_position_m=(pos[0], pos[1], pos[2]))
    for which in ("transmitter", "receiver"):
        tr = getattr(s, which)
        ch = {f: float(values[f"transducers.{which}.{f}"]) for f in ("center_hz", "q")
              if f"transducers.{which}.{f}" in values}
        if ch:
            if tr.kind != "resonator":
                raise ParameterError(f"the {which} is a measured response: its center_hz and q "
                                     "cannot be fitted")
            s = s.replace(**{which: dataclasses.replace(tr, **ch)})
    du, dv = values.get("base_station.axis.u", 0.0), values.get("base_station.axis.v", 0.0)
    if du or dv:
        b = tilt(scene.base_axis, du, dv)
        s = s.replace(base_axis=(float(b[0]), float(b[1]), float(b[2])))
    return s


def scene_is_physical(s: Scene) -> str | None:
    """Why a fitted scene is impossible (None if it is fine)."""
    size = np.asarray(s.room.size_m)
    pos = np.asarray(s.base_position_m)
    if not np.all((pos > 0) & (pos < size)):
        return f"the base station {pos.round(4).tolist()} is outside the room {size.round(4).tolist()}"
    return None


Setter = Callable[[Scene, float], Scene]
