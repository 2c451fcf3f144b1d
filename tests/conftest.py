from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from densesumo.config import ScenarioConfig, SumoConfig
from densesumo.world import World


@contextlib.contextmanager
def world(sumo: SumoConfig | None = None, ego_mode: str = "external", **scenario) -> Iterator[World]:
    """A World that is always closed (libsumo runs one simulation per process)."""
    w = World(ScenarioConfig(**scenario), sumo=sumo, ego_mode=ego_mode)
    try:
        yield w
    finally:
        w.close()


@pytest.fixture
def make_world():
    return world
