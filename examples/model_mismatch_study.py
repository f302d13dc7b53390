"""A model-mismatch study: captures made in a perturbed world, located with the stated scene.

The locator is given the scene as stated (the shipped file); the captures are
synthesised in a world that differs from it in one respect at a time: the
air 1.5 degC warmer, 15 points more humid, the room 1 cm larger, a floor that
reflects only 70 %, a transmitter resonance 1 % off, a receiver tilted by
3 degrees, and all of these at once (the mismatch set of issue 3). The same
receiver positions and noise seeds are used in every world, so the rows
differ only by the mismatch. Prints a table of the 3D errors.

This is the paper's open "sensitivity analysis" in miniature; the full
version is ``workbench evaluate SCENE --perturb ...`` (workbench.match.evaluate).

Run: ``python examples/model_mismatch_study.py [--captures 4] [--seed 7]``
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import workbench as wb


def worlds(scene: wb.Scene) -> dict[str, tuple[wb.Scene, float]]:
    """Name -> (the world that synthesises, receiver tilt in degrees)."""
    air, room, tx = scene.air, scene.room, scene.transmitter
    floor_07 = dataclasses.replace(room, reflection=(*room.reflection[:4], 0.7, room.reflection[5]))
    bigger = dataclasses.replace(room, size_m=tuple(s + 0.01 for s in room.size_m))
    detuned = dataclasses.replace(tx, center_hz=tx.center_hz * 1.01)
    everything = scene.with_air(temperature_c=air.temperature_c + 1.5,
                                humidity_pct=air.humidity_pct + 15.0)
    everything = everything.replace(room=dataclasses.replace(floor_07, size_m=bigger.size_m),
                                    transmitter=detuned)
    return {
        "stated scene": (scene, 0.0),
        "air +1.5 degC": (scene.with_air(temperature_c=air.temperature_c + 1.5), 0.0),
        "humidity +15 %": (scene.with_air(humidity_pct=air.humidity_pct + 15.0), 0.0),
        "room +1 cm": (scene.replace(room=bigger), 0.0),
        "floor Gamma 0.7": (scene.replace(room=floor_07), 0.0),
        "tx resonance +1 %": (scene.replace(transmitter=detuned), 0.0),
        "receiver tilt 3 deg": (scene, 3.0),
        "all of the above": (everything, 3.0),
    }


def tilted(axis: np.ndarray, deg: float, rng: np.random.Generator) -> np.ndarray:
    """``axis`` tilted by ``deg`` towards a random direction."""
    r = rng.normal(size=3)
    r -= r.dot(axis) * axis
    r /= np.linalg.norm(r)
    return np.cos(np.radians(deg)) * axis + np.sin(np.radians(deg)) * r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="dijk2003-office")
    ap.add_argument("--captures", type=int, default=4, help="receiver positions per world")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()

    scene = wb.load_scene(args.scene)
    locator = wb.Locator(scene)  # the stated model, for every world
    rng = np.random.default_rng(args.seed)
    size = np.asarray(scene.room.size_m)
    positions = rng.uniform([0.3, 0.3, 1.0], [size[0] - 0.3, size[1] - 0.3, 1.6],
                            size=(args.captures, 3))
    axis0 = np.asarray(scene.receiver_axis)

    print(f"{args.captures} positions (seed {args.seed}), SNR 30 dB, located with the stated "
          f"{scene.name}\n")
    print(f"{'world':22s} {'median cm':>10s} {'max cm':>8s}  statuses")
    for name, (world, tilt) in worlds(scene).items():
        synth = wb.Synthesiser(world)
        errors, statuses = [], []
        for k, x in enumerate(positions):
            axis = tilted(axis0, tilt, np.random.default_rng([args.seed, k]))  # same per world
            cap = synth.capture(x, axis=axis if tilt else None, snr_db=30.0, seed=args.seed * 100 + k)
            res = locator.locate(cap.samples, t0_s=cap.t0_s)
            errors.append(100 * cap.error_m(res.position_m))
            statuses.append(res.status)
        e = np.asarray(errors)
        counts = {s: statuses.count(s) for s in dict.fromkeys(statuses)}
        print(f"{name:22s} {np.nanmedian(e):10.2f} {np.nanmax(e):8.2f}  "
              + ", ".join(f"{v} {s}" for s, v in counts.items()))


if __name__ == "__main__":
    main()
