"""BVH (Biovision hierarchy) reader.

Conventions of the files, as read here:
- Each joint's rotation is composed from its rotation channels in the order the file lists
  them, intrinsic: for `CHANNELS 3 Zrotation Xrotation Yrotation`, R = Rz(z) Rx(x) Ry(y)
  (degrees); any order is accepted per joint.
- A joint's position is parent position + R_parent_world @ t, with t its OFFSET; where the
  joint has position channels (6-channel joints, the root or MotionBuilder-style non-root
  joints), those channels give t and replace the OFFSET (per axis: an axis with no channel
  keeps its OFFSET value). The root's position channels are thus its position in the file's
  world.
- End Sites become skeleton points named "<parent>_end" (a further one on the same parent
  gets "_end1", ...).
- Units are detected from the stature (see `detect_units`) unless `units=` or `scale=` is
  given; the world is converted from Y up to torchtrack's Z up by the proper rotation of
  +90 degrees about x: (x, y, z) -> (x, -z, y) (`up_axis="z"` keeps the file's axes).
"""
from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from ._rotations import R_ZUP_FROM_YUP, axis_rotation, chain_forward_kinematics
from .mapping import map_to_eval_joints
from .motion import EVAL_JOINTS, Motion

UNITS_M: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.056444,  # CMU ASF unit: (1 / 0.45) inch, as the CMU FAQ says
}
"""Metres per file unit of the units `detect_units` tries."""

STATURE_RANGE_M = (1.4, 2.1)
"""Statures (m) accepted as a standing adult when detecting units."""


@dataclass(frozen=True)
class BvhData:
    """A parsed BVH file, in the file's own units and axes.

    Attributes:
        names: K point names (joints, then each End Site right after its parent's subtree
            entry, named "<parent>_end").
        parents: K parent indices (-1 for the root).
        offsets: [K, 3] float64 OFFSETs.
        channels: K tuples of channel names ("Xposition", "Zrotation", ...), () for End Sites.
        frame_time: seconds per frame.
        values: [T, C] float64 channel values, C = total channel count, in file order.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: torch.Tensor
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    values: torch.Tensor

    @property
    def fps(self) -> float:
        return _snap_fps(1.0 / self.frame_time)


_CHANNEL = re.compile(r"^([xyz])(position|rotation)$", re.IGNORECASE)


def parse_bvh(text: str) -> BvhData:
    """Parse the text of a BVH file (HIERARCHY and MOTION sections)."""
    lines = text.splitlines()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    stack: list[int] = []
    pending: int | None = None  # point just declared, waiting for its "{"
    end_sites: dict[str, int] = {}  # "<parent>_end" -> End Sites named so far (linear naming)
    i = 0
    started = False
    while i < len(lines):
        raw = lines[i].strip()
        i += 1
        if not raw:
            continue
        # braces may share a line with other tokens
        for piece in _split_braces(raw):
            head, _, rest = piece.partition(" ")
            key = head.upper()
            if key == "HIERARCHY":
                started = True
            elif key in ("ROOT", "JOINT") or (key == "END" and rest.strip().upper() == "SITE"):
                started = True
                parent = stack[-1] if stack else -1
                if key == "END":
                    if parent < 0:
                        raise ValueError(f"BVH line {i}: End Site outside a joint")
                    base = f"{names[parent]}_end"
                    count = end_sites.get(base, 0)
                    end_sites[base] = count + 1
                    name = base if count == 0 else f"{base}{count}"
                else:
                    name = rest.strip()
                    if not name:
                        raise ValueError(f"BVH line {i}: {head} without a name")
                    if key == "ROOT" and stack:
                        raise ValueError(f"BVH line {i}: ROOT inside another joint")
                names.append(name)
                parents.append(parent)
                offsets.append([0.0, 0.0, 0.0])
                channels.append(())
                pending = len(names) - 1
            elif key == "{":
                if pending is None:
                    raise ValueError(f"BVH line {i}: '{{' without a joint")
                stack.append(pending)
                pending = None
            elif key == "}":
                if not stack:
                    raise ValueError(f"BVH line {i}: unbalanced '}}'")
                stack.pop()
            elif key == "OFFSET":
                vals = rest.split()
                if len(vals) != 3 or not stack:
                    raise ValueError(f"BVH line {i}: expected 'OFFSET x y z' inside a joint, got {raw!r}")
                offsets[stack[-1]] = [float(v) for v in vals]
            elif key == "CHANNELS":
                vals = rest.split()
                if not stack or not vals:
                    raise ValueError(f"BVH line {i}: CHANNELS outside a joint")
                n = int(vals[0])
                chans = tuple(vals[1:])
                if len(chans) != n or not all(_CHANNEL.match(c) for c in chans):
                    raise ValueError(f"BVH line {i}: expected {n} channels like Xrotation, got {chans}")
                channels[stack[-1]] = chans
            elif key == "MOTION":
                break
            elif started:
                raise ValueError(f"BVH line {i}: unexpected {raw!r} in HIERARCHY")
        else:
            continue
        break  # reached MOTION
    else:
        raise ValueError("BVH has no MOTION section")
    if stack:
        raise ValueError("BVH hierarchy has unbalanced braces")
    if not names:
        raise ValueError("BVH has no joints")

    frames, frame_time = None, None
    while i < len(lines) and (frames is None or frame_time is None):
        raw = lines[i].strip()
        i += 1
        if not raw:
            continue
        low = raw.lower()
        try:
            if low.startswith("frames:"):
                frames = int(raw.split(":", 1)[1])
            elif low.startswith("frame time:"):
                frame_time = float(raw.split(":", 1)[1])
            else:
                raise ValueError(f"BVH line {i}: expected 'Frames:' and 'Frame Time:', got {raw[:60]!r}")
        except ValueError as err:
            if str(err).startswith("BVH line"):
                raise
            raise ValueError(f"BVH line {i}: expected 'Frames: <count>' or 'Frame Time: <seconds>', "
                             f"got {raw[:60]!r}") from None
    if frames is None or frame_time is None:
        raise ValueError(f"BVH MOTION header incomplete: expected 'Frames:' and 'Frame Time:' lines, got "
                         f"frames={frames}, frame time={frame_time}")
    if frames < 1:
        raise ValueError(f"BVH 'Frames: {frames}': expected at least one frame")
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise ValueError(f"BVH 'Frame Time: {frame_time}': expected a positive number of seconds")
    num_channels = sum(len(c) for c in channels)
    rows = []
    for number in range(i, len(lines)):        # one frame a line: every line holds every channel
        raw = lines[number].split()
        if not raw:
            continue
        if len(rows) == frames:
            warnings.warn(f"BVH declares {frames} frames but holds more lines (from line {number + 1}); "
                          f"reading {frames}", stacklevel=2)
            break
        if len(raw) != num_channels:
            raise ValueError(f"BVH line {number + 1} (frame {len(rows)}): expected {num_channels} values "
                             f"(the hierarchy's channels), got {len(raw)}")
        try:
            row = np.array(raw, dtype=np.float64)
        except ValueError:
            bad = next(v for v in raw if not _is_number(v))
            raise ValueError(f"BVH line {number + 1} (frame {len(rows)}): {bad[:20]!r} is not a number") from None
        if not np.isfinite(row).all():
            raise ValueError(f"BVH line {number + 1} (frame {len(rows)}): non-finite value "
                             f"(NaN or inf) in channel {int(np.flatnonzero(~np.isfinite(row))[0])}")
        rows.append(row)
    if not rows:
        raise ValueError(f"BVH declares {frames} frames but holds no frame data after 'Frame Time:'")
    if len(rows) < frames:
        warnings.warn(f"BVH declares {frames} frames but holds {len(rows)} complete ones; reading {len(rows)}",
                      stacklevel=2)
    values = np.stack(rows) if num_channels else np.zeros((len(rows), 0))
    return BvhData(tuple(names), tuple(parents), torch.tensor(offsets, dtype=torch.float64),
                   tuple(channels), float(frame_time), torch.from_numpy(values))


def bvh_positions(data: BvhData) -> torch.Tensor:
    """Forward kinematics of a parsed BVH: every point's position in the file's world.

    Returns:
        [T, K, 3] float64 in the file's units and axes.
    """
    t_count = data.values.shape[0]
    k = len(data.names)
    local_t = data.offsets.expand(t_count, k, 3).clone()
    local_r = np.tile(np.eye(3), (t_count, k, 1, 1))  # NumPy: see chain_forward_kinematics
    col = 0
    for j in range(k):
        chans = data.channels[j]
        vals = data.values[:, col:col + len(chans)]
        col += len(chans)
        r_local = None
        for c, name in enumerate(chans):
            m = _CHANNEL.match(name)
            axis, kind = m.group(1).lower(), m.group(2).lower()
            if kind == "position":
                local_t[:, j, "xyz".index(axis)] = vals[:, c]
            else:
                r_c = axis_rotation(axis, torch.deg2rad(vals[:, c])).numpy()
                r_local = r_c if r_local is None else r_local @ r_c
        if r_local is not None:
            local_r[:, j] = r_local
    pos, _ = chain_forward_kinematics(data.parents, local_t, torch.from_numpy(local_r))
    return pos


def stature_estimate(joints: torch.Tensor, positions: torch.Tensor, up: int = 1) -> float:
    """A standing stature estimate from a skeleton motion, in the positions' units.

    Pose-independent (a crouch or a bent knee does not shorten it): the sum of
    - the trunk: the pelvis-to-head-top distance, median over frames;
    - the drop from the pelvis to the hip joints along the up axis (median, both sides);
    - the legs: thigh plus shank length, median over frames, mean of both sides;
    - the ankle height: the lowest height of either ankle above the lowest skeleton point.

    Args:
        joints: [T, 15, 3] evaluation joints (EVAL_JOINTS order).
        positions: [T, K, 3] all skeleton points (for the floor).
        up: index of the up axis.
    """
    i = EVAL_JOINTS.index

    def dist(a: str, b: str) -> torch.Tensor:
        return (joints[:, i(a)] - joints[:, i(b)]).norm(dim=-1).median()

    trunk = dist("pelvis", "head_top")
    drop = 0.5 * sum((joints[:, i("pelvis"), up] - joints[:, i(f"{s}_hip"), up]).median()
                     for s in "lr")
    legs = 0.5 * sum(dist(f"{s}_hip", f"{s}_knee") + dist(f"{s}_knee", f"{s}_ankle") for s in "lr")
    floor = positions[..., up].min()
    ankle = torch.minimum(joints[:, i("l_ankle"), up], joints[:, i("r_ankle"), up]).min() - floor
    return float(trunk + drop.clamp_min(0) + legs + ankle)


def detect_units(stature: float) -> tuple[str, float]:
    """The file unit giving a plausible adult stature.

    Tries m, cm, mm, inch and the CMU unit (0.056444 m) and returns the one whose stature
    lies in `STATURE_RANGE_M` (1.4-2.1 m); where none does (a child, a giant), the one
    nearest to that range on a log scale, with a warning. The ratios between the candidate
    units all exceed the range's 1.5, so at most one unit fits.

    Args:
        stature: the stature in file units (see `stature_estimate`).

    Returns:
        (unit name, metres per unit).
    """
    if not stature > 0:
        raise ValueError("cannot detect BVH units: the skeleton has no vertical extent")
    lo, hi = STATURE_RANGE_M

    def miss(scale: float) -> float:
        s = stature * scale
        return 0.0 if lo <= s <= hi else min(abs(math.log(s / lo)), abs(math.log(s / hi)))

    unit = min(UNITS_M, key=lambda u: miss(UNITS_M[u]))
    if miss(UNITS_M[unit]) > 0:
        warnings.warn(f"no unit gives a stature in {STATURE_RANGE_M} m (file stature {stature:g}); "
                      f"using {unit!r} ({stature * UNITS_M[unit]:.2f} m); pass units= or scale=",
                      stacklevel=2)
    return unit, UNITS_M[unit]


def read_bvh(path: str | Path, *, units: str | None = None, scale: float | None = None,
             up_axis: str = "y", joint_map: Mapping[str, str] | None = None,
             head_top_factor: float = 1.0, name: str | None = None) -> Motion:
    """Read a BVH file into a Motion (Z up, mm).

    Args:
        path: the .bvh file.
        units: the file's unit, one of `UNITS_M` ("m", "cm", "mm", "inch", "cmu"); detected
            from the stature where None.
        scale: metres per file unit (overrides `units`).
        up_axis: the file's up axis, "y" (BVH's usual; rotated to Z up by (x, y, z) ->
            (x, -z, y)) or "z" (axes kept).
        joint_map: explicit {evaluation joint: BVH joint name} overrides (see `mapping`).
        head_top_factor: see `map_to_eval_joints`.
        name: the motion's label (default: the file's stem).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a folder, expected a .bvh file")
    try:
        data = parse_bvh(path.read_text())
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text BVH file") from None
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from None
    return bvh_to_motion(data, units=units, scale=scale, up_axis=up_axis, joint_map=joint_map,
                         head_top_factor=head_top_factor, name=path.stem if name is None else name)


def bvh_to_motion(data: BvhData, *, units: str | None = None, scale: float | None = None,
                  up_axis: str = "y", joint_map: Mapping[str, str] | None = None,
                  head_top_factor: float = 1.0, name: str = "") -> Motion:
    """A parsed BVH as a Motion; arguments as in `read_bvh`."""
    up_axis = up_axis.lower()
    if up_axis not in ("y", "z"):
        raise ValueError(f"expected up_axis 'y' or 'z', got {up_axis!r}")
    positions = bvh_positions(data)
    joints = map_to_eval_joints(data.names, data.parents, positions, joint_map, head_top_factor)
    if scale is None:
        if units is None:
            up = 1 if up_axis == "y" else 2
            _, scale = detect_units(stature_estimate(joints, positions, up))
        elif units in UNITS_M:
            scale = UNITS_M[units]
        else:
            raise ValueError(f"expected units in {sorted(UNITS_M)}, got {units!r}")
    elif not scale > 0:
        raise ValueError(f"expected scale > 0 (metres per unit), got {scale}")
    positions = positions * (1000.0 * scale)
    joints = joints * (1000.0 * scale)
    if up_axis == "y":
        positions = positions @ R_ZUP_FROM_YUP.T
        joints = joints @ R_ZUP_FROM_YUP.T
    return Motion(joints, positions, data.names, data.parents, data.fps, name)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _split_braces(line: str) -> list[str]:
    """Split a line into its brace tokens and the text between them."""
    out = []
    for part in re.split(r"([{}])", line):
        part = part.strip()
        if part:
            out.append(part)
    return out


def _snap_fps(fps: float) -> float:
    """A frame rate from a frame time, snapped to the nearest integer within 0.1%."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) <= 1e-3 * r else fps
