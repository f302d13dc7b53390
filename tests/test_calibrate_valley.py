"""Self mode's joint profile of the temperature and the far walls (issue 10, round 5).

A higher sound speed is matched almost exactly by the geometry scaled about the base
station (``calibrate.along_valley``). Profiled one at a time - the temperature with the
walls held, then each wall with the temperature held - the profiles are a coordinate
descent in a narrow tilted valley and stop where the other left them (held-out walk
3201: the temperature 1.3 C low and Lx 10.9 mm short). ``calibrate._profile_valley``
profiles them together and takes the minimum of a quadratic surface through its design
(``calibrate.surface_vertex``).
"""

from __future__ import annotations

import numpy as np
import pytest

from workbench.study.calibrate import _valley_design, surface_vertex


def test_surface_vertex_finds_the_minimum_of_a_tilted_bowl():
    # a narrow valley tilted 45 degrees in (u0, u1), plus a third axis, with its minimum
    # off the centre; a small ripple on top (hand-built: the vertex is known)
    rng = np.random.default_rng(3)
    u = _valley_design(2)
    c0 = np.array([0.3, -0.4, 0.2])
    h = np.array([[10.0, -9.0, 0.0], [-9.0, 10.0, 0.0], [0.0, 0.0, 4.0]])
    d = u - c0
    costs = 0.5 * np.einsum("ni,ij,nj->n", d, h, d) + 7.0 + rng.normal(0, 0.01, len(u))
    v, cov, bowl = surface_vertex(u, costs)
    assert bowl
    np.testing.assert_allclose(v, c0, atol=0.02)
    sd = np.sqrt(np.diag(cov))
    assert np.all(sd > 0) and np.all(sd < 0.05)
    # exact without the ripple
    exact, _, _ = surface_vertex(u, 0.5 * np.einsum("ni,ij,nj->n", d, h, d))
    np.testing.assert_allclose(exact, c0, atol=1e-9)


def test_surface_vertex_says_when_the_costs_make_no_bowl():
    # a saddle (the valley's floor falls along one direction): no minimum to report
    u = _valley_design(1)
    costs = u[:, 1] ** 2 - u[:, 0] ** 2
    v, cov, bowl = surface_vertex(u, costs)
    assert not bowl
    assert np.all(np.isinf(cov))
    assert v.tolist() in u.tolist()  # the best design point


def test_valley_design_is_a_factorial_with_the_temperatures_half_steps():
    u = _valley_design(2)
    assert u.shape == (27 + 2, 3)
    assert {tuple(r) for r in u[-2:]} == {(-0.5, 0.0, 0.0), (0.5, 0.0, 0.0)}
    assert pytest.approx(u.mean(axis=0).tolist()) == [0.0, 0.0, 0.0]
