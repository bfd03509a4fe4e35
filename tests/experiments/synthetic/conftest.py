"""Shared small renders for the synthetic-benchmark tests (rendered once per session)."""
from __future__ import annotations

import pytest
import torch

from torchtrack.experiments.mocap import load_motion
from torchtrack.experiments.synthetic import (RenderSettings, SceneRenderer, body_primitives,
                                       default_rig, place_motion)

SIZE = (160, 120)
FRAMES = 3


@pytest.fixture(scope="session")
def walk():
    """builtin:walk, 3 frames 20 apart, placed in the room (float64)."""
    return place_motion(load_motion("builtin:walk", frames=41)[::20])


@pytest.fixture(scope="session")
def rig():
    return default_rig(4, SIZE, dtype=torch.float32)


@pytest.fixture(scope="session")
def renderer(rig):
    return SceneRenderer(rig)


@pytest.fixture(scope="session")
def clean_renderer(rig):
    """No noise, jitter, blur or shadow: person frames and plates are exactly comparable."""
    settings = RenderSettings(shadow=False).clean
    return SceneRenderer(rig, settings=settings)


@pytest.fixture(scope="session")
def body(walk):
    return body_primitives(walk).to(dtype=torch.float32)
