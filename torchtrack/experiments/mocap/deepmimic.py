"""DeepMimic motion reader (`{"Loop": ..., "Frames": [[dt, root_pos(3), root_rot(4), ...]]}`).

Each frame is dt, the root position (m), the root rotation, then per non-root joint of the
skeleton file in ID order: a quaternion (w, x, y, z) for a spherical joint, one angle (rad)
about the joint's local z for a revolute one, nothing for a fixed one. The world is Y up and
is turned into torchtrack's Z up by (x, y, z) -> (x, -z, y) (+90 degrees about x), metres to
millimetres. The skeleton file's AttachTheta rotations are all zero in the humanoid3d
character and are ignored (a nonzero one raises).

Besides the 15 joints, the Motion's skeleton gets points for rendering: `head_top` (the top of
the head sphere of the skeleton file's body shapes, 0.2775 m above the neck joint) and per foot
`<side>_toe` and `<side>_heel` (front and back of the sole of the foot box). The evaluation
joints follow `mapping`: pelvis = root, thorax = neck (the neck base), head top = head_top.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import torch

from ._humanoid import (DEEPMIMIC_JOINTS, FOOT_BOX_CENTRE_M, FOOT_BOX_SIZE_M,
                        HEAD_TOP_ABOVE_NECK_M)
from ._rotations import (R_ZUP_FROM_YUP, axis_rotation, chain_forward_kinematics,
                         quaternion_wxyz_to_matrix)
from .bvh import _snap_fps
from .mapping import map_to_eval_joints
from .motion import Motion

_DOFS = {"none": 0, "fixed": 0, "revolute": 1, "spherical": 4}


def read_deepmimic_skeleton(path: str | Path) -> tuple[tuple[str, str, int, tuple[float, float, float]], ...]:
    """The joints of a DeepMimic skeleton file: (name, type, parent, attach offset m) in ID order."""
    data = json.loads(Path(path).read_text())
    try:
        joints = sorted(data["Skeleton"]["Joints"], key=lambda j: int(j["ID"]))
        out = []
        for j in joints:
            if any(float(j.get(f"AttachTheta{a}", 0.0)) != 0.0 for a in "XYZ"):
                raise ValueError(f"joint {j['Name']!r} has a nonzero AttachTheta (not supported)")
            if j["Type"] not in _DOFS:
                raise ValueError(f"joint {j['Name']!r} has unknown type {j['Type']!r}")
            out.append((str(j["Name"]), str(j["Type"]), int(j["Parent"]),
                        (float(j["AttachX"]), float(j["AttachY"]), float(j["AttachZ"]))))
    except KeyError as e:
        raise ValueError(f"{path}: not a DeepMimic skeleton file (missing {e})") from None
    return tuple(out)


def deepmimic_positions(frames: torch.Tensor, joints: Sequence[tuple[str, str, int, tuple[float, float, float]]]
                        ) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward kinematics of DeepMimic frames in its own Y-up world, metres.

    Args:
        frames: [T, F] float64 rows without the leading dt (F = 7 + the joints' DOFs).
        joints: the skeleton, (name, type, parent, attach) in ID order, root first.

    Returns:
        positions [T, K, 3] and world rotations [T, K, 3, 3] of the K joints.
    """
    expected = 7 + sum(_DOFS[j[1]] for j in joints[1:])
    if frames.ndim != 2 or frames.shape[1] != expected:
        raise ValueError(f"expected frames [T, {expected}] (without dt) for this skeleton, "
                         f"got {list(frames.shape)}")
    t_count, k = frames.shape[0], len(joints)
    local_t = frames.new_tensor([j[3] for j in joints]).expand(t_count, k, 3).clone()
    local_t[:, 0] = frames[:, 0:3]
    local_r = torch.eye(3, dtype=frames.dtype).repeat(t_count, k, 1, 1)
    local_r[:, 0] = quaternion_wxyz_to_matrix(frames[:, 3:7])
    col = 7
    for j in range(1, k):
        kind = joints[j][1]
        if kind == "spherical":
            local_r[:, j] = quaternion_wxyz_to_matrix(frames[:, col:col + 4])
        elif kind == "revolute":
            local_r[:, j] = axis_rotation("z", frames[:, col])
        col += _DOFS[kind]
    return chain_forward_kinematics([j[2] for j in joints], local_t, local_r)


def check_deepmimic_frames(frames: torch.Tensor, joints, path) -> None:
    """Raises ValueError naming the frame (and joint) of a non-finite value or of a quaternion
    that is no rotation (norm below 1e-3: zero). Quaternions are normalised on use (the
    published files hold norms of 0.85-1.12)."""
    expected = 1 + 7 + sum(_DOFS[j[1]] for j in joints[1:])
    if frames.shape[1] != expected:
        raise ValueError(f"{path}: expected {expected} numbers a frame (dt, root, the joints of the skeleton), "
                         f"got {frames.shape[1]}")
    bad = ~torch.isfinite(frames)
    if bool(bad.any()):
        t, c = (int(v) for v in bad.nonzero()[0])
        raise ValueError(f"{path}: frame {t}: non-finite value (NaN or inf) at column {c}")
    quats = [("root", 4)]
    col = 8
    for name, kind, _, _ in joints[1:]:
        if kind == "spherical":
            quats.append((name, col))
        col += _DOFS[kind]
    for name, start in quats:
        norm = frames[:, start:start + 4].norm(dim=1)
        off = norm < 1e-3
        if bool(off.any()):
            t = int(off.nonzero()[0])
            raise ValueError(f"{path}: frame {t}: the {name} quaternion (w, x, y, z) has norm "
                             f"{float(norm[t]):.3g}: zero is no rotation")


def read_deepmimic(path: str | Path, skeleton: str | Path | None = None,
                   name: str | None = None) -> Motion:
    """Read a DeepMimic motion file into a Motion (Z up, mm).

    Args:
        path: the motion (.txt or .json).
        skeleton: its skeleton file; default `skeleton_humanoid3d.txt` next to the motion where
            present, else the built-in humanoid3d skeleton (the same numbers).
        name: the motion's label (default: the file's stem).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, expected a DeepMimic motion file")
    if skeleton is None and (path.parent / "skeleton_humanoid3d.txt").exists():
        skeleton = path.parent / "skeleton_humanoid3d.txt"
    joints = DEEPMIMIC_JOINTS if skeleton is None else read_deepmimic_skeleton(skeleton)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a DeepMimic motion (not JSON: {str(err)[:80]})") from None
    if not isinstance(data, dict) or "Frames" not in data:
        raise ValueError(f"{path}: not a DeepMimic motion (no 'Frames')")
    try:
        frames = torch.tensor(data["Frames"], dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        lengths = sorted({len(f) for f in data["Frames"] if isinstance(f, list)})
        raise ValueError(f"{path}: expected 'Frames' as a list of equal-length lists of numbers, got "
                         f"lengths {lengths[:5]}") from None
    if frames.ndim != 2 or frames.shape[0] == 0:
        raise ValueError(f"{path}: expected a non-empty list of equal-length frames")
    check_deepmimic_frames(frames, joints, path)
    dt = float(frames[:, 0].median())
    if not dt > 0:
        raise ValueError(f"{path}: expected a positive frame duration, got {dt}")
    pos, rot = deepmimic_positions(frames[:, 1:], joints)
    names = [j[0] for j in joints]
    parents = [j[2] for j in joints]
    sites = _sites(names)
    extra = torch.stack([pos[:, p] + torch.einsum("tij,j->ti", rot[:, p], pos.new_tensor(off))
                         for _, p, off in sites], dim=1)
    positions = torch.cat([pos, extra], dim=1) * 1000.0 @ R_ZUP_FROM_YUP.T
    names += [s[0] for s in sites]
    parents += [s[1] for s in sites]
    eval_joints = map_to_eval_joints(names, parents, positions)
    return Motion(eval_joints, positions, tuple(names), tuple(parents), _snap_fps(1.0 / dt),
                  path.stem if name is None else name)


def _sites(names: list[str]) -> list[tuple[str, int, tuple[float, float, float]]]:
    """Extra rendering points (name, parent index, offset in the parent's frame, m)."""
    cx, cy, cz = FOOT_BOX_CENTRE_M
    sx, sy, _ = FOOT_BOX_SIZE_M
    out = [("head_top", names.index("neck"), (0.0, HEAD_TOP_ABOVE_NECK_M, 0.0))] if "neck" in names else []
    for side in ("right", "left"):
        if f"{side}_ankle" in names:
            a = names.index(f"{side}_ankle")
            out.append((f"{side}_toe", a, (cx + sx / 2, cy - sy / 2, cz)))
            out.append((f"{side}_heel", a, (cx - sx / 2, cy - sy / 2, cz)))
    return out
