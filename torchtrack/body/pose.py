"""Reference poses."""
from __future__ import annotations

import math

import torch

from .dofs import NUM_DOFS
from .shape import BodyShape

#: Height of the ankle joint above the floor for a standing adult (mm).
ANKLE_HEIGHT_MM = 80.0


def canonical_pose(shape: BodyShape | None = None, heading: float | torch.Tensor = 0.0,
                   translation=None, arm_abduction: float = 0.2,
                   dtype=torch.float64, device=None) -> torch.Tensor:
    """The upright standing pose: arms hanging at the sides, legs straight, feet down.

    The all-zero pose is not a standing pose in this model (its upper arms point backwards):
    the arms hang down at shoulder y-angles -pi/2 (left) and +pi/2 with a twist of pi (right),
    mirror images of each other, abducted by ``arm_abduction`` so that they clear the torso.

    Args:
        shape: the body, used for the default height (legs straight, ankles
            :data:`ANKLE_HEIGHT_MM` above the floor z = 0); default :meth:`BodyShape.default`.
        heading: rotation about the world z axis (rad); at 0 the body faces +x, its left is +y.
            A tensor [N] gives N poses.
        translation: pelvis position (x, y, z) in mm, [3] or [N, 3]; default (0, 0, leg length
            + ankle height).
        arm_abduction: shoulder abduction (rad) of both arms.
    Returns:
        [31] framework-order pose, or [N, 31] when heading or translation is batched.
    """
    shape = BodyShape.default() if shape is None else shape
    heading = torch.as_tensor(heading, dtype=dtype, device=device)
    if translation is None:
        translation = torch.tensor([0.0, 0.0, shape.leg_mm + ANKLE_HEIGHT_MM], dtype=dtype, device=device)
    translation = torch.as_tensor(translation, dtype=dtype, device=device)
    if translation.shape[-1] != 3:
        raise ValueError(f"expected translation [3] or [N, 3], got {list(translation.shape)}")
    batch = torch.broadcast_shapes(heading.shape, translation.shape[:-1])
    pose = torch.zeros(*batch, NUM_DOFS, dtype=dtype, device=device)
    pose[..., 2] = heading
    pose[..., 3:6] = translation
    pose[..., 16] = arm_abduction
    pose[..., 17] = -math.pi / 2
    pose[..., 22] = arm_abduction
    pose[..., 23] = math.pi / 2
    pose[..., 24] = math.pi
    return pose


#: Arm configurations from which the first frame's search starts (both arms, mirror images):
#: framework DOF index -> value over :func:`canonical_pose`'s arms. Left arm 16-19 and right
#: arm 22-25 (shoulder x, y, z, elbow): ``down`` hangs at the sides, ``bent`` keeps the
#: upper arms down with the forearms forward, ``guard`` has the upper arms forward-down and
#: the hands in front of the chest, ``side`` holds the arms out sideways, ``up`` above the head.
ARM_PRESETS: dict[str, dict[int, float]] = {
    "down": {},
    "bent": {19: -1.6, 25: -1.6},
    "guard": {17: -math.pi / 2 - 0.5, 23: math.pi / 2 + 0.5, 19: -2.0, 25: -2.0},
    "side": {16: math.pi / 2, 22: math.pi / 2},
    "up": {17: -1.5 * math.pi + 0.1, 23: 1.5 * math.pi - 0.1},
}


#: The DOFs of both arms: clavicles (14-15, 20-21), shoulders and elbows (16-19, 22-25).
ARM_DOFS: tuple[int, ...] = tuple(range(14, 26))
#: One arm's DOFs each: its clavicle, shoulder and elbow.
LEFT_ARM_DOFS: tuple[int, ...] = tuple(range(14, 20))
RIGHT_ARM_DOFS: tuple[int, ...] = tuple(range(20, 26))
#: The clavicles' DOFs (left rx, ry, right rx, ry): weakly seen; at rest in :func:`canonical_pose`.
CLAVICLE_DOFS: tuple[int, ...] = (14, 15, 20, 21)


def with_arms(poses: torch.Tensor, preset: str) -> torch.Tensor:
    """``poses`` [..., 31] with both arms (:data:`ARM_DOFS`) set to :func:`canonical_pose`'s
    and then to :data:`ARM_PRESETS` ``[preset]`` (a copy; everything else kept)."""
    if preset not in ARM_PRESETS:
        raise ValueError(f"unknown arm preset {preset!r}; expected one of {sorted(ARM_PRESETS)}")
    out = poses.clone()
    out[..., list(ARM_DOFS)] = canonical_pose(dtype=poses.dtype, device=poses.device)[list(ARM_DOFS)]
    for i, v in ARM_PRESETS[preset].items():
        out[..., i] = v
    return out


#: Leg configurations from which the first frame's search starts: (left hip flexion, left knee,
#: right hip flexion, right knee) in rad (DOFs 7, 9, 11, 13; knee flexion is negative). A
#: mid-stride walk and a crouch put the pelvis lower than straight legs do, which HPSO's first
#: (position) step, done with the legs as they are, cannot find on its own.
LEG_PRESETS: dict[str, tuple[float, float, float, float]] = {
    "stride_left": (0.4, -0.2, -0.3, -0.5),     # left leg forward
    "stride_right": (-0.3, -0.5, 0.4, -0.2),    # right leg forward
    "crouch": (0.6, -1.0, 0.6, -1.0),
}


def with_legs(poses: torch.Tensor, preset: str, shape: BodyShape) -> torch.Tensor:
    """``poses`` [..., 31] with the hips' flexion and the knees set to :data:`LEG_PRESETS`
    ``[preset]`` and the pelvis lowered by what the bent legs lose in height (lower foot kept at
    the height of straight legs; hip abduction and twist kept). Returns a copy."""
    if preset not in LEG_PRESETS:
        raise ValueError(f"unknown leg preset {preset!r}; expected one of {sorted(LEG_PRESETS)}")
    lh, lk, rh, rk = LEG_PRESETS[preset]
    L = [float(x) for x in shape.lengths]

    def height(thigh: float, calf: float, hip: float, knee: float) -> float:
        return thigh * math.cos(hip) + calf * math.cos(hip + knee)

    straight = shape.leg_mm
    bent = max(height(L[2], L[3], lh, lk), height(L[6], L[7], rh, rk))
    out = poses.clone()
    out[..., 7], out[..., 9], out[..., 11], out[..., 13] = lh, lk, rh, rk
    out[..., 5] = out[..., 5] - (straight - bent)
    return out


def with_bend(poses: torch.Tensor, angle: float) -> torch.Tensor:
    """``poses`` [..., 31] bent forward at the hips by ``angle`` (rad): the pelvis pitched
    forward about its left-right axis and both hips flexed by the same angle, so that the torso
    leans towards the facing while the legs keep their direction in the world (a bow, a
    crouch over the knees, a kick's lean). Returns a copy."""
    out = poses.clone()
    out[..., 1] = out[..., 1] + angle
    out[..., 7] = out[..., 7] + angle
    out[..., 11] = out[..., 11] + angle
    return out
