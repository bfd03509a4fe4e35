"""The rendered person: capsules and ellipsoids dressed on a mocap skeleton.

This body is deliberately *not* the tracker's truncated-cone model ("no inverse crime"):
limbs are constant-radius capsules (round ends, no taper), the torso is three ellipsoids
(chest, a thinner waist, pelvis) plus a shoulder capsule, the head is an ellipsoid on a
neck, and there are hands and feet, which the cone model lacks.

Placement comes from the motion's points: the 15 evaluation joints give the limbs, torso and
head; the feet run from heel to toe where the skeleton names such points (`*_heel`, `*_toe*`,
matched with `mocap.split_side`), else they are laid forward from the ankle along the body's
facing direction; the hands continue the forearms. All dimensions scale with the subject:
`SubjectScale` = median over frames of (torso + thigh + shin length) / 1291.5 mm (the
DeepMimic humanoid's 460 + 421.5 + 410 mm), so a fitted subject's radii follow its skeleton.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torchtrack.experiments.mocap import EVAL_JOINTS, Motion, facing_direction, split_side

__all__ = ["BodyPrimitives", "Material", "body_primitives", "subject_scale", "REFERENCE_LEG_TORSO_MM",
           "CAPSULE_NAMES", "ELLIPSOID_NAMES", "ANKLE_HEIGHT_MM"]

REFERENCE_LEG_TORSO_MM = 1291.5
ANKLE_HEIGHT_MM = 75.0
"""Height of the ankle joint above the sole for a reference subject (scaled per subject)."""


class Material:
    """Material ids of the primitives (see `render.shade_person`)."""

    SKIN, SHIRT, TROUSERS, SHOES, HEAD = 0, 1, 2, 3, 4
    COUNT = 5


_J = {n: i for i, n in enumerate(EVAL_JOINTS)}

# name, (from joint, to joint) or special, radius at scale 1 (mm), material
_CAPSULES = (
    ("l_thigh", ("l_hip", "l_knee"), 72.0, Material.TROUSERS),
    ("l_shin", ("l_knee", "l_ankle"), 50.0, Material.TROUSERS),
    ("r_thigh", ("r_hip", "r_knee"), 72.0, Material.TROUSERS),
    ("r_shin", ("r_knee", "r_ankle"), 50.0, Material.TROUSERS),
    ("l_upper_arm", ("l_shoulder", "l_elbow"), 44.0, Material.SHIRT),
    ("l_forearm", ("l_elbow", "l_wrist"), 33.0, Material.SKIN),
    ("r_upper_arm", ("r_shoulder", "r_elbow"), 44.0, Material.SHIRT),
    ("r_forearm", ("r_elbow", "r_wrist"), 33.0, Material.SKIN),
    ("shoulders", ("l_shoulder", "r_shoulder"), 52.0, Material.SHIRT),
    ("neck", "neck", 46.0, Material.SKIN),
    ("l_hand", "l_hand", 30.0, Material.SKIN),
    ("r_hand", "r_hand", 30.0, Material.SKIN),
    ("l_foot", "l_foot", 38.0, Material.SHOES),
    ("r_foot", "r_foot", 38.0, Material.SHOES),
)
CAPSULE_NAMES = tuple(c[0] for c in _CAPSULES)
ELLIPSOID_NAMES = ("chest", "waist", "pelvis", "head")
_ELLIPSOID_MATERIALS = (Material.SHIRT, Material.SHIRT, Material.TROUSERS, Material.HEAD)


@dataclass(frozen=True, eq=False)
class BodyPrimitives:
    """A dressed body over T frames: C capsules and E ellipsoids.

    Every primitive carries a local frame for its texture (columns e1, e2, axis; for the
    torso e1 points forward, e2 to the subject's left, the axis up) and a texture origin, so
    that clothes patterns move with the body.

    Attributes:
        capsule_a, capsule_b: [T, C, 3] segment end points, world mm.
        capsule_radius: [C] mm.
        capsule_frame: [T, C, 3, 3] texture frames (columns e1, e2, axis a->b).
        capsule_material: [C] int64 material ids (`Material`).
        ellipsoid_centre: [T, E, 3] world mm.
        ellipsoid_frame: [T, E, 3, 3] rotation whose columns are the semi-axis directions.
        ellipsoid_radii: [E, 3] semi-axis lengths, mm.
        ellipsoid_tex_origin: [T, E, 3] texture origin (the pelvis for the torso parts, so
            the shirt's stripes run on across chest and waist).
        ellipsoid_material: [E] int64 material ids.
        scale: the subject's scale (see the module docstring).
    """

    capsule_a: Tensor
    capsule_b: Tensor
    capsule_radius: Tensor
    capsule_frame: Tensor
    capsule_material: Tensor
    ellipsoid_centre: Tensor
    ellipsoid_frame: Tensor
    ellipsoid_radii: Tensor
    ellipsoid_tex_origin: Tensor
    ellipsoid_material: Tensor
    scale: float = 1.0

    @property
    def num_frames(self) -> int:
        return int(self.capsule_a.shape[0])

    def __len__(self) -> int:
        return self.num_frames

    def frame(self, t: int) -> "BodyPrimitives":
        """Frame t alone (T = 1)."""
        if not -self.num_frames <= t < self.num_frames:
            raise IndexError(f"BodyPrimitives.frame: frame {t} out of range for T = {self.num_frames}")
        s = slice(t, t + 1) if t != -1 else slice(t, None)
        return BodyPrimitives(self.capsule_a[s], self.capsule_b[s], self.capsule_radius,
                              self.capsule_frame[s], self.capsule_material,
                              self.ellipsoid_centre[s], self.ellipsoid_frame[s],
                              self.ellipsoid_radii, self.ellipsoid_tex_origin[s],
                              self.ellipsoid_material, self.scale)

    def to(self, device=None, dtype=None) -> "BodyPrimitives":
        """A copy on another device / floating dtype (material ids stay int64)."""
        def cast(x: Tensor) -> Tensor:
            return x.to(device=device, dtype=dtype if x.is_floating_point() else None)
        return BodyPrimitives(*(cast(getattr(self, f)) for f in (
            "capsule_a", "capsule_b", "capsule_radius", "capsule_frame", "capsule_material",
            "ellipsoid_centre", "ellipsoid_frame", "ellipsoid_radii", "ellipsoid_tex_origin",
            "ellipsoid_material")), scale=self.scale)

    def bounds(self) -> Tensor:
        """[T, 2, 3] world axis-aligned bounding box (min, max) of each frame's body, mm."""
        r = self.capsule_radius[None, :, None]
        lo = torch.minimum(self.capsule_a, self.capsule_b) - r
        hi = torch.maximum(self.capsule_a, self.capsule_b) + r
        # an ellipsoid's exact AABB half-extent per world axis: sqrt(sum_k (R_ik r_k)^2)
        ext = torch.linalg.vector_norm(self.ellipsoid_frame * self.ellipsoid_radii[None, :, None, :], dim=-1)
        lo = torch.cat((lo, self.ellipsoid_centre - ext), dim=1).min(dim=1).values
        hi = torch.cat((hi, self.ellipsoid_centre + ext), dim=1).max(dim=1).values
        return torch.stack((lo, hi), dim=1)


def _unit(v: Tensor) -> Tensor:
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp_min(1e-9)


def _frame_from(axis: Tensor, forward: Tensor) -> Tensor:
    """[..., 3, 3] columns (e1, e2, axis): e1 = forward made orthogonal to axis, e2 = axis x e1."""
    axis = _unit(axis)
    e1 = forward - (forward * axis).sum(-1, keepdim=True) * axis
    # fall back to any perpendicular where forward is parallel to the axis
    alt = torch.zeros_like(axis)
    alt[..., 0] = 1.0
    alt2 = torch.zeros_like(axis)
    alt2[..., 1] = 1.0
    alt = torch.where((axis[..., :1].abs() > 0.9), alt2, alt)
    alt = alt - (alt * axis).sum(-1, keepdim=True) * axis
    bad = torch.linalg.vector_norm(e1, dim=-1, keepdim=True) < 1e-6
    e1 = _unit(torch.where(bad, alt, e1))
    e2 = torch.linalg.cross(axis, e1, dim=-1)
    return torch.stack((e1, e2, axis), dim=-1)


def subject_scale(joints: Tensor) -> float:
    """The subject's scale: median over frames of (torso + mean thigh + mean shin) / 1291.5 mm.

    Args:
        joints: [T, 15, 3] evaluation joints, mm.
    """
    j = joints

    def length(a: str, b: str) -> Tensor:
        return torch.linalg.vector_norm(j[:, _J[a]] - j[:, _J[b]], dim=-1)

    total = (length("pelvis", "thorax")
             + 0.5 * (length("l_hip", "l_knee") + length("r_hip", "r_knee"))
             + 0.5 * (length("l_knee", "l_ankle") + length("r_knee", "r_ankle")))
    return float(total.median()) / REFERENCE_LEG_TORSO_MM


def _find_point(motion: Motion, side: str, prefixes: tuple[str, ...]) -> int | None:
    for i, name in enumerate(motion.names):
        s, core = split_side(name)
        if s == side and core.startswith(prefixes):
            return i
    return None


def foot_points(motion: Motion, scale: float | None = None) -> tuple[Tensor, Tensor]:
    """Heel and toe sole points of both feet.

    Where the skeleton has `<side>_heel` and `<side>_toe*` points they are used; otherwise
    the sole lies `ANKLE_HEIGHT_MM * scale` below the ankle along world z, from 50 mm behind
    to 150 mm in front of it (times scale) along the body's facing direction.

    Returns:
        heel [T, 2, 3] and toe [T, 2, 3] (left, right), world mm.
    """
    joints = motion.joints
    s = subject_scale(joints) if scale is None else scale
    facing = facing_direction(joints)  # [T, 3]
    heels, toes = [], []
    for side in ("l", "r"):
        ankle = joints[:, _J[f"{side}_ankle"]]
        heel_i = _find_point(motion, side, ("heel",))
        toe_i = _find_point(motion, side, ("toe",))
        sole = ankle.clone()
        sole[:, 2] -= ANKLE_HEIGHT_MM * s
        heel = motion.skeleton[:, heel_i] if heel_i is not None else sole - 50.0 * s * facing
        toe = motion.skeleton[:, toe_i] if toe_i is not None else sole + 150.0 * s * facing
        heels.append(heel)
        toes.append(toe)
    return torch.stack(heels, dim=1), torch.stack(toes, dim=1)


def body_primitives(motion: Motion, scale: float | None = None) -> BodyPrimitives:
    """Dress a motion's skeleton in capsules and ellipsoids.

    Args:
        motion: T frames; its joints and (for the feet) skeleton points, world mm.
        scale: the subject's scale; default `subject_scale(motion.joints)`.

    Returns:
        BodyPrimitives [T, ...] in the motion's dtype and device.
    """
    if len(motion) == 0:
        raise ValueError("body_primitives: expected a motion with at least one frame, got 0")
    j = motion.joints
    s = subject_scale(j) if scale is None else float(scale)
    if not s > 0:
        raise ValueError(f"body_primitives: expected a positive subject scale, got {s}")
    P = {n: j[:, i] for n, i in _J.items()}
    facing = facing_direction(j)  # [T, 3]
    up_torso = _unit(P["thorax"] - P["pelvis"])
    chest_frame = _frame_from(up_torso, facing)  # e1 forward, e2 left, axis up
    hips_lr = P["l_hip"] - P["r_hip"]
    shoulders_lr = P["l_shoulder"] - P["r_shoulder"]
    # torso ellipsoids: chest, waist, pelvis along the pelvis -> thorax axis
    torso_len = torch.linalg.vector_norm(P["thorax"] - P["pelvis"], dim=-1, keepdim=True)
    shoulder_w = torch.linalg.vector_norm(shoulders_lr, dim=-1).median()
    hip_w = torch.linalg.vector_norm(hips_lr, dim=-1).median()
    L = float(torso_len.median())
    pelvis_frame = _frame_from(up_torso, torch.linalg.cross(hips_lr, up_torso, dim=-1))
    waist_frame = _frame_from(up_torso, facing)
    chest_centre = P["pelvis"] + 0.66 * torso_len * up_torso
    waist_centre = P["pelvis"] + 0.36 * torso_len * up_torso
    pelvis_centre = 0.5 * (P["l_hip"] + P["r_hip"]) + 0.06 * torso_len * up_torso
    hip_half = 0.5 * float(hip_w)
    radii = [
        (100.0 * s, max(0.42 * float(shoulder_w), 120.0 * s), 0.30 * L),  # chest (fwd, lat, up)
        (85.0 * s, max(0.34 * float(shoulder_w), 100.0 * s), 0.22 * L),   # waist, thinner
        (100.0 * s, hip_half + 0.95 * 72.0 * s, 0.24 * L),                 # pelvis
    ]
    # head: an ellipsoid around the head-top joint, on a neck capsule
    head_vec = P["head_top"] - P["thorax"]
    head_len = float(torch.linalg.vector_norm(head_vec, dim=-1).median())
    head_up = _unit(head_vec)
    head_frame = _frame_from(head_up, facing)
    head_r_up = 0.40 * head_len
    # hair: the head's top lies 10 mm (times scale) above the head-top joint
    head_centre = P["head_top"] - (head_r_up - 10.0 * s) * head_up
    radii.append((0.36 * head_len, 0.31 * head_len, head_r_up))
    ell_centre = torch.stack((chest_centre, waist_centre, pelvis_centre, head_centre), dim=1)
    ell_frame = torch.stack((chest_frame, waist_frame, pelvis_frame, head_frame), dim=1)
    ell_tex = torch.stack((P["pelvis"], P["pelvis"], P["pelvis"], head_centre), dim=1)
    ell_radii = j.new_tensor(radii)

    heel, toe = foot_points(motion, s)
    a_list, b_list = [], []
    for name, spec, _, _ in _CAPSULES:
        if isinstance(spec, tuple):
            a, b = P[spec[0]], P[spec[1]]
        elif spec == "neck":
            a, b = P["thorax"] - 0.04 * L * up_torso, head_centre - 0.3 * head_r_up * head_up
        elif spec in ("l_hand", "r_hand"):
            side = spec[0]
            d = _unit(P[f"{side}_wrist"] - P[f"{side}_elbow"])
            a = P[f"{side}_wrist"] + 25.0 * s * d
            b = P[f"{side}_wrist"] + 120.0 * s * d
        else:  # feet: heel -> toe, lifted by the radius along the foot's up direction
            k = 0 if spec == "l_foot" else 1
            h_, t_ = heel[:, k], toe[:, k]
            along = _unit(t_ - h_)
            ankle = P[f"{spec[0]}_ankle"]
            up = ankle - h_
            up = _unit(up - (up * along).sum(-1, keepdim=True) * along)
            r = 38.0 * s
            a, b = h_ + r * up + 0.6 * r * along, t_ + r * up - 0.6 * r * along
        a_list.append(a)
        b_list.append(b)
    cap_a = torch.stack(a_list, dim=1)
    cap_b = torch.stack(b_list, dim=1)
    cap_frame = _frame_from(cap_b - cap_a, facing[:, None].expand_as(cap_a))
    long_int = dict(dtype=torch.int64, device=j.device)
    return BodyPrimitives(
        capsule_a=cap_a, capsule_b=cap_b,
        capsule_radius=j.new_tensor([c[2] * s for c in _CAPSULES]),
        capsule_frame=cap_frame,
        capsule_material=torch.tensor([c[3] for c in _CAPSULES], **long_int),
        ellipsoid_centre=ell_centre, ellipsoid_frame=ell_frame, ellipsoid_radii=ell_radii,
        ellipsoid_tex_origin=ell_tex,
        ellipsoid_material=torch.tensor(_ELLIPSOID_MATERIALS, **long_int),
        scale=s,
    )
