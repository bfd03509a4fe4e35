"""Soft silhouette rasteriser: hard limit vs PIL and the framework's masks, mapping, gradients."""
import math

import numpy as np
import pytest
import torch
from PIL import Image, ImageDraw

from torchtrack.body import BodyModel, BodyShape, canonical_pose
from torchtrack.cameras import load_cameras
from torchtrack.likelihood.trapezoids import cone_trapezoids
from torchtrack.likelihood.render import (SilhouetteRenderer, visible_trapezoids, render_silhouettes,
                                          render_silhouettes_from_trapezoids)
from torchtrack.likelihood.sdf import convex_polygon_sdf
from torchtrack.likelihood.silhouette_metrics import silhouette_iou


@pytest.fixture(scope="module")
def scene():
    from shared_data import shared_path
    cams = load_cameras(shared_path("golden", "cal"))
    model = BodyModel(BodyShape.default()).to(torch.float64)
    poses = canonical_pose(BodyShape.default(), heading=torch.tensor([0.0, 1.0, 2.5]),
                           translation=[0.0, 0.0, 1000.0])
    g = torch.Generator().manual_seed(1)
    random = poses[:1].clone()
    random[:, 6:] += 0.3 * torch.randn(1, 25, generator=g, dtype=torch.float64)
    return cams, model, torch.cat((poses, random))


def _pil_masks(traps: torch.Tensor) -> torch.Tensor:
    """[V, L, 4, 2] -> [V, 480, 640] union of PIL-filled polygons (vertices rounded: PIL
    truncates float vertices, so x + 0.5 makes that a rounding)."""
    out = []
    for view in traps:
        im = Image.new("1", (640, 480), 0)
        draw = ImageDraw.Draw(im)
        for quad in view:
            draw.polygon([tuple(p) for p in (quad + 0.5).floor().tolist()], fill=1)
        out.append(torch.from_numpy(np.array(im)))
    return torch.stack(out)


def test_hard_mask_matches_pil(scene):
    cams, model, poses = scene
    state = model(poses)
    hard = render_silhouettes(state, cams, tau=0)                    # [N, V, 480, 640]
    grown = render_silhouettes(state, cams, tau=0, dilate=0.5)
    assert hard.shape == (4, 4, 480, 640)
    assert set(hard.unique().tolist()) == {0.0, 1.0}
    traps = cone_trapezoids(state, cams)
    for n in range(poses.shape[0]):
        pil = _pil_masks(traps[n])
        # PIL also paints the boundary pixels: our mask lies inside it, and a 0.5 px growth
        # (the boundary band) matches it
        assert silhouette_iou(grown[n:n + 1], pil.double()).min() >= 0.97
        assert silhouette_iou(hard[n:n + 1], pil.double()).min() >= 0.93
        outside_pil = (hard[n].bool() & ~pil).sum((-2, -1))
        assert (outside_pil < 0.01 * pil.sum((-2, -1))).all()


def test_hard_mask_matches_framework_masks(golden):
    """observation.npz fg = union of the trapezoids grown by 0.75 px, plus 300 flipped pixels."""
    cams = load_cameras(golden / "cal")
    ob = np.load(golden / "observation.npz")
    model = BodyModel(BodyShape.from_file(golden / "body_shape.txt")).to(torch.float64)
    state = model(torch.from_numpy(ob["true_pose"])[None])
    fg = torch.from_numpy(ob["fg"]).bool()
    mask = render_silhouettes(state, cams, tau=0, dilate=0.75)[0].bool()
    wrong = (mask != fg).sum((-2, -1))
    assert (wrong >= 290).all() and (wrong <= 320).all(), wrong    # the flipped pixels
    plain = render_silhouettes(state, cams, tau=0)[0].bool()
    assert (plain & ~fg).sum() <= 4 * 300                            # a subset, up to the flips


def test_tau_to_zero_is_the_hard_mask(scene):
    cams, model, poses = scene
    state = model(poses[:1])
    hard = render_silhouettes(state, cams, size=(120, 160), tau=0)
    for tau, frac in ((0.02, 0.003), (0.5, 0.05)):
        soft = render_silhouettes(state, cams, size=(120, 160), tau=tau)
        assert ((soft > 0.5) != hard.bool()).float().mean() < frac * hard.mean()
    # the soft map is larger inside than out, monotone in distance
    soft = render_silhouettes(state, cams, size=(120, 160), tau=1.0)
    assert soft[hard.bool()].mean() > 0.6 and soft[~hard.bool()].mean() < 0.05


def test_resolution_mapping_and_values():
    """A square of image pixels lands on the output grid by (u + 0.5) W / W_img - 0.5."""
    sq = torch.tensor([[7.5, 3.5], [15.5, 3.5], [15.5, 11.5], [7.5, 11.5]], dtype=torch.float64)
    traps = sq.expand(1, 1, 1, 4, 2)
    full = render_silhouettes_from_trapezoids(traps, (16, 32), tau=0, image_size=(32, 16))
    want = torch.zeros(16, 32, dtype=torch.float64)
    want[4:12, 8:16] = 1.0
    assert torch.equal(full[0, 0], want)
    half = render_silhouettes_from_trapezoids(traps, (8, 16), tau=0, image_size=(32, 16))
    want = torch.zeros(8, 16, dtype=torch.float64)
    want[2:6, 4:8] = 1.0
    assert torch.equal(half[0, 0], want)
    # soft values are the sigmoid of the exact distance (one part); beyond the support 0
    soft = render_silhouettes_from_trapezoids(traps, (16, 32), tau=1.5, image_size=(32, 16),
                                              support=math.inf)
    ys, xs = torch.meshgrid(torch.arange(16.0), torch.arange(32.0), indexing="ij")
    s = convex_polygon_sdf(torch.stack((xs, ys), -1).double(), sq)
    torch.testing.assert_close(soft[0, 0], torch.sigmoid(-s / 1.5), rtol=0, atol=1e-12)
    cut = render_silhouettes_from_trapezoids(traps, (16, 32), tau=1.5, image_size=(32, 16))
    assert (cut - soft).abs().max() < torch.sigmoid(torch.tensor(-8.0)) + 1e-12


def test_union_rule_and_chunks():
    a = torch.tensor([[2.0, 2.0], [8.0, 2.0], [8.0, 8.0], [2.0, 8.0]], dtype=torch.float64)
    traps = torch.stack((a, a + 3.0))[None, None].expand(5, 2, 2, 4, 2)   # two parts
    one = render_silhouettes_from_trapezoids(traps[:, :, :1], (12, 14), 1.0, support=math.inf)
    two = render_silhouettes_from_trapezoids(traps[:, :, 1:], (12, 14), 1.0, support=math.inf)
    both = render_silhouettes_from_trapezoids(traps, (12, 14), 1.0, support=math.inf)
    torch.testing.assert_close(both, 1 - (1 - one) * (1 - two))
    chunked = render_silhouettes_from_trapezoids(traps, (12, 14), 1.0, support=math.inf, chunk=2)
    torch.testing.assert_close(chunked, both, rtol=0, atol=0)
    valid = torch.ones(5, 2, 2, dtype=torch.bool)
    valid[:, :, 1] = False
    torch.testing.assert_close(
        render_silhouettes_from_trapezoids(traps, (12, 14), 1.0, valid=valid, support=math.inf),
        one)
    caps = render_silhouettes_from_trapezoids(traps, (12, 14), 0.0, caps=True)
    assert (caps >= render_silhouettes_from_trapezoids(traps, (12, 14), 0.0)).all()
    assert caps[0, 0, 5, 1] == 1.0                                   # the cap beyond p0-p3


def test_shapes_dtypes_devices(scene, dtype, device):
    cams, model, poses = scene
    cams = cams.to(device, dtype)
    model = BodyModel(BodyShape.default()).to(device=device, dtype=dtype)
    renderer = SilhouetteRenderer(model, cams, size=(30, 40), tau=1.0)
    out = renderer(poses.to(device, dtype))
    assert out.shape == (4, 4, 30, 40) and out.dtype == dtype and out.device == device
    assert (out >= 0).all() and (out <= 1).all() and (out.amax((-2, -1)) > 0.5).all()
    traps, visible = visible_trapezoids(model(poses.to(device, dtype)), cams)
    assert traps.shape == (4, 4, 10, 4, 2) and visible.all()


def test_cones_behind_the_camera_are_dropped(scene):
    cams, model, poses = scene
    eye = cams.centres[0]
    pose = poses[:1].clone()
    pose[0, 3:6] = eye - 300 * torch.nn.functional.normalize(cams.R[0, 2], dim=0)  # behind cam 0
    state = model(pose)
    traps, visible = visible_trapezoids(state, cams)
    assert not visible[0, 0].any() and visible[0, 1:].all()
    out = render_silhouettes(state, cams, size=(60, 80), tau=1.0)
    assert out[0, 0].max() == 0 and out[0, 1:].max() > 0.5
    unmasked = render_silhouettes_from_trapezoids(traps, (60, 80), 1.0, image_size=cams.image_size)
    assert unmasked[0, 0].max() > 0.5            # the mirrored projection would have been drawn


def test_gradcheck_corners():
    g = torch.Generator().manual_seed(3)
    traps = torch.tensor([[2.0, 2.5], [9.0, 3.0], [8.5, 8.0], [3.0, 7.5]], dtype=torch.float64)
    traps = (traps + 0.3 * torch.rand(2, 1, 2, 4, 2, generator=g, dtype=torch.float64))
    traps[:, :, 1] += 4.0
    traps.requires_grad_()
    weights = torch.rand(12, 16, generator=g, dtype=torch.float64)
    for support in (math.inf, 8.0):
        def f(t):        # weighted pixel sums keep the Jacobian small (few backward passes)
            out = render_silhouettes_from_trapezoids(t, (12, 16), tau=2.0, support=support)
            return (out * weights).sum((-2, -1))
        assert torch.autograd.gradcheck(f, (traps,), eps=1e-6, atol=1e-6)


def test_gradcheck_pose(scene):
    cams, model, poses = scene
    pose = poses[3:4].clone()
    dofs = [0, 3, 4, 5, 9, 16, 19]
    weights = torch.rand(12, 16, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    def f(x):
        p = pose.clone()
        p[0, dofs] = x
        out = render_silhouettes(model(p), cams, size=(12, 16), tau=2.0, support=math.inf)
        return (out * weights).sum((-2, -1))

    x = pose[0, dofs].clone().requires_grad_()
    assert torch.autograd.gradcheck(f, (x,), eps=1e-6, atol=1e-6)
    out = f(x)
    out.sum().backward()
    assert x.grad.abs()[1:4].min() > 0                               # translation moves it


def test_bad_inputs(scene):
    cams, model, poses = scene
    traps = torch.zeros(2, 4, 10, 4, 2)
    with pytest.raises(ValueError, match=r"expected trapezoids \[N, V, L, 4, 2\], got \[2, 4, 10, 3, 2\]"):
        render_silhouettes_from_trapezoids(traps[..., :3, :], (8, 8))
    with pytest.raises(ValueError, match=r"size \(H, W\)"):
        render_silhouettes_from_trapezoids(traps, (8, 0))
    with pytest.raises(ValueError, match="tau >= 0"):
        render_silhouettes_from_trapezoids(traps, (8, 8), tau=-1.0)
    with pytest.raises(ValueError, match=r"image_size .* V = 4, got \[3, 2\]"):
        render_silhouettes_from_trapezoids(traps, (8, 8), image_size=torch.ones(3, 2))
    with pytest.raises(ValueError, match=r"valid \[N, V, L\]"):
        render_silhouettes_from_trapezoids(traps, (8, 8), valid=torch.ones(2, 4, 9, dtype=bool))
    with pytest.raises(ValueError, match="chunk"):
        render_silhouettes_from_trapezoids(traps, (8, 8), chunk=0)
    with pytest.raises(TypeError, match="BodyState"):
        render_silhouettes(poses, cams)
    with pytest.raises(ValueError, match="float32 .* cameras are torch.float64"):
        render_silhouettes(BodyModel(BodyShape.default()).float()(poses.float()), cams)
    with pytest.raises(ValueError, match=r"expected pose \[N, 31\]"):
        SilhouetteRenderer(model, cams)(poses[:, :30])
