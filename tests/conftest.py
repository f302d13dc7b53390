"""Shared fixtures: the shipped scene and its derived models, built once per session."""

from __future__ import annotations

import pytest

from workbench.dsp.chain import Chain, build_chain
from workbench.physics.rays import RayModel
from workbench.scene import Scene, load_scene


@pytest.fixture(scope="session")
def office() -> Scene:
    return load_scene("dijk2003-office")


@pytest.fixture(scope="session")
def office_model(office: Scene) -> RayModel:
    return RayModel.build(office)


@pytest.fixture(scope="session")
def office_chain(office: Scene) -> Chain:
    return build_chain(office)
