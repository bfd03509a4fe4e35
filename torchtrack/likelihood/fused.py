"""The likelihood's sums without materialising the sample set.

Each function computes, per particle, the sum of the per-sample errors and the number of
in-image samples, from the trapezoids and the slot layout of :mod:`.samples`; the sample
positions are computed with exactly the same floating-point operations as
:func:`.samples.sample_points`, so results are identical. The ``*_core`` functions hold all
per-sample work in plain tensor expressions with no data-dependent shapes, so that
``torch.compile`` can fuse them into one loop (``PoseCost(compile=True)``).
"""
from __future__ import annotations

import torch

from .samples import _slots, segment_counts


def _flat_index(col: torch.Tensor, row: torch.Tensor, H: int, W: int) -> torch.Tensor:
    V = col.shape[1]
    offset = (torch.arange(V, device=col.device) * (H * W)).view(1, V, 1)
    return row.clamp(0, H - 1).long() * W + col.clamp(0, W - 1).long() + offset


def edge_core(start, delta, n, side, k, maps, H: int, W: int):
    """Edge sums. start, delta: [N, V, G, 2]; n: [N, V, G]; side, k: [Pe]; maps: [V*H*W].

    Returns ([N] sum of (1 - E)^2 over in-image samples, [N] their count).
    """
    n_s = n[:, :, side]
    frac = k.to(start.dtype) / n_s
    u = start[:, :, side, 0] + frac * delta[:, :, side, 0]
    v = start[:, :, side, 1] + frac * delta[:, :, side, 1]
    col = torch.trunc(u + 0.5)
    row = torch.trunc(v + 0.5)
    inside = (k <= n_s) & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    err = (1.0 - maps[_flat_index(col, row, H, W)]) ** 2
    w = inside.to(start.dtype)
    return (err * w).sum((1, 2)), w.sum((1, 2))


def silhouette_core(p0, p1, p2, p3, n1, n2, cone, i, k, maps, H: int, W: int):
    """Silhouette sums. p*: [N, V, L, 2]; n1, n2: [N, V, L]; cone, i, k: [Ps]; maps: [V*H*W].

    Returns ([N] sum of (1 - F) over in-image samples, [N] their count).
    """
    n1_s, n2_s = n1[:, :, cone], n2[:, :, cone]
    fi = (i.to(p0.dtype) / n1_s).unsqueeze(-1)
    fk = (k.to(p0.dtype) / n2_s).unsqueeze(-1)
    q0, q1, q2, q3 = p0[:, :, cone], p1[:, :, cone], p2[:, :, cone], p3[:, :, cone]
    a = q0 + fi * (q1 - q0)
    b = q3 + fi * (q2 - q3)
    uv = a + fk * (b - a)
    col = torch.trunc(uv[..., 0] + 0.5)
    row = torch.trunc(uv[..., 1] + 0.5)
    inside = (i <= n1_s) & (k < n2_s) & (col >= 0) & (col < W) & (row >= 0) & (row < H)
    err = 1.0 - maps[_flat_index(col, row, H, W)]
    w = inside.to(p0.dtype)
    return (err * w).sum((1, 2)), w.sum((1, 2))


def edge_sums(traps, maps, H: int, W: int, step: float = 5.0, min_segments: int = 4, core=edge_core):
    """[N, V, L, 4, 2] trapezoids, [V*H*W] edge map -> ([N] error sum, [N] count)."""
    N, V, L = traps.shape[:3]
    start = traps[..., (0, 2), :].reshape(N, V, L * 2, 2)
    delta = traps[..., (1, 3), :].reshape(N, V, L * 2, 2) - start
    n = segment_counts(torch.linalg.vector_norm(delta, dim=-1), step, min_segments)
    side, k = _slots(n.reshape(-1, L * 2).amax(0).long() + 1)
    return core(start, delta, n, side, k, maps, H, W)


def silhouette_sums(traps, maps, H: int, W: int, step: float = 10.0, min_segments: int = 4,
                    core=silhouette_core):
    """[N, V, L, 4, 2] trapezoids, [V*H*W] foreground -> ([N] error sum, [N] count)."""
    L = traps.shape[2]
    p0, p1, p2, p3 = traps.unbind(-2)
    m = 0.5 * (p0 + p1) - 0.5 * (p3 + p2)
    n1 = segment_counts(torch.linalg.vector_norm(p1 - p0, dim=-1), step, min_segments)
    n2 = segment_counts(torch.linalg.vector_norm(m, dim=-1), step, min_segments)
    rows = n1.reshape(-1, L).amax(0).long() + 1
    cols = n2.reshape(-1, L).amax(0).long()
    cone, flat = _slots(rows * cols)
    i = flat // cols[cone]
    k = flat % cols[cone]
    return core(p0, p1, p2, p3, n1, n2, cone, i, k, maps, H, W)
