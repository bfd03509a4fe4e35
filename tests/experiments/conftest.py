"""A tiny rendered sequence shared by the experiment tests (built-in walk, 160x120, 2 views)."""
from __future__ import annotations

import pytest

from torchtrack.experiments.specs import PaperConfig


@pytest.fixture(scope="session")
def tiny_config(tmp_path_factory) -> PaperConfig:
    """A sweep of 3 frames at 60 Hz with budgets x 0.01 on the built-in walk (no mocap folder).

    Auto-initialisation is off here (it runs HPSO's full budget per heading, ~30 s); the
    ``--quick`` sweep covers it.
    """
    root = tmp_path_factory.mktemp("paper")
    return PaperConfig(motions=("walk",), steps=(1,), setups=("A",), trials=1, frames=3, size=(160, 120),
                       views=2, background_frames=3, budget_scale=0.01, autoinit=False,
                       autoinit_settings=("tracker.auto_headings=1", "tracker.auto_refinements=0"),
                       out=str(root / "out"), data_cache=str(root / "cache"), mocap=str(root / "no_mocap"))


@pytest.fixture(scope="session")
def tiny_data(tiny_config):
    from torchtrack.experiments.data import prepare_data
    return prepare_data(tiny_config, progress=False)
