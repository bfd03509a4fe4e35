"""The 2D keypoint term of the likelihood: how far the model's joints lie from a detector's rays.

Each detection (u, v) is a ray from its camera (lens distortion undone once, when the term is
built). A model joint at camera coordinates (X, Y, Z) misses it by

    e = |(X, Y) - Z (x, y)|   mm,

(x, y) the detection's undistorted normalised coordinates: the distance, in the plane through the
joint parallel to the image, between the joint and the detection's ray. It is the pixel miss
times ``depth / focal length``, so the same miss costs the same in a near and a far view and at
any image scale, and it needs no projection per evaluation. ``e`` goes through the robust
Geman-McClure function ``rho(e) = e^2 / (e^2 + scale^2)``, which grows like a squared error
below ``scale`` and levels off at 1 above it, so that a detection on the wrong limb or person
costs a bounded amount. The term is the confidence-weighted mean of ``rho`` over the
detections, in [0, 1]: 0 where every joint lies on its detection's ray. A joint behind a
camera costs 1.
"""
from __future__ import annotations

import torch

from torchtrack.cameras import Cameras

__all__ = ["KeypointTerm", "keypoint_cost", "observed_keypoints"]


class KeypointTerm:
    """The keypoint term of one frame's detections (see the module docstring).

    Args:
        cameras: the V cameras.
        keypoints: [V, J, 3] detections (u, v, confidence) in pixels; confidence 0: none.
        scale_mm: the robust function's scale.
    """

    def __init__(self, cameras: Cameras, keypoints: torch.Tensor, scale_mm: float):
        V, J, _ = keypoints.shape
        if V != cameras.num_views:
            raise ValueError(f"KeypointTerm: expected keypoints [V={cameras.num_views}, J, 3], got {list(keypoints.shape)}")
        kp = keypoints.to(device=cameras.device, dtype=cameras.dtype)
        conf = kp[..., 2].clamp(min=0)
        conf = torch.where(torch.isfinite(kp[..., :2]).all(-1), conf, torch.zeros_like(conf))
        uv = torch.where(conf[..., None] > 0, kp[..., :2], cameras.K[:, None, :2, 2].expand(V, J, 2))
        _, directions = cameras.rays(uv)                                   # [V, J, 3] world
        ray = torch.einsum("vab,vjb->vja", cameras.R, directions)          # camera axes
        #: [V, J, 2] the detections' undistorted normalised coordinates (x, y).
        self.normalised = ray[..., :2] / ray[..., 2:].clamp(min=1e-9)
        #: [V, J] each detection's share of the term (confidences summing to 1; 0: none).
        self.weight = conf / conf.sum().clamp(min=1e-12)
        self.R, self.t = cameras.R, cameras.t
        self.scale2 = float(scale_mm) ** 2
        self.joints = J

    def __call__(self, joints: torch.Tensor) -> torch.Tensor:
        """[N] the term of poses whose joints are ``joints`` [N, J, 3] (world mm)."""
        if joints.dim() != 3 or joints.shape[1] != self.joints:
            raise ValueError(f"KeypointTerm: expected joints [N, {self.joints}, 3], got {list(joints.shape)}")
        R, t = self.R.to(joints), self.t.to(joints)
        cam = joints[None] @ R.transpose(1, 2)[:, None] + t[:, None, None, :]   # [V, N, J, 3]
        miss = cam[..., :2] - cam[..., 2:] * self.normalised.to(joints)[:, None]
        e2 = miss.square().sum(-1)
        rho = torch.where(cam[..., 2] > 0, e2 / (e2 + self.scale2), torch.ones_like(e2))
        return (rho * self.weight.to(joints)[:, None]).sum((0, 2))


def keypoint_cost(joints: torch.Tensor, cameras: Cameras, keypoints: torch.Tensor, scale_mm: float) -> torch.Tensor:
    """[N] the keypoint term of N poses' joints [N, J, 3] for detections [V, J, 3]
    (:class:`KeypointTerm`, built and applied once); 0 for every pose where there is no detection."""
    return KeypointTerm(cameras, keypoints, scale_mm)(joints)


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
