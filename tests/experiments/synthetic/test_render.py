import dataclasses

import pytest
import torch
import torch.nn.functional as F

from torchtrack.experiments.synthetic import (RenderSettings, SceneRenderer, body_primitives, default_rig,
                                       default_room, trace_room)
from torchtrack.experiments.synthetic.scene import BOX, FLOOR, WALL


def _dilate(masks: torch.Tensor, px: int) -> torch.Tensor:
    return F.max_pool2d(masks, 2 * px + 1, stride=1, padding=px)


def test_shapes_and_ranges(renderer, body):
    out = renderer.render(body.frame(0), index=0, seed=0, plate=True)
    V, (W, H) = 4, (160, 120)
    assert out.images.shape == (V, 3, H, W) and out.plate.shape == (V, 3, H, W)
    assert out.masks.shape == (V, 1, H, W) and out.images.dtype == torch.float32
    assert float(out.images.min()) >= 0 and float(out.images.max()) <= 1
    assert set(out.masks.unique().tolist()) == {0.0, 1.0}
    area = out.masks.mean(dim=(1, 2, 3))
    assert bool((area > 0.01).all()) and bool((area < 0.3).all())  # the person is well visible


def test_joints_fall_inside_masks(renderer, body, walk):
    cams = renderer.cameras
    inside, total = 0, 0
    for t in range(len(walk)):
        masks = renderer.render(body.frame(t), index=t).masks[:, 0]  # [V, H, W]
        proj = cams.project(walk.joints[t].to(torch.float32)[None])
        px = (proj.uv[:, 0] + 0.5).floor().long()  # nearest pixel [V, 15, 2]
        ok = proj.inside[:, 0]
        assert bool(ok.all())
        v = torch.arange(cams.num_views)[:, None].expand(-1, 15)
        inside += int(masks[v, px[..., 1], px[..., 0]].sum())
        total += px.shape[0] * px.shape[1]
    assert inside / total >= 0.95


def test_plates_differ_only_where_the_person_is(clean_renderer, body):
    out = clean_renderer.render(body.frame(1), index=1, plate=True)
    diff = (out.images - out.plate).abs().amax(dim=1, keepdim=True)
    outside = _dilate(out.masks, 1) == 0
    assert float(diff[outside].max()) == 0.0  # noise-free: exactly the same
    assert float(diff[out.masks > 0].mean()) > 0.05  # the person is visible on the plate's scene


def test_noisy_plates_match_outside_the_person(renderer, body):
    out = renderer.render(body.frame(1), index=1, plate=True)
    floor = renderer.floor_mask()
    outside = (_dilate(out.masks, 3) == 0) & ~floor  # the shadow falls on the floor only
    diff = (out.images - out.plate)[outside.expand(-1, 3, -1, -1)]
    # two independent noises of std 0.008 and gains within +-4 %
    assert float(diff.abs().mean()) < 0.03 and float(diff.std()) < 0.04
    inside = (out.images - out.plate).abs().amax(dim=1, keepdim=True)[out.masks > 0]
    assert float(inside.mean()) > 3 * float(diff.abs().mean())


def test_shadow_darkens_the_floor_under_the_body(rig, body):
    clean = RenderSettings().clean
    with_shadow = SceneRenderer(rig, settings=clean).render(body.frame(0), 0, plate=True)
    darker = (with_shadow.plate - with_shadow.images).mean(dim=1, keepdim=True)
    region = (with_shadow.masks == 0) & SceneRenderer(rig, settings=clean).floor_mask()
    assert float(darker[region].max()) > 0.05  # a shadow exists
    assert float(darker[region].min()) >= 0.0  # and only darkens


def test_same_seed_same_images_other_seed_other_noise(renderer, body):
    a = renderer.render(body.frame(2), index=2, seed=7)
    b = renderer.render(body.frame(2), index=2, seed=7)
    c = renderer.render(body.frame(2), index=2, seed=8)
    assert torch.equal(a.images, b.images) and torch.equal(a.masks, c.masks)
    d = a.images - c.images
    assert 0.005 < float(d.std()) < 0.03  # ~ sqrt(2) x 0.008 plus the gain difference


def test_lighting_changes_per_frame(renderer):
    p0, p1 = renderer.render_background(0), renderer.render_background(1)
    m0, m1 = p0.mean(dim=(1, 2, 3)), p1.mean(dim=(1, 2, 3))
    assert bool(((m0 - m1).abs() > 1e-4).any())  # gains differ
    assert bool(((m0 - m1).abs() < 0.05).all())  # by a few percent
    assert torch.equal(p0, renderer.render_background(0))


def test_static_room_has_texture_and_clutter(renderer):
    room = renderer.room_colour()
    edges = (room[..., 1:, :] - room[..., :-1, :]).abs().amax(dim=1)
    assert float((edges > 0.04).float().mean()) > 0.01  # background edges exist
    # the floor covers a good part of each view
    assert float(renderer.floor_mask().float().mean()) > 0.2


def test_trace_room_hits_floor_walls_boxes():
    room = default_room()
    o = torch.tensor([[0.0, 0.0, 1000.0], [0.0, 0.0, 1000.0], [1100.0, 0.0, 1500.0]], dtype=torch.float64)
    d = torch.tensor([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, -0.5]], dtype=torch.float64)
    d = F.normalize(d, dim=-1)
    hit = trace_room(room, o, d)
    assert hit.surface.tolist()[:2] == [FLOOR, WALL]
    assert torch.allclose(hit.depth[:2], torch.tensor([1000.0, 2500.0], dtype=torch.float64))
    assert int(hit.surface[2]) >= BOX  # the low cabinet against the +y wall
    assert float(hit.points[2, 1]) == pytest.approx(2100.0)  # its front face, at z = 450
    assert torch.allclose(hit.normals[2], torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64))
    assert torch.allclose(hit.normals[0], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))


def test_runs_on_device_and_dtype(device, dtype, walk):
    cams = default_rig(2, (48, 36), dtype=dtype, device=device)
    body = body_primitives(walk).to(device=device, dtype=dtype)
    out = SceneRenderer(cams).render(body.frame(0), 0)
    assert out.images.device.type == device.type and out.images.dtype == dtype
    assert float(out.masks.sum()) > 0


def test_bad_inputs(renderer, body):
    with pytest.raises(ValueError, match="one frame"):
        renderer.render(body, 0)
    with pytest.raises(ValueError, match="use body.to"):
        renderer.render(body.frame(0).to(dtype=torch.float64), 0)
    with pytest.raises(ValueError, match="from above"):
        RenderSettings(light_direction=(0.0, 0.0, -1.0))
    with pytest.raises(ValueError, match="noise_std"):
        RenderSettings(noise_std=-0.1)
    cams = default_rig(2, (48, 36))
    mixed = dataclasses.replace(cams, image_size=torch.tensor([[48, 36], [40, 30]]))
    with pytest.raises(ValueError, match="one image size"):
        SceneRenderer(mixed)
    with pytest.raises(TypeError, match="Cameras"):
        SceneRenderer("cam")
