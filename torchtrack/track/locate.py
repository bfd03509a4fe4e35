"""Where is the person? A coarse visual hull from the foreground of all views."""
from __future__ import annotations

from dataclasses import dataclass

import torch

from torchtrack.cameras import Cameras


@dataclass(frozen=True)
class PersonLocation:
    """The person's rough 3D extent, world mm.

    Attributes:
        found: whether a hull seen by at least ``min_views`` views was found.
        centre: [3] centroid of the occupied voxels.
        bottom: lowest occupied z; top: highest occupied z.
        voxels: number of occupied voxels.
        views: views with enough foreground.
        points: [M, 3] the person's occupied voxels' centres (None where nothing was found).
        others: [M', 3] the occupied voxels of the hull's other parts (other people, clutter),
            empty where there are none (None where nothing was found).
    """

    found: bool
    centre: torch.Tensor
    bottom: float
    top: float
    voxels: int
    views: int
    points: torch.Tensor | None = None
    others: torch.Tensor | None = None


def _ray_centre(foreground: torch.Tensor, cameras: Cameras, seen: torch.Tensor) -> torch.Tensor:
    """Least-squares meeting point [3] of the rays through each seen view's foreground centroid."""
    V, _, H, W = foreground.shape
    fg = foreground[:, 0]
    ys = torch.arange(H, dtype=fg.dtype, device=fg.device)
    xs = torch.arange(W, dtype=fg.dtype, device=fg.device)
    mass = fg.sum((1, 2)).clamp(min=1e-9)
    u = (fg.sum(1) * xs).sum(1) / mass
    v = (fg.sum(2) * ys).sum(1) / mass
    uv = torch.stack([u, v], -1)[:, None].to(cameras.dtype)            # [V, 1, 2]
    origin, direction = cameras.rays(uv)
    o, d = origin[:, 0], direction[:, 0]                                # [V, 3]
    w = seen.to(o.dtype)
    eye = torch.eye(3, dtype=o.dtype, device=o.device)
    proj = eye - d[:, :, None] * d[:, None, :]                          # [V, 3, 3]
    A = (w[:, None, None] * proj).sum(0)
    b = (w[:, None, None] * proj @ o[:, :, None]).sum(0)
    return torch.linalg.solve(A + 1e-9 * eye, b)[:, 0]


def scene_centre(cameras: Cameras, height_mm: float = 900.0) -> torch.Tensor:
    """[3] world mm where to look for the person first: :meth:`Cameras.scene_centre` (the point
    nearest all optical axes), its height replaced by ``height_mm`` (a standing person's pelvis)
    when the axes meet below the floor or far above a person."""
    point = cameras.scene_centre()
    if not -200.0 <= float(point[2]) <= 2200.0:
        point = torch.stack([point[0], point[1], point.new_tensor(height_mm)])
    return point


def _nearest_component(occupied: torch.Tensor, shape: tuple[int, int, int], grid: torch.Tensor,
                       near: torch.Tensor, rank: int = 0) -> torch.Tensor | None:
    """[P] bool: the 26-connected voxel component of ``occupied`` nearest ``near`` (x, y), or the
    ``rank``-th nearest (0: the nearest); None where there are not that many. Components under a
    fifth of the largest one's voxels (phantoms where the views' silhouettes happen to meet) are
    not counted."""
    import numpy as np
    from scipy import ndimage

    labels, count = ndimage.label(occupied.reshape(shape).cpu().numpy(), structure=np.ones((3, 3, 3)))
    if count <= 1 and rank == 0:
        return occupied
    labels = torch.from_numpy(labels.reshape(-1)).to(occupied.device)
    d = (grid[:, :2] - near[:2]).norm(dim=1)
    sizes = torch.bincount(labels, minlength=count + 1)
    big = max(int(sizes[1:].max()), 4)
    found = []
    for k in range(1, count + 1):
        members = labels == k
        if int(sizes[k]) >= max(4, big // 5):    # a person, not a small phantom of the hull
            found.append((float(d[members].min()), k))
    found.sort()
    if rank >= len(found):
        return None
    return labels == found[rank][1]


def locate_person(foreground: torch.Tensor, cameras: Cameras, *, threshold: float = 0.5,
                  min_pixels: int = 100, min_views: int = 2, voxel_mm: float = 50.0,
                  half_extent_mm: float = 1200.0, z_range_mm: tuple[float, float] = (-300.0, 2500.0),
                  misses: int = 0, near: torch.Tensor | None = None, rank: int = 0) -> PersonLocation:
    """A coarse visual hull around the rays' meeting point.

    The rays through the foreground centroids of the views meet near the person; a voxel grid
    of ``voxel_mm`` around that point (``half_extent_mm`` in x and y, ``z_range_mm`` in z) keeps
    the voxels that project into the foreground of every view that sees them (up to
    ``misses`` exceptions), which gives the person's centroid and vertical extent.

    With ``near`` ([3] world mm, e.g. :func:`scene_centre` or the person's last position), the
    grid is centred there instead, and of the hull's connected parts the one nearest ``near``
    is the person (with ``rank`` = N > 0: the N-th nearest, to choose another person): another
    person or a bystander elsewhere in the grid is left out.

    Args:
        foreground: [V, 1, H, W] in [0, 1].
        cameras: the V cameras.
    Returns:
        :class:`PersonLocation` (``found`` False when fewer than ``min_views`` views have
        ``min_pixels`` foreground pixels or no voxel survives).
    """
    V, _, H, W = foreground.shape
    fg = (foreground > threshold)
    counts = fg.flatten(1).sum(1)
    seen = counts >= min_pixels
    dtype, device = cameras.dtype, cameras.device
    empty = PersonLocation(False, torch.zeros(3, dtype=dtype, device=device), 0.0, 0.0, 0, int(seen.sum()))
    if int(seen.sum()) < min_views:
        return empty
    centre = _ray_centre(foreground.to(dtype), cameras, seen) if near is None else \
        torch.as_tensor(near, dtype=dtype, device=device)
    xy = torch.arange(-half_extent_mm, half_extent_mm + 1e-6, voxel_mm, dtype=dtype, device=device)
    zs = torch.arange(z_range_mm[0], z_range_mm[1] + 1e-6, voxel_mm, dtype=dtype, device=device)
    gx, gy, gz = torch.meshgrid(xy + centre[0], xy + centre[1], zs, indexing="ij")
    grid = torch.stack([gx, gy, gz], -1).reshape(1, -1, 3)              # [1, P, 3]
    proj = cameras.project(grid)
    col = torch.trunc(proj.uv[..., 0] + 0.5).long().clamp(0, W - 1)
    row = torch.trunc(proj.uv[..., 1] + 0.5).long().clamp(0, H - 1)
    hit = fg[:, 0][torch.arange(V, device=device)[:, None, None], row, col]   # [V, 1, P]
    visible = proj.inside & seen[:, None, None]
    miss = (visible & ~hit).sum(0)[0]
    n_visible = visible.sum(0)[0]
    occupied = (miss <= misses) & (n_visible >= min_views)
    if not bool(occupied.any()):
        return empty
    everything = occupied
    if near is not None:
        occupied = _nearest_component(occupied, (len(xy), len(xy), len(zs)), grid[0], centre, rank)
        if occupied is None:
            return empty
    pts = grid[0][occupied]
    others = grid[0][everything & ~occupied]
    return PersonLocation(True, pts.mean(0), float(pts[:, 2].min()), float(pts[:, 2].max()),
                          int(occupied.sum()), int(seen.sum()), pts, others)
