"""Built-in procedural motions (no data needed): a straight walk and an arm wave.

The character has 26 points (pelvis, spine, chest, neck, head, head top; per side clavicle,
shoulder, elbow, wrist, hand tip, hip, knee, ankle, toe, heel) with adult proportions for a
1.75 m stature (thigh 430 mm, shank 420 mm, upper arm 300 mm, forearm 255 mm, shoulders
360 mm apart, neck base 1.44 m above the floor). It starts at the origin facing +x (left =
+y), Z up, mm. Joint angles are smooth functions of time; the feet are kept on the floor
z = 0 by a soft minimum over the heel and toe heights (which gives the pelvis its bob), and
the walk advances by the soft-weighted backward motion of the supporting foot, so the
stance foot hardly slides; both corrections are smoothed over 0.05 s (Gaussian sigma), so the
pelvis accelerates by less than 1 g and the lowest foot point stays within about -6 / +20 mm
of the floor.
"""
from __future__ import annotations

import math

import torch

from ._rotations import axis_rotation, chain_forward_kinematics
from .mapping import map_to_eval_joints
from .motion import Motion

BUILTIN_MOTIONS = ("walk", "wave")

# name, parent, offset from the parent in the rest pose (mm, x forward, y left, z up)
_REST: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("pelvis", None, (0.0, 0.0, 930.0)),
    ("spine", "pelvis", (0.0, 0.0, 150.0)),
    ("chest", "spine", (0.0, 0.0, 190.0)),
    ("neck", "chest", (0.0, 0.0, 170.0)),
    ("head", "neck", (15.0, 0.0, 110.0)),
    ("head_top", "head", (0.0, 0.0, 200.0)),
]
for _s, _y in (("l", 1.0), ("r", -1.0)):
    _REST += [
        (f"{_s}_clavicle", "chest", (0.0, 30.0 * _y, 150.0)),
        (f"{_s}_shoulder", f"{_s}_clavicle", (-10.0, 150.0 * _y, 10.0)),
        (f"{_s}_elbow", f"{_s}_shoulder", (0.0, 0.0, -300.0)),
        (f"{_s}_wrist", f"{_s}_elbow", (0.0, 0.0, -255.0)),
        (f"{_s}_hand", f"{_s}_wrist", (0.0, 0.0, -190.0)),
        (f"{_s}_hip", "pelvis", (0.0, 90.0 * _y, -10.0)),
        (f"{_s}_knee", f"{_s}_hip", (0.0, 0.0, -430.0)),
        (f"{_s}_ankle", f"{_s}_knee", (0.0, 0.0, -420.0)),
        (f"{_s}_toe", f"{_s}_ankle", (150.0, 0.0, -65.0)),
        (f"{_s}_heel", f"{_s}_ankle", (-50.0, 0.0, -65.0)),
    ]
NAMES = tuple(n for n, _, _ in _REST)
PARENTS = tuple(-1 if p is None else NAMES.index(p) for _, p, _ in _REST)
_FOOT_POINTS = [NAMES.index(f"{s}_{p}") for s in "lr" for p in ("toe", "heel")]
_SOFT_MM = 4.0  # temperature of the soft minimum over foot heights
_SMOOTH_S = 0.05  # Gaussian smoothing (s) of the resulting pelvis height


def builtin_motion(kind: str, frames: int = 240, fps: float = 60.0, **params: float) -> Motion:
    """A built-in procedural motion.

    Args:
        kind: "walk" (straight along +x, stride frequency `stride_hz` = 0.9 Hz, i.e. 108
            steps a minute, hip swing `hip_amplitude` = 0.38 rad) or "wave" (standing, the
            right arm raised over `raise_s` = 0.8 s and waved at `wave_hz` = 1.5 Hz).
        frames: T, the number of frames.
        fps: frames per second.
        params: the motion's parameters named above.

    Returns:
        A Motion named `builtin:<kind>`, Z up, mm, starting near the origin facing +x.
    """
    if kind not in BUILTIN_MOTIONS:
        raise ValueError(f"unknown built-in motion {kind!r}; expected one of {BUILTIN_MOTIONS}")
    if int(frames) < 1:
        raise ValueError(f"expected frames >= 1, got {frames}")
    if not fps > 0:
        raise ValueError(f"expected fps > 0, got {fps}")
    t = torch.arange(int(frames), dtype=torch.float64) / float(fps)
    maker = _walk if kind == "walk" else _wave
    rotations, root_offset = maker(t, **params)
    positions = _forward_kinematics(rotations, root_offset, t.shape[0])
    positions = _on_floor(positions, advance=(kind == "walk"), smooth_frames=_SMOOTH_S * float(fps))
    joints = map_to_eval_joints(NAMES, PARENTS, positions)
    return Motion(joints, positions, NAMES, PARENTS, float(fps), f"builtin:{kind}")


def _walk(t: torch.Tensor, stride_hz: float = 0.9, hip_amplitude: float = 0.38,
          **unknown: float) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    _no_unknown(unknown)
    rot: dict[str, torch.Tensor] = {}
    phi = 2 * math.pi * stride_hz * t
    for side, ph in (("l", phi), ("r", phi + math.pi)):
        hip = hip_amplitude * torch.sin(ph) + 0.05                      # flexion (+ forward)
        swing = torch.cos(ph).clamp_min(0)                              # hip moving forward
        knee = 0.08 + 0.95 * swing ** 2                                 # peak ~60 deg mid-swing
        ankle = 0.12 * torch.cos(ph) - 0.25 * torch.sin(ph).neg().clamp_min(0) ** 4
        rot[f"{side}_hip"] = axis_rotation("y", -hip)
        rot[f"{side}_knee"] = axis_rotation("y", knee)
        rot[f"{side}_ankle"] = axis_rotation("y", -ankle)
        arm = -0.7 * hip_amplitude * torch.sin(ph)                      # opposite to the leg
        sign = 1.0 if side == "l" else -1.0
        rot[f"{side}_shoulder"] = axis_rotation("y", -arm) @ axis_rotation("x", sign * torch.full_like(t, 0.06))
        rot[f"{side}_elbow"] = axis_rotation("y", -(0.3 + 0.2 * arm.clamp_min(0)))
    rot["pelvis"] = axis_rotation("z", -0.08 * torch.sin(phi)) @ axis_rotation("x", 0.04 * torch.sin(phi))
    rot["chest"] = axis_rotation("z", 0.14 * torch.sin(phi)) @ axis_rotation("x", -0.04 * torch.sin(phi))
    rot["spine"] = axis_rotation("y", torch.full_like(t, 0.05))        # slight forward lean
    rot["head"] = axis_rotation("y", 0.03 * torch.sin(2 * phi))
    root = torch.zeros(t.shape[0], 3, dtype=torch.float64)
    root[:, 1] = -20.0 * torch.cos(phi)                                  # sway over the stance foot
    return rot, root


def _wave(t: torch.Tensor, raise_s: float = 0.8, wave_hz: float = 1.5,
          **unknown: float) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    _no_unknown(unknown)
    s = (t / raise_s).clamp(0, 1)
    up = s * s * (3 - 2 * s)                                             # smoothstep 0 -> 1
    s2 = ((t - 0.5 * raise_s) / raise_s).clamp(0, 1)
    envelope = s2 * s2 * (3 - 2 * s2)                                    # waving fades in smoothly
    wave = envelope * 0.35 * torch.sin(2 * math.pi * wave_hz * t)
    rot = {
        "r_shoulder": axis_rotation("x", -(0.1 + 1.4 * up)),             # abduct to the side
        "r_elbow": axis_rotation("x", -(0.15 + 1.35 * up + wave)),       # forearm up, waving
        "r_wrist": axis_rotation("x", -0.3 * wave),
        "l_shoulder": axis_rotation("x", torch.full_like(t, 0.08)) @ axis_rotation("y", 0.05 * torch.sin(t)),
        "l_elbow": axis_rotation("y", torch.full_like(t, -0.2)),
        "chest": axis_rotation("x", 0.05 * up),                          # lean away from the arm
        "head": axis_rotation("z", -0.25 * up) @ axis_rotation("y", 0.04 * torch.sin(2 * math.pi * wave_hz * t)),
        "pelvis": axis_rotation("x", 0.01 * torch.sin(0.7 * 2 * math.pi * t)),
    }
    for side in "lr":
        rot[f"{side}_knee"] = axis_rotation("y", torch.full_like(t, 0.05))
        rot[f"{side}_hip"] = axis_rotation("y", torch.full_like(t, -0.03))
    return rot, torch.zeros(t.shape[0], 3, dtype=torch.float64)


def _forward_kinematics(rot: dict[str, torch.Tensor], root: torch.Tensor, t_count: int) -> torch.Tensor:
    """Positions [T, 26, 3] from local rotations {name: [T, 3, 3]} and a root offset [T, 3]."""
    local_t = torch.tensor([o for _, _, o in _REST], dtype=torch.float64).repeat(t_count, 1, 1)
    local_t[:, 0] += root
    local_r = torch.eye(3, dtype=torch.float64).repeat(t_count, len(NAMES), 1, 1)
    for j, name in enumerate(NAMES):
        if name in rot:
            local_r[:, j] = rot[name]
    pos, _ = chain_forward_kinematics(PARENTS, local_t, local_r)
    return pos


def _on_floor(pos: torch.Tensor, advance: bool, smooth_frames: float) -> torch.Tensor:
    """Put the feet on z = 0 (soft minimum) and, for a walk, advance by the supporting foot."""
    z = pos[:, _FOOT_POINTS, 2]                                          # [T, 4]
    w = torch.softmax(-z / _SOFT_MM, dim=1)
    floor = -_SOFT_MM * torch.logsumexp(-z / _SOFT_MM, dim=1)            # soft min, <= min
    floor = _smooth(floor, sigma=smooth_frames)                         # no jolt at heel strike
    pos = pos.clone()
    pos[..., 2] -= floor[:, None]
    if advance and pos.shape[0] > 1:
        x = pos[:, _FOOT_POINTS, 0]
        dx = -(0.5 * (w[1:] + w[:-1]) * (x[1:] - x[:-1])).sum(dim=1)      # [T - 1]
        dx = _smooth(dx, sigma=smooth_frames)
        shift = torch.cat([dx.new_zeros(1), dx.cumsum(0)])
        pos[..., 0] += shift[:, None]
    return pos


def _smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian smoothing of a [T] signal along time, edges replicated."""
    if x.shape[0] < 3 or sigma <= 0:
        return x
    r = int(3 * sigma)
    k = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=x.dtype) / sigma) ** 2)
    k = k / k.sum()
    padded = torch.cat([x[:1].expand(r), x, x[-1:].expand(r)])
    return torch.nn.functional.conv1d(padded.view(1, 1, -1), k.view(1, 1, -1)).view(-1)


def _no_unknown(unknown: dict) -> None:
    if unknown:
        raise TypeError(f"unknown motion parameters {sorted(unknown)}")
