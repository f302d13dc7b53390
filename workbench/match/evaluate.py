"""Evaluation on synthetic sets: captures at random positions, located and scored.

A set is reproducible from (scene, n, seed, SNR range, heights, perturbation).
A *perturbation* makes the world that synthesises the captures differ from the
scene the locator is given, to measure robustness to model errors (the
paper's open "sensitivity analysis"):

============== =========================================================
key            meaning (applied to the synthesising scene)
============== =========================================================
temperature_c  air temperature offset, deg C
humidity_pct   humidity offset, percentage points
room_m         offset added to every room dimension, m
gamma_z0       floor reflection factor (likewise gamma_x0 ... gamma_z1)
tx_center_rel  relative offset of the transmitter's resonance frequency
tilt_deg       receiver tilted by this angle in a random direction
============== =========================================================
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..physics.orientation import angle_deg, random_axis_in_cone
from ..physics.synthesiser import Synthesiser
from ..scene import SURFACES, Room, Scene
from .locate import LocateOptions, LocateResult, Locator

__all__ = ["PERTURBATIONS", "MISMATCH", "SyntheticCapture", "perturbed_scene", "make_set",
           "Evaluation", "evaluate", "summary", "write_figures"]

PERTURBATIONS = ("temperature_c", "humidity_pct", "room_m", "tx_center_rel", "tilt_deg",
                 *(f"gamma_{s}" for s in SURFACES))

#: The model mismatch of issue 3: 1.5 C, 15 % RH, 1 cm of room, a floor of Gamma 0.7,
#: a transmitter resonance 1 % off, a receiver tilted by 3 degrees.
MISMATCH: dict[str, float] = {"temperature_c": 1.5, "humidity_pct": 15.0, "room_m": 0.01,
                              "gamma_z0": 0.7, "tx_center_rel": 0.01, "tilt_deg": 3.0}


@dataclass(frozen=True)
class SyntheticCapture:
    truth_m: np.ndarray
    axis: np.ndarray
    snr_db: float
    samples: np.ndarray


def perturbed_scene(scene: Scene, perturb: Mapping[str, float]) -> Scene:
    """The scene with the perturbation applied (tilt is applied per capture)."""
    unknown = set(perturb) - set(PERTURBATIONS)
    if unknown:
        raise ParameterError(f"unknown perturbation {sorted(unknown)[0]!r} "
                             f"(known: {', '.join(PERTURBATIONS)})")
    s = scene
    air = s.air
    s = s.with_air(temperature_c=air.temperature_c + perturb.get("temperature_c", 0.0),
                   humidity_pct=float(np.clip(air.humidity_pct + perturb.get("humidity_pct", 0.0),
                                              0, 100)))
    gam = list(s.room.reflection)
    for i, name in enumerate(SURFACES):
        if f"gamma_{name}" in perturb:
            gam[i] = float(perturb[f"gamma_{name}"])
    size = tuple(v + perturb.get("room_m", 0.0) for v in s.room.size_m)
    s = s.replace(room=Room(size_m=size, reflection=tuple(gam)))  # type: ignore[arg-type]
    if "tx_center_rel" in perturb:
        tx = s.transmitter
        s = s.replace(transmitter=dataclasses.replace(
            tx, center_hz=tx.center_hz * (1 + perturb["tx_center_rel"])))
    return s


def _tilted(axis: np.ndarray, deg: float, rng: np.random.Generator) -> np.ndarray:
    """The axis tilted by ``deg`` in a random direction (the draw is made even for 0)."""
    r = rng.normal(size=3)
    if deg == 0:
        return axis
    r -= r.dot(axis) * axis
    r /= np.linalg.norm(r)
    t = np.radians(deg)
    return np.cos(t) * axis + np.sin(t) * r


def make_set(scene: Scene, n: int, *, seed: int, snr_db: tuple[float, float] = (24.0, 30.0),
             heights_m: tuple[float, float] = (1.0, 1.6), perturb: Mapping[str, float] | None = None,
             margin_m: float = 0.2, n_samples: int = 12500,
             axis_spread_deg: float = 0.0,
             world_at: Callable[[int], Scene] | None = None) -> list[SyntheticCapture]:
    """n captures at uniform random positions (heights in ``heights_m``), unknown gain.

    The random draws do not depend on the perturbation: one seed gives the same
    positions, SNRs, gains and noise with and without it. ``axis_spread_deg``
    draws each receiver axis uniformly over the cone of that half-angle about
    the scene's (then tilted by ``tilt_deg``, if perturbed), from a generator of
    its own, so the other draws do not depend on it either. ``world_at(i)``: the
    world of capture i (``scene`` plus a person walking, say), perturbed likewise;
    a receiver it holds is drawn again.
    """
    perturb = dict(perturb or {})
    world = perturbed_scene(scene, perturb)
    rng = np.random.default_rng(seed)
    synth = Synthesiser(world, n_samples=n_samples)
    size = np.asarray(scene.room.size_m)
    axis_rng = np.random.default_rng([seed, 0xA815])
    out = []
    for i in range(n):
        if world_at is not None:  # this capture's world (a person moved on)
            world = perturbed_scene(world_at(i), perturb)
            synth = Synthesiser(world, n_samples=n_samples)
        x = np.array([rng.uniform(margin_m, size[0] - margin_m),
                      rng.uniform(margin_m, size[1] - margin_m), rng.uniform(*heights_m)])
        # a receiver inside furniture records nothing: draw again (an empty room never
        # redraws, so its sets are those of before obstacles existed)
        while world.obstacle_at(x) is not None:
            x = np.array([rng.uniform(margin_m, size[0] - margin_m),
                          rng.uniform(margin_m, size[1] - margin_m), rng.uniform(*heights_m)])
        axis = np.asarray(scene.receiver_axis)
        if axis_spread_deg:
            axis = random_axis_in_cone(axis, axis_spread_deg, axis_rng)
        axis = _tilted(axis, perturb.get("tilt_deg", 0.0), rng)
        snr = float(rng.uniform(*snr_db))
        # the gain is unknown to the locator: the clean peak lands anywhere in 20-90 % of full scale
        headroom = float(rng.uniform(0.2, 0.9))
        y = synth.samples(x, axis=axis, snr_db=snr, headroom=headroom, rng=rng)
        out.append(SyntheticCapture(truth_m=x, axis=axis, snr_db=snr, samples=y))
    return out


@dataclass(frozen=True)
class Evaluation:
    truth_m: np.ndarray  # (N, 3)
    results: list[LocateResult]
    errors_m: np.ndarray  # (N,) nan where no position
    elapsed_s: np.ndarray  # (N,)
    axes: np.ndarray | None = None  # (N, 3) true receiver axes

    @property
    def statuses(self) -> list[str]:
        return [r.status for r in self.results]


def evaluate(scene: Scene, captures: list[SyntheticCapture], *,
             options: LocateOptions | None = None, locator: Locator | None = None,
             progress: Callable[[int, int], None] | None = None) -> Evaluation:
    """Locate every capture with the scene (the nominal model) and measure the errors."""
    loc = locator or Locator(scene, options)
    results, errs, times = [], [], []
    for i, cap in enumerate(captures):
        t = time.perf_counter()
        r = loc.locate(cap.samples, t0_s=0.0)
        times.append(time.perf_counter() - t)
        results.append(r)
        errs.append(float(np.linalg.norm(r.position_m - cap.truth_m))
                    if r.position_m is not None else np.nan)
        if progress:
            progress(i + 1, len(captures))
    return Evaluation(truth_m=np.array([c.truth_m for c in captures]), results=results,
                      errors_m=np.array(errs), elapsed_s=np.array(times),
                      axes=np.array([c.axis for c in captures]))


def summary(ev: Evaluation) -> dict[str, float | int]:
    """Error statistics: over all located captures, and over those reported ok."""
    e = ev.errors_m
    ok = np.array([s == "ok" for s in ev.statuses])
    located = ~np.isnan(e)

    def pct(x: np.ndarray, q: float) -> float:
        return float(np.percentile(x, q)) if x.size else float("nan")

    return {"captures": int(e.size), "ok": int(ok.sum()),
            "ambiguous": int(sum(s == "ambiguous" for s in ev.statuses)),
            "no_los": int(sum(s == "no_los" for s in ev.statuses)),
            "bad_capture": int(sum(s == "bad_capture" for s in ev.statuses)),
            "median_error_m": pct(e[located], 50), "p90_error_m": pct(e[located], 90),
            "max_error_m": float(np.max(e[located])) if located.any() else float("nan"),
            "max_error_ok_m": float(np.max(e[ok])) if ok.any() else float("nan"),
            "over_30cm_ok": int(np.sum(e[ok] > 0.30)),
            "median_axis_error_deg": _median_axis_error(ev),
            "median_elapsed_ms": float(np.median(ev.elapsed_s) * 1e3)}


def _median_axis_error(ev: Evaluation) -> float:
    """Median angle between the located captures' axes and the true ones, degrees."""
    if ev.axes is None:
        return float("nan")
    errs = [float(angle_deg(r.axis, a)) for r, a in zip(ev.results, ev.axes, strict=True)
            if r.position_m is not None and r.axis is not None]
    return float(np.median(errs)) if errs else float("nan")


def write_figures(scene: Scene, ev: Evaluation, stem: str | Path) -> list[Path]:
    """The paper's Fig. 8 (top view, true -> estimated) and Fig. 9 (error per position) as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stem = Path(stem)
    size = scene.room.size_m
    fig, ax = plt.subplots(figsize=(4.5, 8))
    ax.add_patch(plt.Rectangle((0, 0), size[0], size[1], fill=False, lw=1.5))
    bs = scene.base_position_m
    ax.plot(bs[0], bs[1], "k^", ms=9, label="base station")
    for i, (t, r) in enumerate(zip(ev.truth_m, ev.results, strict=True)):
        ax.plot(t[0], t[1], "o", mfc="none", mec="tab:blue", ms=10)
        ax.annotate(str(i + 1), (t[0], t[1]), textcoords="offset points", xytext=(6, 6), fontsize=7)
        if r.position_m is not None:
            colour = "tab:red" if r.status != "ok" else "k"
            ax.plot([t[0], r.position_m[0]], [t[1], r.position_m[1]], "-", color=colour, lw=1.5)
    ax.set_xlim(-0.2, size[0] + 0.2)
    ax.set_ylim(-0.2, size[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("True positions (circles) and estimates (line tips)", fontsize=9)
    fig.tight_layout()
    top = stem.with_name(stem.name + "-topview.png")
    fig.savefig(top, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3))
    e = np.nan_to_num(ev.errors_m, nan=0.0) * 100
    colours = ["tab:blue" if s == "ok" else "tab:red" for s in ev.statuses]
    ax.bar(np.arange(1, e.size + 1), e, color=colours)
    ax.set_xlabel("position")
    ax.set_ylabel("3D error (cm)")
    ax.set_title("3D position error per capture (red: not ok)", fontsize=9)
    fig.tight_layout()
    bars = stem.with_name(stem.name + "-errors.png")
    fig.savefig(bars, dpi=120)
    plt.close(fig)
    return [top, bars]
