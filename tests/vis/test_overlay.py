"""Overlays on the golden Brown scene: shapes, drawn pixels, PNG output."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from shared_data import shared_path
from torchtrack.body import BodyModel
from torchtrack.data import Frame, load_sequence
from torchtrack.vis import draw_overlay, image_grid, overlay, save_image_grid, save_overlay


@pytest.fixture(scope="module")
def scene():
    seq = load_sequence(shared_path("golden", "brown_layout"))
    state = BodyModel(seq.body_shape).double()(seq.initial_pose[None])
    return seq[0], seq.cameras, state


def test_overlay_shape_and_drawn_pixels(scene):
    frame, cameras, state = scene
    drawn = overlay(frame, cameras, state, color=(0.0, 1.0, 0.0))
    assert drawn.shape == (4, 3, 480, 640) and drawn.dtype == frame.images.dtype
    assert 0 <= drawn.min() and drawn.max() <= 1
    grey = frame.images.expand(-1, 3, -1, -1)
    changed = (drawn - grey).abs().amax(1) > 1e-6                           # [V, H, W]
    uv = cameras.project(state.joints).uv[:, 0]             # [V, J, 2]
    for v in range(4):
        u, w = (int(round(x)) for x in uv[v, 0].tolist())                   # pelvis
        assert changed[v, w - 1:w + 2, u - 1:u + 2].all(), v                # a red disc there
        assert torch.allclose(drawn[v, :, w, u], torch.tensor([1.0, 0.0, 0.0]))
        assert changed[v].float().mean() < 0.1                              # the rest untouched
        assert torch.equal(drawn[v, :, 0, 0], grey[v, :, 0, 0])
    # The outline is drawn: green pixels exist where no joint disc is.
    green = (drawn[:, 1] == 1) & (drawn[:, 0] == 0) & (drawn[:, 2] == 0)
    assert (green.flatten(1).sum(1) > 200).all()


def test_overlay_without_joints_draws_outline_only(scene):
    frame, cameras, state = scene
    drawn = overlay(frame, cameras, state, joints=False, color=(0.0, 0.0, 1.0))
    red = (drawn[:, 0] == 1) & (drawn[:, 1] == 0)
    blue = (drawn[:, 2] == 1) & (drawn[:, 0] == 0) & (drawn[:, 1] == 0)
    assert not red.any() and blue.flatten(1).sum(1).min() > 200


def test_overlay_rgb_and_other_pose(scene):
    frame, cameras, state = scene
    rgb = Frame(frame.images.expand(-1, 3, -1, -1).double(), None, 0)
    states = BodyModel().double()(torch.zeros(2, 31, dtype=torch.float64))
    drawn = overlay(rgb, cameras, states, index=1)
    assert drawn.dtype == torch.float64 and drawn.shape == (4, 3, 480, 640)


def test_overlay_bad_input(scene):
    frame, cameras, state = scene
    with pytest.raises(ValueError, match=r"V = 2 views but there are 4 cameras"):
        draw_overlay(frame.images[:2], cameras, state)
    with pytest.raises(ValueError, match=r"images are 320x240"):
        draw_overlay(frame.images[..., :240, :320], cameras, state)
    with pytest.raises(ValueError, match=r"expected images \[V, C, H, W\]"):
        draw_overlay(frame.images[0], cameras, state)
    with pytest.raises(IndexError, match="pose index 3"):
        overlay(frame, cameras, state, index=3)
    with pytest.raises(ValueError, match=r"\(r, g, b\) in \[0, 1\]"):
        overlay(frame, cameras, state, color=(0, 255, 0))


def test_save_overlay_png(scene, tmp_path):
    frame, cameras, state = scene
    path = save_overlay(tmp_path / "overlay.png", frame, cameras, state)
    image = np.asarray(Image.open(path))
    assert image.shape == (2 * 480 + 4, 2 * 640 + 4, 3) and image.dtype == np.uint8
    drawn = overlay(frame, cameras, state)
    tile = (drawn[3].permute(1, 2, 0) * 255).round().to(torch.uint8).numpy()
    bottom_right = image[484:, 644:]
    assert (bottom_right[40:] == tile[40:]).all()     # below the label, the overlay itself


def test_image_grid(tmp_path):
    images = torch.rand(3, 1, 10, 20)
    grid = image_grid(images, None, columns=2, gap=2)
    assert grid.shape == (3, 22, 42)
    assert torch.allclose(grid[:, 12:, :20], images[2].expand(3, -1, -1), atol=0.5 / 255)
    assert (grid[:, 12:, 22:] == 0).all()  # empty cell
    path = save_image_grid(tmp_path / "grid.png", torch.rand(4, 3, 30, 60), ["a", "b", "c", "d"])
    assert np.asarray(Image.open(path)).shape == (64, 124, 3)
    with pytest.raises(ValueError, match="expected 4 names"):
        image_grid(torch.rand(4, 3, 5, 5), ["a"])
