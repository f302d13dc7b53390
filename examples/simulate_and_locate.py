"""Simulate one capture with the model and locate it: the library in ten lines.

Shows the public API of ``import workbench as wb``: a shipped scene
(:func:`wb.load_scene`), the model's synthesiser (:class:`wb.Synthesiser`,
whose :class:`wb.Capture` carries the truth it was made from) and the
locator (:class:`wb.Locator`), with what the result reports: status, position,
error, the line-of-sight distance, the fit and the time per stage.

Run: ``python examples/simulate_and_locate.py [--rx X Y Z] [--snr-db 30] [--seed 1]``
"""

from __future__ import annotations

import argparse

import workbench as wb


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="dijk2003-office", help="shipped scene name or TOML file")
    ap.add_argument("--rx", type=float, nargs=3, default=[2.6, 1.7, 1.27], metavar=("X", "Y", "Z"))
    ap.add_argument("--snr-db", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    scene = wb.load_scene(args.scene)
    cap = wb.Synthesiser(scene).capture(args.rx, snr_db=args.snr_db, seed=args.seed)
    res = wb.Locator(scene).locate(cap.samples, t0_s=cap.t0_s)

    print(f"scene     {scene.name}: room {scene.room.size_m} m, base station at {scene.base_position_m}")
    print(f"capture   {cap.n_samples} samples at {cap.sample_rate_hz} Hz, SNR {cap.snr_db} dB, "
          f"seed {cap.seed}")
    print(f"truth     {cap.position_m.round(3).tolist()} m")
    print(f"status    {res.status} {res.message}")
    if res.position_m is not None:
        error_cm = 100 * cap.error_m(res.position_m)
        print(f"estimate  {res.position_m.round(3).tolist()} m, error {error_cm:.2f} cm")
        print(f"LoS       {res.d_los_m:.3f} m, chi2/sample {res.chi2:.2f}, "
              f"{res.n_candidates} grid candidates")
    print("time      " + ", ".join(f"{k} {1e3 * v:.0f} ms" for k, v in res.timings_s.items()))


if __name__ == "__main__":
    main()
