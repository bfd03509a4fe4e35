"""observe(): Observation from a Frame with given masks or a background model."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from torchtrack.data.frame import Frame
from torchtrack.observe import BackgroundModel, Observation, edge_map, observe


def _frame(masks=True, dtype=torch.float32, device="cpu", views=2, channels=1):
    gen = torch.Generator().manual_seed(0)
    images = torch.rand(views, channels, 24, 30, generator=gen).to(device=device, dtype=dtype)
    m = None
    if masks:
        m = torch.zeros(views, 1, 24, 30, device=device, dtype=dtype)
        m[..., 5:15, 8:20] = 1.0
    return Frame(images, m, index=7)


def test_observe_with_masks(device, dtype):
    frame = _frame(dtype=dtype, device=device)
    obs = observe(frame)
    assert isinstance(obs, Observation)
    assert obs.edges.shape == obs.foreground.shape == (2, 1, 24, 30)
    assert obs.edges.dtype == obs.foreground.dtype == dtype
    assert obs.edges.device.type == device.type
    assert obs.image_size == (24, 30) and obs.index == 7 and obs.num_views == 2
    assert obs.foreground_source == "masks"
    assert torch.equal(obs.foreground, frame.masks)
    assert torch.equal(obs.edges, edge_map(frame.images))
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.edges = obs.foreground


def test_observe_golden_frame(golden):
    data = np.load(golden / "observation.npz")
    images = torch.from_numpy(data["images"]).unsqueeze(1).double() / 255.0
    masks = torch.from_numpy(data["fg"]).unsqueeze(1).double()
    obs = observe(Frame(images, masks, 0))
    assert torch.equal(obs.edges, torch.from_numpy(data["edges"]).unsqueeze(1).double() / 255.0)
    assert torch.equal(obs.foreground, masks)
    fast = observe(Frame(images, masks, 0), exact_edges=False)
    assert float((fast.edges - obs.edges).abs().max()) <= 1.0 / 255.0 + 1e-12


def test_observe_with_background_model():
    gen = torch.Generator().manual_seed(1)
    plates = 0.5 + 0.01 * torch.randn(10, 2, 3, 24, 30, generator=gen)
    model = BackgroundModel(components=2, morph_kernel=3).fit(plates)
    images = plates[0].clone()
    images[..., 6:16, 10:20] = 0.95
    obs = observe(Frame(images, None, 3), model)
    assert obs.foreground_source == "background"
    truth = torch.zeros(2, 1, 24, 30)
    truth[..., 6:16, 10:20] = 1.0
    assert torch.equal(obs.foreground, truth)
    # The frame's own masks take precedence over the model.
    given = observe(Frame(images, torch.zeros(2, 1, 24, 30), 3), model)
    assert given.foreground_source == "masks" and float(given.foreground.sum()) == 0.0
    # Online adaptation only on request.
    seen = model.state.frames_seen
    observe(Frame(images, None, 3), model)
    assert model.state.frames_seen == seen
    observe(Frame(images, None, 3), model, update_background=True)
    assert model.state.frames_seen == seen + 1


def test_observation_to(dtype):
    obs = observe(_frame()).to(dtype=dtype)
    assert obs.edges.dtype == obs.foreground.dtype == dtype and obs.image_size == (24, 30)


def test_observe_needs_a_foreground():
    with pytest.raises(ValueError, match="no masks.*no background model"):
        observe(_frame(masks=False))


def test_observe_bad_input():
    with pytest.raises(TypeError, match="Frame"):
        observe(torch.zeros(2, 1, 24, 30))
    good = _frame()
    with pytest.raises(ValueError, match=r"frame.masks \[V=2, 1, H=24, W=30\]"):
        observe(Frame(good.images, good.masks[:1], 0))
    with pytest.raises(ValueError, match=r"frame.masks in \[0, 1\]"):
        observe(Frame(good.images, good.masks * 255, 0))
    with pytest.raises(ValueError, match=r"frame.images \[V, C, H, W\]"):
        observe(Frame(good.images[0], None, 0))
    with pytest.raises(TypeError, match="floating-point"):
        observe(Frame((good.images * 255).to(torch.uint8), good.masks, 0))
