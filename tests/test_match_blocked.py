"""A blocked line of sight (issue 13 deliverable 3; paper section 4.1): the goodness-of-fit
test of :mod:`workbench.match.blocked` and the search off the sphere of
:mod:`workbench.match.offsphere`.

Captures come from the foreign simulator (pyroomacoustics image sources), with a person
the locator's scene does not know of standing between the receiver and the base station
(the LoS blocked, as the simulator reports) or behind the receiver (the LoS clear). The
positions are those of ``benchmarks/bench_blocked.py``'s development seed 2001.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from workbench.errors import ParameterError
from workbench.match import LocateOptions, Locator
from workbench.match.blocked import fit_p_value, los_check
from workbench.match.decide import Decision
from workbench.match.refine import ModeFit
from workbench.scene import Scene
from workbench.testing import ForeignCapture, World, holder_capture


@pytest.fixture(scope="module")
def world(office: Scene) -> World:
    return World.from_scene(office)


@pytest.fixture(scope="module")
def locator(office: Scene) -> Locator:
    return Locator(office)


def _set(world: World, seed: int, n: int, *, towards: bool) -> list[ForeignCapture]:
    rng = np.random.default_rng(seed)
    return [holder_capture(world, rng, towards=towards) for _ in range(n)]


def test_p_value_against_the_closed_form_for_two_degrees_of_freedom() -> None:
    # chi^2 with 2 dof: P(X >= x) = exp(-x / 2), x = chi2_per_sample * k_eff
    for c in (0.1, 1.0, 3.0, 10.0):
        assert fit_p_value(c, 2.0) == pytest.approx(np.exp(-c), rel=1e-12)
    assert fit_p_value(1.0, 60.0) == pytest.approx(chi2.sf(60.0, 60.0))
    assert fit_p_value(5.0, 0.0) == 1.0


def test_los_check_keeps_a_good_fit_and_rejects_a_bad_one() -> None:
    x = np.array([1.0, 2.0, 1.2])
    good = Decision(status="ok", best=ModeFit(x, 343.0, -0.9, chi2=0.9))
    assert los_check(good, k_eff=60.0, false_alarm=1e-6) is good
    bad = Decision(status="ambiguous", best=ModeFit(x, 343.0, -3.0, chi2=3.0),
                   alternatives=[ModeFit(x + 1, 343.0, -3.1, chi2=3.1)])
    out = los_check(bad, k_eff=60.0, false_alarm=1e-6)  # p = sf(180, 60) ~ 1e-13
    assert out.status == "los_blocked" and out.alternatives == [] and "blocked" in out.message
    nan = Decision(status="ok", best=ModeFit(x, 343.0, -1.0))  # no chi^2: nothing to test
    assert los_check(nan, k_eff=60.0, false_alarm=1e-6) is nan


def test_fit_false_alarm_is_validated(office: Scene) -> None:
    for bad in (0.0, 1.0, -1e-3):
        with pytest.raises(ParameterError, match="fit_false_alarm"):
            LocateOptions(fit_false_alarm=bad).validated()


def test_blocked_los_is_located_off_the_sphere(world: World, locator: Locator) -> None:
    """Seed 2001 captures 1 and 2: before the goodness-of-fit test, 1 was ``ok`` 1.57 m off
    and 2 ``ambiguous`` 1.29 m off (both with chi^2 >= 5 per sample); with it, both were
    ``los_blocked`` without a position. The off-sphere search (offsphere.py) finds them
    inside the first arrival's sphere, behind a body, within 1.4 and 7 cm."""
    caps = _set(world, 2001, 3, towards=True)[1:]
    for cap in caps:
        assert cap.los_blocked
        r = locator.locate(cap.samples, t0_s=cap.t0_s)
        assert r.status == "los_blocked", (r.status, r.chi2)
        assert r.position_m is not None and "blocked" in r.message, r.message
        assert np.linalg.norm(r.position_m - cap.position_m) < 0.15
        assert r.timings_s["off_sphere"] > 0


def test_blocked_los_without_the_search_gives_no_position(world: World, locator: Locator) -> None:
    """With the off-sphere stage switched off, stage 8 alone: ``los_blocked``, no position."""
    cap = _set(world, 2001, 2, towards=True)[1]
    r = locator.with_options(off_sphere=False).locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked" and r.position_m is None and r.chi2 is not None


def test_blocked_los_with_a_moderate_misfit_is_not_ok_far_off(world: World,
                                                              locator: Locator) -> None:
    """Regression: seed 2001 capture 0 was ``ok`` 2.03 m off (chi^2 1.54 per sample, p =
    1.6e-3: within what a model mismatch gives, so stage 8 let it through; a strict xfail
    until the off-sphere search). A position inside the sphere behind a body fits with
    chi^2 0.40: ``los_blocked``, located within 30 cm."""
    cap = _set(world, 2001, 1, towards=True)[0]
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked", (r.status, r.chi2)
    assert r.position_m is not None
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.30


def test_no_candidate_on_the_sphere_is_located_from_the_reflections(world: World,
                                                                    locator: Locator) -> None:
    """Seed 2001 capture 6: the first arrival is 8.77 m away, a sphere with no point in the
    room (``no_los`` before); inside it, behind a body, a position fits (3 cm off)."""
    cap = _set(world, 2001, 7, towards=True)[6]
    r = locator.locate(cap.samples, t0_s=cap.t0_s)
    assert r.status == "los_blocked" and r.position_m is not None, (r.status, r.message)
    assert np.linalg.norm(r.position_m - cap.position_m) < 0.30


def test_clear_los_with_a_person_behind_stays_ok(world: World, locator: Locator) -> None:
    for cap in _set(world, 2501, 3, towards=False):
        assert not cap.los_blocked
        r = locator.locate(cap.samples, t0_s=cap.t0_s)
        assert r.status == "ok", (r.status, r.chi2)
        assert r.position_m is not None
        assert np.linalg.norm(r.position_m - cap.position_m) < 0.05


def test_importing_the_locator_does_not_import_scipy_stats():
    """Regression: blocked.py imported scipy.stats (about 1 s) at import, every process start."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import sys, workbench.match; "
                        "print('scipy.stats' in sys.modules)"], capture_output=True, text=True,
                       check=True)
    assert r.stdout.strip() == "False"


def test_p_value_is_the_chi2_survival_function():
    for c, k in [(1.5, 77.6), (0.5, 60.0), (3.2, 41.5), (1.0, 2.0)]:
        assert fit_p_value(c, k) == pytest.approx(chi2.sf(c * k, k), rel=1e-10)
