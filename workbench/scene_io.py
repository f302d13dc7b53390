"""Writing scenes: the inverse of :func:`workbench.scene.load_scene`.

:func:`scene_to_toml` writes every key of a :class:`~workbench.scene.Scene` in
the format of ``scenes/dijk2003-office.toml``, so that ``load_scene`` of the
text gives back an equal scene (floats are written with ``repr``, which
round-trips exactly). A header, e.g. a calibration report, is written as
comment lines at the top.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from .errors import ParameterError
from .scene import SURFACES, Scene, Transducer

__all__ = ["scene_to_toml", "write_scene"]


def _num(x: float) -> str:
    v = float(x)
    if not math.isfinite(v):
        raise ParameterError(f"cannot write a non-finite value {x!r} to a scene")
    return repr(v)


def _vec(v: Iterable[float]) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _transducer(name: str, t: Transducer) -> list[str]:
    lines = [f"[transducers.{name}]", f"kind = {_string(t.kind)}"]
    if t.kind == "resonator":
        lines += [f"center_hz = {_num(t.center_hz)}", f"q = {_num(t.q)}"]
    else:
        if t.path is None or t.sample_rate_hz is None:
            raise ParameterError(f"the {name}'s measured response has no file to refer to")
        lines += [f"path = {_string(str(Path(t.path).resolve()))}",
                  f"sample_rate_hz = {_num(t.sample_rate_hz)}"]
    lines.append(f"piston_radius_m = {_num(t.piston_radius_m)}")
    return lines


def scene_to_toml(scene: Scene, *, header: str | Iterable[str] = "") -> str:
    """The scene as TOML text that :func:`~workbench.scene.load_scene` reads back equal.

    header : comment text (a string with newlines, or lines), written as ``# ``
        lines before the first key. A measured transducer response is referred
        to by its absolute path.
    """
    head = header.splitlines() if isinstance(header, str) else list(header)
    out = [("# " + h).rstrip() for h in head]
    if out:
        out.append("")
    out.append(f"name = {_string(scene.name)}")
    out += ["", "[room]", f"size_m = {_vec(scene.room.size_m)}", "", "[room.reflection]"]
    out += [f"{s} = {_num(g)}" for s, g in zip(SURFACES, scene.room.reflection, strict=True)]
    a = scene.air
    out += ["", "[air]", f"temperature_c = {_num(a.temperature_c)}",
            f"humidity_pct = {_num(a.humidity_pct)}", f"pressure_kpa = {_num(a.pressure_kpa)}"]
    out += ["", "[base_station]", f"position_m = {_vec(scene.base_position_m)}",
            f"axis = {_vec(scene.base_axis)}"]
    out += ["", "[receiver]", f"axis = {_vec(scene.receiver_axis)}"]
    if scene.receiver_axis_spread_deg:
        out.append(f"axis_spread_deg = {_num(scene.receiver_axis_spread_deg)}")
    out += ["", *_transducer("transmitter", scene.transmitter), "",
            *_transducer("receiver", scene.receiver)]
    s = scene.signal
    out += ["", "[signal]", f"carrier_hz = {_num(s.carrier_hz)}", f"burst_cycles = {s.burst_cycles}",
            f"adc_rate_hz = {s.adc_rate_hz}", f"signature_rate_hz = {s.signature_rate_hz}"]
    for ob in scene.obstacles:  # a mesh is referred to by its file's absolute path
        out += ["", "[[obstacles]]", f"name = {_string(ob.name)}", f"kind = {_string(ob.kind)}"]
        if ob.kind == "box":
            out += [f"min_m = {_vec(ob.min_m)}", f"max_m = {_vec(ob.max_m)}"]
        else:
            if ob.file is None:
                raise ParameterError(f"obstacle {ob.name!r} is a mesh without a file: it cannot "
                                     "be written to a scene file")
            out.append(f"file = {_string(str(Path(ob.file).absolute()))}")
        out.append(f"reflection = {_num(ob.reflection)}")
    return "\n".join(out) + "\n"


def write_scene(scene: Scene, path: str | Path, *, header: str | Iterable[str] = "") -> Path:
    """Write :func:`scene_to_toml` to ``path`` (whole, or not at all: via a temporary file)."""
    p = Path(path)
    text = scene_to_toml(scene, header=header)
    tmp = p.with_name(p.name + ".tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ParameterError(f"cannot write the scene to {str(p)!r}: {exc.strerror or exc}") from None
    return p
