"""The recovery experiment's disturbance: one limb of an estimate thrown a given distance off."""
from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass, replace

import torch

from torchtrack.body.dofs import HPSO_GROUPS


@dataclass(frozen=True)
class ThrownLimb:
    """A disturbed pose.

    Attributes:
        pose: [31] the disturbed pose (inside the bounds).
        delta: [31] ``pose - original`` (zero outside the limb's DOFs).
        displacement_mm: the largest joint displacement it causes.
    """

    pose: torch.Tensor
    delta: torch.Tensor
    displacement_mm: float


def limb_dofs(limb: str) -> tuple[int, ...]:
    """The pose indices of an HPSO group (``right_upper_arm`` -> (20, 21, 22, 23))."""
    for g in HPSO_GROUPS:
        if g.name == limb:
            return tuple(g.indices)
    raise ValueError(f"unknown limb {limb!r}; valid: {[g.name for g in HPSO_GROUPS[2:]]}")


def throw_limb(model, pose: torch.Tensor, limb: str, offset_mm: float, lower: torch.Tensor,
               upper: torch.Tensor, samples: int = 64) -> ThrownLimb:
    """Turn every DOF of ``limb`` by the same angle s (either sign) until a joint moves ``offset_mm``.

    The smallest s (on a grid of ``samples`` angles in (0, pi] per sign, linearly interpolated)
    whose largest joint displacement reaches ``offset_mm``; where none does, the largest reached.

    Args:
        model: the :class:`~torchtrack.body.BodyModel` (pose [N, 31] -> joints [N, 15, 3] mm).
        pose: [31] the estimate.
        limb: an HPSO group name of a limb, e.g. ``right_upper_arm``.
        offset_mm: the wanted displacement (> 0).
        lower, upper: [31] the search limits (the disturbed pose is clamped into them).
    Returns:
        :class:`ThrownLimb`.
    """
    if pose.shape != (31,):
        raise ValueError(f"expected pose [31], got {list(pose.shape)}")
    if not offset_mm > 0:
        raise ValueError(f"expected offset_mm > 0, got {offset_mm}")
    idx = list(limb_dofs(limb))
    direction = torch.zeros_like(pose)
    direction[idx] = 1.0
    s = torch.linspace(0, torch.pi, samples + 1, dtype=pose.dtype, device=pose.device)   # [S]
    signed = torch.cat([s, -s])                                                          # [2S]
    cand = torch.maximum(torch.minimum(pose + signed[:, None] * direction, upper), lower)  # [2S, 31]
    with torch.no_grad():
        joints = model(torch.cat([pose[None], cand])).joints                             # [1+2S, 15, 3]
    disp = (joints[1:] - joints[:1]).norm(dim=-1).amax(dim=-1).view(2, samples + 1)      # [2, S]
    reach = disp >= offset_mm
    best = None
    for sign in range(2):
        hit = torch.nonzero(reach[sign]).flatten()
        if hit.numel():
            k = int(hit[0])
            d0, d1 = float(disp[sign, k - 1]), float(disp[sign, k])
            frac = (offset_mm - d0) / max(d1 - d0, 1e-9)
            angle = float(s[k - 1] + frac * (s[k] - s[k - 1]))
            if best is None or angle < best[0]:
                best = (angle, 1.0 if sign == 0 else -1.0)
    if best is None:
        flat = int(disp.flatten().argmax())
        best = (float(s[flat % (samples + 1)]), 1.0 if flat <= samples else -1.0)
    thrown = torch.maximum(torch.minimum(pose + best[1] * best[0] * direction, upper), lower)
    with torch.no_grad():
        j = model(torch.stack([pose, thrown])).joints
    return ThrownLimb(thrown, thrown - pose, float((j[1] - j[0]).norm(dim=-1).max()))


def shift_state(state, delta: torch.Tensor):
    """A filter's carried particle cloud moved by ``delta`` [31] (clamped); others unchanged.

    A PF/APF carries its weighted cloud from frame to frame, so throwing only the point
    estimate off would not disturb it; the cloud is moved with it.
    """
    if state is None or not is_dataclass(state):
        return state
    names = {f.name for f in fields(state)}
    if "particles" not in names or "bounds" not in names or "weights" not in names:
        return state
    moved = state.particles + delta.to(state.particles)
    return replace(state, particles=state.bounds.clamp(moved))
