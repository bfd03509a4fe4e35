"""torchtrack.eval.coverage: a reference skeleton's share on a foreground."""
from __future__ import annotations

import torch

from torchtrack.cameras import Cameras
from torchtrack.eval.coverage import bone_points, points_on_foreground


def _camera() -> Cameras:
    K = torch.tensor([[[100.0, 0.0, 31.5], [0.0, 100.0, 23.5], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    return Cameras(K, torch.zeros(1, 5, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None],
                   torch.tensor([[0.0, 0.0, 1000.0]], dtype=torch.float64), torch.tensor([[64, 48]]), ("cam",))


def test_bone_points_run_from_one_keypoint_to_the_other():
    positions = torch.tensor([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 30.0, 0.0]], dtype=torch.float64)
    pts = bone_points(positions, ["a", "b", "c"], bones=(("a", "b"), ("a", "c")), samples=11)
    assert pts.shape == (22, 3)
    assert torch.equal(pts[0], positions[0]) and torch.equal(pts[10], positions[1]) and torch.equal(pts[21], positions[2])
    assert torch.allclose(pts[5], torch.tensor([5.0, 0.0, 0.0], dtype=torch.float64))


def test_points_on_foreground_counts_the_hits_among_the_points_in_view():
    cams = _camera()
    # x = 0 projects to column 31.5 -> 32 (rounded); x = -100 mm to column 21.5 -> 22
    points = torch.tensor([[0.0, 0.0, 0.0], [-100.0, 0.0, 0.0], [0.0, 0.0, -2000.0]], dtype=torch.float64)
    foreground = torch.zeros(1, 1, 48, 64)
    foreground[0, 0, :, 28:36] = 1.0
    on, seen = points_on_foreground(points, cams, foreground)
    assert seen.tolist() == [2.0]              # the third point lies behind the camera
    assert on.tolist() == [1.0]
    on, _ = points_on_foreground(points, cams, foreground * 0.5)   # ambiguous (0.5) is not foreground
    assert on.tolist() == [0.0]
