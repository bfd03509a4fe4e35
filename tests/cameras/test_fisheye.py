"""The fisheye model in Cameras: projection and rays against cv2.fisheye, mixed batches,
gradients, I/O of the per-view flag."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from cameras_helpers import random_cameras, random_points

from torchtrack.cameras import Cameras, load_cameras, save_cameras

FISHEYE_DIST = [[0.08, -0.03, 0.01, -0.002, 0.0], [-0.02, 0.004, -0.001, 0.0002, 0.0]]


def _mixed(skew: bool = True) -> Cameras:
    """Four views: pinhole, fisheye, pinhole, fisheye (wide: f ~ 300 px on 1280 x 960)."""
    base = random_cameras(4, seed=61, skew=skew, size=(1280, 960))
    K, dist = base.K.clone(), base.dist.clone()
    for v, d in zip((1, 3), FISHEYE_DIST):
        K[v, 0, 0], K[v, 1, 1] = 300.0, 302.0
        K[v, 0, 1] = 300.0 * 2e-3 if skew else 0.0
        dist[v] = torch.tensor(d, dtype=torch.float64)
    return Cameras(K=K, dist=dist, R=base.R, t=base.t, image_size=base.image_size,
                   fisheye=[False, True, False, True])


def _wide_points(cameras: Cameras, v: int, n: int = 300, max_deg: float = 85.0) -> np.ndarray:
    """World points seen by view v at angles up to max_deg from its optical axis."""
    rng = np.random.default_rng(v)
    theta = np.radians(rng.uniform(0, max_deg, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    depth = rng.uniform(500, 5000, n)
    cam = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1)
    cam = cam * depth[:, None]
    R, t = cameras.R[v].numpy(), cameras.t[v].numpy()
    return (cam - t) @ R  # R^T (x_cam - t)


def test_fisheye_projection_matches_cv2_in_a_mixed_batch():
    cameras = _mixed()
    for v in range(4):
        points = _wide_points(cameras, v)
        uv = cameras.project(torch.from_numpy(points)[None]).uv[v, 0].numpy()
        K, dist = cameras.K[v].numpy(), cameras.dist[v].numpy()
        rvec = cv2.Rodrigues(cameras.R[v].numpy())[0]
        if v in (1, 3):
            ref, _ = cv2.fisheye.projectPoints(points[:, None], rvec, cameras.t[v].numpy(), K,
                                               dist[:4], alpha=K[0, 1] / K[0, 0])
            np.testing.assert_allclose(uv, ref[:, 0], atol=1e-8)
        else:
            K0 = K.copy()
            K0[0, 1] = 0.0
            cam = points @ cameras.R[v].numpy().T + cameras.t[v].numpy()
            ref, _ = cv2.projectPoints(points[cam[:, 2] > 0], rvec, cameras.t[v].numpy(), K0,
                                       dist)
            skewed = ref[:, 0].copy()  # cv2.projectPoints ignores skew: add it back
            skewed[:, 0] += K[0, 1] * (ref[:, 0, 1] - K[1, 2]) / K[1, 1]
            np.testing.assert_allclose(uv[cam[:, 2] > 0], skewed, atol=1e-7)


def test_pinhole_views_are_unchanged_by_fisheye_neighbours():
    cameras = _mixed()
    pinhole = cameras.select([0, 2])
    assert not pinhole.any_fisheye and cameras.any_fisheye
    points = torch.from_numpy(random_points(100))[None]
    # the same pinhole model, to rounding: vectorised loops round differently with the batch's size
    # on some CPUs (1e-13 px on an AMD EPYC); a fisheye model applied by mistake is pixels off
    torch.testing.assert_close(cameras.project(points).uv[[0, 2]], pinhole.project(points).uv, rtol=0, atol=1e-9)
    uv = pinhole.project(points).uv[:, 0]
    torch.testing.assert_close(cameras.select([0, 2]).rays(uv)[1], pinhole.rays(uv)[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("skew", [False, True])
def test_fisheye_rays_match_cv2_undistort_and_reproject(skew):
    cameras = _mixed(skew=skew)
    for v in (1, 3):
        points = _wide_points(cameras, v, max_deg=80.0)
        proj = cameras.project(torch.from_numpy(points)[None])
        uv = proj.uv[:, 0]
        origins, directions = cameras.rays(uv)
        K, dist = cameras.K[v].numpy(), cameras.dist[v].numpy()[:4]
        und = cv2.fisheye.undistortPoints(uv[v].numpy()[:, None], K, dist,
                                          criteria=(cv2.TERM_CRITERIA_COUNT
                                                    | cv2.TERM_CRITERIA_EPS, 50, 1e-14))[:, 0]
        ray = np.c_[und, np.ones(len(und))]
        ray = ray @ cameras.R[v].numpy()  # camera -> world directions
        ray /= np.linalg.norm(ray, axis=1, keepdims=True)
        if not skew:  # cv2.fisheye.undistortPoints ignores K[0, 1]
            np.testing.assert_allclose(directions[v].numpy(), ray, atol=1e-9)
        true = points - cameras.centres[v].numpy()
        true /= np.linalg.norm(true, axis=1, keepdims=True)
        np.testing.assert_allclose(directions[v].numpy(), true, atol=1e-12)
        again = cameras.project((origins + 1500.0 * directions)[:, :, None]).uv[:, :, 0]
        assert (again[v] - uv[v]).abs().max().item() < 1e-8


def test_fisheye_beyond_ninety_degrees_and_on_axis():
    """atan2(r, Z): a point 100 degrees off axis (Z < 0, behind the image plane) projects and
    back-projects consistently (and is not `inside`); the optical axis maps to the centre."""
    cameras = _mixed().select([1])
    theta = np.radians(100.0)
    cam = torch.tensor([[np.sin(theta) * 800, 0.0, np.cos(theta) * 800], [0.0, 0.0, 900.0]],
                       dtype=torch.float64)
    world = (cam - cameras.t[0]) @ cameras.R[0]
    proj = cameras.project(world[None])
    assert proj.inside[0, 0].tolist() == [False, True]
    torch.testing.assert_close(proj.uv[0, 0, 1], cameras.K[0, :2, 2])
    _, directions = cameras.rays(proj.uv[:, 0])
    expected = (cam / cam.norm(dim=-1, keepdim=True)) @ cameras.R[0]
    torch.testing.assert_close(directions[0], expected, atol=1e-12, rtol=0)


def test_fisheye_gradcheck():
    cameras = _mixed().select([1, 3])
    points = torch.from_numpy(_wide_points(cameras, 0, n=6, max_deg=70)).reshape(2, 3, 3)
    assert torch.autograd.gradcheck(lambda p: cameras.project(p).uv, (points.requires_grad_(),))
    on_axis = (torch.tensor([[0.0, 0.0, 1000.0]], dtype=torch.float64) - cameras.t[0]) \
        @ cameras.R[0]
    grad_input = on_axis[None].clone().requires_grad_()
    cameras.project(grad_input).uv.sum().backward()
    assert torch.isfinite(grad_input.grad).all()
    uv = cameras.project(points.detach().reshape(1, 6, 3)).uv[:, 0].detach()
    assert torch.autograd.gradcheck(lambda x: cameras.rays(x)[1], (uv.requires_grad_(),))


def test_fisheye_flag_survives_select_cat_to_scaled_and_own_format(tmp_path):
    cameras = _mixed()
    assert cameras.select([3, 0]).fisheye.tolist() == [True, False]
    both = Cameras.cat([cameras.select([0, 1]), Cameras(
        K=cameras.K[2:], dist=cameras.dist[2:], R=cameras.R[2:], t=cameras.t[2:],
        image_size=cameras.image_size[2:], names=("c", "d"), fisheye=cameras.fisheye[2:])])
    assert both.fisheye.tolist() == [False, True, False, True]
    assert cameras.to(dtype=torch.float32).fisheye.dtype == torch.bool
    assert cameras.scaled(0.5).fisheye.tolist() == cameras.fisheye.tolist()
    for suffix in (".yaml", ".json"):
        path = save_cameras(cameras, tmp_path / f"rig{suffix}")
        assert "version: 2" in path.read_text() or '"version": 2' in path.read_text()
        loaded = load_cameras(path)
        assert loaded.fisheye.tolist() == [False, True, False, True]
        for field in ("K", "dist", "R", "t"):
            assert torch.equal(getattr(loaded, field), getattr(cameras, field))
    pinhole = save_cameras(cameras.select([0, 2]), tmp_path / "pin.yaml").read_text()
    assert "version: 1" in pinhole and "model" not in pinhole


def test_fisheye_constructor_checks():
    base = random_cameras(2)
    parts = dict(K=base.K, dist=base.dist, R=base.R, t=base.t, image_size=base.image_size)
    assert Cameras(**parts, fisheye=True).fisheye.tolist() == [True, True]
    with pytest.raises(ValueError, match=r"expected fisheye \[V\] bool with V = 2"):
        Cameras(**parts, fisheye=torch.tensor([True, False, True]))
    with pytest.raises(ValueError, match=r"expected fisheye \[V\] bool"):
        Cameras(**parts, fisheye=torch.tensor([1, 0]))
    assert "fisheye=[True, True]" in repr(Cameras(**parts, fisheye=True))
