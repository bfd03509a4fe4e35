"""Background subtraction on real footage: utrecht4 (4 calibrated cameras, 644 x 486).

The model learns from empty-room plates (background.avi), is checked on later plates it has not
seen, on frames with the (sitting) person (video.avi), and by the visual hull its 4 silhouettes
carve, which must project back onto each silhouette.

Frame indices are those of imageio's sequential ffmpeg decoding (67-68 plates and 214-215
person frames per camera; the containers claim 50 fps and about twice as many frames).
"""
from __future__ import annotations

import pytest
import torch

from shared_data import shared_path
from observe_video import read_video_frames
from torchtrack.observe.background import BackgroundModel, connected_components, filter_blobs

H, W = 486, 644
TRAIN = list(range(0, 45, 4))  # 12 plates
HELD_BACK = [55, 66]  # later plates, never learnt
PERSON = [0, 100]


@pytest.fixture(scope="module")
def utrecht4():
    root = shared_path("multiview", "utrecht4")
    plates = torch.stack(
        [read_video_frames(root / f"cam{v}" / "background.avi", TRAIN + HELD_BACK) for v in range(1, 5)], 1
    )  # [T, V, 3, H, W]
    person = torch.stack([read_video_frames(root / f"cam{v}" / "video.avi", PERSON) for v in range(1, 5)], 1)
    # K = 3 keeps the fit fast; shadows on: the person's shadow on the floor is not foreground.
    model = BackgroundModel(components=3, shadows=True, morph_kernel=5).fit(plates[: len(TRAIN)])
    person_fg = torch.stack([model.foreground(images) for images in person])  # [T, V, 1, H, W]
    return root, model, plates[len(TRAIN) :], person_fg


def test_held_back_plates_are_background(utrecht4):
    _, model, held, _ = utrecht4
    for images in held:
        fg = model.foreground(images)
        assert fg.shape == (4, 1, H, W)
        fraction = fg.flatten(1).mean(1)
        assert (fraction < 0.01).all(), fraction.tolist()


def _largest_blob_share(fg: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(largest blob / all foreground, largest blob / image) per view for fg [V, 1, H, W]."""
    labels = connected_components(fg.bool()).flatten(1)
    slot = torch.where(labels >= 0, labels, torch.full_like(labels, H * W))
    sizes = torch.zeros(fg.shape[0], H * W + 1, dtype=torch.int64).scatter_add_(1, slot, torch.ones_like(slot))
    largest = sizes[:, :-1].amax(1).double()
    return largest / fg.flatten(1).sum(1).double(), largest / (H * W)


def test_person_frames_have_one_dominant_blob(utrecht4):
    _, _, _, person_fg = utrecht4
    for fg in person_fg:
        assert fg.shape == (4, 1, H, W)
        share, area = _largest_blob_share(fg)
        assert (share >= 0.8).all(), share.tolist()
        # A seated person (with the chair) at 4-6 m: about 2.5-5 % of the image.
        assert ((area > 0.01) & (area < 0.15)).all(), area.tolist()


def _carve(cameras, masks: torch.Tensor, lo, hi, step: float) -> torch.Tensor:
    """Voxel centres [M, 3] (world mm) of the grid lo..hi whose projections fall on every mask."""
    axes = [torch.arange(a, b, step, dtype=torch.float64) for a, b in zip(lo, hi)]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(1, -1, 3)
    proj = cameras.project(grid)
    col, row = torch.floor(proj.uv + 0.5).long().unbind(-1)
    views = torch.arange(masks.shape[0])[:, None, None]
    hit = masks[:, 0][views, row.clamp(0, H - 1), col.clamp(0, W - 1)] & proj.inside
    return grid[0][hit.all(0)[0]]


def test_visual_hull_reprojects_onto_the_silhouettes(utrecht4):
    cams_mod = pytest.importorskip("torchtrack.cameras")
    import kornia.morphology as KM

    root, _, _, person_fg = utrecht4
    cameras = cams_mod.load_cameras(root, image_size=(W, H))
    assert cameras.num_views == 4
    masks = filter_blobs(person_fg[1].bool(), keep_largest=1)  # [4, 1, H, W], the person only
    # Coarse carve of a 10 x 10 x 3 m volume, then a fine one around what survived.
    coarse = _carve(cameras, masks, (-5000, -5000, -2500), (5000, 5000, 600), 100.0)
    assert len(coarse) > 50
    lo = (coarse.min(0).values - 100).tolist()
    hi = (coarse.max(0).values + 100).tolist()
    hull = _carve(cameras, masks, lo, hi, 20.0)
    # Splat the hull's voxel centres into each view (20 mm is about 2 px here) and close.
    uv = torch.floor(cameras.project(hull[None]).uv[:, 0] + 0.5).long()  # [V, M, 2]
    index = uv[..., 1].clamp(0, H - 1) * W + uv[..., 0].clamp(0, W - 1)
    splat = torch.zeros(4, H * W).scatter_(1, index, 1.0).view(4, 1, H, W)
    rendered = KM.closing(splat, torch.ones(5, 5)) > 0.5
    iou = (rendered & masks).flatten(1).sum(1) / (rendered | masks).flatten(1).sum(1)
    assert (iou >= 0.8).all(), iou.tolist()
