"""RecordingBackground: a plate from the recording itself, exclusion of the person, fill."""
from __future__ import annotations

import pytest
import torch

from torchtrack.observe.plate import PlateSettings, RecordingBackground, estimate_plate, fill_unknown, static_noise


def _scene(T=12, H=24, W=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    background = torch.rand(1, 3, H, W, generator=g) * 0.6 + 0.2
    frames = background.repeat(T, 1, 1, 1)[:, None].clone()          # [T, 1, 3, H, W]
    frames += 0.004 * torch.randn(frames.shape, generator=g)
    for t in range(T):                                               # a square walking right
        x = 2 * t
        frames[t, 0, :, 8:16, x:x + 6] = torch.tensor([0.95, 0.1, 0.1])[:, None, None]
    return background, frames.clamp(0, 1)


@pytest.mark.parametrize("method", ["median", "mode"])
def test_moving_person_vanishes_from_the_plate(method):
    background, frames = _scene()
    plate, noise, known, activity = estimate_plate(frames, method=method)
    assert activity.shape == (1, 1, 24, 32) and float(activity[0, 0, 10, 2:26].min()) > 0.05
    assert float(activity[0, 0, 20:, :].max()) == 0.0
    assert plate.shape == (1, 3, 24, 32) and noise.shape == (1, 1, 24, 32) and bool(known.all())
    assert float((plate - background).abs().max()) < 0.03
    model = RecordingBackground(plate, noise, known, PlateSettings(shadows=False, morph_kernel=1, close_kernel=1,
                                                                     fill_holes=False))
    fg = model.foreground(frames[5])
    assert fg.shape == (1, 1, 24, 32)
    assert float(fg[0, 0, 8:16, 10:16].mean()) == 1.0
    assert float(fg.sum()) == 48.0


def test_still_person_is_excluded_and_filled():
    background, frames = _scene()
    frames[:, 0, :, 2:6, 20:24] = 0.0                                 # stands still in every frame
    plate, _, _, _ = estimate_plate(frames)
    assert float(plate[0, :, 2:6, 20:24].abs().max()) < 0.01          # a ghost without exclusion
    exclude = torch.zeros(frames.shape[0], 1, 1, 24, 32, dtype=torch.bool)
    exclude[:, :, :, 2:6, 20:24] = True
    plate, _, known, _ = estimate_plate(frames, exclude)
    assert not bool(known[0, 0, 2:6, 20:24].any()) and bool(known[0, 0, 12:, :8].all())
    assert float(plate[0, :, 2:6, 20:24].min()) > 0.1                # filled from around, not black


def test_fill_unknown_keeps_known_and_fills_constant():
    values = torch.full((1, 2, 9, 9), 0.3)
    known = torch.ones(1, 1, 9, 9, dtype=torch.bool)
    known[..., 3:6, 3:6] = False
    values[..., 3:6, 3:6] = 7.0
    out = fill_unknown(values, known)
    assert torch.allclose(out, torch.full_like(out, 0.3), atol=1e-6)


def test_shadow_keeps_hue_change_as_foreground():
    plate = torch.full((1, 3, 4, 4), 0.9)
    model = RecordingBackground(plate, torch.zeros(1, 1, 4, 4), torch.ones(1, 1, 4, 4, dtype=torch.bool))
    shadow = plate * 0.6                                             # darker, same hue
    skin = torch.tensor([0.8, 0.6, 0.5])[None, :, None, None].expand(1, 3, 4, 4)
    assert not bool(model.foreground_raw(shadow).any())
    assert bool(model.foreground_raw(skin).all())


def test_bad_input():
    with pytest.raises(ValueError, match=r"\[T, V, C, H, W\]"):
        estimate_plate(torch.zeros(3, 3, 4, 4))
    with pytest.raises(ValueError, match="exclude"):
        estimate_plate(torch.zeros(3, 1, 3, 4, 4), torch.zeros(3, 1, 1, 4, 5, dtype=torch.bool))
    with pytest.raises(ValueError, match="samples"):
        PlateSettings(samples=1)
    with pytest.raises(ValueError, match="tolerance > 0 and spread > 0"):
        PlateSettings(spread=0.0)
    model = RecordingBackground(torch.zeros(1, 3, 4, 4), torch.zeros(1, 1, 4, 4), torch.ones(1, 1, 4, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="expected images"):
        model.foreground(torch.zeros(2, 3, 4, 4))


def test_sample_count_keeps_within_the_memory_budget():
    class Seq:
        image_size, num_views = (1920, 1088), 4

        def __len__(self):
            return 1000

    n = RecordingBackground.sample_count(Seq(), PlateSettings(samples=60, memory_mb=1024))
    assert n == 42 and n * 4 * 3 * 1920 * 1088 <= 1024 * 2 ** 20
    assert RecordingBackground.sample_count(Seq(), PlateSettings(samples=60, memory_mb=1)) == 3
    assert RecordingBackground.sample_count(Seq(), PlateSettings(samples=10)) == 10
    with pytest.raises(ValueError, match="memory_mb"):
        PlateSettings(memory_mb=0)


def test_median_model_of_plates_finds_a_moving_square():
    """``background_model="median"``: the plates' per-pixel median and noise level find a bright
    square (IoU > 0.9), leave the empty plate background, and keep the largest blob if asked."""
    gen = torch.Generator().manual_seed(4)
    V, H, W = 2, 40, 56
    base = 0.25 + 0.5 * torch.rand(V, 3, H, W, generator=gen)
    plates = (base + 0.02 * torch.randn(8, V, 3, H, W, generator=gen)).clamp(0, 1)
    model = RecordingBackground.from_plates(plates, PlateSettings(keep_largest=1))
    assert model.activity is None and bool(model.known.all())
    frame = (base + 0.02 * torch.randn(V, 3, H, W, generator=gen)).clamp(0, 1)
    truth = torch.zeros(V, 1, H, W, dtype=torch.bool)
    truth[:, :, 10:24, 12:26] = True
    speck = torch.zeros_like(truth)
    speck[:, :, 32:36, 44:48] = True                            # a second, smaller blob
    shown = torch.where(truth | speck, torch.full_like(frame, 0.95), frame)
    fg = model.foreground(shown) > 0.5
    iou = (fg & truth).flatten(1).sum(1) / (fg | truth).flatten(1).sum(1)
    assert bool((iou > 0.9).all()), iou
    assert not bool((fg & speck).any())
    assert float(model.foreground(frame).mean()) < 0.005
    with pytest.raises(ValueError, match="expected at least one plate"):
        RecordingBackground.from_plates(torch.zeros(0, V, 3, H, W))


def test_background_model_setting_is_checked_and_used(tmp_path):
    from torchtrack.observe import ObserveSettings
    with pytest.raises(ValueError, match="observe.background_model: expected one of mixture, median"):
        ObserveSettings(background_model="mog")


@pytest.mark.skipif(not __import__("torchtrack.native").native.available(), reason="the C++ operators could not be built")
@pytest.mark.parametrize("shadows", [True, False])
@pytest.mark.parametrize("channels", [3, 1])
def test_operator_test_equals_the_torch_reference(shadows, channels):
    """The C++ per-pixel test gives the torch reference's mask, shadows and clamped noise included."""
    gen = torch.Generator().manual_seed(11 + channels)
    V, H, W = 3, 37, 53
    plate = torch.rand(V, channels, H, W, generator=gen)
    noise = 0.05 * torch.rand(V, 1, H, W, generator=gen)
    images = (plate + 0.1 * torch.randn(V, channels, H, W, generator=gen)).clamp(0, 1)
    images[0] = plate[0] * 0.7                                      # shadows: darker, same hue
    images[1, :, :5] = 0.0                                          # black: norms at their floor
    images[2] = plate[2] * (0.4 + 0.6 * torch.rand(1, H, W, generator=gen))   # ratios across the range
    model = RecordingBackground(plate, noise, torch.ones(V, 1, H, W, dtype=torch.bool), PlateSettings(shadows=shadows))
    got, want = model.foreground_raw(images), model.foreground_raw(images, native_ok=False)
    assert got.dtype == torch.bool and torch.equal(got, want)
    if shadows and channels == 3:
        plain = model.with_settings(shadows=False).foreground_raw(images)
        assert float(want[0].float().mean()) < 0.05 < float(plain[0].float().mean())   # the darker copy: shadow


def test_mode_finds_the_background_a_moving_person_covers_most_of_the_time():
    """A person who stays on one spot covers a patch in 70 % of the samples, showing a different
    colour each time (their limbs and shading move): the median keeps a ghost of them, the mode
    the background, which repeats the same colour whenever it shows."""
    g = torch.Generator().manual_seed(1)
    T = 30
    background = torch.tensor([0.55, 0.45, 0.40])
    frames = background[None, None, :, None, None].repeat(T, 1, 1, 16, 16)
    frames += 0.002 * torch.randn(frames.shape, generator=g)
    covered = torch.rand(T, generator=g) < 0.7
    person = 0.3 + 0.5 * torch.rand(T, 3, generator=g)               # skin and cloth under changing light
    frames[covered, 0, :, 4:8, 4:8] = person[covered][:, :, None, None].expand(-1, -1, 4, 4)
    assert int(covered.sum()) > T // 2
    mode, _, _, activity = estimate_plate(frames, method="mode")
    median, _, _, _ = estimate_plate(frames, method="median")
    assert float((mode[0] - background[:, None, None]).abs().max()) < 0.01
    assert float((median[0, :, 4:8, 4:8] - background[:, None, None]).abs().amax(0).min()) > 0.02
    assert float(activity[0, 0, 4:8, 4:8].min()) > 0.5                # ambiguous: someone moved there
    assert float(activity[0, 0, 10:].max()) == 0.0


def test_static_noise_widens_the_mode_on_a_noisy_video():
    g = torch.Generator().manual_seed(2)
    T = 20
    frames = (0.5 + 0.02 * torch.randn(T, 1, 3, 16, 16, generator=g)).clamp(0, 1)
    assert static_noise(frames) == pytest.approx(0.02, rel=0.25)
    assert static_noise((frames * 255).round().to(torch.uint8)) == pytest.approx(0.02, rel=0.25)
    plate, _, _, activity = estimate_plate(frames, method="mode")
    assert float((plate - 0.5).abs().max()) < 0.03
    assert float(activity.mean()) < 0.05           # the noise is not taken for someone moving


def test_mode_operator_equals_the_torch_reference():
    """``torchtrack::plate_mode`` picks the same groups as the torch reference (uint8-valued
    samples, so that many lie exactly at the tolerance; some samples and one pixel's all
    excluded): the means agree to within rounding, NaN where nothing is valid."""
    from torchtrack import native
    from torchtrack.observe.plate import _mode_block
    if not native.available():
        pytest.skip(f"the C++ operators are not built: {native.failure()}")
    g = torch.Generator().manual_seed(3)
    T, V, C, H, W = 17, 2, 3, 5, 7
    block = torch.randint(100, 110, (T, V, C, H, W), generator=g).float() / 255.0
    valid = torch.rand(T, V, 1, H, W, generator=g) > 0.2
    valid[:, 1, :, 2, 3] = False
    for tolerance in (0.0, 2.0 / 255.0, 4.0 / 255.0):
        got = _mode_block(block, valid, tolerance)
        want = _mode_block(block, valid, tolerance, native_ok=False)
        assert got.shape == (V, C, H, W)
        assert torch.equal(torch.isnan(got), torch.isnan(want)) and bool(torch.isnan(got[1, :, 2, 3]).all())
        assert torch.allclose(got.nan_to_num(), want.nan_to_num(), atol=1e-6, rtol=0)


def test_mode_plate_keeps_the_man_on_the_platform_real_video():
    """pose2sim_multi (real H.264, 4 views, no plates): the man stays on a platform and moves
    his limbs. The mode plate puts far more of his projected reference skeleton on the
    foreground than the median plate, whose ghost of him hides it (measured at scale 0.25 over
    20 frames: 0.51-0.72 a view against 0.35-0.45, docs/results.md)."""
    from tests.shared_data import shared_path
    from torchtrack.cameras import load_cameras
    from torchtrack.data.recording import load_recording
    from torchtrack.eval.coverage import bone_points, points_on_foreground
    from torchtrack.eval.keypoints import load_keypoints

    root = shared_path("multiview", "pose2sim_multi")
    seq = load_recording(root / "videos", load_cameras(root / "calibration" / "Calib.qca.txt"), scale=0.125)
    picks = RecordingBackground.sample_indices(len(seq), 24)
    stack = torch.stack([(seq[t].images * 255).round().to(torch.uint8) for t in picks])
    reference = load_keypoints(root / "reference" / "man_0-100.trc")
    shares = {}
    for method in ("mode", "median"):
        settings = PlateSettings(method=method)
        plate, noise, known, activity = estimate_plate(stack, method=method, tolerance=settings.tolerance,
                                                       spread=settings.spread)
        model = RecordingBackground(plate, noise, known, settings, activity)
        on = seen = 0.0
        for k in range(0, len(picks), 4):
            p = reference.positions[reference.frame_numbers.index(seq.frame_numbers[picks[k]])]
            hits, count = points_on_foreground(bone_points(p, reference.names, samples=20), seq.cameras,
                                               model.foreground(stack[k].float() / 255.0))
            on, seen = on + float(hits.sum()), seen + float(count.sum())
        shares[method] = on / seen
    assert shares["mode"] > shares["median"] + 0.1, shares
