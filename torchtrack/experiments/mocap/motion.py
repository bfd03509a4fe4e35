"""The `Motion` type: a motion-capture clip in torchtrack's world (Z up, millimetres).

All positions are torch float64 tensors on the CPU (readers produce them; move them with
`.to()` on the fields yourself where needed): mocap is ground truth, kept in full precision.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

EVAL_JOINTS: tuple[str, ...] = (
    "pelvis", "thorax", "head_top",
    "l_shoulder", "l_elbow", "l_wrist",
    "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle",
    "r_hip", "r_knee", "r_ankle",
)
"""The J = 15 evaluation joints, in the HumanEva order ("l" = subject's left)."""

NUM_EVAL_JOINTS = len(EVAL_JOINTS)

_RATIO_TOL = 1e-3


@dataclass(frozen=True)
class Motion:
    """A motion-capture clip of T frames in torchtrack's world: Z up, millimetres.

    Attributes:
        joints: [T, 15, 3] float64, mm: the evaluation joints in `EVAL_JOINTS` order.
        skeleton: [T, K, 3] float64, mm: every point of the source skeleton (joints and end
            sites: hands, feet, head), for rendering.
        names: K names of the skeleton points.
        parents: K parent indices into the skeleton (-1 for a root).
        fps: frames per second.
        name: an optional label (e.g. the file's stem).
    """

    joints: torch.Tensor
    skeleton: torch.Tensor
    names: tuple[str, ...]
    parents: tuple[int, ...]
    fps: float
    name: str = ""

    def __post_init__(self) -> None:
        j, s = self.joints, self.skeleton
        if not isinstance(j, torch.Tensor) or j.ndim != 3 or j.shape[1:] != (NUM_EVAL_JOINTS, 3):
            raise ValueError(f"expected joints [T, 15, 3], got {_shape(j)}")
        if not isinstance(s, torch.Tensor) or s.ndim != 3 or s.shape[2] != 3:
            raise ValueError(f"expected skeleton [T, K, 3], got {_shape(s)}")
        if s.shape[0] != j.shape[0]:
            raise ValueError(f"joints have {j.shape[0]} frames but skeleton has {s.shape[0]}")
        k = s.shape[1]
        object.__setattr__(self, "names", tuple(str(n) for n in self.names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        if len(self.names) != k or len(self.parents) != k:
            raise ValueError(
                f"expected {k} names and parents for skeleton [T, {k}, 3], "
                f"got {len(self.names)} names and {len(self.parents)} parents"
            )
        if any(p < -1 or p >= k for p in self.parents):
            raise ValueError(f"parents must lie in [-1, {k - 1}], got {self.parents}")
        if not (math.isfinite(float(self.fps)) and float(self.fps) > 0):
            raise ValueError(f"expected fps > 0, got {self.fps}")
        object.__setattr__(self, "fps", float(self.fps))

    # ------------------------------------------------------------------ basic access
    def __len__(self) -> int:
        return int(self.joints.shape[0])

    @property
    def num_frames(self) -> int:
        return len(self)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame, (T - 1) / fps."""
        return max(len(self) - 1, 0) / self.fps

    def joint(self, name: str) -> torch.Tensor:
        """One evaluation joint's track, [T, 3] mm."""
        if name not in EVAL_JOINTS:
            raise KeyError(f"unknown evaluation joint {name!r}; expected one of {EVAL_JOINTS}")
        return self.joints[:, EVAL_JOINTS.index(name)]

    def point(self, name: str) -> torch.Tensor:
        """One skeleton point's track by its source name, [T, 3] mm."""
        if name not in self.names:
            raise KeyError(f"no skeleton point {name!r}; available: {list(self.names)}")
        return self.skeleton[:, self.names.index(name)]

    def __getitem__(self, index: slice) -> "Motion":
        """Frames by a slice (`motion[a:b:step]`); fps is divided by the step."""
        if not isinstance(index, slice):
            raise TypeError(f"a Motion is indexed by a slice of frames, got {type(index).__name__}")
        step = 1 if index.step is None else int(index.step)
        if step <= 0:
            raise ValueError(f"expected a positive slice step, got {step}")
        return replace(self, joints=self.joints[index], skeleton=self.skeleton[index],
                       fps=self.fps / step)

    def slice(self, start: int | None = None, stop: int | None = None, step: int = 1) -> "Motion":
        """Same as `motion[start:stop:step]`."""
        return self[start:stop:step]

    # ------------------------------------------------------------------ time
    def resample(self, fps: float) -> "Motion":
        """The motion at another frame rate.

        Where `self.fps / fps` is an integer n (within 1e-3), this is exact subsampling:
        every n-th frame starting at frame 0 (60 -> 30 Hz as in the paper keeps frames 0, 2,
        4, ...). Otherwise positions are interpolated linearly in time at t_k = k / fps for
        every t_k within the clip (positions, not rotations: the skeleton's bone lengths then
        shrink slightly where a joint turns fast between two frames).
        """
        fps = float(fps)
        if not (math.isfinite(fps) and fps > 0):
            raise ValueError(f"expected fps > 0, got {fps}")
        ratio = self.fps / fps
        n = round(ratio)
        if n >= 1 and abs(ratio - n) < _RATIO_TOL:
            return replace(self[::n], fps=fps)
        t_count = len(self)
        if t_count == 0:
            return replace(self, fps=fps)
        k = math.floor(self.duration * fps + 1e-9) + 1
        src = torch.arange(k, dtype=torch.float64) * (self.fps / fps)  # source frame positions
        src = src.clamp(max=t_count - 1)
        i0 = src.floor().long().clamp(max=max(t_count - 2, 0))
        i1 = (i0 + 1).clamp(max=t_count - 1)
        w = (src - i0.to(torch.float64)).view(-1, 1, 1)

        def lerp(x: torch.Tensor) -> torch.Tensor:
            w_ = w.to(x.dtype)
            return x[i0] * (1 - w_) + x[i1] * w_

        return replace(self, joints=lerp(self.joints), skeleton=lerp(self.skeleton), fps=fps)

    # ------------------------------------------------------------------ space
    def translated(self, offset_mm) -> "Motion":
        """The motion moved by a constant offset, [3] mm."""
        off = torch.as_tensor(offset_mm, dtype=self.joints.dtype, device=self.joints.device)
        if off.shape != (3,):
            raise ValueError(f"expected offset [3], got {list(off.shape)}")
        return replace(self, joints=self.joints + off, skeleton=self.skeleton + off)

    def rotated_z(self, angle: float) -> "Motion":
        """The motion turned about the world z axis through the origin by `angle` radians."""
        c, s = math.cos(angle), math.sin(angle)
        R = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
                         dtype=self.joints.dtype, device=self.joints.device)
        return replace(self, joints=self.joints @ R.T, skeleton=self.skeleton @ R.T)

    def floor_height(self) -> float:
        """The lowest z (mm) of any skeleton point or joint over the whole motion."""
        return float(torch.minimum(self.skeleton[..., 2].min(), self.joints[..., 2].min()))

    def stature(self) -> float:
        """Median over frames of head top height above the motion's floor, in mm.

        For standing motions this is the subject's stature (with the source skeleton's head top).
        """
        return float((self.joint("head_top")[:, 2] - self.floor_height()).median())


def place_on_floor_centred(motion: Motion, floor_offset_mm: float = 0.0) -> Motion:
    """The motion moved (not turned) so that it stands on the floor, centred on the origin.

    The lowest point of the whole motion (any skeleton point or joint over all frames, e.g.
    a heel or toe end site) is put at z = `floor_offset_mm` (0: the floor plane z = 0), and
    the centre of the bounding box of the pelvis's ground-plane (x, y) path at x = y = 0.
    """
    if len(motion) == 0:
        raise ValueError("expected a motion with at least one frame, got 0 frames")
    pelvis_xy = motion.joint("pelvis")[:, :2]
    centre = 0.5 * (pelvis_xy.min(dim=0).values + pelvis_xy.max(dim=0).values)
    offset = torch.stack([-centre[0], -centre[1],
                          pelvis_xy.new_tensor(float(floor_offset_mm) - motion.floor_height())])
    return motion.translated(offset)


def facing_direction(joints: torch.Tensor) -> torch.Tensor:
    """The body's horizontal facing direction from its hips and shoulders.

    f = (left - right) x up with up = +z, the left-minus-right vector being the sum of the
    hip and shoulder vectors, made horizontal and unit length.

    Args:
        joints: [..., 15, 3] evaluation joints.

    Returns:
        [..., 3] unit vectors with zero z.
    """
    i = EVAL_JOINTS.index
    lr = (joints[..., i("l_hip"), :] - joints[..., i("r_hip"), :]
          + joints[..., i("l_shoulder"), :] - joints[..., i("r_shoulder"), :])
    up = torch.zeros_like(lr)
    up[..., 2] = 1
    f = torch.linalg.cross(lr, up, dim=-1)
    f[..., 2] = 0
    return f / f.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _shape(x) -> str:
    return str(list(x.shape)) if isinstance(x, torch.Tensor) else type(x).__name__
