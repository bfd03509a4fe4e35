"""Exact signed distances to convex polygons (hand-made shapes) and the grid fast path."""
import math

import pytest
import torch

from torchtrack.likelihood.sdf import (convex_polygon_inside_grid, convex_polygon_sdf,
                                   convex_polygon_sdf_grid, disc_sdf, polygon_signed_area)

SQUARE = [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]


@pytest.mark.parametrize("flip", [False, True], ids=["ccw", "cw"])
def test_square_exact(flip, dtype, device):
    sq = torch.tensor(SQUARE, dtype=dtype, device=device)
    sq = sq.flip(0) if flip else sq
    pts = torch.tensor([[2.0, 2.0], [1.0, 2.0], [2.0, 0.0], [6.0, 2.0], [5.0, 5.0], [-3.0, -4.0],
                        [2.0, -1.5], [0.5, 0.25]], dtype=dtype, device=device)
    want = torch.tensor([-2.0, -1.0, 0.0, 2.0, math.sqrt(2.0), 5.0, 1.5, -0.25], dtype=dtype)
    got = convex_polygon_sdf(pts, sq)
    assert got.shape == (8,) and got.dtype == dtype and got.device == device
    torch.testing.assert_close(got.cpu(), want, rtol=0, atol=1e-6)


def test_triangle_as_quad_with_repeated_vertex():
    tri = torch.tensor([[0.0, 0.0], [3.0, 0.0], [3.0, 0.0], [0.0, 3.0]], dtype=torch.float64)
    pts = torch.tensor([[1.0, 1.0], [2.0, 2.0], [-1.0, -1.0], [4.0, 0.0], [1.5, -2.0]],
                       dtype=torch.float64)
    # (1, 1): nearest line is the hypotenuse x + y = 3 at 1/sqrt(2); (2, 2) lies outside it
    want = torch.tensor([-1.0 / math.sqrt(2.0), 1.0 / math.sqrt(2.0), math.sqrt(2.0), 1.0, 2.0],
                        dtype=torch.float64)
    torch.testing.assert_close(convex_polygon_sdf(pts, tri), want, rtol=0, atol=1e-12)


def test_signed_area_and_disc():
    sq = torch.tensor(SQUARE)
    assert polygon_signed_area(sq).item() == pytest.approx(16.0)
    assert polygon_signed_area(sq.flip(0)).item() == pytest.approx(-16.0)
    d = disc_sdf(torch.tensor([[0.0, 0.0], [3.0, 4.0]]), torch.zeros(2), torch.tensor(2.0))
    torch.testing.assert_close(d, torch.tensor([-2.0, 3.0]))


def _random_trapezoids(M: int, seed: int = 0) -> torch.Tensor:
    """Convex quads like projected cones: an axis, two half widths, random orientation."""
    g = torch.Generator().manual_seed(seed)
    c = torch.rand(M, 2, generator=g, dtype=torch.float64) * 10
    ang = torch.rand(M, generator=g, dtype=torch.float64) * 2 * math.pi
    ln = 2 + 8 * torch.rand(M, generator=g, dtype=torch.float64)
    b, t = 1 + 3 * torch.rand(2, M, generator=g, dtype=torch.float64)
    a = torch.stack((ang.cos(), ang.sin()), -1)
    n = torch.stack((-ang.sin(), ang.cos()), -1)
    p0, p3 = c - b[:, None] * n, c + b[:, None] * n
    p1, p2 = c + ln[:, None] * a - t[:, None] * n, c + ln[:, None] * a + t[:, None] * n
    quads = torch.stack((p0, p1, p2, p3), 1)
    quads[::2] = quads[::2].flip(1)                                  # both orientations
    return quads


def test_grid_path_equals_generic():
    quads = _random_trapezoids(30)
    xs = (torch.arange(-8.0, 22.0, dtype=torch.float64) + 0.25).expand(30, -1)
    ys = (torch.arange(-9.0, 21.0, dtype=torch.float64) - 0.4).expand(30, -1)
    pts = torch.stack(torch.broadcast_tensors(xs[:, None, :], ys[:, :, None]), -1)
    ref = convex_polygon_sdf(pts, quads[:, None, None])
    grid = convex_polygon_sdf_grid(quads, xs, ys)
    assert grid.shape == (30, 30, 30)
    torch.testing.assert_close(grid, ref, rtol=0, atol=1e-12)
    assert torch.equal(convex_polygon_inside_grid(quads, xs, ys), ref <= 0)
    # against brute force: distance to densely sampled boundary points, sign by containment
    quads, pts, ref = quads[:8], pts[:8, ::3, ::3], ref[:8, ::3, ::3]
    s = torch.linspace(0, 1, 1001, dtype=torch.float64)
    edges = quads.roll(-1, 1) - quads
    boundary = (quads[:, :, None] + s[None, None, :, None] * edges[:, :, None]).flatten(1, 2)
    brute = (pts.flatten(1, 2)[:, :, None] - boundary[:, None]).norm(dim=-1).amin(-1)
    torch.testing.assert_close(ref.flatten(1, 2).abs(), brute, rtol=0, atol=1e-2)


def test_sdf_gradcheck():
    quads = _random_trapezoids(3).requires_grad_()
    pts = torch.tensor([[[1.0, 2.0]], [[5.0, 5.0]], [[12.0, -3.0]]], dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda q: convex_polygon_sdf(pts, q), (quads,))
    xs = torch.arange(-2.0, 12.0, dtype=torch.float64).expand(3, -1)
    assert torch.autograd.gradcheck(lambda q: convex_polygon_sdf_grid(q, xs, xs), (quads,))
