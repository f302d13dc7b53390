"""Known obstacles reach the locator through RayModel.rays: its fast prediction includes them."""

import numpy as np
import pytest

from workbench.dsp.expected import expected_signature
from workbench.match import Locator
from workbench.physics.synth import synthesise_capture
from workbench.scene import load_scene


@pytest.fixture(scope="module")
def furnished():
    return load_scene("dijk2003-office-furnished")


def test_fast_prediction_includes_occlusion_and_obstacle_reflections(furnished, office):
    loc = Locator(furnished)
    empty = Locator(office)
    # above the table (its top reflects), under it (LoS blocked), beside the cabinet
    for x in ([2.0, 3.6, 1.0], [2.0, 3.6, 0.5], [2.9, 5.5, 1.2]):
        fast = loc.predict(x)
        exact = expected_signature(furnished, x, chain=loc.chain, n_samples=12500)
        assert np.sqrt(np.mean((fast.values - exact.values) ** 2)) < 1e-3
        other = empty.predict(x)
        assert np.sqrt(np.mean((fast.values - other.values) ** 2)) > 1e-2


def test_locates_over_the_table_with_the_furniture_known(furnished):
    x = np.array([2.0, 3.6, 1.0])  # the table-top echo arrives 0.24 m after the LoS
    y = synthesise_capture(furnished, x, snr_db=30, rng=11)
    r = Locator(furnished).locate(y)
    assert r.status == "ok" and np.linalg.norm(r.position_m - x) < 0.03


def test_make_set_draws_no_receiver_inside_furniture():
    """Regression: make_set put about 2 % of receivers inside the cabinet (every path blocked)."""
    from workbench.match.evaluate import make_set
    from workbench.scene import load_scene

    scene = load_scene("dijk2003-office-furnished")
    caps = make_set(scene, 60, seed=3, heights_m=(0.3, 1.8))
    assert all(scene.obstacle_at(c.truth_m) is None for c in caps)
