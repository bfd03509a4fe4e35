"""A background estimated from the recording itself, for videos without empty-scene plates.

Ordinary recordings have no frame of the empty room. The background is then a robust per-pixel
statistic of frames sampled evenly over the recording (:func:`estimate_plate`), with the median
absolute deviation around it as the pixel's noise. By default the statistic is the per-pixel
**mode**: the mean of the largest group of samples that agree within a couple of grey levels.
A static background repeats the same colour (up to the video's noise) in every sample in which
it shows, while a person who moves over a pixel shows a different patch of skin or cloth, under
different shading, in each sample: so the background wins the vote even where the person covers
the pixel in most samples (a person who stays on one spot but moves their limbs), where the
median would keep a ghost of them. A bystander who stands still repeats the same colour too,
stays in the plate, and so is background, as they should be.

A person who stays entirely still stays in either statistic as a ghost, and the foreground
becomes "person now XOR ghost". Every sample can therefore be excluded where the tracked person
is (``exclude``: the projection of the body, or of a generous volume around the person's located
centre): the plate is then the statistic over the frames in which the pixel was not covered,
and pixels covered in almost every sample (``min_known``) are filled from the known plate around
them (:func:`fill_unknown`, a push-pull pyramid fill).

:meth:`RecordingBackground.foreground` compares a frame with the plate: a pixel is foreground
where its colour differs from the plate by more than ``threshold`` noise levels in some channel.
The shadow test keeps the chromaticity strict (a shadow darkens a surface without changing its
hue), so skin in front of a bright wall, which darkens and changes hue, stays foreground.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F

from torchtrack import native
from torchtrack.observe.morphology import clean_mask

__all__ = ["PlateSettings", "RecordingBackground", "estimate_plate", "fill_unknown", "static_noise"]


@dataclass(frozen=True)
class PlateSettings:
    """How a recording's own background is estimated and used.

    Attributes:
        samples: frames sampled evenly over the recording.
        memory_mb: at most this much memory for the samples (uint8): at full resolution fewer
            frames are sampled (4 x 1088x1920 views: 42 frames a GiB).
        method, tolerance: the per-pixel statistic (see :func:`estimate_plate`): ``"mode"``
            groups samples within ``tolerance`` per channel (2 grey levels: static pixels of
            a compressed video repeat to within 1), widened to twice the video's own noise
            where that is larger (:func:`static_noise`); ``"median"``: the per-channel median.
        spread: the window (3 x ``spread``) within which samples count as the plate's own noise,
            beyond which as someone passing (the noise and activity of :func:`estimate_plate`).
        min_known: share of the samples in which a pixel must be uncovered (not excluded) for
            its plate value to be its own median; other pixels are filled from around them.
        threshold: foreground where ``|image - plate|`` exceeds this many noise levels in some
            channel.
        noise_floor: lowest noise level (intensity scale [0, 1]): video compression and sensor
            noise leave a few grey levels even on a static pixel.
        noise_ceiling: highest noise level: a pixel that changes in many samples (a bystander
            who moves about) keeps a usable threshold.
        shadows: detect cast shadows (darker by a ratio in ``[shadow_low, shadow_high]`` with the
            hue kept within ``shadow_chroma``) and report them as background.
        shadow_low, shadow_high: brightness ratio range of a shadow.
        shadow_chroma: largest change of normalised colour (``x / |x|``) of a shadow.
        morph_kernel, close_kernel, fill_holes, keep_largest: clean-up of the binary mask
            (opening, closing, hole filling, the largest blobs kept per view, 0: all), as
            :func:`~torchtrack.observe.morphology.clean_mask`.
        active_share, active_value: background pixels where at least ``active_share`` of the
            samples differed from the plate (someone moved there, so the plate may hold a ghost
            of them) get the foreground value ``active_value`` (0.5: ambiguous) instead of 0;
            0: plain binary maps.
    """

    samples: int = 60
    memory_mb: int = 1024
    method: str = "mode"
    tolerance: float = 2.0 / 255.0
    spread: float = 10.0 / 255.0
    min_known: float = 0.15
    threshold: float = 4.0
    noise_floor: float = 6.0 / 255.0
    noise_ceiling: float = 20.0 / 255.0
    shadows: bool = True
    shadow_low: float = 0.45
    shadow_high: float = 0.92
    shadow_chroma: float = 0.035
    morph_kernel: int = 3
    close_kernel: int = 5
    fill_holes: bool = True
    keep_largest: int = 0
    active_share: float = 0.15
    active_value: float = 0.5

    def __post_init__(self):
        if not self.memory_mb > 0:
            raise ValueError(f"PlateSettings.memory_mb: expected > 0, got {self.memory_mb}")
        if int(self.samples) < 3:
            raise ValueError(f"PlateSettings.samples: expected >= 3, got {self.samples}")
        if not (self.tolerance > 0 and self.spread > 0):
            raise ValueError(f"PlateSettings: expected tolerance > 0 and spread > 0, got {self.tolerance}, {self.spread}")
        if not 0.0 < self.min_known <= 1.0:
            raise ValueError(f"PlateSettings.min_known: expected in (0, 1], got {self.min_known}")
        if not (self.threshold > 0 and 0 < self.noise_floor <= self.noise_ceiling):
            raise ValueError(f"PlateSettings: expected threshold > 0 and 0 < noise_floor <= noise_ceiling, got "
                             f"{self.threshold}, {self.noise_floor}, {self.noise_ceiling}")


def fill_unknown(values: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
    """Fill unknown pixels from the known ones around them (push-pull pyramid).

    Args:
        values: [B, C, H, W] maps.
        known: [B, 1, H, W] bool, True where ``values`` holds a value.
    Returns:
        [B, C, H, W]: known pixels unchanged, unknown ones the average of the nearest known
        neighbourhood, at the coarsest pyramid level that has one.
    """
    weight = known.to(values.dtype)
    if bool(known.all()) or not bool(known.any()):
        return values
    levels = [(values * weight, weight)]
    while min(levels[-1][1].shape[-2:]) > 1 and not bool((levels[-1][1] > 0).all()):
        v, w = levels[-1]
        levels.append((F.avg_pool2d(v, 2, ceil_mode=True), F.avg_pool2d(w, 2, ceil_mode=True)))
    v, w = levels[-1]
    filled = v / w.clamp_min(1e-12)
    for v, w in reversed(levels[:-1]):
        up = F.interpolate(filled, size=v.shape[-2:], mode="bilinear", align_corners=False)
        own = v / w.clamp_min(1e-12)
        filled = torch.where(w > 1e-6, own * w.clamp(max=1) + up * (1 - w.clamp(max=1)), up)
    return torch.where(known, values, filled)


def _mode_operator(device: torch.device, dtype: torch.dtype) -> bool:
    """Whether :func:`_mode_block` takes the C++ operator for samples on ``device`` of ``dtype``."""
    return device.type == "cpu" and dtype == torch.float32 and native.available()


def _mode_block(block: torch.Tensor, valid: torch.Tensor, tolerance: float, native_ok: bool = True) -> torch.Tensor:
    """Per-pixel mode colour of samples: the mean of the largest group of samples within
    ``tolerance`` (per channel) of one sample (the first such sample on ties).

    float32 on the CPU: the C++ operator ``torchtrack::plate_mode`` (the same groups, the mean
    equal to within rounding, tested) where it is available; else, or with ``native_ok=False``,
    the torch reference below.

    Args:
        block: [T, V, C, h, W] samples; valid: [T, V, 1, h, W] bool.
    Returns:
        [V, C, h, W] (NaN where no sample is valid).
    """
    if native_ok and _mode_operator(block.device, block.dtype):
        return torch.ops.torchtrack.plate_mode(block, valid, float(tolerance))
    near = valid[:, None] & valid[None]                                              # [T, T, V, 1, h, W]
    for c in range(block.shape[2]):     # a channel at a time: [T, T, V, 1, h, W] floats at most
        channel = block[:, :, c:c + 1]
        near &= (channel[:, None] - channel[None]).abs() <= tolerance
    support = near.sum(1)                                                            # [T, V, 1, h, W]
    best = support.argmax(0, keepdim=True)                                           # [1, V, 1, h, W]
    members = near.gather(0, best[None].expand(1, *near.shape[1:]))[0]              # [T, V, 1, h, W]
    w = members.to(block.dtype)
    total = w.sum(0)
    return (block.nan_to_num() * w).sum(0) / total.where(total > 0, torch.full_like(total, float("nan")))


def static_noise(frames, pixels: int = 65536) -> float:
    """The noise level of a recording's static pixels, intensity scale [0, 1].

    The median over pixels and channels of the per-pixel median absolute change between
    consecutive samples, divided by 0.954 (the median of ``|a - b|`` for two draws of a normal of
    deviation sigma is 0.954 sigma): most pixels show the static background, so moving people do
    not enter it.

    Args:
        frames: [T, V, C, H, W] float images in [0, 1] (or uint8), T >= 2.
        pixels: at most this many pixels (evenly strided) enter the estimate.
    """
    T = frames.shape[0]
    if T < 2:
        return 0.0
    flat = frames.reshape(T, -1)
    step = max(1, flat.shape[1] // pixels)
    sample = flat[:, ::step].to(torch.float32)
    if not frames.is_floating_point():
        sample = sample / 255.0
    change = (sample[1:] - sample[:-1]).abs().median(0).values
    return float(change.median()) / 0.954


def estimate_plate(frames, exclude=None, min_known: float = 0.15, rows: int = 16,
                   method: str = "mode", tolerance: float = 2.0 / 255.0, spread: float = 10.0 / 255.0):
    """Per-pixel background colour and noise of a recording's frames.

    Args:
        frames: [T, V, C, H, W] float images in [0, 1] (or uint8, divided by 255).
        exclude: [T, V, 1, H, W] bool, True where a sample is not background (the person), or
            None.
        min_known: share of the T samples a pixel needs uncovered to keep its own estimate.
        rows: image rows processed at once (fewer for ``mode``, so that its T^2 x V x rows x W
            comparison stays within 64 MB).
        method: ``"mode"``: the mean of the largest group of mutually similar samples (within
            ``tolerance`` per channel of one of them), which finds the background where it shows
            in fewer than half the samples, as long as whatever covers it varies (a person's
            skin, clothes and limbs passing); ``"median"``: the per-channel median.
        tolerance: the group's half-width for ``mode`` (intensity scale); where the frames'
            :func:`static_noise` is larger than half of it, twice that noise instead.
        spread: samples within 3 x ``spread`` of the estimate are the background's own noise
            (flicker, compression, texture under a shaking camera); farther ones are something
            passing. Wider than ``tolerance``: the group finds the background's colour, this
            window measures its noise and the activity. Widened to twice the frames'
            :func:`static_noise` where that is larger, as ``tolerance`` is.
    Returns:
        ``(plate [V, C, H, W], noise [V, 1, H, W], known [V, 1, H, W] bool, activity [V, 1, H, W])``:
        the estimate, the noise (1.4826 x the median absolute deviation from it over the samples
        that agree with it within 3 x ``spread``, largest over channels), where the pixel had
        enough uncovered samples (elsewhere ``plate`` and ``noise`` are filled from around), and
        the share of its samples that differ from the estimate by more than 3 x ``spread``
        (something moved there).
    """
    if frames.dim() != 5:
        raise ValueError(f"estimate_plate: expected frames [T, V, C, H, W], got {list(frames.shape)}")
    if method not in ("mode", "median"):
        raise ValueError(f"estimate_plate: method must be 'mode' or 'median', got {method!r}")
    T, V, C, H, W = frames.shape
    if exclude is not None and tuple(exclude.shape) != (T, V, 1, H, W):
        raise ValueError(f"estimate_plate: expected exclude [T={T}, V={V}, 1, H={H}, W={W}], got {list(exclude.shape)}")
    dtype = frames.dtype if frames.is_floating_point() else torch.float32
    noise_level = static_noise(frames)
    tolerance = max(float(tolerance), 2.0 * noise_level)
    spread = max(float(spread), 2.0 * noise_level)
    plate = torch.empty((V, C, H, W), dtype=dtype, device=frames.device)
    noise = torch.empty((V, 1, H, W), dtype=dtype, device=frames.device)
    known = torch.empty((V, 1, H, W), dtype=torch.bool, device=frames.device)
    activity = torch.empty((V, 1, H, W), dtype=dtype, device=frames.device)
    need = max(1, int(round(min_known * T)))
    if method == "mode" and not _mode_operator(frames.device, dtype):   # T x T x V x rows x W floats
        rows = max(1, min(rows, (1 << 26) // (4 * T * T * V * W)))
    for r in range(0, H, rows):
        block = frames[:, :, :, r:r + rows].to(dtype)
        if not frames.is_floating_point():
            block = block / 255.0
        if exclude is not None:
            valid = ~exclude[:, :, :, r:r + rows]
        else:
            valid = torch.ones((T, V, 1) + block.shape[-2:], dtype=torch.bool, device=frames.device)
        count = valid.sum(0)
        if method == "mode":
            est = _mode_block(block, valid, tolerance)
        else:
            est = block.masked_fill(~valid, float("nan")).nanmedian(0).values
        dev = (block - est).abs()
        far = valid & (dev.amax(2, keepdim=True) > 3 * spread)
        activity[:, :, r:r + rows] = (far.sum(0) / count.clamp_min(1)).to(dtype)
        agree = valid & ~far
        mad = dev.masked_fill(~agree, float("nan")).nanmedian(0).values.amax(1, keepdim=True)
        plate[:, :, r:r + rows] = est
        noise[:, :, r:r + rows] = 1.4826 * mad
        known[:, :, r:r + rows] = (count >= need) & torch.isfinite(est).all(1, keepdim=True)
    plate = fill_unknown(torch.nan_to_num(plate), known)
    noise = fill_unknown(torch.nan_to_num(noise), known)
    return plate, noise, known, activity


@dataclass
class RecordingBackground:
    """Background of a recording without plates: its robust plate and per-pixel noise.

    Build it with :meth:`from_sequence`; it answers :meth:`foreground` like
    :class:`~torchtrack.observe.BackgroundModel`, so the tracker uses either.

    Attributes:
        plate: [V, C, H, W] background colour in [0, 1].
        noise: [V, 1, H, W] noise level.
        known: [V, 1, H, W] bool: the plate was seen there (not filled in).
        settings: :class:`PlateSettings`.
        activity: [V, 1, H, W] share of the samples that differed from the plate, or None.
    """

    plate: torch.Tensor
    noise: torch.Tensor
    known: torch.Tensor
    settings: PlateSettings = PlateSettings()
    activity: torch.Tensor | None = None

    @staticmethod
    def sample_indices(length: int, samples: int) -> list[int]:
        """``samples`` frame indices spread evenly over ``length`` frames (all where fewer)."""
        if length <= samples:
            return list(range(length))
        return sorted({int(round(i * (length - 1) / (samples - 1))) for i in range(samples)})

    @staticmethod
    def sample_count(sequence, settings: PlateSettings) -> int:
        """How many frames :meth:`from_sequence` samples: ``settings.samples``, fewer where they
        would hold more than ``settings.memory_mb`` (at least 3), and at most the sequence's."""
        H, W = sequence.image_size
        frame_bytes = sequence.num_views * 3 * H * W
        fit = max(3, int(settings.memory_mb * 2 ** 20 // frame_bytes))
        return min(int(settings.samples), fit, len(sequence))

    @classmethod
    def from_sequence(cls, sequence, settings: PlateSettings = PlateSettings(), *, exclude=None,
                      indices=None, device=None, dtype=torch.float32) -> "RecordingBackground":
        """Estimate the plate from ``sequence``'s own frames.

        Args:
            sequence: a :class:`~torchtrack.data.Sequence`.
            exclude: optional ``exclude(t) -> [V, 1, H, W] bool`` giving where frame t (an index
                of ``sequence``) shows the person; such samples do not enter the median.
            indices: the frames to sample (default :meth:`sample_indices`).
        """
        if indices is None:
            indices = cls.sample_indices(len(sequence), cls.sample_count(sequence, settings))
        stack = ex = None
        for k, t in enumerate(indices):   # in order: videos decode as one stream
            image = (sequence[t].images * 255).round().to(device=device, dtype=torch.uint8)
            if stack is None:             # one uint8 buffer: memory is samples x the frame's bytes
                stack = torch.empty((len(indices),) + tuple(image.shape), dtype=torch.uint8, device=image.device)
            stack[k] = image
            if exclude is not None:
                mask = exclude(t).to(device=image.device, dtype=torch.bool)
                if ex is None:
                    ex = torch.empty((len(indices),) + tuple(mask.shape), dtype=torch.bool, device=image.device)
                ex[k] = mask
        plate, noise, known, activity = estimate_plate(stack, ex, min_known=settings.min_known,
                                                       method=settings.method, tolerance=settings.tolerance,
                                                       spread=settings.spread)
        return cls(plate.to(dtype), noise.to(dtype), known, settings, activity.to(dtype))

    @classmethod
    def from_plates(cls, plates, settings: PlateSettings = PlateSettings(), *, device=None,
                    dtype=torch.float32) -> "RecordingBackground":
        """The single-colour model of empty-scene plates: every plate's pixel is background, so
        the plate is their per-pixel median and nothing is ambiguous (``active_value`` unused).

        Args:
            plates: [T, V, C, H, W] images in [0, 1], or a :class:`~torchtrack.data.Sequence`
                of empty-scene frames; T >= 1.
        """
        if not isinstance(plates, torch.Tensor):
            plates = torch.stack([plates[t].images for t in range(len(plates))]) if len(plates) else None
        if plates is None or plates.dim() != 5 or plates.shape[0] < 1:
            shape = None if plates is None else list(plates.shape)
            raise ValueError(f"RecordingBackground.from_plates: expected at least one plate [T, V, C, H, W], got {shape}")
        stack = (plates.to(device=device) * 255).round().clamp(0, 255).to(torch.uint8)
        plate, noise, known, _ = estimate_plate(stack, None, min_known=1.0 / stack.shape[0],
                                                method="median", tolerance=settings.tolerance,
                                                spread=settings.spread)
        return cls(plate.to(dtype), noise.to(dtype), known, settings, None)

    def with_settings(self, **changes) -> "RecordingBackground":
        return replace(self, settings=replace(self.settings, **changes))

    def to(self, device=None, dtype=None) -> "RecordingBackground":
        activity = None if self.activity is None else self.activity.to(device=device, dtype=dtype)
        return replace(self, plate=self.plate.to(device=device, dtype=dtype),
                       noise=self.noise.to(device=device, dtype=dtype), known=self.known.to(device=device),
                       activity=activity)

    def foreground_raw(self, images: torch.Tensor, native_ok: bool = True) -> torch.Tensor:
        """[V, 1, H, W] bool: differs from the plate beyond the threshold, shadows removed.

        float32 on the CPU: the C++ operator ``torchtrack::plate_foreground`` (the same test in
        one pass over the pixels, equal results, tested) where it is available; else, or with
        ``native_ok=False``, the torch reference below."""
        s = self.settings
        if tuple(images.shape) != tuple(self.plate.shape):
            raise ValueError(f"RecordingBackground: expected images {list(self.plate.shape)}, got {list(images.shape)}")
        plate = self.plate.to(images)
        if native_ok and images.dtype == torch.float32 and images.device.type == "cpu" and native.available():
            return torch.ops.torchtrack.plate_foreground(
                images, plate, self.noise.to(images), s.threshold, s.noise_floor, s.noise_ceiling,
                bool(s.shadows), s.shadow_low, s.shadow_high, s.shadow_chroma)
        sigma = self.noise.to(images).clamp(s.noise_floor, s.noise_ceiling)
        diff = (images - plate).abs()
        fg = (diff > s.threshold * sigma).any(1, keepdim=True)
        if s.shadows and images.shape[1] == 3:
            # channel norms as sums of squares: torch's norm over a short, strided dim is slow on the CPU
            norm_x = images.square().sum(dim=1, keepdim=True).sqrt().clamp_min(1e-6)
            norm_b = plate.square().sum(dim=1, keepdim=True).sqrt().clamp_min(1e-6)
            ratio = norm_x / norm_b
            chroma = (images / norm_x - plate / norm_b).square().sum(dim=1, keepdim=True).sqrt()
            shadow = (ratio >= s.shadow_low) & (ratio <= s.shadow_high) & (chroma <= s.shadow_chroma)
            fg = fg & ~shadow
        return fg

    def foreground(self, images: torch.Tensor, native_ok: bool = True, floor=None) -> torch.Tensor:
        """[V, 1, H, W] foreground of ``images`` [V, C, H, W], cleaned up: 0 or 1, and
        ``active_value`` where the plate may hold a ghost (see :class:`PlateSettings`;
        ``native_ok``: see :meth:`foreground_raw`; ``floor``: a
        :class:`~torchtrack.observe.shadows.FloorShadows`, so that only the pixels the views
        agree are floor shadows are taken for shadows)."""
        s = self.settings
        raw = self.foreground_raw(images, native_ok)
        if floor is not None and s.shadows:
            raw = floor.keep(raw.to(torch.bool), self.with_settings(shadows=False).foreground_raw(images, native_ok))
        mask = raw.to(images.dtype)
        fg = clean_mask(mask, kernel_size=s.morph_kernel, close_kernel=s.close_kernel,
                        keep_largest=s.keep_largest if s.keep_largest > 0 else None, holes=s.fill_holes).to(images.dtype)
        if s.active_value > 0 and self.activity is not None:
            active = (self.activity.to(images) >= s.active_share) & (fg < 0.5)
            fg = torch.where(active, torch.full_like(fg, float(s.active_value)), fg)
        return fg
