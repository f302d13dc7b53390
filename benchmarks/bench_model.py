"""Benchmark of the model's hot paths on the shipped scene.

    python benchmarks/bench_model.py

Rays for 13,000 receiver positions (the locator's candidate set) with the
compiled kernel, against a straightforward vectorised numpy evaluation of the
same formula measured in the same run; the expected signature of one position;
the signature chain of one capture; the synthesis of one capture.
"""

from __future__ import annotations

import os
import platform
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_ms  # noqa: E402

from workbench.dsp.chain import build_chain, signature  # noqa: E402
from workbench.dsp.expected import expected_signature  # noqa: E402
from workbench.physics.beampattern import beampattern  # noqa: E402
from workbench.physics.rays import RayModel  # noqa: E402
from workbench.physics.synth import synthesise_capture  # noqa: E402
from workbench.scene import load_scene  # noqa: E402


def numpy_rays(model: RayModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Baseline: the ray formula in plain broadcast numpy, float32, Bessel beampattern."""
    img = model.images.positions.astype(np.float32)
    diff = x[:, None, :].astype(np.float32) - img[None, :, :]  # (P, M, 3)
    d = np.sqrt(np.einsum("pmk,pmk->pm", diff, diff))
    u = diff / d[..., None]
    cos_t = np.einsum("pmk,mk->pm", u, model.tx_axes.astype(np.float32))
    cos_r = -(u @ model.receiver_axis.astype(np.float32))
    bt = beampattern(np.arccos(np.clip(cos_t, -1, 1)), ka=model.tx_beam.ka)
    br = beampattern(np.arccos(np.clip(cos_r, -1, 1)), ka=model.rx_beam.ka)
    amp = model.gamma * bt * br / d * 10.0 ** (-model.alpha_db_per_m * d / 20.0)
    amp[d > model.max_distance] = 0
    return d, amp


def main() -> None:
    scene = load_scene("dijk2003-office")
    model = RayModel.build(scene)
    chain = build_chain(scene)
    rng = np.random.default_rng(0)
    x = rng.uniform([0.05, 0.05, 0.05], np.array(scene.room.size_m) - 0.05, size=(13000, 3))
    print(f"# workbench model benchmark: {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, python {platform.python_version()}, numpy {np.__version__}")
    print(f"# {len(model.images)} image sources within 15 m of the room; 13,000 receivers")

    kernel, k90 = median_ms(lambda: model.rays(x), repeat=31)
    base, b90 = median_ms(lambda: numpy_rays(model, x), repeat=5, warmup=1)
    d_k = model.rays(x)
    d_b, a_b = numpy_rays(model, x)
    err = float(np.max(np.abs(d_k.amplitude - a_b)) / np.max(a_b))
    print(f"rays, 13,000 receivers, kernel     : median {kernel:8.2f} ms  (p90 {k90:.2f})")
    print(f"rays, 13,000 receivers, numpy      : median {base:8.2f} ms  (p90 {b90:.2f})")
    print(f"  kernel speed-up over numpy       : {base / kernel:8.1f} x   (max amplitude diff {err:.1e})")

    y = synthesise_capture(scene, [2.6, 1.7, 1.27], snr_db=30, rng=1, model=model)
    syn, _ = median_ms(lambda: synthesise_capture(scene, [2.6, 1.7, 1.27], snr_db=30, rng=1,
                                                  model=model, template=chain.template), repeat=11)
    sig, _ = median_ms(lambda: signature(y, t0_s=0.0, chain=chain))
    exp, _ = median_ms(lambda: expected_signature(scene, [2.6, 1.7, 1.27], chain=chain,
                                                  n_samples=y.size, model=model), repeat=11)
    print(f"synthesise one capture (12,500 smp): median {syn:8.2f} ms")
    print(f"signature chain of one capture      : median {sig:8.2f} ms")
    print(f"expected signature, one position    : median {exp:8.2f} ms  (exact frequency domain)")


if __name__ == "__main__":
    main()
