"""The match map as a figure: the paper's Fig. 7 heat map and the measured against the expected signature.

Left: the match value of every candidate on the line-of-sight sphere, over
azimuth theta and elevation phi about the base station (degrees; white where
the sphere is outside the room), with the true position and the estimate
marked. This is the grid stage of the locator (paper section 4.2, steps 2-7):
one bright region around the truth, and the weaker mirror-image regions that
make the problem hard. Right: the measured signature (section 5.1) over the
matching window, against the signature the model expects at the estimate.

Writes one PNG (default ``out/match_map.png`` under the working directory).

Run: ``python examples/match_map_figure.py [--rx X Y Z] [--seed 2] [-o FILE.png]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import workbench as wb  # noqa: E402


def angles_deg(center: np.ndarray, point: np.ndarray) -> tuple[float, float]:
    """(theta, phi) of ``point`` about ``center`` in degrees, as the locator's grid defines them."""
    v = np.asarray(point, dtype=float) - center
    return (float(np.degrees(np.arctan2(v[1], v[0]))),
            float(np.degrees(np.arcsin(v[2] / np.linalg.norm(v)))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="dijk2003-office")
    ap.add_argument("--rx", type=float, nargs=3, default=[1.8, 3.2, 1.1], metavar=("X", "Y", "Z"))
    ap.add_argument("--snr-db", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("-o", "--output", type=Path, default=Path("out") / "match_map.png")
    args = ap.parse_args()

    scene = wb.load_scene(args.scene)
    cap = wb.Synthesiser(scene).capture(args.rx, snr_db=args.snr_db, seed=args.seed)
    loc = wb.Locator(scene)
    res = loc.locate(cap.samples, t0_s=cap.t0_s)
    if res.position_m is None or res.signature is None or res.context is None:
        raise SystemExit(f"no estimate to draw: {res.status} {res.message}")

    # the grid stage's values on the full (theta, phi) grid; NaN outside the room
    n_theta, n_phi = res.grid_shape
    image = np.full((n_phi, n_theta), np.nan)
    image[res.grid_index[:, 1], res.grid_index[:, 0]] = res.match
    # the grid is theta = -180 + i step, phi = -90 + j step (workbench.match.candidates)
    k = int(np.argmax(res.grid_index[:, 0]))
    step = (np.degrees(res.theta[k]) + 180.0) / max(int(res.grid_index[k, 0]), 1)
    extent = (-180 - step / 2, -180 + (n_theta - 0.5) * step, -90 - step / 2, -90 + (n_phi - 0.5) * step)
    lo, hi = np.nanpercentile(res.match, [5, 100])  # the metric is -chi^2/K: clip its long tail

    base = np.asarray(scene.base_position_m)
    fig, (ax_map, ax_sig) = plt.subplots(1, 2, figsize=(13, 4.8),
                                         gridspec_kw={"width_ratios": [1.1, 1]})
    im = ax_map.imshow(image, origin="lower", extent=extent, aspect="auto", cmap="viridis",
                       vmin=lo, vmax=hi, interpolation="nearest")
    fig.colorbar(im, ax=ax_map, label=f"match value ({res.metric}, higher is better)")
    for point, style, label in ((cap.position_m, "wx", "truth"), (res.position_m, "r+", "estimate")):
        th, ph = angles_deg(base, point)
        ax_map.plot(th, ph, style, ms=12, mew=2, label=label)
    theta_in, phi_in = np.degrees(res.theta), np.degrees(res.phi)
    ax_map.set_xlim(theta_in.min() - 5, theta_in.max() + 5)
    ax_map.set_ylim(phi_in.min() - 5, phi_in.max() + 5)
    ax_map.set_xlabel("azimuth theta (deg)")
    ax_map.set_ylabel("elevation phi (deg)")
    ax_map.set_title(f"match over the LoS sphere, d_LoS = {res.d_los_m:.2f} m "
                     f"({res.n_candidates} candidates)", fontsize=10)
    ax_map.legend(loc="lower left", fontsize=8)

    sig = res.signature
    expected = loc.predict(res.position_m, n_samples=cap.n_samples, t0_s=cap.t0_s)
    a, b = res.context.window_m
    win = (sig.distance_m >= a) & (sig.distance_m <= b)
    # both are unit-RMS over the whole capture; put the model on the measurement's scale
    e, s = expected.values[win], sig.values[win]
    gain = float(e @ s / (e @ e)) if e @ e > 0 else 1.0
    ax_sig.plot(sig.distance_m[win], s, color="0.3", lw=1.0, label="measured")
    ax_sig.plot(expected.distance_m[win], gain * e, color="tab:red", lw=1.0, alpha=0.8,
                label="expected at the estimate")
    ax_sig.set_xlabel("path length c t (m)")
    ax_sig.set_ylabel("compensated envelope (unit RMS)")
    ax_sig.set_title(f"signatures over the matching window; error "
                     f"{100 * cap.error_m(res.position_m):.1f} cm, status {res.status}", fontsize=10)
    ax_sig.legend(fontsize=8)
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=110)
    plt.close(fig)
    print(f"wrote {args.output} (truth {cap.position_m.tolist()}, estimate "
          f"{res.position_m.round(3).tolist()}, {res.status})")


if __name__ == "__main__":
    main()
