"""Robust multi-view triangulation of 2D keypoints.

Each detection is a ray (:meth:`Cameras.rays`, lens distortion undone); a keypoint's 3D point
is the least-squares meeting point of its rays. A detector sometimes puts a joint on the wrong
limb or the wrong person in one view, so every pair of confident views proposes a point, the
proposal that the most views agree with (ray within ``max_distance_mm``; ties: the smaller
summed distance; with ``near``, among the proposals near where the person is) wins, and the point is refitted from the views that agree with it. A keypoint
seen by fewer than two agreeing views is left undefined (NaN).
"""
from __future__ import annotations

import itertools

import torch

from torchtrack.cameras.cameras import Cameras

__all__ = ["ray_meeting_points", "triangulate"]


def ray_meeting_points(origins: torch.Tensor, directions: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Weighted least-squares points nearest a set of rays.

    Args:
        origins, directions: [V, K, 3] one ray per view and point (directions unit length).
        weights: [..., V, K] >= 0 (leading dimensions: several weightings at once).
    Returns:
        [..., K, 3]; where fewer than two non-parallel rays have weight, the solve is
        regularised towards the origin's mean and the caller must discard the point.
    """
    eye = torch.eye(3, dtype=origins.dtype, device=origins.device)
    proj = eye - directions[..., :, None] * directions[..., None, :]          # [V, K, 3, 3]
    w = weights[..., None, None]
    A = (w * proj).sum(-4)                                                    # [..., K, 3, 3]
    b = (w * (proj @ origins[..., None])).sum(-4)                             # [..., K, 3, 1]
    return torch.linalg.solve(A + 1e-6 * eye, b)[..., 0]


def _distances(points: torch.Tensor, origins: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:
    """[..., V, K] distance of points [..., K, 3] from each view's ray [V, K, 3]."""
    d = points[..., None, :, :] - origins
    return torch.linalg.cross(d, directions.expand_as(d), dim=-1).norm(dim=-1)


def triangulate(cameras: Cameras, keypoints: torch.Tensor, *, min_confidence: float = 0.5,
                max_distance_mm: float = 60.0, near: torch.Tensor | None = None,
                near_mm: float = 500.0) -> tuple[torch.Tensor, torch.Tensor]:
    """3D points of 2D keypoints seen in several views.

    Args:
        cameras: the V cameras.
        keypoints: [V, K, 3] (u, v, confidence) in each view's pixels; confidence below
            ``min_confidence`` is not a detection.
        min_confidence: the confidence a detection needs.
        max_distance_mm: how far from the point a view's ray may pass and still agree.
        near: [M, 3] world mm where the person is (e.g. their visual hull's voxels), or None: a
            proposal farther than ``near_mm`` from all of them is not the person's and is not
            chosen.
        near_mm: see ``near``.
    Returns:
        points [K, 3] world mm (NaN where fewer than two views agree) and inliers [V, K] bool
        (the views each point was fitted to).
    """
    V, K, _ = keypoints.shape
    if V != cameras.num_views:
        raise ValueError(f"triangulate: expected keypoints [V={cameras.num_views}, K, 3], got {list(keypoints.shape)}")
    kp = keypoints.to(device=cameras.device, dtype=cameras.dtype)
    seen = (kp[..., 2] >= min_confidence) & torch.isfinite(kp[..., :2]).all(-1)      # [V, K]
    origins, directions = cameras.rays(kp[..., :2])                                  # [V, K, 3]
    conf = torch.where(seen, kp[..., 2], torch.zeros_like(kp[..., 2]))
    pairs = list(itertools.combinations(range(V), 2))
    points = torch.full((K, 3), float("nan"), dtype=cameras.dtype, device=cameras.device)
    inliers = torch.zeros(V, K, dtype=torch.bool, device=cameras.device)
    if not pairs:
        return points, inliers
    pick = torch.zeros(len(pairs), V, K, dtype=cameras.dtype, device=cameras.device)
    for n, (a, b) in enumerate(pairs):
        pick[n, a], pick[n, b] = conf[a], conf[b]
    usable = (pick > 0).sum(1) == 2                                                  # [P, K]
    proposals = ray_meeting_points(origins, directions, pick)                        # [P, K, 3]
    dist = _distances(proposals, origins, directions)                                # [P, V, K]
    agree = (dist <= max_distance_mm) & seen                                         # [P, V, K]
    votes = agree.sum(1).to(cameras.dtype) - dist.where(agree, torch.zeros_like(dist)).sum(1) / (
        max_distance_mm * V + 1.0)                                                   # more views, then nearer
    if near is not None and near.shape[0] > 0:
        gap = torch.cdist(proposals.reshape(-1, 3), near.to(proposals)).min(1).values.reshape(usable.shape)
        usable = usable & (gap <= near_mm)
    votes = votes.where(usable, torch.full_like(votes, -1.0))
    best = votes.argmax(0)                                                           # [K]
    chosen = agree[best, :, torch.arange(K)].T                                       # [V, K]
    good = usable[best, torch.arange(K)] & (chosen.sum(0) >= 2)
    if bool(good.any()):
        refit = ray_meeting_points(origins, directions, torch.where(chosen, conf, torch.zeros_like(conf)))
        points = torch.where(good[:, None], refit, points)
        inliers = chosen & good[None]
    return points, inliers
