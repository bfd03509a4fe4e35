"""The multi-view floor-shadow check: floor shadows stay shadows, a limb the test removed does not."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.experiments.synthetic import default_rig
from torchtrack.observe import BackgroundModel, ObserveSettings
from torchtrack.observe.morphology import dilate
from torchtrack.observe.shadows import FloorShadows, floor_shadows

H, W = 120, 160


def _rig(dtype=torch.float64, device="cpu"):
    """The benchmark's four corner cameras (with lens distortion), 160 x 120."""
    return default_rig(4, (W, H), dtype=dtype, device=device)


def _paint(cameras, points):
    """[V, 1, H, W] bool: where the world points [P, 3] project, dilated into solid regions."""
    p = cameras.project(points[None].to(cameras.dtype))
    mask = torch.zeros(cameras.num_views, 1, H, W)
    for v in range(cameras.num_views):
        ok = p.inside[v, 0]
        mask[v, 0, p.uv[v, 0, ok, 1].round().long().clamp(0, H - 1), p.uv[v, 0, ok, 0].round().long().clamp(0, W - 1)] = 1
    return dilate(mask, 3) > 0.5


def _scene(cameras):
    """A floor shadow (a disc on the floor seen by every view) and a forearm (a rod 1 m above
    the floor); returns (shadow, limb) [V, 1, H, W] bool masks."""
    r, a = torch.meshgrid(torch.linspace(0, 300, 16), torch.linspace(0, 2 * math.pi, 48), indexing="ij")
    disc = torch.stack((600 + r * torch.cos(a), r * torch.sin(a), torch.zeros_like(r)), -1).reshape(-1, 3)
    s = torch.linspace(0, 1, 60)[:, None]
    rod = torch.tensor([[-200.0, -300.0, 1000.0]]) * (1 - s) + torch.tensor([[-200.0, 100.0, 1000.0]]) * s
    return _paint(cameras, disc.double()), _paint(cameras, rod.double())


def test_floor_shadows_keep_the_floor_and_return_the_limb(dtype):
    cams = _rig(dtype)
    shadow, limb = _scene(cams)
    limb_only = limb & ~shadow
    # the shadow test took out the floor shadow in every view, and the forearm in view 0
    removed = shadow.clone()
    removed[0] |= limb_only[0]
    changed = shadow | limb                       # the forearm differs from the background in every view
    confirmed = floor_shadows(removed, changed, cams)
    assert confirmed.dtype == torch.bool and confirmed.shape == removed.shape
    assert not bool((confirmed & ~removed).any())
    assert float((confirmed & shadow).sum()) / float(shadow.sum()) > 0.9   # the floor shadow stays
    assert float((confirmed[0] & limb_only[0]).sum()) / float(limb_only[0].sum()) < 0.1   # the limb is back

    keep = FloorShadows(cams).keep(changed & ~removed, changed)
    assert float((keep[0] & limb_only[0]).sum()) / float(limb_only[0].sum()) > 0.9
    assert float((keep & shadow & ~limb).sum()) / float((shadow & ~limb).sum()) < 0.1


def test_a_shadow_one_view_alone_sees_changed_is_not_confirmed():
    cams = _rig()
    shadow, _ = _scene(cams)
    removed = shadow.clone()
    changed = shadow.clone()
    changed[1:] = False                          # the other views see that floor unchanged
    confirmed = floor_shadows(removed, changed, cams)
    assert float(confirmed[0].sum()) < 0.1 * float(shadow[0].sum())


def test_floor_height_moves_the_plane():
    cams = _rig()
    shadow, _ = _scene(cams)
    # the disc drawn at z = 0 is not consistent with a floor 400 mm higher
    on_floor = floor_shadows(shadow, shadow, cams).sum()
    raised = floor_shadows(shadow, shadow, cams, floor_z_mm=400.0).sum()
    assert float(raised) < 0.5 * float(on_floor)


def test_floor_shadows_empty_and_bad_shapes():
    cams = _rig()
    none = torch.zeros(4, 1, H, W, dtype=torch.bool)
    assert not bool(floor_shadows(none, none, cams).any())
    with pytest.raises(ValueError, match="expected removed and changed"):
        floor_shadows(none[:, 0], none[:, 0], cams)
    with pytest.raises(ValueError, match="3 views of masks but 4 cameras"):
        floor_shadows(none[:3], none[:3], cams)


def test_mixture_foreground_with_the_floor_check_keeps_a_darker_limb():
    """A forearm darker than the floor with the floor's hue is a 'shadow' to the per-pixel test;
    with the check it is foreground, and the real floor shadow is not."""
    cams = _rig(torch.float32)
    shadow, limb = _scene(cams)
    plates = torch.full((6, 4, 3, H, W), 0.6)
    plates += 0.01 * torch.randn(plates.shape, generator=torch.Generator().manual_seed(0))
    model = BackgroundModel.from_settings(ObserveSettings(keep_largest=0, fill_holes=False, morph_kernel=1,
                                                          close_kernel=1, shadow_value=0.0))
    model.fit(p for p in plates)
    image = plates[0].clone()
    image[shadow.expand(-1, 3, -1, -1)] *= 0.6      # darker, same hue: a shadow to the test
    image[limb.expand(-1, 3, -1, -1)] *= 0.7        # the forearm too
    plain = model.foreground(image) > 0.5
    checked = model.foreground(image, floor=FloorShadows(cams)) > 0.5
    limb_only = limb & ~shadow
    assert float((plain & limb_only).sum()) < 0.1 * float(limb_only.sum())
    assert float((checked & limb_only).sum()) > 0.9 * float(limb_only.sum())
    assert float((checked & shadow & ~limb).sum()) < 0.1 * float((shadow & ~limb).sum())
