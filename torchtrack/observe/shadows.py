"""Which of the pixels a shadow test removed are shadows on the floor: a multi-view check.

A per-pixel shadow test (darker than the background, with its hue kept) cannot tell a cast
shadow from skin, wood-coloured clothes or hair in front of a similar background: it removes
forearms and hands along with the shadows. A cast shadow lies on the floor, so the calibrated
views can tell them apart. Each pixel the test removed is back-projected to the floor plane
(world ``z = floor_z_mm``; the world z axis points up); a shadow on the floor there is seen as
changed (a shadow, or the person in front of it) by every other view that sees that floor point,
while a limb in front of the floor hides a floor point that the other views mostly see unchanged.
Only the pixels whose floor point every other view seeing it shows changed (and at least one
does) stay shadows; the others are foreground.

Measured on the rendered benchmark's walk (``dm_walk_30hz``, 4 views, every 5th frame, per pixel
before the clean-up, against the true masks): the shadow test alone keeps 61 % of the limbs
narrower than 9 px (recall 0.888, precision 0.997); with this check 91 % (recall 0.954, precision
0.982); without any shadow test recall is the same 0.954 but precision falls to 0.776.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torchtrack.observe.morphology import dilate

__all__ = ["FloorShadows", "floor_shadows"]


def floor_shadows(removed: Tensor, changed: Tensor, cameras, floor_z_mm: float = 0.0,
                  tolerance_px: int = 1) -> Tensor:
    """The pixels of ``removed`` that are shadows on the floor (see the module docstring).

    Args:
        removed: [V, 1, H, W] bool: pixels a shadow test took out of the foreground.
        changed: [V, 1, H, W] bool: pixels that differ from the background, the shadow test off
            (``removed`` is a subset).
        cameras: the V views' :class:`~torchtrack.cameras.Cameras` (image size H x W).
        floor_z_mm: height of the floor plane (world z, mm).
        tolerance_px: a floor point counts as changed in another view where ``changed`` holds
            within this many pixels of it (the shadow's outline differs by a pixel or so between
            views: calibration, rounding).

    Returns:
        [V, 1, H, W] bool on ``removed``'s device: True on the pixels of ``removed`` whose ray
        meets the floor in front of the camera at a point that at least one other view sees and
        every other view that sees it shows changed.
    """
    if removed.ndim != 4 or removed.shape[1] != 1 or changed.shape != removed.shape:
        raise ValueError(f"floor_shadows: expected removed and changed [V, 1, H, W] alike, got "
                         f"{list(removed.shape)} and {list(changed.shape)}")
    V, _, H, W = removed.shape
    if cameras.num_views != V:
        raise ValueError(f"floor_shadows: {V} views of masks but {cameras.num_views} cameras")
    out = torch.zeros_like(removed)
    view_of, pixel = removed.flatten(1).nonzero(as_tuple=True)     # [P] each, by view
    if pixel.numel() == 0:
        return out
    counts = torch.bincount(view_of, minlength=V)                   # [V]
    M = int(counts.max())
    rank = torch.arange(pixel.numel(), device=pixel.device) - (torch.cumsum(counts, 0) - counts)[view_of]
    # the removed pixels of every view, padded to M a view: [V, M] flat indices
    order = torch.zeros(V, M, dtype=torch.long, device=pixel.device)
    order[view_of, rank] = pixel
    valid = torch.arange(M, device=pixel.device)[None] < counts[:, None]            # [V, M]
    rows, cols = order // W, order % W
    uv = torch.stack((cols, rows), dim=-1).to(cameras.dtype).to(cameras.device)     # [V, M, 2]
    origins, directions = cameras.rays(uv)                                          # [V, M, 3]
    dz = directions[..., 2]
    depth = (floor_z_mm - origins[..., 2]) / torch.where(dz.abs() > 1e-9, dz, torch.full_like(dz, 1e-9))
    on_floor = (depth > 0) & valid.to(depth.device)                                  # [V, M]
    points = origins + depth[..., None] * directions                                # [V, M, 3]
    seen = cameras.project(points)                  # uv [U, V, M, 2], inside [U, V, M]: view u sees v's points
    u_px = seen.uv[..., 0].round().long().clamp(0, W - 1)
    v_px = seen.uv[..., 1].round().long().clamp(0, H - 1)
    views = torch.arange(V, device=u_px.device)
    flat = (views[:, None, None] * H + v_px) * W + u_px                             # [U, V, M]
    near_changed = dilate(changed, 2 * int(tolerance_px) + 1) if tolerance_px > 0 else changed
    shows_changed = near_changed.to(u_px.device).flatten()[flat]                    # [U, V, M]
    other = views[:, None, None] != views[None, :, None]                            # [U, V, 1]
    sees = seen.inside & other
    confirmed = on_floor & (sees.sum(0) >= 1) & (~sees | shows_changed).all(0)      # [V, M]
    out.view(V, -1)[view_of, pixel] = confirmed[view_of.to(confirmed.device), rank.to(confirmed.device)].to(out.device)
    return out


@dataclass(frozen=True)
class FloorShadows:
    """The floor-shadow check of a calibrated rig, for the background models' ``foreground``.

    Attributes:
        cameras: the rig's :class:`~torchtrack.cameras.Cameras`.
        floor_z_mm: height of the floor plane (world z, mm; z points up).
    """

    cameras: object
    floor_z_mm: float = 0.0

    def shadows(self, removed: Tensor, changed: Tensor) -> Tensor:
        """[V, 1, H, W] bool: the pixels of ``removed`` that are floor shadows (:func:`floor_shadows`)."""
        return floor_shadows(removed, changed, self.cameras, self.floor_z_mm)

    def keep(self, shadow_free: Tensor, changed: Tensor) -> Tensor:
        """The foreground with only the floor shadows removed: [V, 1, H, W] bool from the
        shadow test's result ``shadow_free`` and the test-free ``changed`` (both bool)."""
        removed = changed & ~shadow_free
        return changed & ~self.shadows(removed, changed)
