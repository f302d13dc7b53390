"""Scene parameters named by dotted keys, and a world where one of them is off.

A *world error* makes the scene that synthesises captures differ from the scene
the locator is told (the paper's open "sensitivity analysis of the input
parameters", section 6). Keys follow the scene file (``scenes/*.toml``):

=========================================== ======= ==================================================
key                                          unit    the error means
=========================================== ======= ==================================================
``temperature_c``                            degC    added to the air temperature
``humidity_pct``                             %RH     added to the relative humidity (clipped to 0-100)
``pressure_kpa``                             kPa     added to the static pressure
``room.size_m``                              m       added to every room dimension
``room.size_m.x`` (``.y``, ``.z``)           m       added to one dimension (the wall at x = Lx moves)
``room.reflection``                          1       added to every reflection factor (clipped to 0-1)
``room.reflection.z0`` (x0 x1 y0 y1 z1)      1       added to one surface's factor (clipped to 0-1)
``transducers.transmitter.center_hz``        Hz      added to the resonance frequency (also ``receiver``)
``transducers.transmitter.q``                1       added to the quality factor (also ``receiver``)
``transducers.transmitter.piston_radius_m``  m       added to the piston radius (also ``receiver``)
``base_station.position_m``                  m       the base station displaced by this distance in a
                                                     random direction, drawn per capture among those
                                                     that keep it 5 mm inside the room
``base_station.position_m.x`` (``.y .z``)    m       displaced along one axis
``base_station.axis``                        deg     the transmitter axis tilted by this angle in a
                                                     random direction, drawn per capture
``receiver.axis``                            deg     the receiver axis tilted likewise, per capture
=========================================== ======= ==================================================

The box keeps its corner at the origin, so a room-size error moves the walls at
x = Lx, y = Ly and the ceiling. Random directions are drawn from their own
stream (:func:`world`'s ``rng``) so that one seed gives the same positions, SNRs
and noise for every key and error size.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from ..errors import ParameterError
from ..scene import SURFACES, Room, Scene

__all__ = ["PARAMETERS", "parameter_unit", "check_parameter", "world", "tilted", "parse_vary"]

_AXES = ("x", "y", "z")

#: Every key with its unit and meaning (the module docstring's table).
PARAMETERS: dict[str, tuple[str, str]] = {
    "temperature_c": ("degC", "added to the air temperature"),
    "humidity_pct": ("%RH", "added to the relative humidity"),
    "pressure_kpa": ("kPa", "added to the static pressure"),
    "room.size_m": ("m", "added to every room dimension"),
    **{f"room.size_m.{a}": ("m", f"added to the room's {a} dimension") for a in _AXES},
    "room.reflection": ("1", "added to every reflection factor"),
    **{f"room.reflection.{s}": ("1", f"added to the reflection factor of {s}") for s in SURFACES},
    **{f"transducers.{t}.{k}": (u, f"added to the {t}'s {k}")
       for t in ("transmitter", "receiver")
       for k, u in (("center_hz", "Hz"), ("q", "1"), ("piston_radius_m", "m"))},
    "base_station.position_m": ("m", "base station displaced in a random direction per capture"),
    **{f"base_station.position_m.{a}": ("m", f"base station displaced along {a}") for a in _AXES},
    "base_station.axis": ("deg", "transmitter axis tilted in a random direction per capture"),
    "receiver.axis": ("deg", "receiver axis tilted in a random direction per capture"),
}


def parameter_unit(key: str) -> str:
    """The unit of a key's error (``"m"``, ``"degC"`` ...)."""
    return PARAMETERS[check_parameter(key)][0]


def check_parameter(key: str) -> str:
    """Return ``key`` if it names a parameter, else raise :class:`ParameterError`."""
    if key not in PARAMETERS:
        raise ParameterError(f"unknown parameter {key!r} (known: {', '.join(PARAMETERS)})")
    return key


def tilted(axis: np.ndarray, deg: float, rng: np.random.Generator) -> np.ndarray:
    """``axis`` tilted by ``deg`` degrees in a random direction (the draw is made even for 0)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    r = rng.normal(size=3)
    r -= r.dot(a) * a
    r /= np.linalg.norm(r)
    t = np.radians(deg)
    return np.cos(t) * a + np.sin(t) * r


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def world(scene: Scene, key: str, error: float, rng: np.random.Generator
          ) -> tuple[Scene, np.ndarray]:
    """The synthesising scene and the receiver axis of one capture with ``key`` off by ``error``.

    rng : the capture's stream for random directions (always drawn from, so that
        the stream does not depend on the key). Raises :class:`ParameterError`
        when the error makes no physical scene (e.g. a base station outside the
        room, a negative Q).
    """
    check_parameter(key)
    e = float(error)
    if not np.isfinite(e):
        raise ParameterError(f"{key}: error must be finite, got {error!r}")
    direction = _unit(rng)
    tilt_rng = np.random.default_rng(rng.integers(2**63))
    rx_axis = np.asarray(scene.receiver_axis, dtype=float)
    s = scene
    air = s.air
    head, _, tail = key.partition(".")
    if key == "temperature_c":
        s = s.with_air(temperature_c=air.temperature_c + e)
    elif key == "humidity_pct":
        s = s.with_air(humidity_pct=float(np.clip(air.humidity_pct + e, 0.0, 100.0)))
    elif key == "pressure_kpa":
        s = s.with_air(pressure_kpa=air.pressure_kpa + e)
    elif key.startswith("room.size_m"):
        size = list(s.room.size_m)
        axes = range(3) if key == "room.size_m" else [_AXES.index(key[-1])]
        for i in axes:
            size[i] += e
        s = s.replace(room=Room(size_m=(size[0], size[1], size[2]), reflection=s.room.reflection))
    elif key.startswith("room.reflection"):
        gam = list(s.room.reflection)
        idx = range(6) if key == "room.reflection" else [SURFACES.index(key.rsplit(".", 1)[1])]
        for i in idx:
            gam[i] = float(np.clip(gam[i] + e, 0.0, 1.0))
        s = s.replace(room=Room(size_m=s.room.size_m, reflection=tuple(gam)))  # type: ignore[arg-type]
    elif head == "transducers":
        which, field = tail.split(".")
        tr = getattr(s, which)
        if tr.kind != "resonator" and field != "piston_radius_m":
            raise ParameterError(f"{key}: the {which} is a measured response, it has no {field}")
        s = s.replace(**{which: dataclasses.replace(tr, **{field: getattr(tr, field) + e})})
    elif key.startswith("base_station.position_m"):
        p0 = np.asarray(s.base_position_m)
        if key == "base_station.position_m":
            # a random direction that keeps the base station 5 mm inside the room
            box = np.asarray(s.room.size_m)
            for _ in range(200):
                p = p0 + e * direction
                if np.all((p > 0.005) & (p < box - 0.005)):
                    break
                direction = _unit(rng)
        else:
            p = p0 + e * np.eye(3)[_AXES.index(key[-1])]
        s = s.replace(base_position_m=(float(p[0]), float(p[1]), float(p[2])))
    elif key == "base_station.axis":
        a = tilted(np.asarray(s.base_axis), e, tilt_rng)
        s = s.replace(base_axis=(float(a[0]), float(a[1]), float(a[2])))
    elif key == "receiver.axis":
        rx_axis = tilted(rx_axis, e, tilt_rng)
    _check_physical(s, key)
    return s, rx_axis


def _check_physical(s: Scene, key: str) -> None:
    size = np.asarray(s.room.size_m)
    pos = np.asarray(s.base_position_m)
    if np.any(size <= 0):
        raise ParameterError(f"{key}: the room size {size.tolist()} is not positive")
    if not np.all((pos > 0) & (pos < size)):
        raise ParameterError(f"{key}: the base station {pos.round(3).tolist()} is outside the room "
                             f"{size.round(3).tolist()}")
    for tr in (s.transmitter, s.receiver):
        if tr.kind == "resonator" and not (tr.center_hz > 0 and tr.q > 0):
            raise ParameterError(f"{key}: a transducer's center_hz and q must stay positive")
        if not tr.piston_radius_m > 0:
            raise ParameterError(f"{key}: a transducer's piston radius must stay positive")
    if not s.air.pressure_kpa > 0:
        raise ParameterError(f"{key}: the pressure must stay positive")
    if not -50 <= s.air.temperature_c <= 60:
        raise ParameterError(f"{key}: the temperature {s.air.temperature_c} degC is out of range")


def parse_vary(text: str) -> tuple[str, list[float]]:
    """``"room.size_m=0.01,0.02"`` -> ``("room.size_m", [0.01, 0.02])``."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not values.strip():
        raise ParameterError(f"--vary {text!r}: expected PARAM=E1,E2,...")
    check_parameter(key)
    out = []
    for v in re.split(r"[,\s]+", values.strip()):
        try:
            x = float(v)
        except ValueError:
            raise ParameterError(f"--vary {text!r}: {v!r} is not a number") from None
        if not np.isfinite(x):
            raise ParameterError(f"--vary {text!r}: {v!r} is not finite")
        out.append(x)
    return key, out
