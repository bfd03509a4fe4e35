"""The optimiser registry."""
from __future__ import annotations

import dataclasses

import pytest

from torchtrack.track.optimisers import body_hpso
from torchtrack.optim import APF, OPTIMISERS, PF, PSO, make_optimiser, optimiser_fields


def test_names_and_construction():
    assert sorted(OPTIMISERS) == ["apf", "hpso", "pf", "pso"]
    from torchtrack.track import HPSO_PAPER, HPSO_TRACKING
    from torchtrack.track import make_optimiser as tracker_optimiser
    assert tracker_optimiser("hpso", mode="parallel") == body_hpso(mode="parallel", **HPSO_TRACKING)
    assert tracker_optimiser("hpso") == body_hpso(**HPSO_TRACKING)      # what --algo hpso tracks with
    assert tracker_optimiser("hpso", **HPSO_PAPER) == body_hpso() and body_hpso().budget == 7200
    with pytest.raises(ValueError, match="groups"):
        make_optimiser("hpso")                  # torchtrack.optim knows no body
    assert isinstance(make_optimiser("PSO"), PSO)
    assert make_optimiser("pf", particles=3000).particles == 3000
    assert make_optimiser("apf", particles=600, layers=5).budget == 3000
    assert "noise_std" in optimiser_fields("pf")
    with pytest.raises(TypeError):
        OPTIMISERS["x"] = PF  # read-only


def test_unknown_name_lists_valid_names():
    with pytest.raises(KeyError, match=r"valid names: \['apf', 'hpso', 'pf', 'pso'\]"):
        make_optimiser("cmaes")


def test_unknown_field_lists_valid_fields():
    with pytest.raises(TypeError, match=r"\['particlez'\].*valid fields: \['particles', 'layers'"):
        make_optimiser("apf", particlez=3)


def test_configs_are_frozen_and_hashable():
    opt = make_optimiser("apf")
    assert isinstance(opt, APF)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opt.particles = 2
    assert len({PSO(), PSO(), body_hpso(), PF(noise_std=[0.1] * 31), APF()}) == 4


def test_search_has_no_scale_the_body_gives_its_spread():
    import torch

    from torchtrack.body.dofs import NUM_DOFS, TRANSLATION_DOFS
    from torchtrack.optim import Bounds
    from torchtrack.track import make_optimiser as tracker_optimiser
    from torchtrack.track.optimisers import body_spread

    mean = torch.zeros(4)
    with pytest.raises(ValueError, match="spread .* got None"):      # torchtrack.optim knows no angles or mm
        PSO().init(mean, Bounds(mean - 1, mean + 1), torch.Generator())
    # the body's spread: 0.1 rad per angle, 100 mm per translation, bitwise in either dtype
    for dtype in (torch.float32, torch.float64):
        want = torch.full((NUM_DOFS,), 0.1, dtype=dtype)
        want[list(TRANSLATION_DOFS)] = 100.0
        assert torch.equal(torch.tensor(body_spread(), dtype=dtype), want)
    for name, field in (("pso", "spread"), ("hpso", "spread"), ("pf", "noise_std"), ("apf", "noise_std")):
        assert getattr(tracker_optimiser(name), field) == body_spread()
        assert getattr(tracker_optimiser(name, **{field: 0.5}), field) == 0.5
    assert body_hpso().spread == body_spread()
