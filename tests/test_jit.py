"""Compiled kernels: cached on disk, and the first compile announced only when the cache is cold.

Each case runs a fresh process with its own ``NUMBA_CACHE_DIR`` (an empty
folder is a cold cache) and compiles the ray kernel alone (about 3 s), the
smallest piece of work that needs a compile.
"""

from __future__ import annotations

import os
import subprocess
import sys

from workbench._jit import kernel_names

RAYS = ("from workbench.scene import load_scene; from workbench.physics.rays import RayModel; "
        "m = RayModel.build(load_scene('dijk2003-office')); "
        "print(float(m.rays([[2.6, 1.7, 1.27]]).distance.min()))")


#: A local search's scan of the LoS sphere (3,493 poses, the grid's nearest-phase values and
#: the refinement's interpolated ones): the SHA-256 of each value array.
SCAN = ("import hashlib; import numpy as np; from workbench.match import Locator; "
        "from workbench.match.score import scores; "
        "from workbench.physics.synth import synthesise_capture; "
        "from workbench.scene import load_scene; from workbench.track.measure import LocatorMeasurer; "
        "s = load_scene('dijk2003-office'); m = LocatorMeasurer(Locator(s)); "
        "x = np.array([2.7, 3.0, 1.2]); prep = m.prepare(synthesise_capture(s, x, snr_db=24.0, "
        "rng=12)).handle; pr = m._problem(prep, x, 0.2); "
        "pts = m._disc(m._on_sphere(pr, x), 0.2, 0.006); "
        "print(len(pts), *(hashlib.sha256(scores(pr.model, pts, np.full(len(pts), "
        "pr.model.speed_m_s), prep.ctx_coarse, pr.pulses.coarse_table, pr.metric, axis=pr.axis, "
        "interp=i).tobytes()).hexdigest() for i in (False, True)))")


def run(env_extra: dict[str, str], code: str = RAYS) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, **env_extra}
    env.pop("NUMBA_DISABLE_JIT", None)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          check=True, timeout=600)


def test_every_kernel_is_declared_through_the_cached_decorator():
    import workbench.match._kernels  # noqa: F401
    import workbench.physics._kernels  # noqa: F401

    names = kernel_names()
    for want in ("physics._kernels.rays_kernel", "match._kernels.envelopes",
                 "match._kernels.scores", "match._kernels._baseband", "match._kernels._score"):
        assert want in names


def test_cold_cache_announces_the_compile_and_warm_cache_is_silent(tmp_path):
    cold = run({"NUMBA_CACHE_DIR": str(tmp_path)})
    lines = cold.stderr.splitlines()
    assert lines[0] == "workbench: compiling kernels (first run only) ..."
    assert any("physics._kernels.rays_kernel" in ln and "[1/" in ln for ln in lines[1:])
    assert any(tmp_path.rglob("*.nbi")), "nothing was written to the cache"
    warm = run({"NUMBA_CACHE_DIR": str(tmp_path)})
    assert warm.stderr == ""
    assert warm.stdout == cold.stdout


def test_no_writable_cache_still_computes_and_says_so(tmp_path):
    # only the zip-file locator: no cache folder for a plain source file, as when
    # neither site-packages nor the home folder is writable
    r = run({"NUMBA_CACHE_LOCATOR_CLASSES": "ZipCacheLocator", "NUMBA_CACHE_DIR": ""})
    assert r.stderr.splitlines()[0] == "workbench: compiling kernels (no writable cache: every run) ..."
    assert float(r.stdout) > 0


def test_a_scan_by_the_process_that_compiled_the_kernels_equals_one_that_loaded_them(tmp_path):
    """Issue 12: with ``reassoc`` in the baseband kernel's fastmath, the code numba compiled in
    a process and the code it loaded from the cache rounded the grid scans' values apart (up
    to 2e-7), so the tracker's ridge test depended on whether the process had compiled the
    kernels (the full suite in a fresh clone) or loaded them (the test alone afterwards)."""
    cold = run({"NUMBA_CACHE_DIR": str(tmp_path)}, SCAN)
    assert "compiling kernels" in cold.stderr
    warm = run({"NUMBA_CACHE_DIR": str(tmp_path)}, SCAN)
    assert warm.stderr == ""
    n, *hashes = cold.stdout.split()
    assert int(n) > 1000 and len(hashes) == 2
    assert warm.stdout == cold.stdout
