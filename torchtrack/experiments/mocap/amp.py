"""Reader for the AMP (Isaac Gym poselib) `.npy` motions.

The file is a NumPy 0-d object array holding a pickled dict: `rotation` (local joint
quaternions x, y, z, w, [T, K, 4]), `root_translation` ([T, 3] m), `skeleton_tree`
(`node_names`, `parent_indices`, `local_translation` [K, 3] m), `fps`, arrays stored as
{"arr": ndarray, "context": ...}. World Z up, metres: only converted to millimetres.

The pickle is read by a restricted unpickler that builds NumPy arrays, dicts and lists and
turns any other class it references (e.g. from the writing library) into a plain
`_Opaque` container holding its arguments and state, so that no foreign code runs.

The character is the DeepMimic humanoid3d (its `head` body starts at the neck base); points
added for rendering: `head_top` (0.27 m above the head joint, the top of the MJCF head
sphere: centre 0.175 m, radius 0.095 m) and `<side>_toe` / `<side>_heel` on the foot box.
"""
from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
import torch

from ._humanoid import FOOT_BOX_CENTRE_M, FOOT_BOX_SIZE_M
from ._rotations import chain_forward_kinematics, quaternion_xyzw_to_matrix
from .bvh import _snap_fps
from .mapping import map_to_eval_joints
from .motion import Motion

AMP_HEAD_TOP_ABOVE_HEAD_M = 0.175 + 0.095

_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("collections", "OrderedDict"),
    ("builtins", "dict"), ("builtins", "list"), ("builtins", "tuple"), ("builtins", "set"),
    ("builtins", "frozenset"), ("builtins", "int"), ("builtins", "float"), ("builtins", "str"),
    ("builtins", "bool"), ("builtins", "complex"), ("builtins", "bytes"),
}


class _Opaque:
    """Stands in for a class the pickle names but we do not import."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs, self.state = args, kwargs, None

    def __setstate__(self, state):
        self.state = state


def _opaque_class(module: str, name: str) -> type:
    return type(name, (_Opaque,), {"__module__": f"torchtrack_opaque.{module}"})


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        return _opaque_class(module, name)


def load_npy_object(path: str | Path):
    """The object stored in a `.npy` object array, unpickled without running foreign code."""
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        shape, _, dtype = (np.lib.format.read_array_header_1_0(f) if version == (1, 0)
                           else np.lib.format.read_array_header_2_0(f))
        if not dtype.hasobject:
            f.seek(0)
            return np.load(f, allow_pickle=False)
        arr = _RestrictedUnpickler(io.BufferedReader(f)).load()
    return arr.item() if isinstance(arr, np.ndarray) and arr.shape == () else arr


def _field(d, key: str) -> np.ndarray:
    if isinstance(d, _Opaque):
        d = d.state if isinstance(d.state, dict) else {}
    if not isinstance(d, dict) or key not in d:
        raise ValueError(f"AMP motion: missing field {key!r}")
    v = d[key]
    if isinstance(v, dict) and "arr" in v:
        v = v["arr"]
    return np.asarray(v)


def read_amp(path: str | Path, name: str | None = None) -> Motion:
    """Read an AMP `.npy` motion into a Motion (Z up, mm)."""
    path = Path(path)
    data = load_npy_object(path)
    if isinstance(data, _Opaque) and isinstance(data.state, dict):
        data = data.state
    tree = data["skeleton_tree"] if isinstance(data, dict) and "skeleton_tree" in data else None
    if tree is None:
        raise ValueError(f"{path}: not an AMP motion (no 'skeleton_tree')")
    names = [str(n) for n in _field(tree, "node_names").tolist()]
    parents = [int(p) for p in _field(tree, "parent_indices").tolist()]
    local_t = torch.from_numpy(_field(tree, "local_translation").astype(np.float64))
    quats = torch.from_numpy(_field(data, "rotation").astype(np.float64))
    root = torch.from_numpy(_field(data, "root_translation").astype(np.float64))
    fps = float(_field(data, "fps"))
    k = len(names)
    if quats.ndim != 3 or quats.shape[1:] != (k, 4) or root.shape != (quats.shape[0], 3) \
            or local_t.shape != (k, 3) or len(parents) != k:
        raise ValueError(f"{path}: inconsistent AMP shapes: rotation {list(quats.shape)}, "
                         f"root_translation {list(root.shape)}, local_translation {list(local_t.shape)}, "
                         f"{k} names, {len(parents)} parents")
    if not bool(np.asarray(data.get("is_local", True))):
        raise ValueError(f"{path}: global rotations (is_local False) are not supported")
    local_r = quaternion_xyzw_to_matrix(quats)  # [T, K, 3, 3]
    t_count = quats.shape[0]
    local_t = local_t.expand(t_count, k, 3).clone()
    for j, p in enumerate(parents):
        if p < 0:
            local_t[:, j] = root  # the root's position is root_translation
    pos, rot = chain_forward_kinematics(parents, local_t, local_r)
    cx, cy, _ = FOOT_BOX_CENTRE_M
    sx, sy, _ = FOOT_BOX_SIZE_M
    sites = []
    if "head" in names:
        sites.append(("head_top", names.index("head"), (0.0, 0.0, AMP_HEAD_TOP_ABOVE_HEAD_M)))
    for side in ("right", "left"):
        if f"{side}_foot" in names:
            f = names.index(f"{side}_foot")
            # DeepMimic (forward, up, right) -> AMP (forward, left, up): (x, y, z) -> (x, -z, y)
            sites.append((f"{side}_toe", f, (cx + sx / 2, 0.0, cy - sy / 2)))
            sites.append((f"{side}_heel", f, (cx - sx / 2, 0.0, cy - sy / 2)))
    if sites:
        extra = torch.stack([pos[:, p] + torch.einsum("tij,j->ti", rot[:, p], pos.new_tensor(o))
                             for _, p, o in sites], dim=1)
        pos = torch.cat([pos, extra], dim=1)
        names += [s[0] for s in sites]
        parents += [s[1] for s in sites]
    positions = pos * 1000.0
    joints = map_to_eval_joints(names, parents, positions)
    return Motion(joints, positions, tuple(names), tuple(parents), _snap_fps(fps),
                  path.stem if name is None else name)
