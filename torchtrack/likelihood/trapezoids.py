"""Projected cone outlines: each cone seen by a camera is a trapezoid.

As the framework's ``ProjectedCylinder::ImageProjection``: the camera centre is taken into the
cone's local (scaled) frame, e = T_world_cone^-1 eye; the outline direction in the cone's
cross-section plane is perpendicular to the line from the cone's mid-axis point to the
camera, d = (-r_y, r_x, 0) / |r_xy| with r = (0, 0, L/2) - e; the four corners are
p0 = -b d (z = 0), p1 = -t d (z = L), p2 = +t d (z = L), p3 = +b d (z = 0), mapped through the
cone frame and projected with distortion.
"""
from __future__ import annotations

import torch

from torchtrack.body.model import BodyState
from torchtrack.cameras import Cameras


def trapezoid_corners_world(state: BodyState, eyes: torch.Tensor) -> torch.Tensor:
    """3D outline corners of every cone as seen from each camera centre.

    Args:
        state: posed body, N poses.
        eyes: [V, 3] camera centres in world mm.
    Returns:
        [V, N, L, 4, 3] corners p0..p3 in world mm (L = 10 cones).
    """
    A = state.cone_frames[..., :3, :3]                                # [N, L, 3, 3] scaled rotation
    origin = state.cone_frames[..., :3, 3]                            # [N, L, 3]
    inv_scale2 = 1.0 / (A * A).sum(-2)                                # [N, L, 3]  (1/sx^2, 1/sy^2, 1)
    rel = eyes[:, None, None, :] - origin                             # [V, N, L, 3]
    e = torch.einsum("nlij,vnli->vnlj", A, rel) * inv_scale2          # A^-1 = S^-2 A^T
    rx, ry = -e[..., 0], -e[..., 1]                                   # r = (0, 0, L/2) - e
    norm = torch.sqrt(rx * rx + ry * ry)
    dx, dy = -ry / norm, rx / norm                                    # [V, N, L]
    b, t = state.radii[:, 0], state.radii[:, 1]                       # [L]
    L = state.lengths
    zero = torch.zeros_like(dx)
    # local corners [V, N, L, 4, 3]
    sx = torch.stack([-b * dx, -t * dx, t * dx, b * dx], -1)
    sy = torch.stack([-b * dy, -t * dy, t * dy, b * dy], -1)
    sz = torch.stack([zero, zero + L, zero + L, zero], -1)
    local = torch.stack([sx, sy, sz], -1)
    return torch.einsum("nlij,vnlkj->vnlki", A, local) + origin[None, :, :, None, :]


def cone_trapezoids(state: BodyState, cameras: Cameras) -> torch.Tensor:
    """Image trapezoids of every cone in every view.

    Args:
        state: posed body, N poses.
        cameras: V cameras (same device and dtype).
    Returns:
        [N, V, L, 4, 2] corners (u, v) in distorted pixels, ordered p0, p1, p2, p3.
    """
    corners = trapezoid_corners_world(state, cameras.centres)         # [V, N, L, 4, 3]
    V, N, L = corners.shape[:3]
    uv = cameras.project(corners.reshape(V, N, L * 4, 3)).uv          # [V, N, L*4, 2]
    return uv.reshape(V, N, L, 4, 2).transpose(0, 1)
