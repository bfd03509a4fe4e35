"""Gaussian-mixture background model on synthetic scenes; clean-up and connected components."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from torchtrack.observe.background import (
    BackgroundModel,
    MixtureParams,
    classify_foreground,
    clean_mask,
    connected_components,
    dilate,
    erode,
    filter_blobs,
    init_mixture,
    update_mixture,
)

V, H, W = 2, 40, 56


def _scene(channels: int, frames: int, dtype=torch.float32, device="cpu", seed=0):
    """Static textured background plus N(0, 0.02) noise per frame: [T, V, C, H, W]."""
    gen = torch.Generator().manual_seed(seed)
    base = 0.25 + 0.5 * torch.rand(V, channels, H, W, generator=gen, dtype=torch.float64)
    noise = 0.02 * torch.randn(frames, V, channels, H, W, generator=gen, dtype=torch.float64)
    return base, (base + noise).clamp(0, 1).to(device=device, dtype=dtype)


def _square_mask(t: int) -> torch.Tensor:
    """[V, 1, H, W] bool: a 12 x 12 square moving right by 3 px a frame (shifted per view)."""
    mask = torch.zeros(V, 1, H, W, dtype=torch.bool)
    for v in range(V):  # test data construction only
        r, c = 8 + 4 * v, 4 + 3 * t
        mask[v, 0, r : r + 12, c : c + 12] = True
    return mask


def _iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    a, b = a.bool(), b.bool()
    return (a & b).flatten(1).sum(1) / (a | b).flatten(1).sum(1).clamp(min=1)


def _paint_square(images: torch.Tensor, mask: torch.Tensor, seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    colour = torch.rand(images.shape, generator=gen, dtype=torch.float64)
    colour = (0.9 + 0.1 * colour).to(images)  # bright object, far from the 0.25..0.75 background
    return torch.where(mask.to(images.device), colour, images)


@pytest.mark.parametrize("channels", [1, 3], ids=["grey", "colour"])
def test_moving_square_iou(channels, device, dtype):
    _, plates = _scene(channels, 30, dtype, device)
    model = BackgroundModel(components=3, morph_kernel=3).fit(plates[:20])
    for t in range(20, 30):
        truth = _square_mask(t - 20)
        fg = model.foreground(_paint_square(plates[t], truth, seed=t))
        assert fg.shape == (V, 1, H, W) and fg.dtype == dtype and fg.device.type == device.type
        assert set(fg.unique().tolist()) <= {0.0, 1.0}
        assert (_iou(fg.cpu(), truth) > 0.9).all()
        # The empty plate itself is (almost) all background.
        assert float(model.foreground(plates[t]).mean()) < 0.005


@pytest.mark.parametrize("channels", [1, 3], ids=["grey", "colour"])
def test_online_update_learns_and_keeps_detecting_a_moving_object(channels):
    # 20 empty frames learnt online, then a square crossing the view at 6 px a frame (each
    # pixel covered for 2 frames, too short to be absorbed at this learning rate and ratio).
    _, plates = _scene(channels, 27)
    model = BackgroundModel(components=4, learning_rate=0.02, background_ratio=0.8, morph_kernel=3)
    ious = []
    for t in range(27):
        truth = _square_mask(2 * (t - 20)) if t >= 20 else torch.zeros(V, 1, H, W, dtype=torch.bool)
        images = _paint_square(plates[t], truth, seed=t)
        if t >= 20:
            ious.append(_iou(model.foreground(images), truth))
        model.update(images)
    assert model.state.frames_seen == 27
    assert (torch.stack(ious) > 0.9).all()
    weights = model.state.weights
    assert torch.allclose(weights.sum(1), torch.ones_like(weights.sum(1)))
    # A still object is absorbed into the background eventually (here after 40 more frames).
    still = _paint_square(plates[0], _square_mask(0), seed=0)
    for _ in range(40):
        model.update(still)
    assert float(model.foreground(still).sum()) == 0.0


@pytest.mark.parametrize("channels", [1, 3], ids=["grey", "colour"])
def test_shadow_suppression(channels, dtype):
    _, plates = _scene(channels, 21, dtype)
    region = torch.zeros(V, 1, H, W, dtype=torch.bool)
    region[..., 10:30, 15:40] = True
    darkened = torch.where(region, plates[20] * 0.6, plates[20])  # same chromaticity, 40 % darker
    kwargs = dict(components=3, morph_kernel=3)
    with_shadows = BackgroundModel(shadows=True, shadow_tau=0.5, **kwargs).fit(plates[:20])
    without = BackgroundModel(shadows=False, **kwargs).fit(plates[:20])
    assert float(with_shadows.foreground(darkened)[region].mean()) < 0.01
    assert float(without.foreground(darkened)[region].mean()) > 0.99
    # Darker than tau is not a shadow; a real (bright) object is never one.
    too_dark = torch.where(region, plates[20] * 0.3, plates[20])
    assert float(with_shadows.foreground(too_dark)[region].mean()) > 0.99
    bright = _paint_square(plates[20], region, seed=3)
    assert float(with_shadows.foreground(bright)[region].mean()) > 0.99


def test_shadow_needs_similar_chromaticity():
    _, grey = _scene(1, 21)
    gen = torch.Generator().manual_seed(7)
    plates = grey.expand(-1, -1, 3, -1, -1) + 0.01 * torch.randn(21, V, 3, H, W, generator=gen)
    region = torch.zeros(V, 1, H, W, dtype=torch.bool)
    region[..., 10:30, 15:40] = True
    model = BackgroundModel(components=3, shadows=True, morph_kernel=3).fit(plates[:20])
    shade = torch.where(region, plates[20] * 0.6, plates[20])
    assert float(model.foreground(shade)[region].mean()) < 0.01
    tint = torch.tensor([0.8, 0.2, 0.8]).view(1, 3, 1, 1)  # as dark on average, but green
    tinted = torch.where(region, plates[20] * tint, plates[20])  # drops 4 times as much
    assert float(model.foreground(tinted)[region].mean()) > 0.99


def test_fit_tensor_equals_iterable_and_is_pure():
    _, plates = _scene(3, 8)
    a = BackgroundModel(components=3).fit(plates)
    b = BackgroundModel(components=3).fit(list(plates))
    for f in ("weights", "means", "variances"):
        assert torch.equal(getattr(a.state, f), getattr(b.state, f))
    params = MixtureParams(components=3)
    before = a.state
    snapshot = before.means.clone()
    after = update_mixture(before, plates[0], params)
    assert torch.equal(before.means, snapshot) and after.frames_seen == before.frames_seen + 1


def test_first_frame_and_running_mean():
    # alpha = 1/(t+1) early: a model fitted on frames that all match one component holds their
    # running mean.
    _, plates = _scene(1, 10)
    state = init_mixture(plates[0], 2)
    params = MixtureParams(components=2, complexity_prior=0.0, variance_max=1.0, variance_init=0.25)
    for t in range(10):
        state = update_mixture(state, plates[t], params)
    assert torch.allclose(state.weights.amax(1), torch.ones(V, 1, H, W))
    heavy = state.means.gather(1, state.weights.argmax(1, keepdim=True))[:, 0]
    assert torch.allclose(heavy, plates.mean(0), atol=1e-5)


def test_classify_foreground_raw_and_variance_floor():
    _, plates = _scene(1, 20)
    params = MixtureParams(components=3)
    state = init_mixture(plates[0], 3)
    for t in range(20):
        state = update_mixture(state, plates[t], params)
    assert float(state.variances[state.weights > 0].min()) >= params.variance_min * (1 - 1e-6)
    # 0.25 above the plate: > 3 sigma even for a new component (sigma_init = 15 / 255).
    raw = classify_foreground(state, plates[0] + 0.25, params)
    assert raw.dtype == torch.bool and raw.shape == (V, 1, H, W) and bool(raw.all())


def test_to_moves_state(dtype):
    _, plates = _scene(3, 6)
    model = BackgroundModel(components=3).fit(plates)
    ref = model.foreground(plates[0])
    model.to(dtype=dtype)
    assert model.state.means.dtype == dtype and model.state.weights.dtype == dtype
    assert torch.equal(model.foreground(plates[0].to(dtype)), ref.to(dtype))


def test_clean_mask_opening_then_closing():
    mask = torch.zeros(1, 1, 30, 30, dtype=torch.bool)
    mask[0, 0, 5:20, 5:20] = True
    mask[0, 0, 10, 10] = False  # a one-pixel hole: closed
    mask[0, 0, 25, 25] = True  # an isolated pixel: opened away
    out = clean_mask(mask, kernel_size=3)
    want = torch.zeros_like(mask)
    want[0, 0, 5:20, 5:20] = True
    assert torch.equal(out, want)
    assert torch.equal(clean_mask(mask, kernel_size=1), mask)


@pytest.mark.parametrize("size", [1, 2, 3, 4, 7, 15])
def test_dilate_erode_equal_square_pooling_of_the_replicated_map(size):
    """The separable shifted maxima are the size x size max-pooling of the edge-replicated map."""
    gen = torch.Generator().manual_seed(size)
    x = torch.rand(3, 1, 23, 31, generator=gen)
    x[1] = (x[1] > 0.8).float()
    lo, hi = size // 2, size - 1 - size // 2
    pool = lambda y: torch.nn.functional.max_pool2d(  # noqa: E731
        torch.nn.functional.pad(y, (lo, hi, lo, hi), mode="replicate"), size, stride=1)
    assert torch.equal(dilate(x, size), pool(x))
    assert torch.equal(erode(x, size), -pool(-x))
    assert dilate(x, size).shape == x.shape
    b = x[1:2] > 0.5                                       # bool masks stay bool, same values
    assert dilate(b, size).dtype == torch.bool and torch.equal(dilate(b, size).float(), pool(b.float()))
    assert torch.equal(erode(b, size).float(), -pool(-b.float()))


def test_connected_components_on_a_device_stay_on_it(device):
    """On a non-CPU device the labels come from the torch union-find there (no host copy), the
    same labels as scipy's on the CPU."""
    gen = torch.Generator().manual_seed(9)
    masks = torch.rand(2, 1, 40, 45, generator=gen) < 0.45
    from torchtrack.observe.morphology import connected_components_torch
    assert torch.equal(connected_components_torch(masks), connected_components(masks))
    on = masks.to(device)
    labels = connected_components(on)
    assert labels.device.type == device.type and torch.equal(labels.cpu(), connected_components(masks))


def test_connected_components_hand_example():
    m = torch.zeros(1, 1, 6, 7, dtype=torch.bool)
    m[0, 0, 0, 0] = m[0, 0, 1, 1] = True  # diagonal neighbours: one 8-connected blob
    m[0, 0, 3:6, 4:7] = True
    m[0, 0, 5, 0] = True
    labels = connected_components(m)[0, 0]
    assert labels[0, 0] == labels[1, 1] == 0
    assert int(labels[3, 4]) == 3 * 7 + 4 and bool((labels[3:6, 4:7] == 25).all())
    assert labels[5, 0] == 35
    assert bool((labels[~m[0, 0]] == -1).all())


def test_connected_components_match_opencv():
    cv2 = pytest.importorskip("cv2")
    gen = torch.Generator().manual_seed(5)
    masks = torch.rand(3, 1, 50, 60, generator=gen) < 0.45  # many blobs, some long and snaky
    labels = connected_components(masks)
    for v in range(3):  # compare with the reference per view
        n, ref = cv2.connectedComponents(masks[v, 0].numpy().astype(np.uint8), connectivity=8)
        ours = labels[v, 0].numpy()
        fg = ref > 0
        pairs = set(zip(ref[fg].tolist(), ours[fg].tolist()))
        assert len(pairs) == n - 1 == len(np.unique(ours[fg]))  # the same partition


def test_filter_blobs():
    m = torch.zeros(2, 1, 20, 20, dtype=torch.bool)
    m[:, :, 0:5, 0:5] = True  # 25 px
    m[:, :, 10:13, 10:13] = True  # 9 px
    m[1, :, 17:19, 0:2] = True  # 4 px, view 1 only
    assert torch.equal(filter_blobs(m), m)
    small_gone = filter_blobs(m, min_area=10)
    assert small_gone.flatten(1).sum(1).tolist() == [25, 25]
    largest_two = filter_blobs(m, keep_largest=2)
    assert largest_two.flatten(1).sum(1).tolist() == [34, 34]
    model = BackgroundModel(keep_largest=1, morph_kernel=0)
    assert model.keep_largest == 1


def test_keep_largest_in_foreground():
    _, plates = _scene(1, 21)
    img = plates[20].clone()
    img[:, :, 5:20, 5:20] = 1.0
    img[:, :, 30:34, 40:44] = 1.0
    fg = BackgroundModel(components=3, morph_kernel=3, keep_largest=1).fit(plates[:20]).foreground(img)
    assert fg.flatten(1).sum(1).tolist() == [225.0, 225.0]
    fg = BackgroundModel(components=3, morph_kernel=3, min_blob_area=20).fit(plates[:20]).foreground(img)
    assert fg.flatten(1).sum(1).tolist() == [225.0, 225.0]


@pytest.mark.parametrize(
    "kwargs",
    [
        {"components": 0},
        {"learning_rate": 0.0},
        {"learning_rate": 1.5},
        {"match_threshold": -1.0},
        {"background_ratio": 0.0},
        {"variance_min": 0.0},
        {"variance_init": 10.0},
        {"shadow_tau": 0.0},
        {"morph_kernel": -1},
        {"min_blob_area": -3},
        {"keep_largest": 0},
    ],
)
def test_bad_parameters(kwargs):
    with pytest.raises(ValueError, match="expected"):
        BackgroundModel(**kwargs)


def test_bad_inputs():
    _, plates = _scene(3, 3)
    model = BackgroundModel(components=2)
    with pytest.raises(RuntimeError, match="fit"):
        model.foreground(plates[0])
    with pytest.raises(ValueError, match=r"\[T, V, C, H, W\]"):
        model.fit(plates[0])
    with pytest.raises(ValueError, match="at least one frame"):
        model.fit([])
    model.fit(plates)
    with pytest.raises(ValueError, match="like the background model"):
        model.foreground(plates[0, :, :1])
    with pytest.raises(ValueError, match="like the background model"):
        model.update(plates[0, :1])
    with pytest.raises(ValueError, match=r"\[V, C, H, W\]"):
        model.foreground(plates[0, 0])
    with pytest.raises(TypeError, match="floating-point"):
        model.foreground((plates[0] * 255).to(torch.uint8))
    with pytest.raises(ValueError, match=r"\[V, 1, H, W\]"):
        connected_components(torch.zeros(2, 2, 5, 5))


def test_state_is_frozen_dataclass():
    _, plates = _scene(1, 2)
    model = BackgroundModel(components=2).fit(plates)
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.state.frames_seen = 0


@pytest.mark.skipif(not __import__("torchtrack.native").native.available(), reason="the C++ operators could not be built")
@pytest.mark.parametrize("channels", [1, 3], ids=["grey", "colour"])
@pytest.mark.parametrize("shadows", [True, False])
def test_operator_test_equals_the_torch_reference(channels, shadows):
    """The C++ per-pixel test gives the torch reference's two masks (with and without the shadow
    test) on a learnt mixture, shadows and pixels near the match threshold included."""
    _, plates = _scene(channels, 12, seed=2)
    model = BackgroundModel(components=3, shadows=shadows).fit(plates)
    gen = torch.Generator().manual_seed(channels)
    frame = _paint_square(plates[-1], _square_mask(2), seed=1)
    frame[0] = frame[0] * (0.4 + 0.6 * torch.rand(1, H, W, generator=gen))        # shadow ratios
    frame[1] = plates[-1][1] + 0.08 * torch.randn(channels, H, W, generator=gen)  # near the threshold
    frame = frame.clamp(0, 1)
    comp = model._components()
    got = classify_foreground(model.state, frame, model.params, with_shadows=True, components=comp)
    want = classify_foreground(model.state, frame, model.params, with_shadows=True, components=comp, native_ok=False)
    assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
    assert 0.01 < float(want[1][1].float().mean()) < 0.99        # the near-threshold view has both answers
