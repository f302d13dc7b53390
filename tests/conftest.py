"""Shared fixtures: the shipped scene and its derived models, built once per session."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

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


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """Debian's Chromium through Playwright, one per test module (the viewer's browser tests)."""
    from playwright.sync_api import sync_playwright
    from test_viewer_browser import ARGS, CHROMIUM

    assert Path(CHROMIUM).exists(), f"{CHROMIUM} is missing: apt-get install -y chromium"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        try:
            yield b
        finally:
            b.close()
