"""Exact 2D signed distances to convex polygons and discs (negative inside).

All functions broadcast: the leading dimensions of the query points and of the shape
parameters follow the usual PyTorch broadcasting rules, so one call evaluates many
polygons at many pixels without a Python loop.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["convex_polygon_inside_grid", "convex_polygon_sdf", "convex_polygon_sdf_grid", "disc_sdf", "polygon_signed_area"]


def _safe_sqrt(x: Tensor) -> Tensor:
    """sqrt(x) for x >= 0 with a finite derivative at 0 (x is clamped to the dtype's tiny, an
    error below 1e-19), so that branches masked by ``where`` never back-propagate NaN."""
    return x.clamp_min(torch.finfo(x.dtype).tiny).sqrt()


def polygon_signed_area(vertices: Tensor) -> Tensor:
    """Shoelace area of polygons.

    Args:
        vertices: [..., K, 2] polygon vertices (u, v) in order.
    Returns:
        [...] signed area; positive when the vertices turn counter-clockwise in a
        right-handed (x, y) frame, i.e. clockwise on screen in image coordinates (v down).
    """
    x, y = vertices[..., 0], vertices[..., 1]
    xn, yn = x.roll(-1, dims=-1), y.roll(-1, dims=-1)
    return 0.5 * (x * yn - xn * y).sum(-1)


def convex_polygon_sdf(points: Tensor, vertices: Tensor, eps: float = 1e-12) -> Tensor:
    """Exact Euclidean signed distance from points to convex polygons.

    Inside (and on the boundary) the value is the largest signed distance to the edges' lines,
    ``max_k n_k . (p - a_k)`` (<= 0), which for a convex polygon equals minus the distance to
    the boundary; outside it is the distance to the nearest point of the boundary (an edge or a
    vertex), ``min_k |p - closest point of segment k|``. Either vertex order (clockwise or
    counter-clockwise) is accepted; the orientation is taken from the signed area.
    Degenerate edges (length <= sqrt(eps)) are ignored for the inside test but still count as
    points for the outside distance, so triangles given as quads with a repeated vertex work.
    A polygon of zero area has no inside: its value is the (non-negative) distance to it.

    Args:
        points: [..., 2] query points (u, v); broadcast against the polygons' leading dims.
        vertices: [..., K, 2] convex polygons, K >= 3 vertices in order.
        eps: squared length below which an edge counts as degenerate.
    Returns:
        [...] signed distances, in the units of the coordinates (broadcast shape).
    """
    a = vertices                                                    # [..., K, 2]
    e = vertices.roll(-1, dims=-2) - vertices                       # [..., K, 2] edge vectors
    w = points.unsqueeze(-2) - a                                    # [..., K, 2]
    ee = (e * e).sum(-1)                                            # [..., K]
    degenerate = ee <= eps
    ee_safe = torch.where(degenerate, torch.ones_like(ee), ee)
    # Distance to each closed segment.
    t = ((w * e).sum(-1) / ee_safe).clamp(0.0, 1.0)
    t = torch.where(degenerate, torch.zeros_like(t), t)
    r = w - t.unsqueeze(-1) * e
    outside_distance = _safe_sqrt((r * r).sum(-1).amin(-1))        # [...]
    # Signed distance to each edge's line, positive on the outer side.
    area = polygon_signed_area(vertices)                            # [...]
    orientation = torch.where(area < 0, -torch.ones_like(area), torch.ones_like(area))
    cross = e[..., 0] * w[..., 1] - e[..., 1] * w[..., 0]           # > 0 left of the edge
    line = -orientation.unsqueeze(-1) * cross / torch.sqrt(ee_safe)
    line = torch.where(degenerate, torch.full_like(line, -torch.finfo(line.dtype).max), line)
    inside_distance = line.amax(-1)                                 # [...]
    has_area = area.abs() > eps
    inside = (inside_distance <= 0) & has_area
    return torch.where(inside, inside_distance, outside_distance)


def disc_sdf(points: Tensor, centres: Tensor, radii: Tensor) -> Tensor:
    """Signed distance to discs, |p - c| - r.

    Args:
        points: [..., 2] query points; broadcast against the discs' leading dims.
        centres: [..., 2] disc centres.
        radii: [...] radii (>= 0).
    Returns:
        [...] signed distances.
    """
    d = points - centres
    return _safe_sqrt((d * d).sum(-1)) - radii


def _edge_lines(vertices: Tensor):
    """Per-edge affine coefficients of convex polygons [M, K, 2].

    Returns normal [M, K, 2] and offset [M, K] with n . p + offset the signed distance to the
    edge's line (positive outside; degenerate edges get -big), unit [M, K, 2] and along0 [M, K]
    with u . p + along0 the coordinate along the edge from its first vertex, length [M, K] and
    the signed area [M].
    """
    dtype = vertices.dtype
    big = torch.finfo(dtype).max ** 0.5 / 4
    e = vertices.roll(-1, dims=-2) - vertices                       # [M, K, 2]
    ee = (e * e).sum(-1)                                            # [M, K]
    degenerate = ee <= 1e-12
    length = _safe_sqrt(torch.where(degenerate, torch.zeros_like(ee), ee))
    unit = e / torch.where(degenerate, torch.ones_like(length), length).unsqueeze(-1)
    unit = torch.where(degenerate.unsqueeze(-1), torch.zeros_like(unit), unit)
    area = polygon_signed_area(vertices)                            # [M]
    orientation = torch.where(area < 0, -torch.ones_like(area), torch.ones_like(area))
    normal = orientation[:, None, None] * torch.stack((unit[..., 1], -unit[..., 0]), -1)
    offset = -(normal * vertices).sum(-1)
    offset = torch.where(degenerate, torch.full_like(offset, -big), offset)
    along0 = -(unit * vertices).sum(-1)
    return normal, offset, unit, along0, length, area


def _affine_on_grid(coef: Tensor, const: Tensor, xs: Tensor, ys: Tensor) -> Tensor:
    """coef [M, K, 2] . (x, y) + const [M, K] on the window grid -> [K, M, h, w].

    Edges first, so that reductions over them are elementwise over contiguous slices.
    """
    coef, const = coef.permute(1, 0, 2), const.t()                  # [K, M, 2], [K, M]
    return coef[..., 0, None, None] * xs[None, :, None, :] + (
        coef[..., 1, None, None] * ys[None, :, :, None] + const[..., None, None])


def convex_polygon_inside_grid(vertices: Tensor, xs: Tensor, ys: Tensor) -> Tensor:
    """The hard mask sdf <= 0 of :func:`convex_polygon_sdf_grid` (boundary included).

    Args:
        vertices: [M, K, 2] convex polygons; xs: [M, w]; ys: [M, h].
    Returns:
        [M, h, w] bool.
    """
    normal, offset, _, _, _, area = _edge_lines(vertices)
    d = _affine_on_grid(normal, offset, xs, ys)                     # [K, M, h, w]
    return (d.amax(0) <= 0) & (area.abs() > 1e-12)[:, None, None]


def convex_polygon_sdf_grid(vertices: Tensor, xs: Tensor, ys: Tensor) -> Tensor:
    """:func:`convex_polygon_sdf` of each polygon on its own pixel window (the fast path).

    The same exact distance, with every edge's signed line distance and along-edge coordinate
    written as affine functions of (x, y), so that each is one broadcast add on the grid.

    Args:
        vertices: [M, K, 2] convex polygons.
        xs: [M, w] column coordinates of each polygon's window.
        ys: [M, h] row coordinates of each polygon's window.
    Returns:
        [M, h, w] signed distances at the points (xs[m, j], ys[m, i]).
    """
    normal, offset, unit, along0, length, area = _edge_lines(vertices)
    half = length / 2
    d = _affine_on_grid(normal, offset, xs, ys)                     # [K, M, h, w]
    t = _affine_on_grid(unit, along0 - half, xs, ys)                # along the edge from its middle
    excess = (t.abs() - half.t()[..., None, None]).clamp_min(0)     # beyond the segment's ends
    outside = _safe_sqrt(torch.addcmul(d * d, excess, excess).amin(0))       # [M, h, w]
    inside = d.amax(0)
    is_inside = (inside <= 0) & (area.abs() > 1e-12)[:, None, None]
    return torch.where(is_inside, inside, outside)
