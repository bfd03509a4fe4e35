"""The Cameras class: construction, selection, conversion, projection and rays."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from cameras_helpers import random_cameras, random_points

from torchtrack.cameras import Cameras, Projection, load_cameras


@pytest.fixture
def cams(device, dtype) -> Cameras:
    return random_cameras(3).to(device=device, dtype=dtype)


# --------------------------------------------------------------------------- golden values
def test_golden_projection(golden, device, dtype):
    data = np.load(golden / "cameras.npz")
    cameras = load_cameras(golden / "cal").to(device=device, dtype=dtype)
    points = torch.from_numpy(data["points"]).to(device=device, dtype=dtype)[None]  # [1, 200, 3]
    proj = cameras.project(points)
    assert proj.uv.shape == (4, 1, 200, 2) and proj.uv.dtype == dtype
    assert proj.uv.device.type == device.type
    tol = 1e-6 if dtype == torch.float64 else 1e-3
    err = (proj.uv[:, 0].double().cpu() - torch.from_numpy(data["uv"])).abs().max().item()
    assert err < tol
    assert bool(proj.inside.all())  # the README: all 800 points fall inside the images
    eye_err = (cameras.centres.double().cpu() - torch.from_numpy(data["eye"])).abs().max().item()
    assert eye_err < (1e-6 if dtype == torch.float64 else 1e-2)


def test_golden_skew_matters(golden):
    """Camera 1 has alpha_c = 0.001: dropping K[0, 1] must move its points measurably."""
    data = np.load(golden / "cameras.npz")
    cameras = load_cameras(golden / "cal").select(0)
    K = cameras.K.clone()
    K[:, 0, 1] = 0
    no_skew = Cameras(K=K, dist=cameras.dist, R=cameras.R, t=cameras.t,
                      image_size=cameras.image_size)
    points = torch.from_numpy(data["points"])[None]
    diff = (no_skew.project(points).uv - cameras.project(points).uv).abs().max().item()
    assert diff > 0.05


# ----------------------------------------------------------------------------- basics
def test_properties(cams, device, dtype):
    assert len(cams) == cams.num_views == 3
    assert cams.dtype == dtype and cams.device.type == device.type
    assert cams.image_size.dtype == torch.int64 and cams.image_size.shape == (3, 2)
    assert cams.names == ("cam1", "cam2", "cam3")
    assert cams.width.tolist() == [640] * 3 and cams.height.tolist() == [480] * 3
    T = cams.T_cam_world
    assert T.shape == (3, 4, 4)
    centres_h = torch.cat([cams.centres, torch.ones(3, 1, dtype=dtype, device=device)], -1)
    cam_centres = torch.einsum("vij,vj->vi", T, centres_h)[:, :3]
    assert cam_centres.abs().max().item() < (1e-8 if dtype == torch.float64 else 1e-2)
    eye = torch.eye(4, dtype=dtype, device=device).expand(3, 4, 4)
    torch.testing.assert_close(T @ cams.T_world_cam, eye, rtol=0,
                               atol=1e-9 if dtype == torch.float64 else 2e-3)
    assert cams.P.shape == (3, 3, 4)


def test_P_projects_like_undistorted_project():
    cams = random_cameras(2, distortion=False)
    points = torch.from_numpy(random_points(10))
    homog = torch.einsum("vij,pj->vpi", cams.P, torch.cat([points, torch.ones(10, 1,
                                                                      dtype=points.dtype)], -1))
    uv = homog[..., :2] / homog[..., 2:]
    torch.testing.assert_close(cams.project(points[None]).uv[:, 0], uv)


def test_to_converts_every_tensor(cams):
    other = cams.to(dtype=torch.float64 if cams.dtype == torch.float32 else torch.float32)
    for name in ("K", "dist", "R", "t"):
        assert getattr(other, name).dtype == other.dtype != cams.dtype
    assert other.image_size.dtype == torch.int64
    assert other.names == cams.names
    with pytest.raises(TypeError, match="floating"):
        cams.to(dtype=torch.int32)


def test_select_by_index_name_and_tensor(cams):
    by_index = cams.select([2, 0])
    by_name = cams.select(["cam3", "cam1"])
    by_tensor = cams.select(torch.tensor([-1, 0]))
    for sub in (by_index, by_name, by_tensor):
        assert sub.names == ("cam3", "cam1") and len(sub) == 2
        assert torch.equal(sub.K, cams.K[[2, 0]]) and torch.equal(sub.t, cams.t[[2, 0]])
        assert torch.equal(sub.image_size, cams.image_size[[2, 0]])
    single = cams.select("cam2")
    assert len(single) == 1 and torch.equal(single.R, cams.R[1:2])
    with pytest.raises(KeyError, match="no view named 'nope'"):
        cams.select("nope")
    with pytest.raises(IndexError, match="out of range"):
        cams.select(3)
    with pytest.raises(TypeError):
        cams.select([1.5])


def test_cat_and_unique_names():
    a, b = random_cameras(2, seed=1), random_cameras(1, seed=2)
    with pytest.raises(ValueError, match="unique"):
        Cameras.cat([a, b])  # both name their first view cam1
    b = Cameras(K=b.K, dist=b.dist, R=b.R, t=b.t, image_size=b.image_size, names=("extra",))
    both = Cameras.cat([a, b])
    assert both.names == ("cam1", "cam2", "extra") and both.K.shape == (3, 3, 3)


def test_scaled_keeps_pixel_centre_convention():
    cams = random_cameras(2, distortion=False)
    half = cams.scaled(0.5)
    assert half.image_size.tolist() == [[320, 240]] * 2
    points = torch.from_numpy(random_points(15))[None]
    uv, uv_half = cams.project(points).uv, half.project(points).uv
    torch.testing.assert_close(uv_half, 0.5 * (uv + 0.5) - 0.5)


# ------------------------------------------------------------------------- bad inputs
def _parts(V=2):
    c = random_cameras(V)
    return dict(K=c.K, dist=c.dist, R=c.R, t=c.t, image_size=c.image_size)


@pytest.mark.parametrize("field,value,message", [
    ("K", torch.zeros(2, 3, 4, dtype=torch.float64), r"expected K \[V, 3, 3\], got \[2, 3, 4\]"),
    ("dist", torch.zeros(2, 4, dtype=torch.float64), r"expected dist \[V, 5\] with V = 2"),
    ("R", torch.zeros(3, 3, 3, dtype=torch.float64), r"expected R \[V, 3, 3\] with V = 2"),
    ("t", torch.zeros(2, 3, dtype=torch.float32), r"t is torch.float32"),
    ("image_size", torch.zeros(3, 2, dtype=torch.int64), r"expected image_size \[V, 2\]"),
    ("image_size", torch.zeros(2, 2, dtype=torch.int64), r"positive"),
    ("image_size", torch.ones(2, 2), r"integer image_size"),
])
def test_constructor_errors(field, value, message):
    parts = _parts()
    parts[field] = value
    with pytest.raises((ValueError, TypeError), match=message):
        Cameras(**parts)


def test_constructor_rejects_non_triangular_K_and_bad_names():
    parts = _parts()
    parts["K"] = parts["K"].clone()
    parts["K"][0, 1, 0] = 3.0
    with pytest.raises(ValueError, match="upper-triangular"):
        Cameras(**parts)
    with pytest.raises(ValueError, match="2 view names"):
        Cameras(**_parts(), names=("a",))


def test_constructor_accepts_one_size_for_all():
    parts = _parts(3)
    parts["image_size"] = (800, 600)
    assert Cameras(**parts).image_size.tolist() == [[800, 600]] * 3


def test_project_rejects_bad_points(cams):
    expected = r"expected points \[N, P, 3\] or \[V, N, P, 3\] with V = 3"
    with pytest.raises(ValueError, match=expected):
        cams.project(torch.zeros(5, 3, dtype=cams.dtype, device=cams.device))
    with pytest.raises(ValueError, match=r"got \[2, 4, 5, 3\]"):
        cams.project(torch.zeros(2, 4, 5, 3, dtype=cams.dtype, device=cams.device))
    other = torch.float64 if cams.dtype == torch.float32 else torch.float32
    with pytest.raises(ValueError, match="use cameras.to"):
        cams.project(torch.zeros(4, 5, 3, dtype=other, device=cams.device))
    with pytest.raises(ValueError, match=r"expected uv \[V, M, 2\]"):
        cams.rays(torch.zeros(3, 5, 3, dtype=cams.dtype, device=cams.device))


# ------------------------------------------------------------------------- projection
def test_project_shapes_shared_and_per_view(cams, device, dtype):
    points = torch.from_numpy(random_points(24)).to(device=device, dtype=dtype).reshape(4, 6, 3)
    shared = cams.project(points)
    assert isinstance(shared, Projection)
    assert shared.uv.shape == (3, 4, 6, 2)
    assert shared.depth.shape == shared.inside.shape == (3, 4, 6)
    assert shared.inside.dtype == torch.bool
    per_view = cams.project(points.expand(3, 4, 6, 3).clone())
    torch.testing.assert_close(per_view.uv, shared.uv)
    # per-view points really are per view: move view 1's points only
    moved = points.expand(3, 4, 6, 3).clone()
    moved[1] += 100.0
    out = cams.project(moved)
    torch.testing.assert_close(out.uv[[0, 2]], shared.uv[[0, 2]])
    assert (out.uv[1] - shared.uv[1]).abs().max() > 1.0


def test_inside_mask_boundaries():
    """inside = depth > 0 and -0.5 <= u < W - 0.5 and -0.5 <= v < H - 0.5."""
    K = torch.tensor([[[100.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    cams = Cameras(K=K, dist=torch.zeros(1, 5, dtype=torch.float64),
                   R=torch.eye(3, dtype=torch.float64)[None],
                   t=torch.zeros(1, 3, dtype=torch.float64),
                   image_size=(10, 8))
    # At Zc = 100 mm, u = X and v = Y exactly.
    uv = torch.tensor([[-0.5, 0.0], [-0.51, 0.0], [9.49, 0.0], [9.5, 0.0], [0.0, 7.49], [0.0, 7.5],
                       [0.0, -0.5], [3.0, 3.0]], dtype=torch.float64)
    points = torch.cat([uv, torch.full((8, 1), 100.0, dtype=torch.float64)], -1)
    proj = cams.project(points[None])
    torch.testing.assert_close(proj.uv[0, 0], uv)
    assert proj.inside[0, 0].tolist() == [True, False, True, False, True, False, True, True]
    behind = cams.project(-points[None])  # mirrored into the image but behind the camera
    assert not bool(behind.inside.any())
    assert bool((behind.depth < 0).all())
    on_plane = cams.project(torch.tensor([[[1.0, 2.0, 0.0]]], dtype=torch.float64))
    assert torch.isfinite(on_plane.uv).all() and not bool(on_plane.inside.any())


def test_project_gradcheck():
    cams = random_cameras(2)
    points = torch.from_numpy(random_points(6)).reshape(2, 3, 3).requires_grad_()
    assert torch.autograd.gradcheck(lambda p: cams.project(p).uv, (points,))

    rows, cols = (0, 0, 0, 1, 1), (0, 1, 2, 1, 2)  # fx, s, cx, fy, cy

    def by_camera(k, dist, R, t):
        fx, s, cx, fy, cy = k.unbind(-1)
        zero, one = torch.zeros_like(fx), torch.ones_like(fx)
        K = torch.stack([fx, s, cx, zero, fy, cy, zero, zero, one], -1).reshape(-1, 3, 3)
        c = Cameras(K=K, dist=dist, R=R, t=t, image_size=cams.image_size)
        return c.project(points.detach()).uv

    k = cams.K[:, rows, cols]
    inputs = tuple(x.clone().requires_grad_() for x in (k, cams.dist, cams.R, cams.t))
    assert torch.autograd.gradcheck(by_camera, inputs)


# ------------------------------------------------------------------------------- rays
def test_rays_recover_direction(cams, device, dtype):
    points = torch.from_numpy(random_points(400)).to(device=device, dtype=dtype)
    points = points[cams.project(points[None]).inside[:, 0].all(0)]  # seen by every view
    M = points.shape[0]
    assert M > 200
    proj = cams.project(points[None])
    origins, directions = cams.rays(proj.uv[:, 0])
    assert origins.shape == directions.shape == (3, M, 3)
    torch.testing.assert_close(origins, cams.centres[:, None].expand(3, M, 3))
    norms = torch.linalg.vector_norm(directions, dim=-1)
    assert (norms - 1).abs().max().item() < 1e-6
    true = points[None] - cams.centres[:, None]
    true = true / torch.linalg.vector_norm(true, dim=-1, keepdim=True)
    angle = torch.linalg.vector_norm(directions - true, dim=-1).max().item()
    assert angle < (1e-11 if dtype == torch.float64 else 2e-6)
    # reprojecting a point along the ray gives the pixel back
    again = cams.project((origins + 2500.0 * directions)[:, :, None]).uv[:, :, 0]
    err = (again - proj.uv[:, 0]).abs().max().item()
    assert err < (1e-8 if dtype == torch.float64 else 2e-3)


def test_rays_whole_image_golden(golden):
    """Undistortion is accurate up to the image corners of the golden cameras."""
    cameras = load_cameras(golden / "cal")
    u, v = torch.meshgrid(torch.linspace(-0.5, 639.5, 33, dtype=torch.float64),
                          torch.linspace(-0.5, 479.5, 25, dtype=torch.float64), indexing="xy")
    uv = torch.stack([u, v], -1).reshape(1, -1, 2).expand(4, -1, -1)
    origins, directions = cameras.rays(uv)
    back = cameras.project((origins + 3000.0 * directions)[:, :, None]).uv[:, :, 0]
    # (not 1e-12: the golden R is orthonormal only to 1e-10 and rays use R^T as its inverse)
    assert (back - uv).abs().max().item() < 1e-6


def test_rays_gradcheck():
    cams = random_cameras(2)
    uv = (torch.rand(2, 3, 2, dtype=torch.float64) * torch.tensor([640.0, 480.0],
                                                                 dtype=torch.float64))
    assert torch.autograd.gradcheck(lambda x: cams.rays(x)[1], (uv.requires_grad_(),))
