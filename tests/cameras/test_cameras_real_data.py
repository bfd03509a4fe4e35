"""Real calibrations: utrecht4 (OpenCV XML per camera folder) and dancer8 (3x4 P matrices),
with a visual hull of dancer8's 8 silhouettes that must reproject onto every silhouette."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from shared_data import shared_path
from PIL import Image

from torchtrack.cameras import Cameras, load_cameras

DANCER_SIZE = (780, 582)
UTRECHT_SIZE = (644, 486)


def _opencv_matrix(path, key) -> np.ndarray:
    node = ET.parse(path).getroot().find(key)
    rows, cols = int(node.find("rows").text), int(node.find("cols").text)
    return np.array(node.find("data").text.split(), dtype=np.float64).reshape(rows, cols)


# -------------------------------------------------------------------------------- utrecht4
def test_utrecht4_loads_config_of_each_camera_folder():
    root = shared_path("multiview", "utrecht4")
    cameras = load_cameras(root, image_size=UTRECHT_SIZE)
    assert cameras.names == ("cam1", "cam2", "cam3", "cam4")
    assert cameras.image_size.tolist() == [list(UTRECHT_SIZE)] * 4
    for v in range(4):
        config = root / f"cam{v + 1}" / "config.xml"  # intrinsics.xml is ignored (no pose)
        K = _opencv_matrix(config, "CameraMatrix")
        dist = _opencv_matrix(config, "DistortionCoeffs").reshape(-1)
        rvec = _opencv_matrix(config, "Rotation")
        tvec = _opencv_matrix(config, "Translation").reshape(-1)
        assert np.array_equal(cameras.K[v].numpy(), K)
        assert np.array_equal(cameras.dist[v].numpy(), dist)
        assert np.array_equal(cameras.t[v].numpy(), tvec)
        np.testing.assert_allclose(cameras.R[v].numpy(), cv2.Rodrigues(rvec)[0], atol=1e-14)
        # the same projection as OpenCV's for the 8x6 checkerboard (115 mm) at the origin
        board = np.stack(np.meshgrid(np.arange(8) * 115.0, np.arange(6) * 115.0), -1)
        board = np.c_[board.reshape(-1, 2), np.zeros(48)]
        ref, _ = cv2.projectPoints(board, rvec, tvec, K, dist)
        proj = cameras.select(v).project(torch.from_numpy(board)[None])
        np.testing.assert_allclose(proj.uv[0, 0].numpy(), ref[:, 0], atol=1e-8)
        assert bool(proj.inside.all())  # every camera sees the calibration board
    # camera centres some metres from the board, all on the same side of the floor
    distance = torch.linalg.vector_norm(cameras.centres, dim=-1)
    assert bool(((distance > 2000) & (distance < 10000)).all())
    assert len(set(torch.sign(cameras.centres[:, 2]).tolist())) == 1


# --------------------------------------------------------------------------------- dancer8
def _dancer_P(path) -> np.ndarray:
    text = re.search(r"<camera>(.*)</camera>", path.read_text(), re.S).group(1)
    return np.array(text.split(), dtype=np.float64).reshape(3, 4)


def test_dancer8_projection_matrices_decompose():
    root = shared_path("multiview", "dancer8")
    cameras = load_cameras(root, image_size=DANCER_SIZE, unit_mm=1000.0)
    assert cameras.names == tuple(f"cam{v:02d}" for v in range(8))
    assert torch.equal(cameras.dist, torch.zeros(8, 5, dtype=torch.float64))
    assert bool((torch.linalg.det(cameras.R) - 1).abs().max() < 1e-9)
    assert bool((cameras.K[:, [0, 1], [0, 1]] > 0).all())
    in_metres = load_cameras(root / "calibration", image_size=DANCER_SIZE)
    torch.testing.assert_close(cameras.t, 1000.0 * in_metres.t)
    for v in range(8):
        P = _dancer_P(root / "calibration" / f"cam{v:02d}.xml")
        ours = in_metres.P[v].numpy()
        scale = np.linalg.norm(P[2, :3]) / np.linalg.norm(ours[2, :3])  # P ~ K [R | t]
        np.testing.assert_allclose(scale * ours, P, rtol=1e-9, atol=1e-9)


def _silhouettes(root) -> torch.Tensor:
    paths = sorted((root / "silhouettes").glob("*.pbm"))
    assert len(paths) == 8
    return torch.from_numpy(np.stack([np.array(Image.open(p)) for p in paths]))  # True = person


def _grid(lo: np.ndarray, hi: np.ndarray, step: float) -> torch.Tensor:
    """[X, Y, Z, 3] voxel centres covering [lo, hi] in steps of `step` mm (float32)."""
    counts = np.ceil((hi - lo) / step).astype(int)
    axes = [torch.tensor(lo[i] + step * (np.arange(counts[i]) + 0.5), dtype=torch.float32)
            for i in range(3)]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)


def _pixels(cameras: Cameras, points: torch.Tensor):
    """Nearest pixel (col, row) [V, M] of points [M, 3] and the in-image mask [V, M]."""
    proj = cameras.project(points[None])
    col_row = torch.floor(proj.uv[:, 0] + 0.5).long()
    return col_row[..., 0], col_row[..., 1], proj.inside[:, 0]


def _carve(cameras: Cameras, masks: torch.Tensor, points: torch.Tensor, stride: int = 1):
    """[M] points whose pixel is foreground in every view (masks [V, H/stride, W/stride])."""
    col, row, inside = _pixels(cameras, points)
    V, h, w = masks.shape
    views = torch.arange(V)[:, None]
    hit = masks[views, (row // stride).clamp(0, h - 1), (col // stride).clamp(0, w - 1)]
    return (hit & inside).all(dim=0), (col, row, inside)


def test_dancer8_visual_hull_reprojects_onto_every_silhouette():
    root = shared_path("multiview", "dancer8")
    cameras = load_cameras(root, image_size=DANCER_SIZE, unit_mm=1000.0).to(dtype=torch.float32)
    sil = _silhouettes(root)  # [8, 582, 780] bool
    V, H, W = sil.shape
    assert sil.shape[1:] == (DANCER_SIZE[1], DANCER_SIZE[0])

    # 1. Bounds: carve 100 mm voxels over a generous 8 x 8 x 4 m box against silhouettes
    #    dilated by >= 16 px (a voxel's projected half-diagonal) so no part is lost.
    coarse_step, stride = 100.0, 8
    small = F.max_pool2d(sil[:, None].float(), stride, stride, ceil_mode=True)
    small = F.max_pool2d(small, 5, 1, 2)[:, 0].bool()
    grid = _grid(np.array([-4000.0, -4000.0, -1000.0]), np.array([4000.0, 4000.0, 3000.0]),
                 coarse_step)
    occupied = _carve(cameras, small, grid.reshape(-1, 3), stride)[0].reshape(grid.shape[:3])
    centres = grid[occupied]
    lo = centres.min(0).values.numpy() - coarse_step
    hi = centres.max(0).values.numpy() + coarse_step

    # 2. The hull on 20 mm voxels (world Z up: a person some 1.5-2 m tall, feet near z = 0).
    step = 20.0
    grid = _grid(lo, hi, step)
    occupied = _carve(cameras, sil, grid.reshape(-1, 3))[0].reshape(grid.shape[:3])
    z = grid[occupied][:, 2]
    assert 1400.0 < float(z.max() - z.min()) < 2200.0
    assert -300.0 < float(z.min()) < 300.0

    # 3. Refine the boundary band (dilation minus erosion) into 3^3 children of 6.7 mm and
    #    splat the surviving children; a 3x3 closing fills sub-pixel gaps.
    occ = occupied.float()[None, None]
    band = (F.max_pool3d(occ, 3, 1, 1) + F.max_pool3d(-occ, 3, 1, 1))[0, 0] > 0
    sub = 3
    offsets = (torch.arange(sub, dtype=torch.float32) + 0.5) / sub - 0.5
    offsets = torch.stack(torch.meshgrid(offsets, offsets, offsets, indexing="ij"), -1)
    children = (grid[band][:, None, :] + step * offsets.reshape(1, -1, 3)).reshape(-1, 3)
    keep, (col, row, inside) = _carve(cameras, sil, children)
    shown = inside & keep[None]
    views = torch.arange(V)[:, None].expand_as(shown)
    image = torch.zeros(V, H, W, dtype=torch.bool)
    image[views[shown], row[shown], col[shown]] = True
    image = F.max_pool2d(image[:, None].float(), 3, 1, 1)
    image = (-F.max_pool2d(-image, 3, 1, 1))[:, 0].bool()

    intersection = (image & sil).sum((1, 2)).float()
    iou = intersection / (image | sil).sum((1, 2)).float()
    precision = intersection / image.sum((1, 2)).float()
    assert bool((iou >= 0.9).all()), f"visual hull IoU per view {iou.tolist()}"
    assert bool((precision >= 0.95).all()), f"hull outside the silhouettes {precision.tolist()}"
