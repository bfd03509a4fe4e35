"""How much of a reference skeleton lies on a foreground: a measure of a plate-free background.

Another tool's 3D keypoints of the tracked person (``reference/man_0-100.trc`` of Pose2Sim's demo,
for example) are sampled along their bones, projected into every view, and looked up in that
view's foreground: a foreground that misses the person (a plate holding their ghost) leaves
much of the skeleton on background.
"""
from __future__ import annotations

import torch

from torchtrack.cameras import Cameras

__all__ = ["SKELETON_BONES", "bone_points", "points_on_foreground"]

#: Keypoint pairs along the body's bones, in Pose2Sim's / OpenPose BODY_25B marker names.
SKELETON_BONES: tuple[tuple[str, str], ...] = (
    ("RHip", "RKnee"), ("RKnee", "RAnkle"), ("LHip", "LKnee"), ("LKnee", "LAnkle"),
    ("RShoulder", "RElbow"), ("RElbow", "RWrist"), ("LShoulder", "LElbow"), ("LElbow", "LWrist"),
    ("Neck", "RHip"), ("Neck", "LHip"), ("Neck", "Head"), ("RShoulder", "LShoulder"))


def bone_points(positions: torch.Tensor, names, bones=SKELETON_BONES, samples: int = 40) -> torch.Tensor:
    """[len(bones) * samples, 3] points evenly along each bone, ends included.

    Args:
        positions: [K, 3] one frame's keypoints (mm); names: their K names.
    """
    names = list(names)
    s = torch.linspace(0, 1, samples, dtype=positions.dtype, device=positions.device)[:, None]
    return torch.cat([positions[names.index(a)] * (1 - s) + positions[names.index(b)] * s for a, b in bones])


def points_on_foreground(points: torch.Tensor, cameras: Cameras, foreground: torch.Tensor,
                         threshold: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """Per view, how many of ``points`` project onto the foreground, and how many into the image.

    Args:
        points: [P, 3] world mm; foreground: [V, 1, H, W] in [0, 1] (foreground where above
            ``threshold``).
    Returns:
        ``(on [V], seen [V])`` float counts; ``on / seen`` is the share on foreground.
    """
    proj = cameras.project(points[None].to(cameras.dtype))
    H, W = foreground.shape[-2:]
    mask = foreground[:, 0] > threshold                                          # [V, H, W]
    u = proj.uv[:, 0, :, 0].round().long().clamp(0, W - 1)                       # [V, P]
    r = proj.uv[:, 0, :, 1].round().long().clamp(0, H - 1)
    inside = proj.inside[:, 0]                                                   # [V, P]
    hit = mask.flatten(1).gather(1, r * W + u)                                   # [V, P]
    return (hit & inside).sum(1).to(torch.float64), inside.sum(1).to(torch.float64)
