"""Robust multi-view triangulation (torchtrack.cameras.triangulate)."""
import math

import torch

from torchtrack.cameras.triangulate import triangulate
from tests.made_runs import ring_cameras


def _points():
    return torch.tensor([[0.0, 0.0, 1000.0], [150.0, -80.0, 1400.0], [-200.0, 120.0, 300.0]],
                        dtype=torch.float64)


def _detections(cameras, points, confidence=0.9):
    uv = cameras.project(points[None]).uv[:, 0]                       # [V, K, 2]
    return torch.cat([uv, torch.full_like(uv[..., :1], confidence)], -1)


def test_exact_detections_give_the_points():
    cameras = ring_cameras(4, size=(640, 480))
    points = _points()
    found, inliers = triangulate(cameras, _detections(cameras, points))
    assert torch.allclose(found, points, atol=1e-3)
    assert bool(inliers.all())


def test_a_view_on_the_wrong_place_is_left_out():
    cameras = ring_cameras(4, size=(640, 480))
    points = _points()
    kp = _detections(cameras, points)
    kp[1, 0, :2] += torch.tensor([60.0, -40.0])                        # view 1 puts point 0 elsewhere
    found, inliers = triangulate(cameras, kp)
    assert torch.allclose(found, points, atol=1e-3)
    assert not bool(inliers[1, 0]) and bool(inliers[[0, 2, 3], 0].all())
    # plain least squares over every view would be pulled off by the wrong one
    from torchtrack.cameras.triangulate import ray_meeting_points
    o, d = cameras.rays(kp[..., :2])
    naive = ray_meeting_points(o, d, torch.ones(4, 3, dtype=torch.float64))
    assert float((naive[0] - points[0]).norm()) > 20.0


def test_points_seen_by_fewer_than_two_views_are_undefined():
    cameras = ring_cameras(3, size=(640, 480))
    points = _points()
    kp = _detections(cameras, points)
    kp[1:, 2, 2] = 0.1                                                 # point 2: one confident view
    found, inliers = triangulate(cameras, kp)
    assert torch.isnan(found[2]).all() and not bool(inliers[:, 2].any())
    assert torch.allclose(found[:2], points[:2], atol=1e-3)


def test_noise_gives_a_small_error():
    torch.manual_seed(0)
    cameras = ring_cameras(4, size=(640, 480))
    points = _points()
    kp = _detections(cameras, points)
    kp[..., :2] += torch.randn_like(kp[..., :2]) * 0.5                  # half a pixel
    found, _ = triangulate(cameras, kp)
    # half a pixel at f = 150 px and 4 m is ~13 mm per view; the fit averages views
    assert float((found - points).norm(dim=-1).max()) < 30.0
    assert math.isfinite(float(found.sum()))


def test_a_wrong_consensus_far_from_the_person_is_not_chosen():
    """Three of five views agree on a place 0.9 m off (another person's wrist, say); the two
    views that see the person's own joint agree too. Alone, the larger group wins; told where
    the person is, the right pair does."""
    cameras = ring_cameras(5, size=(640, 480))
    points = _points()[:1]
    wrong = points + torch.tensor([[600.0, -500.0, 400.0]], dtype=torch.float64)
    kp = _detections(cameras, points)
    kp[:3] = _detections(cameras, wrong)[:3]   # views 0, 1 and 2: the wrong place
    alone, _ = triangulate(cameras, kp)
    assert torch.allclose(alone, wrong, atol=1e-3)
    found, inliers = triangulate(cameras, kp, near=points + 100.0)
    assert torch.allclose(found, points, atol=1e-3)
    assert inliers[:, 0].tolist() == [False, False, False, True, True]
