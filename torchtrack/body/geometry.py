"""The framework's self-intersection test (``BodyGeometry::Valid``), batched."""
from __future__ import annotations

import torch

from .model import BodyState

#: Cone pairs that the framework tests: left forearm vs torso, right forearm vs torso,
#: left calf vs right calf.
TESTED_PAIRS: tuple[tuple[int, int], ...] = ((6, 0), (8, 0), (2, 4))
MAX_SPHERES = 20


def _sphere_chain(state: BodyState, cone: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Spheres approximating a cone: centres [N, S, 3], radii [S], validity [S] (S = 21)."""
    b, t = state.radii[cone, 0], state.radii[cone, 1]
    length = state.lengths[cone]
    n = torch.clamp(torch.floor((length / torch.maximum(b, t) / 2).abs() + 0.5), max=MAX_SPHERES)
    k = torch.arange(MAX_SPHERES + 1, dtype=state.joints.dtype, device=state.joints.device)
    alpha = k / n
    valid = k <= n
    frame = state.cone_frames[:, cone]
    origin = frame[:, :3, 3]
    axis = frame[:, :3, 2] * length
    centres = origin[:, None] + alpha[None, :, None] * axis[:, None]
    radii = (b + alpha * (t - b)) / torch.sqrt(1 + ((t - b) / length) ** 2)
    return centres, radii, valid


def self_intersecting(state: BodyState) -> torch.Tensor:
    """The framework's geometry test: spheres along the tested cone pairs overlap.

    Each cone is n + 1 spheres along its axis, n = min(int(|L| / max(b, t) / 2 + 0.5), 20),
    sphere k at fraction k / n with radius (b + k/n (t - b)) / sqrt(1 + ((t - b) / L)^2)
    (scales ignored); two cones intersect when some pair has (ra + rb)^2 > d^2.

    Args:
        state: posed body with N poses.
    Returns:
        [N] bool, True where the pose is invalid (some tested pair intersects).
    """
    hit = torch.zeros(state.num_poses, dtype=torch.bool, device=state.joints.device)
    for a, b in TESTED_PAIRS:
        ca, ra, va = _sphere_chain(state, a)
        cb, rb, vb = _sphere_chain(state, b)
        d2 = ((ca[:, :, None] - cb[:, None, :]) ** 2).sum(-1)                # [N, S, S]
        r2 = (ra[:, None] + rb[None, :]) ** 2
        pair_valid = va[:, None] & vb[None, :]
        hit |= ((r2 > d2) & pair_valid).flatten(1).any(1)
    return hit


def valid_pose(state: BodyState) -> torch.Tensor:
    """[N] bool, True where the framework's geometry test accepts the pose."""
    return ~self_intersecting(state)
