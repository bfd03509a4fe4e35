"""Small batched rotation helpers for the mocap readers (float64, column vectors)."""
from __future__ import annotations

import torch


def axis_rotation(axis: str, angle: torch.Tensor) -> torch.Tensor:
    """Right-handed rotation about a coordinate axis.

    Args:
        axis: "x", "y" or "z".
        angle: [...] radians.

    Returns:
        [..., 3, 3] rotation matrices (R @ v rotates v by +angle about the axis).
    """
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "x":
        rows = [one, zero, zero, zero, c, -s, zero, s, c]
    elif axis == "y":
        rows = [c, zero, s, zero, one, zero, -s, zero, c]
    elif axis == "z":
        rows = [c, -s, zero, s, c, zero, zero, zero, one]
    else:
        raise ValueError(f"expected axis 'x', 'y' or 'z', got {axis!r}")
    return torch.stack(rows, dim=-1).reshape(*angle.shape, 3, 3)


def quaternion_wxyz_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (w, x, y, z) to rotation matrices.

    Args:
        q: [..., 4] (normalised here, so slightly denormalised file values are fine).

    Returns:
        [..., 3, 3].
    """
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    rows = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


def quaternion_xyzw_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (x, y, z, w) (scipy / Isaac order) to rotation matrices, [..., 4] -> [..., 3, 3]."""
    return quaternion_wxyz_to_matrix(torch.cat([q[..., 3:], q[..., :3]], dim=-1))


# Proper rotation (+90 degrees about x) taking a Y-up world into torchtrack's Z-up world:
# (x, y, z) -> (x, -z, y), so +y (up) -> +z and +z -> -y.
R_ZUP_FROM_YUP = torch.tensor(
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], dtype=torch.float64
)


def chain_forward_kinematics(parents, local_t: torch.Tensor, local_r: torch.Tensor
                             ) -> tuple[torch.Tensor, torch.Tensor]:
    """World positions and rotations of a kinematic tree, frames batched.

    p_j = p_parent + R_parent @ t_j and R_j = R_parent @ r_j; a root (parent -1) has
    p = t and R = r. Parents must precede their children. The chain runs in NumPy: its
    batched 3x3 products stay single-threaded there, which is much faster on a busy machine
    than torch's thread pool for these small sizes.

    Args:
        parents: K parent indices.
        local_t: [T, K, 3] local translations.
        local_r: [T, K, 3, 3] local rotations.

    Returns:
        positions [T, K, 3] and rotations [T, K, 3, 3], float64 tensors.
    """
    t = local_t.detach().cpu().numpy().astype("float64", copy=False)
    r = local_r.detach().cpu().numpy().astype("float64", copy=False)
    pos = t.copy()
    rot = r.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            if p >= j:
                raise ValueError(f"parent {p} of joint {j} does not precede it")
            pos[:, j] = pos[:, p] + (rot[:, p] @ t[:, j, :, None])[..., 0]
            rot[:, j] = rot[:, p] @ r[:, j]
    return torch.from_numpy(pos), torch.from_numpy(rot)
