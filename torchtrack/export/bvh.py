"""BVH export of the cone body model: the 15 evaluation joints as a joint hierarchy.

Every joint of :data:`torchtrack.body.JOINT_NAMES` is a BVH ``ROOT`` or ``JOINT`` of that
name, each at its evaluation-joint position, in the tree

    pelvis (ROOT) -> l_hip -> l_knee -> l_ankle;  pelvis -> r_hip -> r_knee -> r_ankle;
    pelvis -> thorax -> l_shoulder -> l_elbow -> l_wrist;  thorax -> r_shoulder -> ... ;
    thorax -> head_top

and every chain end (ankles, wrists, head top) carries rotation channels and an ``End Site``
50 mm beyond it along its segment. Each joint's frame is a frame of the model's kinematic tree
(:mod:`torchtrack.body.skeleton`): pelvis, thigh, calf, thorax, upper arm, lower arm, head;
the ankles and wrists keep their calf's and lower arm's frame. Rotations are the frames'
rotations relative to the parent joint's frame, written as ``Zrotation Xrotation Yrotation``
in degrees (R = Rz Rx Ry, the framework's own Euler order). OFFSETs are constant lengths of
the subject's :class:`~torchtrack.body.BodyShape` (hip offsets, thigh, calf, upper and lower
arm), in millimetres.

Three points of the model move against their parent's frame, not with it: the thorax turns
about the pelvis (the torso's angles pivot there), the shoulders about the thorax (the
clavicles) and the head top about the thorax (the head). Those joints (``thorax``,
``l_shoulder``, ``r_shoulder``, ``head_top``) carry position channels besides their rotations
(``Xposition Yposition Zposition``, the joint's offset in its parent's frame each frame), as
MotionBuilder-style BVH files do; their OFFSET is the offset at the zero pose.

The world is written Y up by default, as BVH viewers expect, by the proper rotation of -90
degrees about x: a Z-up point (x, y, z) is written (x, z, -y) (the inverse of what
:func:`torchtrack.experiments.mocap.bvh.read_bvh` applies to a Y-up file); ``up="z"`` keeps the
world's axes. BVH cannot leave a frame out: a missing frame holds the nearest earlier pose
(``motion.json`` and ``motion.csv`` flag those frames).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from torchtrack.body import JOINT_NAMES, BodyModel, BodyShape
from torchtrack.body.skeleton import FRAME_NAMES

from .motion import ExportMotion

#: End Site distance beyond each chain end, mm.
END_SITE_MM = 50.0

#: BVH joints in file order: (name, parent name, tree frame of the joint's rotation,
#: moves against its parent's frame).
HIERARCHY: tuple[tuple[str, str | None, str, bool], ...] = (
    ("pelvis", None, "pelvis", True),
    ("l_hip", "pelvis", "l_thigh", False),
    ("l_knee", "l_hip", "l_calf", False),
    ("l_ankle", "l_knee", "l_calf", False),
    ("r_hip", "pelvis", "r_thigh", False),
    ("r_knee", "r_hip", "r_calf", False),
    ("r_ankle", "r_knee", "r_calf", False),
    ("thorax", "pelvis", "thorax", True),
    ("l_shoulder", "thorax", "l_upper_arm", True),
    ("l_elbow", "l_shoulder", "l_lower_arm", False),
    ("l_wrist", "l_elbow", "l_lower_arm", False),
    ("r_shoulder", "thorax", "r_upper_arm", True),
    ("r_elbow", "r_shoulder", "r_lower_arm", False),
    ("r_wrist", "r_elbow", "r_lower_arm", False),
    ("head_top", "thorax", "head", True),
)
assert sorted(h[0] for h in HIERARCHY) == sorted(JOINT_NAMES)

#: Chain ends and the signed direction (local z) of their End Site.
_END_SITES = {"l_ankle": 1.0, "r_ankle": 1.0, "l_wrist": -1.0, "r_wrist": -1.0, "head_top": 1.0}

# Y-up world from torchtrack's Z-up world: (x, y, z) -> (x, z, -y).
_YUP_FROM_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def euler_zxy_degrees(R: np.ndarray) -> np.ndarray:
    """Angles (z, x, y) in degrees with ``R = Rz(z) Rx(x) Ry(y)``; [..., 3, 3] -> [..., 3].

    At the gimbal lock (x = +-90 degrees) y is set to 0 and z takes the whole turn.
    """
    x = np.arcsin(np.clip(R[..., 2, 1], -1.0, 1.0))
    cx = np.cos(x)
    lock = cx < 1e-9
    y = np.where(lock, 0.0, np.arctan2(-R[..., 2, 0], R[..., 2, 2]))
    z = np.where(lock, np.arctan2(R[..., 1, 0], R[..., 0, 0]), np.arctan2(-R[..., 0, 1], R[..., 1, 1]))
    return np.degrees(np.stack([z, x, y], axis=-1))


def bvh_frames(shape: BodyShape, poses: np.ndarray, up: str = "y"):
    """World joint frames of the BVH joints for each pose.

    Args:
        shape: the subject's shape.
        poses: [T, 31] framework-order poses (no NaN).
        up: ``"y"`` or ``"z"``, the file's up axis.
    Returns:
        (R [T, 15, 3, 3], p [T, 15, 3] mm) in :data:`HIERARCHY` order and the file's axes.
    """
    model = BodyModel(shape)
    with torch.no_grad():
        R_tree, _ = model.frames(torch.from_numpy(poses))
        joints = model(torch.from_numpy(poses)).joints
    R_tree, joints = R_tree.numpy(), joints.numpy()
    R = np.stack([R_tree[:, FRAME_NAMES.index(h[2])] for h in HIERARCHY], axis=1)
    p = np.stack([joints[:, JOINT_NAMES.index(h[0])] for h in HIERARCHY], axis=1)
    if up == "y":
        R = _YUP_FROM_ZUP @ R
        p = p @ _YUP_FROM_ZUP.T
    elif up != "z":
        raise ValueError(f"--up: expected y or z, got {up!r}")
    return R, p


def _rest_offsets(shape: BodyShape) -> np.ndarray:
    """[15, 3] each joint's offset in its parent's frame at the zero pose (root: 0)."""
    R, p = bvh_frames(shape, np.zeros((1, 31)), up="z")
    return _local(R, p)[1][0]


def _local(R: np.ndarray, p: np.ndarray):
    """(local rotations [T, 15, 3, 3], offsets in the parent frame [T, 15, 3])."""
    names = [h[0] for h in HIERARCHY]
    R_loc = R.copy()
    off = p.copy()
    for j, (_, parent, _, _) in enumerate(HIERARCHY):
        if parent is None:
            continue
        q = names.index(parent)
        Rq_T = np.swapaxes(R[:, q], -1, -2)
        R_loc[:, j] = Rq_T @ R[:, j]
        off[:, j] = (Rq_T @ (p[:, j] - p[:, q])[..., None])[..., 0]
    return R_loc, off


def write_bvh(motion: ExportMotion, path: str | Path, up: str = "y") -> Path:
    """Write ``motion`` as a BVH of the cone skeleton (see the module docstring)."""
    if motion.shape is None:
        raise ValueError(f"{motion.run}: BVH needs the run's body shape (body_shape.txt)")
    path = Path(path)
    poses = motion.held_poses()
    R, p = bvh_frames(motion.shape, poses, up)
    R_loc, off = _local(R, p)
    rest = _rest_offsets(motion.shape)
    angles = euler_zxy_degrees(R_loc)                                   # [T, 15, 3] z, x, y
    names = [h[0] for h in HIERARCHY]
    children = {n: [h[0] for h in HIERARCHY if h[1] == n] for n in names}
    lines = ["HIERARCHY"]
    columns: list[np.ndarray] = []

    def emit(j: int, depth: int) -> None:
        name, parent, _, moving = HIERARCHY[j]
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET " + " ".join(f"{v:.6f}" for v in rest[j]))
        if moving:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
            columns.append(off[:, j])
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        columns.append(angles[:, j])
        for child in children[name]:
            emit(names.index(child), depth + 1)
        if name in _END_SITES:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET 0.000000 0.000000 {_END_SITES[name] * END_SITE_MM:.6f}")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit(0, 0)
    values = np.concatenate(columns, axis=1)
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {1.0 / motion.fps:.9f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in values]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
