"""Fitting the cone body model's shape to motion capture (the first step of :mod:`torchtrack.body.fit`).

:func:`fit_body_shape`: the 18 lengths from the mocap's joint distances (medians over frames),
radii from a given table or the default adult scaled to the fitted stature.

Geometry the fits rely on (read off :mod:`torchtrack.body.skeleton`): every model length is
exactly one distance between two evaluation joints in every pose,

==================  ======================================================================
length              joint pair
==================  ======================================================================
0 torso             pelvis - thorax (the thorax lies on the torso axis)
1 / 5 hip offsets   pelvis - l_hip / r_hip (the hips lie on the pelvis's lateral y axis)
2 / 6 thighs        hip - knee;  3 / 7 calves: knee - ankle
9 / 13 clavicles    thorax - shoulder
10 / 14 upper arms  shoulder - elbow;  11 / 15 forearms: elbow - wrist
17 head             thorax - head_top
==================  ======================================================================

(:func:`torchtrack.body.fit.fit_pose` relies on the same table to place the limbs.)
"""
from __future__ import annotations

from typing import Mapping

import torch

from .model import JOINT_NAMES
from .shape import CONE_NAMES, NUM_CONES, NUM_LENGTHS, BodyShape

__all__ = ["estimate_stature", "fit_body_shape", "joint_lengths"]

NUM_JOINTS = len(JOINT_NAMES)
_J = {name: i for i, name in enumerate(JOINT_NAMES)}

#: (length index, joint a, joint b): lengths that are a plain joint-to-joint distance.
_SEGMENTS: tuple[tuple[int, str, str], ...] = (
    (2, "l_hip", "l_knee"), (3, "l_knee", "l_ankle"),
    (6, "r_hip", "r_knee"), (7, "r_knee", "r_ankle"),
    (9, "thorax", "l_shoulder"), (10, "l_shoulder", "l_elbow"), (11, "l_elbow", "l_wrist"),
    (13, "thorax", "r_shoulder"), (14, "r_shoulder", "r_elbow"), (15, "r_elbow", "r_wrist"),
    (17, "thorax", "head_top"),
)
#: Left/right length pairs, averaged by ``symmetric=True``.
_MIRROR_LENGTHS: tuple[tuple[int, int], ...] = ((1, 5), (2, 6), (3, 7), (9, 13), (10, 14), (11, 15))
#: Lengths of the default adult that the stature is estimated from (all used lengths).
_USED = (0, 1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15, 17)
_DEFAULT_STATURE_MM = 1750.0


# ============================================================================ inputs
def _joints_of(motion_or_joints, what: str = "joints", missing: bool = False) -> torch.Tensor:
    """[T, 15, 3] floating tensor from a Motion-like object (``.joints``) or a tensor; with
    ``missing``, NaN (a joint not seen) is allowed."""
    joints = getattr(motion_or_joints, "joints", motion_or_joints)
    if not isinstance(joints, torch.Tensor):
        try:
            joints = torch.as_tensor(joints)
        except (TypeError, ValueError, RuntimeError):
            raise TypeError(f"expected a Motion (with .joints) or {what} [T, 15, 3], "
                            f"got {type(motion_or_joints).__name__}") from None
    if joints.dim() == 2 and tuple(joints.shape) == (NUM_JOINTS, 3):
        joints = joints.unsqueeze(0)
    if joints.dim() != 3 or tuple(joints.shape[1:]) != (NUM_JOINTS, 3):
        raise ValueError(f"expected {what} [T, 15, 3], got {list(joints.shape)}")
    if joints.shape[0] == 0:
        raise ValueError(f"expected {what} [T, 15, 3] with T >= 1, got 0 frames")
    if not joints.is_floating_point():
        raise TypeError(f"expected floating-point {what}, got {joints.dtype}")
    wrong = joints.isinf() if missing else ~torch.isfinite(joints)
    if bool(wrong.any()):
        bad = wrong.flatten(1).any(1).nonzero().flatten()[:5].tolist()
        raise ValueError(f"{what} must be finite; frames {bad} (first ones) are not")
    return joints


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


# ============================================================================ shape
def joint_lengths(joints: torch.Tensor) -> torch.Tensor:
    """Per-frame model lengths measured on joints.

    The hip offsets are the signed distances from the pelvis's foot point on the hip line
    (l_hip - r_hip) to each hip, and the torso is measured from that foot point: the model's
    pelvis lies on its hip line, so this is exact for the model's own joints, and on mocap whose
    pelvis is off the hip line it lets the model reproduce both hips and the thorax.

    Args:
        joints: [T, 15, 3] mm (order :data:`JOINT_NAMES`).
    Returns:
        [T, 18] mm; the unused lengths (4, 8, 12, 16) are 0.
    """
    j = joints
    out = j.new_zeros(j.shape[0], NUM_LENGTHS)
    lhip, rhip, pelvis = j[:, _J["l_hip"]], j[:, _J["r_hip"]], j[:, _J["pelvis"]]
    axis = _unit(lhip - rhip)                                                # [T, 3]
    out[:, 1] = ((lhip - pelvis) * axis).sum(-1)
    out[:, 5] = ((pelvis - rhip) * axis).sum(-1)
    mid = (lhip + rhip) / 2
    foot = mid + ((pelvis - mid) * axis).sum(-1, keepdim=True) * axis            # on the hip line
    out[:, 0] = (j[:, _J["thorax"]] - foot).norm(dim=-1)
    for k, a, b in _SEGMENTS:
        out[:, k] = (j[:, _J[a]] - j[:, _J[b]]).norm(dim=-1)
    return out


def estimate_stature(lengths: torch.Tensor) -> float:
    """Stature (mm) of the default adult whose lengths best match ``lengths`` [18] (least squares)."""
    ref = BodyShape.default(_DEFAULT_STATURE_MM).lengths[list(_USED)]
    got = lengths.to(torch.float64)[list(_USED)]
    return float(_DEFAULT_STATURE_MM * (got * ref).sum() / (ref * ref).sum())


def _radii_table(radii, default_limbs: torch.Tensor) -> torch.Tensor:
    """[10, 4] limbs: the default's with the given radii (dict or [10, 2] / [10, 4] tensor)."""
    limbs = default_limbs.clone()
    if radii is None:
        return limbs
    if isinstance(radii, Mapping):
        unknown = sorted(set(radii) - set(CONE_NAMES))
        if unknown:
            raise ValueError(f"radii: unknown cone names {unknown}; expected names from {CONE_NAMES}")
        for name, value in radii.items():
            v = torch.as_tensor(value, dtype=torch.float64).flatten()
            if v.numel() not in (1, 2):
                raise ValueError(f"radii[{name!r}]: expected one radius or (origin, far end), "
                                 f"got {v.numel()} values")
            limbs[CONE_NAMES.index(name), :2] = v.expand(2)
        return limbs
    table = torch.as_tensor(radii, dtype=torch.float64).cpu()
    if tuple(table.shape) == (NUM_CONES, 2):
        limbs[:, :2] = table
    elif tuple(table.shape) == (NUM_CONES, 4):
        limbs = table.clone()
    else:
        raise ValueError(f"radii: expected a dict by cone name, [10, 2] or [10, 4], got {list(table.shape)}")
    return limbs


def fit_body_shape(motion_or_joints, *, radii=None, stature_scale: bool = True,
                   symmetric: bool = False, where: str = "fit_body_shape") -> BodyShape:
    """The subject's body model from motion capture.

    Lengths are the medians over frames of the joint distances of :func:`joint_lengths` (each
    model length is exactly one such distance, see the module docstring), so a motion generated
    by the model itself gives back its lengths; a frame with a joint missing (NaN) counts for the
    lengths it does measure. Cross-sections: x/y scales are those of
    :meth:`BodyShape.default`; radii come from ``radii`` where given, the rest from the default
    adult, scaled to the fitted stature (:func:`estimate_stature`) when ``stature_scale``.

    Args:
        motion_or_joints: a ``Motion`` (anything with ``.joints``) or joints [T, 15, 3] mm.
        radii: the renderer's body radii: a dict ``{cone name: r or (r_origin, r_far)}``
            (names :data:`CONE_NAMES`; missing cones keep the default), a [10, 2] tensor
            (radius at each cone's origin and far end, mm) or a full [10, 4] limbs table.
        stature_scale: scale the default radii by fitted stature / 1750 mm.
        symmetric: average each left/right length pair.
        where: what the joints are, for the error message.
    Returns:
        :class:`BodyShape` (float64).
    Raises:
        ValueError: a length that no frame measures (``where`` names the joints).
    """
    joints = _joints_of(motion_or_joints, missing=True).to(torch.float64)
    lengths = joint_lengths(joints).nanmedian(dim=0).values.cpu()            # [18]
    if symmetric:                        # the pair's mean, or the one side measured
        for a, b in _MIRROR_LENGTHS:
            lengths[a] = lengths[b] = lengths[[a, b]].nanmean()
    unmeasured = [i for i in range(NUM_LENGTHS) if not bool(torch.isfinite(lengths[i]))]
    if unmeasured:
        raise ValueError(f"{where}: no frame sees both joints of the lengths {unmeasured} to fit a body shape to")
    bad = [name for i, name in enumerate(("torso", "l_hip_offset", "", "", "", "r_hip_offset"))
           if name and lengths[i] <= 0]
    if bad:
        raise ValueError(f"fit_body_shape: {bad} came out <= 0 mm: the pelvis is not between the "
                         f"hips in these joints; check the joint order (expected {JOINT_NAMES})")
    stature = estimate_stature(lengths) if stature_scale else _DEFAULT_STATURE_MM
    limbs = _radii_table(radii, BodyShape.default(stature).limbs)
    return BodyShape(limbs, lengths)

