"""Analytic ray intersection with capsules and ellipsoids.

The `*_hit` functions work on broadcastable operands (one ray per primitive, or outer
products via unsqueezed dims); `intersect_*` are the [Q rays] x [C primitives] forms.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["capsule_hit", "ellipsoid_hit", "intersect_capsules", "intersect_ellipsoids",
           "closest_on_segments"]

_INF = float("inf")


def _dot(x: Tensor, y: Tensor) -> Tensor:
    return (x * y).sum(-1)


def _sphere_entry(oc: Tensor, d: Tensor, r2: Tensor) -> Tensor:
    """Entry t of unit-direction rays into spheres; oc = origin - centre [..., 3]; r2 [...]."""
    b = _dot(oc, d)
    h = b * b - (_dot(oc, oc) - r2)
    t = -b - torch.sqrt(h.clamp_min(0.0))
    return torch.where((h >= 0) & (t > 0), t, torch.full_like(t, _INF))


def capsule_hit(o: Tensor, d: Tensor, a: Tensor, b: Tensor, radius: Tensor) -> Tensor:
    """Distance along rays to capsule surfaces (inf where missed), broadcasting.

    A capsule is the set of points within `radius` of the segment a-b. The entry point is the
    nearest of the lateral cylinder hit (restricted to the segment's span) and the two end
    sphere hits, which is exact for the union. Rays start outside the capsules.

    Args:
        o, d: [..., 3] ray origins and unit directions.
        a, b: [..., 3] segment end points (broadcast with o).
        radius: [...] radii.

    Returns:
        [...] ray parameter t > 0 of the first hit, inf where the ray misses.
    """
    ba = b - a
    oa = o - a
    baba = _dot(ba, ba)
    bard = _dot(ba, d)
    baoa = _dot(ba, oa)
    r2 = radius * radius
    qa = baba - bard * bard
    qb = baba * _dot(d, oa) - baoa * bard
    qc = baba * _dot(oa, oa) - baoa * baoa - r2 * baba
    h = qb * qb - qa * qc
    degenerate = qa.abs() < 1e-9 * baba.clamp_min(1e-12)
    t_cyl = (-qb - torch.sqrt(h.clamp_min(0.0))) / torch.where(degenerate, torch.ones_like(qa), qa)
    y = baoa + t_cyl * bard
    ok = (h >= 0) & ~degenerate & (y > 0) & (y < baba) & (t_cyl > 0)
    t_cyl = torch.where(ok, t_cyl, torch.full_like(t_cyl, _INF))
    t_a = _sphere_entry(oa, d, r2)
    t_b = _sphere_entry(o - b, d, r2)
    return torch.minimum(t_cyl, torch.minimum(t_a, t_b))


def ellipsoid_hit(o: Tensor, d: Tensor, centre: Tensor, frame: Tensor, radii: Tensor) -> Tensor:
    """Distance along rays to ellipsoids (inf where missed), broadcasting.

    Args:
        o, d: [..., 3] ray origins (outside) and unit directions.
        centre: [..., 3] centres.
        frame: [..., 3, 3] rotations whose columns are the semi-axis directions.
        radii: [..., 3] semi-axis lengths.

    Returns:
        [...] ray parameter t > 0 of the first hit, inf where the ray misses.
    """
    # local unit-sphere coordinates x' = R^T (x - c) / radii
    o_loc = (frame * (o - centre)[..., :, None]).sum(-2) / radii
    d_loc = (frame * d[..., :, None]).sum(-2) / radii
    qa = _dot(d_loc, d_loc)
    qb = _dot(o_loc, d_loc)
    h = qb * qb - qa * (_dot(o_loc, o_loc) - 1.0)
    t = (-qb - torch.sqrt(h.clamp_min(0.0))) / qa
    return torch.where((h >= 0) & (t > 0), t, torch.full_like(t, _INF))


def intersect_capsules(origins: Tensor, directions: Tensor, a: Tensor, b: Tensor,
                       radius: Tensor) -> Tensor:
    """Every ray against every capsule.

    Args:
        origins: [Q, 3] ray origins; directions: [Q, 3] unit directions.
        a, b: [C, 3] segment end points; radius: [C].

    Returns:
        [Q, C] distance to the first hit, inf where missed.
    """
    return capsule_hit(origins[:, None], directions[:, None], a[None], b[None], radius[None])


def intersect_ellipsoids(origins: Tensor, directions: Tensor, centre: Tensor, frame: Tensor,
                         radii: Tensor) -> Tensor:
    """Every ray against every ellipsoid.

    Args:
        origins: [Q, 3]; directions: [Q, 3] unit.
        centre: [E, 3]; frame: [E, 3, 3] (columns = semi-axis directions); radii: [E, 3].

    Returns:
        [Q, E] distance to the first hit, inf where missed.
    """
    return ellipsoid_hit(origins[:, None], directions[:, None], centre[None], frame[None], radii[None])


def closest_on_segments(points: Tensor, a: Tensor, b: Tensor) -> Tensor:
    """The closest point of segment a-b to each point.

    Args:
        points: [..., 3]; a, b: [..., 3] (broadcast).

    Returns:
        [..., 3] closest points on the segments.
    """
    ba = b - a
    s = _dot(points - a, ba)[..., None] / _dot(ba, ba)[..., None].clamp_min(1e-12)
    return a + s.clamp(0.0, 1.0) * ba
