"""Motion capture for torchtrack: the `Motion` type, readers and built-in motions.

Every reader returns a `Motion` in torchtrack's world: Z up, millimetres, torch float64,
with the 15 evaluation joints (`EVAL_JOINTS`) and the full source skeleton for rendering.

- BVH (`read_bvh`): any channel order, End Sites, 6-channel joints, units from the stature,
  Y up turned to Z up by (x, y, z) -> (x, -z, y).
- DeepMimic JSON (`read_deepmimic`), with its `skeleton_humanoid3d.txt`.
- AMP / Isaac Gym poselib `.npy` (`read_amp`), read without running foreign pickled code.
- Procedural `builtin_motion("walk" | "wave")`.
- `load_motion` picks one of these from a path or a "builtin:<kind>" spec.
"""
from __future__ import annotations

from pathlib import Path

from torchtrack.cli import UsageError

from .amp import read_amp
from .bvh import UNITS_M, BvhData, bvh_positions, detect_units, parse_bvh, read_bvh, stature_estimate
from .deepmimic import read_deepmimic
from .mapping import JointMatch, map_to_eval_joints, match_joints, split_side
from .motion import EVAL_JOINTS, NUM_EVAL_JOINTS, Motion, facing_direction, place_on_floor_centred
from .procedural import BUILTIN_MOTIONS, builtin_motion

__all__ = [
    "EVAL_JOINTS", "NUM_EVAL_JOINTS", "Motion", "facing_direction", "place_on_floor_centred",
    "read_bvh", "parse_bvh", "bvh_positions", "BvhData", "detect_units", "stature_estimate",
    "UNITS_M", "read_deepmimic", "read_amp", "match_joints", "map_to_eval_joints", "JointMatch",
    "split_side", "builtin_motion", "BUILTIN_MOTIONS", "load_motion", "MotionSpecError",
]


class MotionSpecError(UsageError):
    """A motion named in a way no reader takes (an unknown ``builtin:`` kind or file suffix): a
    usage error, unlike a motion file that cannot be read."""


def load_motion(path_or_spec: str | Path, **kwargs) -> Motion:
    """Load a motion by path or spec.

    Args:
        path_or_spec: "builtin:walk" / "builtin:wave" (keyword arguments go to
            `builtin_motion`: frames, fps, motion parameters), a `.bvh` file (to `read_bvh`),
            a DeepMimic `.json` / `.txt` file (to `read_deepmimic`) or an AMP `.npy` file (to
            `read_amp`).
        kwargs: passed to the chosen reader.
    """
    spec = str(path_or_spec)
    if spec.startswith("builtin:"):
        kind = spec.split(":", 1)[1]
        if kind not in BUILTIN_MOTIONS:
            raise MotionSpecError(f"unknown built-in motion {spec!r}; expected one of "
                                  f"{['builtin:' + m for m in BUILTIN_MOTIONS]}")
        return builtin_motion(kind, **kwargs)
    path = Path(spec)
    if path.is_dir():
        raise IsADirectoryError(f"motion {spec!r} is a folder, expected a motion file (.bvh, DeepMimic "
                                f".json/.txt, AMP .npy) or builtin:<kind> ({', '.join(BUILTIN_MOTIONS)})")
    suffix = path.suffix.lower()
    readers = {".bvh": read_bvh, ".json": read_deepmimic, ".txt": read_deepmimic, ".npy": read_amp}
    if suffix not in readers:
        raise MotionSpecError(f"cannot tell the motion format of {spec!r}: expected 'builtin:<kind>' "
                         f"({', '.join(BUILTIN_MOTIONS)}) or a file ending in {sorted(readers)}")
    if not path.exists():
        raise FileNotFoundError(f"motion file not found: {path}")
    return readers[suffix](path, **kwargs)
