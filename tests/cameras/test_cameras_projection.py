"""Pure projection functions: formula, OpenCV agreement, undistortion, gradients."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from cameras_helpers import random_cameras, random_points

from torchtrack.cameras import (
    distort,
    normalized_to_pixels,
    pixels_to_normalized,
    project_points,
    undistort,
    world_to_camera,
)
from torchtrack.cameras.projection import distort_jacobian


def _reference_distort(x, y, k1, k2, p1, p2, k3):
    """The golden README's formula, written out separately."""
    r2 = x**2 + y**2
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    return (x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x**2),
            y * radial + p1 * (r2 + 2 * y**2) + 2 * p2 * x * y)


def test_distort_matches_formula(device, dtype):
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.6, 0.6, (50, 2))
    coeffs = np.array([-0.3, 0.14, 1e-3, -5e-4, 0.01])
    got = distort(torch.tensor(xy, device=device, dtype=dtype),
                  torch.tensor(coeffs, device=device, dtype=dtype))
    assert got.shape == (50, 2) and got.dtype == dtype and got.device == device
    xd, yd = _reference_distort(xy[:, 0], xy[:, 1], *coeffs)
    tol = 1e-12 if dtype == torch.float64 else 1e-6
    np.testing.assert_allclose(got.cpu().double().numpy(), np.stack([xd, yd], -1), atol=tol)


def test_distort_zero_is_identity():
    xy = torch.randn(4, 7, 2, dtype=torch.float64)
    assert torch.equal(distort(xy, torch.zeros(5, dtype=torch.float64)), xy)


def test_distort_tangential_terms_are_not_swapped():
    """p1 moves y by p1 (r2 + 2 y^2) and x by 2 p1 x y (bodytrack's kc[2] bug would differ)."""
    xy = torch.tensor([[0.0, 0.5]], dtype=torch.float64)
    out = distort(xy, torch.tensor([0.0, 0.0, 0.01, 0.0, 0.0], dtype=torch.float64))
    assert out[0, 0].item() == pytest.approx(0.0)
    assert out[0, 1].item() == pytest.approx(0.5 + 0.01 * (0.25 + 0.5))
    out = distort(xy, torch.tensor([0.0, 0.0, 0.0, 0.01, 0.0], dtype=torch.float64))
    assert out[0, 0].item() == pytest.approx(0.01 * 0.25)
    assert out[0, 1].item() == pytest.approx(0.5)


def test_distort_jacobian_matches_autograd():
    xy = torch.randn(6, 2, dtype=torch.float64) * 0.4
    coeffs = torch.tensor([-0.35, 0.2, 1e-3, -2e-3, -0.05], dtype=torch.float64)
    J = distort_jacobian(xy, coeffs)
    auto = torch.stack([torch.autograd.functional.jacobian(lambda p: distort(p, coeffs), xy[i])
                        for i in range(6)])
    torch.testing.assert_close(J, auto, atol=1e-12, rtol=0)


def test_undistort_inverts_distort(dtype):
    rng = np.random.default_rng(3)
    xy = torch.tensor(rng.uniform(-0.7, 0.7, (500, 2)), dtype=dtype)
    coeffs = torch.tensor([[-0.37, 0.20, 3e-4, 2e-5, -0.07]], dtype=dtype)  # utrecht4-like
    recovered = undistort(distort(xy, coeffs), coeffs)
    tol = 1e-12 if dtype == torch.float64 else 2e-6
    assert (recovered - xy).abs().max().item() < tol


def test_pixels_normalized_round_trip(dtype):
    K = torch.tensor([[600.0, 1.2, 321.0], [0.0, 590.0, 239.0], [0.0, 0.0, 1.0]], dtype=dtype)
    xy = torch.randn(3, 10, 2, dtype=dtype) * 0.3
    uv = normalized_to_pixels(xy, K)
    assert uv[..., 0].sub(600 * xy[..., 0] + 1.2 * xy[..., 1] + 321).abs().max() < 1e-3
    torch.testing.assert_close(pixels_to_normalized(uv, K), xy)


def test_project_points_matches_cv2():
    cams = random_cameras(4, seed=5, skew=False)  # cv2.projectPoints ignores K[0, 1]
    points = random_points(300)
    cam = world_to_camera(torch.from_numpy(points)[None], cams.R, cams.t)
    uv = project_points(cam, cams.K, cams.dist)
    assert uv.shape == (4, 300, 2)
    for v in range(4):
        rvec, _ = cv2.Rodrigues(cams.R[v].numpy())
        ref, _ = cv2.projectPoints(points, rvec, cams.t[v].numpy(), cams.K[v].numpy(),
                                   cams.dist[v].numpy())
        np.testing.assert_allclose(uv[v].numpy(), ref[:, 0], atol=1e-8)


def test_world_to_camera_shared_and_per_view():
    cams = random_cameras(3)
    points = torch.from_numpy(random_points(20)).reshape(4, 5, 3)
    shared = world_to_camera(points[None], cams.R, cams.t)
    per_view = world_to_camera(points.expand(3, 4, 5, 3), cams.R, cams.t)
    assert shared.shape == per_view.shape == (3, 4, 5, 3)
    torch.testing.assert_close(shared, per_view)
    expected = torch.einsum("vij,npj->vnpi", cams.R, points) + cams.t[:, None, None]
    torch.testing.assert_close(shared, expected)


def test_project_points_gradcheck():
    cams = random_cameras(2)
    cam = world_to_camera(torch.from_numpy(random_points(6)).reshape(1, 2, 3, 3), cams.R, cams.t)
    inputs = (cam.clone().requires_grad_(), cams.K.clone().requires_grad_(),
              cams.dist.clone().requires_grad_())
    assert torch.autograd.gradcheck(project_points, inputs)


def test_undistort_gradcheck():
    xy_d = (torch.rand(5, 2, dtype=torch.float64) - 0.5).requires_grad_()
    coeffs = torch.tensor([-0.3, 0.1, 1e-3, -1e-3, 0.01], dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(undistort, (xy_d, coeffs))
