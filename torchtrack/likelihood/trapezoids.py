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
from torchtrack.cameras.projection import project_points, world_to_camera


def outline_constants(state: BodyState) -> tuple[torch.Tensor, torch.Tensor]:
    """Pose-independent constants of the outlines: (coef [L, 4] signed radii of p0..p3,
    height [L, 4] their heights along the cone axis)."""
    b, t, L = state.radii[:, 0], state.radii[:, 1], state.lengths
    coef = torch.stack([-b, -t, t, b], -1)
    height = torch.stack([torch.zeros_like(L), L, L, torch.zeros_like(L)], -1)
    return coef, height


def trapezoid_corners_world(state: BodyState, eyes: torch.Tensor, constants=None) -> torch.Tensor:
    """3D outline corners of every cone as seen from each camera centre.

    Args:
        state: posed body, N poses.
        eyes: [V, 3] camera centres in world mm.
        constants: :func:`outline_constants` of the shape, to skip recomputing them.
    Returns:
        [V, N, L, 4, 3] corners p0..p3 in world mm (L = 10 cones).
    """
    A = state.cone_frames[..., :3, :3]                                # [N, L, 3, 3] scaled rotation
    origin = state.cone_frames[..., :3, 3]                            # [N, L, 3]
    Axy = A[..., :2]                                                  # [N, L, 3, 2] scaled x, y columns
    inv_scale2 = 1.0 / (Axy * Axy).sum(-2)                            # [N, L, 2]  (1/sx^2, 1/sy^2)
    rel = eyes[:, None, None, :] - origin                             # [V, N, L, 3]
    e = (Axy * rel[..., None]).sum(-2) * inv_scale2                   # [V, N, L, 2]  (A^-1 = S^-2 A^T)
    # r = (0, 0, L/2) - e and d = (-r_y, r_x) / |r_xy| = (e_y, -e_x) / |e_xy|
    d = torch.stack([e[..., 1], -e[..., 0]], -1) / torch.linalg.vector_norm(e, dim=-1, keepdim=True)
    D = (Axy * d[..., None, :]).sum(-1)                               # [V, N, L, 3] world direction of d
    coef, height = outline_constants(state) if constants is None else constants   # [L, 4] each
    axis = A[..., 2]                                                  # [N, L, 3]
    return (origin[:, :, None] + height[..., None] * axis[:, :, None]
            + coef[..., None] * D[..., None, :])


def cone_trapezoids(state: BodyState, cameras: Cameras, constants=None) -> torch.Tensor:
    """Image trapezoids of every cone in every view.

    Args:
        state: posed body, N poses.
        cameras: V cameras (same device and dtype).
        constants: :func:`outline_constants` of the shape (optional).
    Returns:
        [N, V, L, 4, 2] corners (u, v) in distorted pixels, ordered p0, p1, p2, p3.
    """
    return project_trapezoids(state, cameras.centres, cameras.R, cameras.t, cameras.K, cameras.dist,
                              constants)


def project_trapezoids(state: BodyState, eyes, R, t, K, dist, constants=None) -> torch.Tensor:
    """:func:`cone_trapezoids` from the cameras' tensors (eyes [V, 3], R [V, 3, 3], t [V, 3],
    K [V, 3, 3], dist [V, 5]): the pure projection :func:`~torchtrack.cameras.projection.project_points`
    without the visibility tests of ``Cameras.project``. Returns [N, V, L, 4, 2]."""
    corners = trapezoid_corners_world(state, eyes, constants)         # [V, N, L, 4, 3]
    V, N, L = corners.shape[:3]
    uv = project_points(world_to_camera(corners.reshape(V, N, L * 4, 3), R, t), K, dist)
    return uv.reshape(V, N, L, 4, 2).transpose(0, 1)


#: Where :func:`guard_trapezoids` puts degenerate trapezoids: far outside any image.
OFF_IMAGE = -1.0e5


def guard_trapezoids(traps: torch.Tensor, height: int, width: int, margin: float | None = None) -> torch.Tensor:
    """Move degenerate trapezoids off the image so that none of their samples count.

    A trapezoid with a non-finite corner, or a corner more than ``margin`` pixels outside the
    image (default: one image size), comes from a cone crossing a camera's image plane or seen
    through the folded rim of the distortion polynomial; its sample counts would explode while
    none of its samples mean anything. Real poses seen by the cameras never reach that far out.

    Args:
        traps: [N, V, L, 4, 2] corners.
    Returns:
        [N, V, L, 4, 2] the same, with degenerate trapezoids collapsed to :data:`OFF_IMAGE`.
    """
    m = float(max(height, width)) if margin is None else float(margin)
    u, v = traps[..., 0], traps[..., 1]
    ok = (torch.isfinite(traps).all(-1) & (u > -m) & (u < width + m) & (v > -m) & (v < height + m)).all(-1)
    return torch.where(ok[..., None, None], traps, traps.new_tensor(OFF_IMAGE))
