"""Starting a recording: the subject's body shape and the first pose from what the user has.

- :func:`keypoint_joints`: another tool's 3D keypoints (Pose2Sim/OpenSim ``.trc``, ``.c3d``,
  EasyMocap JSON, ``.npy`` with names; see :func:`torchtrack.load_keypoints`) as the cone
  model's 15 joints of chosen frames, through :func:`torchtrack.eval.keypoints.to_eval_joints`
  (its docstring gives the marker mapping and the offsets of joints that tools define
  differently: hips, shoulders, neck and head).
- :func:`shape_from_keypoints`: the body's 18 lengths as the medians of those joints' distances
  (:func:`~torchtrack.body.fit.fit_body_shape`), radii of the default adult scaled to the fitted
  stature.
- :func:`shape_from_height`: the default adult scaled to a stature.
- :func:`pose_from_keypoints`: the 31-DOF pose whose joints best match one frame's keypoints
  (:func:`~torchtrack.body.fit.fit_pose`, limits enforced).
"""
from __future__ import annotations

from pathlib import Path

import torch

from torchtrack.body import BodyShape
from torchtrack.body.fit import fit_body_shape, fit_pose

__all__ = ["keypoint_joints", "pose_from_keypoints", "shape_from_height", "shape_from_keypoints"]

#: Statures (mm) a shape estimate is kept within: beyond them the estimate is not a person's.
STATURE_RANGE_MM = (1200.0, 2300.0)


def keypoint_joints(path: str | Path, frame_numbers) -> torch.Tensor:
    """[T, 15, 3] mm: the keypoints of ``path`` at the source frames ``frame_numbers`` as the
    model's joints (order :data:`torchtrack.body.JOINT_NAMES`; NaN where a frame has none).

    Raises:
        ValueError: the file maps to none of the joints, or holds none of the frames.
    """
    from torchtrack.eval.keypoints import load_keypoints, to_eval_joints

    keypoints = load_keypoints(path)
    joints, defined = to_eval_joints(keypoints)
    if not bool(defined.all()):
        from torchtrack.body import JOINT_NAMES
        missing = [n for n, d in zip(JOINT_NAMES, defined.tolist()) if not d]
        raise ValueError(f"{path}: keypoints give no {', '.join(missing)}; a start pose needs all 15 joints")
    index = {int(n): i for i, n in enumerate(keypoints.frame_numbers)}
    rows = [index.get(int(n)) for n in frame_numbers]
    if all(r is None for r in rows):
        raise ValueError(f"{path}: holds frames {keypoints.frame_numbers[0]}..{keypoints.frame_numbers[-1]}, "
                         f"none of the tracked frames {frame_numbers[0]}..{frame_numbers[-1]}")
    out = torch.full((len(rows), 15, 3), float("nan"), dtype=torch.float64)
    for k, r in enumerate(rows):
        if r is not None:
            out[k] = joints[r]
    return out


def shape_from_keypoints(joints: torch.Tensor, where: str = "keypoints") -> BodyShape:
    """The subject's body from joints [T, 15, 3] mm (NaN where a joint is not seen): each length
    is the median over the frames that see both of its joints."""
    shape = fit_body_shape(joints, symmetric=True, where=where)
    from torchtrack.body.fit import estimate_stature
    stature = estimate_stature(shape.lengths)
    lo, hi = STATURE_RANGE_MM
    if not lo <= stature <= hi:
        raise ValueError(f"{where}: the keypoints give a stature of {stature:.0f} mm, outside a person's "
                         f"{lo:.0f}-{hi:.0f} mm; check the file's units")
    return shape


def shape_from_height(stature_mm: float) -> BodyShape:
    """The default adult (:meth:`BodyShape.default`) of the given stature, kept within
    :data:`STATURE_RANGE_MM`."""
    lo, hi = STATURE_RANGE_MM
    return BodyShape.default(min(max(float(stature_mm), lo), hi))


def pose_from_keypoints(shape: BodyShape, joints: torch.Tensor) -> torch.Tensor:
    """[31] pose (float64) whose joints best match ``joints`` [15, 3] mm, within the limits."""
    if not bool(torch.isfinite(joints).all()):
        raise ValueError("pose_from_keypoints: the first tracked frame has no keypoints for every joint")
    return fit_pose(shape, joints[None].to(torch.float64), limit_mode="clamp")[0]
