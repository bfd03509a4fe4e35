"""Sample points of the framework's likelihood, generated apart from the cost.

For every cone's image trapezoid (p0, p1, p2, p3; see :mod:`.trapezoids`), as the framework's
``ImageMeasurements``:

- **edge samples** along the two long sides p0 -> p1 and p2 -> p3: each side gets n + 1 points
  at fractions k / n, k = 0..n, with n = max(int(|side| / step + 0.5), min_segments)
  (step 5 px, at least 4 segments a side, both ends included);
- **silhouette samples** on a grid inside: n1 = max(int(|p1 - p0| / step + 0.5), 4) and
  n2 = max(int(|m| / step + 0.5), 4) with m the midpoint of p0p1 minus the midpoint of p3p2;
  row i = 0..n1 runs from a = p0 + (i / n1)(p1 - p0) to b = p3 + (i / n1)(p2 - p3), with
  points a + (k / n2)(b - a), k = 0..n2 - 1 (side p3p2 itself is excluded); step 10 px.

The counts vary per trapezoid, so the points are laid out in fixed-size tensors: each cone gets
as many slots as its largest count over the batch, and a validity mask marks the slots in use.
The result has exactly the framework's points, in number and position.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class SampleSet:
    """Sample points of N poses in V views.

    Attributes:
        edge_uv: [N, V, Pe, 2] edge sample pixels (u, v).
        edge_valid: [N, V, Pe] bool, slot in use (before the in-image test).
        sil_uv: [N, V, Ps, 2] silhouette sample pixels.
        sil_valid: [N, V, Ps] bool.
        edge_cone: [Pe] long, cone of each edge slot; sil_cone: [Ps] long.
    """

    edge_uv: torch.Tensor
    edge_valid: torch.Tensor
    sil_uv: torch.Tensor
    sil_valid: torch.Tensor
    edge_cone: torch.Tensor
    sil_cone: torch.Tensor


#: Segment counts are capped at this many segments (a guard for degenerate projections: a cone
#: crossing a camera's image plane projects to sides of millions of pixels). Far above any side
#: that lies in a real image (a 5 px step covers 20 000 px), so framework counts are unchanged.
MAX_SEGMENTS = 4096


def segment_counts(length: torch.Tensor, step: float, minimum: int) -> torch.Tensor:
    """The framework's ``max(int(length / step + 0.5), minimum)`` for lengths >= 0 (same dtype),
    capped at :data:`MAX_SEGMENTS` (non-finite lengths count as ``minimum``)."""
    n = torch.clamp(torch.floor(length / step + 0.5), min=minimum, max=MAX_SEGMENTS)
    return torch.nan_to_num(n, nan=float(minimum))


def _slots(counts: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat slot layout for per-group maxima.

    Args:
        counts: [G] long, slots needed per group.
    Returns:
        (group [S], k [S]): the group of each slot and its index inside the group.
    """
    group = torch.repeat_interleave(torch.arange(counts.numel(), device=counts.device), counts)
    start = torch.cumsum(counts, 0) - counts
    k = torch.arange(group.numel(), device=counts.device) - start[group]
    return group, k


def edge_samples(traps: torch.Tensor, step: float = 5.0, min_segments: int = 4):
    """Edge sample points along the two long sides of every trapezoid.

    Args:
        traps: [N, V, L, 4, 2] trapezoid corners.
    Returns:
        (uv [N, V, Pe, 2], valid [N, V, Pe], cone [Pe]).
    """
    N, V, L = traps.shape[:3]
    start = traps[..., (0, 2), :]                                     # [N, V, L, 2, 2] p0, p2
    end = traps[..., (1, 3), :]                                       # p1, p3
    delta = end - start
    n = segment_counts(torch.linalg.vector_norm(delta, dim=-1), step, min_segments)  # [N, V, L, 2]
    per_side = n.reshape(-1, L * 2).amax(0).long() + 1                # [L*2] slots per side
    side, k = _slots(per_side)
    n_s = n.reshape(N, V, L * 2)[:, :, side]                          # [N, V, Pe]
    frac = k.to(traps.dtype) / n_s
    uv = (start.reshape(N, V, L * 2, 2)[:, :, side]
          + frac.unsqueeze(-1) * delta.reshape(N, V, L * 2, 2)[:, :, side])
    return uv, k <= n_s, side // 2


def silhouette_samples(traps: torch.Tensor, step: float = 10.0, min_segments: int = 4):
    """Silhouette sample grid inside every trapezoid.

    Args:
        traps: [N, V, L, 4, 2] trapezoid corners.
    Returns:
        (uv [N, V, Ps, 2], valid [N, V, Ps], cone [Ps]).
    """
    N, V, L = traps.shape[:3]
    p0, p1, p2, p3 = traps.unbind(-2)                                 # [N, V, L, 2] each
    m = 0.5 * (p0 + p1) - 0.5 * (p3 + p2)
    n1 = segment_counts(torch.linalg.vector_norm(p1 - p0, dim=-1), step, min_segments)
    n2 = segment_counts(torch.linalg.vector_norm(m, dim=-1), step, min_segments)
    rows = n1.reshape(-1, L).amax(0).long() + 1                       # [L]
    cols = n2.reshape(-1, L).amax(0).long()                           # [L]
    cone, flat = _slots(rows * cols)
    i = flat // cols[cone]
    k = flat % cols[cone]
    n1_s, n2_s = n1[:, :, cone], n2[:, :, cone]                       # [N, V, Ps]
    fi = i.to(traps.dtype) / n1_s
    fk = k.to(traps.dtype) / n2_s
    p0c, p1c, p2c, p3c = (p[:, :, cone] for p in (p0, p1, p2, p3))
    a = p0c + fi.unsqueeze(-1) * (p1c - p0c)
    b = p3c + fi.unsqueeze(-1) * (p2c - p3c)
    uv = a + fk.unsqueeze(-1) * (b - a)
    valid = (i <= n1_s) & (k < n2_s)
    return uv, valid, cone


def sample_points(traps: torch.Tensor, edge_step: float = 5.0, silhouette_step: float = 10.0,
                  min_segments: int = 4) -> SampleSet:
    """Both sample sets of the framework's likelihood.

    Args:
        traps: [N, V, L, 4, 2] trapezoid corners (from :func:`cone_trapezoids`).
    Returns:
        :class:`SampleSet`.
    """
    e_uv, e_valid, e_cone = edge_samples(traps, edge_step, min_segments)
    s_uv, s_valid, s_cone = silhouette_samples(traps, silhouette_step, min_segments)
    return SampleSet(e_uv, e_valid, s_uv, s_valid, e_cone, s_cone)


def foreground_points(foreground: torch.Tensor, count: int, threshold: float = 0.5):
    """A regular subsample of each view's foreground pixels.

    Args:
        foreground: [V, H, W] in [0, 1].
        count: M points per view.
    Returns:
        (points [V, M, 2] pixel (u, v), valid [V, M] bool; views with fewer foreground pixels
        than M repeat some, views with none are all invalid).
    """
    V, H, W = foreground.shape
    flat = foreground.reshape(V, -1) > threshold
    n = flat.sum(1)                                                      # [V]
    order = torch.argsort((~flat).to(torch.uint8), dim=1, stable=True)   # foreground first
    pos = (torch.arange(count, device=foreground.device, dtype=torch.float64) + 0.5) / count
    pick = (pos[None] * n[:, None].double()).long().clamp(max=H * W - 1)   # [V, M]
    idx = order.gather(1, pick)
    uv = torch.stack([idx % W, idx // W], -1).to(foreground.dtype)
    return uv, (n > 0)[:, None].expand(V, count)


def lookup_nearest(maps: torch.Tensor, uv: torch.Tensor, valid: torch.Tensor):
    """The framework's pixel read ``map[int(v + 0.5), int(u + 0.5)]``.

    Args:
        maps: [V, H, W] values.
        uv: [N, V, P, 2] pixels; valid: [N, V, P] bool.
    Returns:
        (values [N, V, P], inside [N, V, P] bool: valid and on the image).
    """
    V, H, W = maps.shape
    col = torch.trunc(uv[..., 0] + 0.5)
    row = torch.trunc(uv[..., 1] + 0.5)
    inside = valid & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    offset = torch.arange(V, device=maps.device).mul_(H * W).view(1, V, 1)
    index = (row.clamp(0, H - 1).long() * W + col.clamp(0, W - 1).long()) + offset
    return maps.reshape(-1)[index], inside


def lookup_bilinear(maps: torch.Tensor, uv: torch.Tensor, valid: torch.Tensor):
    """Bilinear reads of the maps (smooth mode); same signature as :func:`lookup_nearest`."""
    V, H, W = maps.shape
    N, _, P, _ = uv.shape
    inside = valid & (uv[..., 0] > -0.5) & (uv[..., 0] < W - 0.5) & (uv[..., 1] > -0.5) & (uv[..., 1] < H - 0.5)
    scale = uv.new_tensor([2.0 / max(W - 1, 1), 2.0 / max(H - 1, 1)])
    grid = (uv * scale - 1.0).transpose(0, 1)                         # [V, N, P, 2]
    values = torch.nn.functional.grid_sample(maps.unsqueeze(1).to(uv.dtype), grid, mode="bilinear",
                                             padding_mode="border", align_corners=True)
    return values[:, 0].transpose(0, 1), inside                       # [N, V, P]


def pooled_mean(err: torch.Tensor, inside: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sum of err over inside samples / their count, per particle; 1 where none is inside."""
    w = inside.to(err.dtype)
    count = w.flatten(1).sum(1)
    total = (err * w).flatten(1).sum(1)
    return torch.where(count > 0, total / count.clamp(min=1), torch.ones_like(total)), count.long()
