"""The likelihood's sums without materialising the sample set.

Each function computes, per particle, the sum of the per-sample errors and the number of
in-image samples from the trapezoids and the slot layout of :mod:`.samples`, with the
framework's sample positions and pixel rounding. Two devices keep the per-sample work small:

- the slots form dense grids ([N, V, sides, K] edge samples, [N, V, L, I, K] silhouette
  samples, K and I the largest counts of the batch) computed by broadcasting, with no gathers;
- the maps are padded into *error* maps (``(1 - E)^2`` and ``1 - F``) next to a *count* map
  (1 on the image, 0 on the padding): a sample off the image, or a slot not in use, reads the
  padding and adds nothing to either sum, so there is no per-sample bounds test.

The ``*_core`` functions hold all per-sample work in plain tensor expressions with no
data-dependent shapes, so ``torch.compile`` can fuse them (``PoseCost(compile=True)``).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from .samples import segment_counts


@dataclass(frozen=True)
class ErrorMaps:
    """Per-pixel error and count of one observation, padded.

    Attributes:
        table: [V * Hp * Wp, 2] (error, count) per padded pixel, flattened over views.
        height, width: the image size H, W; pad: the padding on each side (pixels).
        dead: flat index of a padding pixel (error 0, count 0) for unused slots.
    """

    table: torch.Tensor
    height: int
    width: int
    pad: int

    @property
    def padded(self) -> tuple[int, int]:
        return self.height + 2 * self.pad, self.width + 2 * self.pad


def error_maps(errors: torch.Tensor, pad: int = 2) -> ErrorMaps:
    """[V, H, W] per-pixel errors -> padded (error, count) table.

    The padding is 2 px: pixel reads are clamped into the padded frame, and any sample off the
    image (column or row outside 0..W-1 / 0..H-1, after the framework's rounding) lands on a
    padding pixel, which counts nothing.
    """
    V, H, W = errors.shape
    err = torch.nn.functional.pad(errors, (pad, pad, pad, pad))
    cnt = torch.nn.functional.pad(torch.ones_like(errors), (pad, pad, pad, pad))
    return ErrorMaps(torch.stack([err, cnt], -1).reshape(-1, 2), H, W, pad)


def _read(maps: ErrorMaps, u: torch.Tensor, v: torch.Tensor, use: torch.Tensor) -> torch.Tensor:
    """Sum over (V, S) of the (error, count) pairs read at ``map[int(v + 0.5), int(u + 0.5)]``.

    Args:
        u, v: [N, V, S] pixel coordinates; use: [N, V, S] bool, slot in use.
    Returns:
        [N, 2] (error sum, count).
    """
    Hp, Wp = maps.padded
    p = maps.pad
    # int() truncates toward zero, as the framework's C cast; then into the padded frame
    col = torch.clamp((u + 0.5).trunc() + p, 0, Wp - 1)
    row = torch.clamp((v + 0.5).trunc() + p, 0, Hp - 1)
    V = u.shape[1]
    if maps.table.shape[0] >= 2 ** 24 and u.dtype != torch.float64:   # beyond float32's integers
        col, row = col.long(), row.long()
    offset = (torch.arange(V, device=u.device) * (Hp * Wp)).view(1, V, 1).to(col.dtype)
    flat = row * Wp + col + offset
    flat = torch.where(use, flat, torch.zeros_like(flat))       # index 0 is a padding pixel
    return maps.table[flat.long()].sum((1, 2))


def edge_core(start, delta, n, k, maps: ErrorMaps):
    """Edge sums on a dense [N, V, G, K] slot grid (K = the largest count over the batch).

    Args:
        start, delta: [N, V, G, 2] per side (G = 2 L sides: p0 -> p1 and p2 -> p3).
        n: [N, V, G] segments per side; k: [K] slot indices 0..K-1.
    Returns:
        [N, 2] (sum of (1 - E)^2, count) over in-image samples.
    """
    frac = k.to(start.dtype) / n[..., None]                           # [N, V, G, K]
    u = start[..., 0, None] + frac * delta[..., 0, None]
    v = start[..., 1, None] + frac * delta[..., 1, None]
    N, V = u.shape[:2]
    use = k <= n[..., None]
    return _read(maps, u.reshape(N, V, -1), v.reshape(N, V, -1), use.reshape(N, V, -1))


def silhouette_core(p0, d1, p3, d2, n1, n2, i, k, maps: ErrorMaps):
    """Silhouette sums on a dense [N, V, L, I, K] slot grid.

    Args:
        p0, d1 = p1 - p0, p3, d2 = p2 - p3: [N, V, L, 2]; n1, n2: [N, V, L] grid counts;
        i: [I] row indices, k: [K] column indices.
    Returns:
        [N, 2] (sum of (1 - F), count) over in-image samples.
    """
    fi = (i.to(p0.dtype) / n1[..., None])[..., None]                  # [N, V, L, I, 1]
    a = p0[..., None, :] + fi * d1[..., None, :]                      # [N, V, L, I, 2] row starts
    b = p3[..., None, :] + fi * d2[..., None, :]                      # row ends
    ab = b - a
    fk = k.to(p0.dtype) / n2[..., None]                               # [N, V, L, K]
    u = a[..., None, 0] + fk[..., None, :] * ab[..., None, 0]         # [N, V, L, I, K]
    v = a[..., None, 1] + fk[..., None, :] * ab[..., None, 1]
    use = (i <= n1[..., None])[..., None] & (k < n2[..., None])[..., None, :]
    N, V = u.shape[:2]
    return _read(maps, u.reshape(N, V, -1), v.reshape(N, V, -1), use.reshape(N, V, -1))


def edge_counts(traps: torch.Tensor, step: float = 5.0, min_segments: int = 4) -> torch.Tensor:
    """[N, V, L, 4, 2] trapezoids -> [N, V, L, 2] segments of the sides p0 -> p1 and p2 -> p3."""
    delta = traps[..., (1, 3), :] - traps[..., (0, 2), :]
    return segment_counts(torch.linalg.vector_norm(delta, dim=-1), step, min_segments)


def silhouette_counts(traps: torch.Tensor, step: float = 10.0, min_segments: int = 4):
    """[N, V, L, 4, 2] trapezoids -> (rows n1 [N, V, L], columns n2 [N, V, L]) of the grid."""
    p0, p1, p2, p3 = traps.unbind(-2)
    m = 0.5 * (p0 + p1) - 0.5 * (p3 + p2)
    n1 = segment_counts(torch.linalg.vector_norm(p1 - p0, dim=-1), step, min_segments)
    n2 = segment_counts(torch.linalg.vector_norm(m, dim=-1), step, min_segments)
    return n1, n2


def edge_inputs(traps: torch.Tensor, counts: torch.Tensor):
    """The arguments (start, delta, n) of :func:`edge_core` from trapezoids and their
    :func:`edge_counts` [N, V, L, 2]."""
    N, V, L = traps.shape[:3]
    start = traps[..., (0, 2), :].reshape(N, V, L * 2, 2)             # p0, p2
    delta = traps[..., (1, 3), :].reshape(N, V, L * 2, 2) - start     # p1 - p0, p3 - p2
    return start, delta, counts.reshape(N, V, L * 2)


def silhouette_inputs(traps: torch.Tensor):
    """The corner arguments (p0, p1 - p0, p3, p2 - p3) of :func:`silhouette_core`."""
    p0, p1, p2, p3 = traps.unbind(-2)
    return p0, p1 - p0, p3, p2 - p3


def edge_sums(traps, maps: ErrorMaps, step: float = 5.0, min_segments: int = 4, core=edge_core):
    """[N, V, L, 4, 2] trapezoids -> [N, 2] (edge error sum, count)."""
    start, delta, n = edge_inputs(traps, edge_counts(traps, step, min_segments))
    k = torch.arange(int(n.max()) + 1, device=traps.device)
    return core(start, delta, n, k, maps)


def silhouette_sums(traps, maps: ErrorMaps, step: float = 10.0, min_segments: int = 4,
                    core=silhouette_core):
    """[N, V, L, 4, 2] trapezoids -> [N, 2] (silhouette error sum, count)."""
    n1, n2 = silhouette_counts(traps, step, min_segments)
    i = torch.arange(int(n1.max()) + 1, device=traps.device)
    k = torch.arange(int(n2.max()), device=traps.device)
    return core(*silhouette_inputs(traps), n1, n2, i, k, maps)
