"""The 2D keypoint term of the likelihood: how far the model's joints project from a detector's.

For every particle, view and detected joint, the pixel distance between the model joint's
projection and the detection is turned into millimetres at the joint's depth
(``pixels x depth / focal length``: the same miss costs the same in a near and a far view, at
any image scale) and passed through the robust Geman-McClure function
``rho(e) = e^2 / (e^2 + scale^2)``, which grows like a squared error below ``scale`` and levels
off at 1 above it, so that a detection on the wrong limb or person costs a bounded amount. The
term is the confidence-weighted mean of ``rho`` over the detections, in [0, 1]: 0 where every
joint projects onto its detection. A joint behind a camera costs 1.
"""
from __future__ import annotations

import torch

from torchtrack.cameras import Cameras

__all__ = ["keypoint_cost", "observed_keypoints"]


def keypoint_cost(joints: torch.Tensor, cameras: Cameras, keypoints: torch.Tensor, scale_mm: float) -> torch.Tensor:
    """[N] the keypoint term of N poses (see the module docstring).

    Args:
        joints: [N, J, 3] world mm, the model's joints.
        cameras: the V cameras (same dtype and device as ``joints``).
        keypoints: [V, J, 3] detections (u, v, confidence) in pixels; confidence 0: none.
        scale_mm: the robust function's scale.
    Returns:
        [N]; 0 for every pose where there is no detection.
    """
    V, J, _ = keypoints.shape
    if joints.dim() != 3 or joints.shape[1] != J:
        raise ValueError(f"keypoint_cost: expected joints [N, {J}, 3] for keypoints [V, {J}, 3], "
                         f"got {list(joints.shape)}")
    kp = keypoints.to(joints)
    conf = kp[..., 2].clamp(min=0)                                   # [V, J]
    total = conf.sum()
    proj = cameras.project(joints)                                   # uv [V, N, J, 2], depth [V, N, J]
    focal = 0.5 * (cameras.K[:, 0, 0].abs() + cameras.K[:, 1, 1].abs())
    miss2 = (proj.uv - kp[:, None, :, :2]).square().sum(-1)          # [V, N, J] squared pixels
    e2 = miss2 * (proj.depth.clamp(min=1.0) / focal[:, None, None]).square()   # mm^2 at the joint's depth
    rho = torch.where(proj.depth > 0, e2 / (e2 + float(scale_mm) ** 2), torch.ones_like(e2))
    rho = torch.where(conf[:, None, :] > 0, rho, torch.zeros_like(rho))
    return (rho * conf[:, None, :]).sum((0, 2)) / total.clamp(min=1e-12)


def observed_keypoints(observation, cameras: Cameras, weight: float, dtype, device) -> torch.Tensor | None:
    """The observation's keypoints [V, 15, 3] (checked, in ``dtype`` on ``device``) where the
    term is on: ``weight`` > 0 and at least one detection; else None."""
    keypoints = getattr(observation, "keypoints", None)
    if keypoints is None or weight <= 0:
        return None
    if keypoints.dim() != 3 or keypoints.shape[0] != cameras.num_views or keypoints.shape[2] != 3:
        raise ValueError(f"PoseCost: expected observation.keypoints [V={cameras.num_views}, 15, 3], "
                         f"got {list(keypoints.shape)}")
    if not bool((keypoints[..., 2] > 0).any()):
        return None
    return keypoints.to(device=device, dtype=dtype)
