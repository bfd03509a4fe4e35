"""Per-pixel Gaussian-mixture background model (Stauffer & Grimson 1999, Zivkovic 2004).

Every pixel of every view holds K Gaussian components over its colour (C = 3) or grey level
(C = 1), each with a weight, a mean [C] and one isotropic variance (the same for all channels).
All of it lives in tensors on the data's device, batched over views and pixels; only frames are
looped over.

Conventions of this implementation (the literature leaves them open):

- Distances are per channel: ``d2 = |x - mu|^2 / C``, and a pixel matches a component when
  ``d2 < (match_threshold * sigma)^2``, so the threshold is in standard deviations whatever C
  is. Intensities are on the [0, 1] scale, so are the variances (``(4 / 255)^2`` is a standard
  deviation of 4 grey levels).
- Learning rate: frame t (0-based) of the model learns with ``alpha = max(learning_rate,
  1 / (t + 1))``, so the first frames give a running average and a model fitted to a few dozen
  empty frames is already good; afterwards it forgets at ``learning_rate``.
- Update (Zivkovic): the matching component of highest weight takes the sample: ``w += alpha
  (1 - w)``, ``mu += rho (x - mu)``, ``sigma^2 += rho (d2 - sigma^2)`` with ``rho = alpha / w``
  (at most 1), the variance kept in ``[variance_min, variance_max]``; other components decay,
  ``w -= alpha w``; every component also loses ``alpha * complexity_prior`` and is dropped when
  its weight reaches 0. Where nothing matches, the weakest component is replaced by a new one at
  the sample with weight ``alpha`` and variance ``variance_init``. Weights are then renormalised.
- Background components: sorted by weight, the heaviest ones until their cumulative weight
  first reaches ``background_ratio`` (a component belongs when the components heavier than it
  weigh less than the ratio). A pixel is background when it matches one of them.
- Shadows (optional, Prati et al. 2003 as in Zivkovic's implementation): a foreground pixel is
  a shadow of a background component ``mu`` when its brightness ratio ``a = <x, mu> / |mu|^2``
  lies in ``[shadow_tau, 1]`` and its colour distortion is small, ``|x - a mu|^2 / C <
  (match_threshold * a * sigma)^2``. Shadows are reported as background. On grey images there is
  no chromaticity to compare, so every darkening by a factor in ``[shadow_tau, 1]`` counts.

:meth:`BackgroundModel.foreground` returns a **binary** mask (0.0 / 1.0) after clean-up:
a morphological opening then closing with a square kernel (as max pooling: the same values as
kornia.morphology's, and far faster on the CPU), then optionally the
removal of 8-connected blobs smaller than ``min_blob_area`` pixels and/or keeping only the
``keep_largest`` largest blobs per view.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Iterable

import torch

from torchtrack import native
from torchtrack.observe.morphology import (  # noqa: F401  (re-exported: their home is observe.morphology)
    clean_mask,
    connected_components,
    connected_components_torch,
    dilate,
    erode,
    fill_holes as fill_holes,  # noqa: F811  (BackgroundModel has a fill_holes option)
    filter_blobs,
    keep_largest_blob,
)

__all__ = [
    "MixtureParams",
    "MixtureState",
    "init_mixture",
    "update_mixture",
    "classify_foreground",
    "connected_components",
    "filter_blobs",
    "clean_mask",
    "BackgroundModel",
]


@dataclass(frozen=True)
class MixtureParams:
    """Parameters of the mixture model (intensities on the [0, 1] scale).

    Attributes:
        components: K, Gaussians per pixel.
        learning_rate: long-run learning rate alpha (Zivkovic: 1 / history).
        match_threshold: match distance in standard deviations (per-channel RMS distance).
        background_ratio: cumulative weight of the components that model the background.
        variance_init: variance of a new component.
        variance_min: variance floor (sensor and compression noise).
        variance_max: variance ceiling.
        complexity_prior: Zivkovic's c_T; weight every component loses per unit of alpha, which
            prunes components that stop being observed. 0 gives Stauffer-Grimson's update.
        shadows: report shadows (see the module docstring) as background.
        shadow_tau: the darkest brightness ratio still taken for a shadow (Zivkovic: 0.5).
    """

    components: int = 5
    learning_rate: float = 0.005
    match_threshold: float = 3.0
    background_ratio: float = 0.9
    variance_init: float = (15.0 / 255.0) ** 2
    variance_min: float = (4.0 / 255.0) ** 2
    variance_max: float = (50.0 / 255.0) ** 2
    complexity_prior: float = 0.05
    shadows: bool = False
    shadow_tau: float = 0.5

    def __post_init__(self):
        if int(self.components) != self.components or self.components < 1:
            raise ValueError(f"expected components >= 1 (an integer), got {self.components}")
        if not 0.0 < self.learning_rate <= 1.0:
            raise ValueError(f"expected learning_rate in (0, 1], got {self.learning_rate}")
        if not self.match_threshold > 0.0:
            raise ValueError(f"expected match_threshold > 0, got {self.match_threshold}")
        if not 0.0 < self.background_ratio <= 1.0:
            raise ValueError(f"expected background_ratio in (0, 1], got {self.background_ratio}")
        if not 0.0 < self.variance_min <= self.variance_max:
            raise ValueError(
                f"expected 0 < variance_min <= variance_max, got {self.variance_min}, {self.variance_max}"
            )
        if not self.variance_min <= self.variance_init <= self.variance_max:
            raise ValueError(
                f"expected variance_init in [variance_min, variance_max] = "
                f"[{self.variance_min}, {self.variance_max}], got {self.variance_init}"
            )
        if not 0.0 <= self.complexity_prior < 1.0:
            raise ValueError(f"expected complexity_prior in [0, 1), got {self.complexity_prior}")
        if not 0.0 < self.shadow_tau <= 1.0:
            raise ValueError(f"expected shadow_tau in (0, 1], got {self.shadow_tau}")


@dataclass(frozen=True)
class MixtureState:
    """The per-pixel mixtures of V views.

    Attributes:
        weights: [V, K, 1, H, W] component weights, summing to 1 over K (0 = unused component).
        means: [V, K, C, H, W] component means in [0, 1].
        variances: [V, K, 1, H, W] isotropic component variances.
        frames_seen: frames learnt so far.
    """

    weights: torch.Tensor
    means: torch.Tensor
    variances: torch.Tensor
    frames_seen: int

    def to(self, device=None, dtype=None) -> "MixtureState":
        """A copy with every tensor field moved to ``device`` / cast to ``dtype``."""
        moved = {
            f.name: getattr(self, f.name).to(device=device, dtype=dtype)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }
        return dataclasses.replace(self, **moved)


def _check_images(images: torch.Tensor, name: str = "images") -> None:
    if not isinstance(images, torch.Tensor):
        raise TypeError(f"expected {name} as a torch.Tensor [V, C, H, W], got {type(images).__name__}")
    if images.dim() != 4 or images.shape[1] not in (1, 3):
        raise ValueError(f"expected {name} [V, C, H, W] with C = 1 or 3, got {list(images.shape)}")
    if not images.is_floating_point():
        raise TypeError(f"expected floating-point {name} in [0, 1], got dtype {images.dtype}")


def init_mixture(images: torch.Tensor, components: int) -> MixtureState:
    """An empty model (all weights 0) shaped, placed and typed like ``images``.

    Args:
        images: [V, C, H, W] float in [0, 1] (only its shape, device and dtype are used).
        components: K.

    Returns:
        A state with weights [V, K, 1, H, W] = 0, means [V, K, C, H, W] = 0, variances 1.
    """
    _check_images(images)
    v, c, h, w = images.shape
    return MixtureState(
        weights=images.new_zeros(v, components, 1, h, w),
        means=images.new_zeros(v, components, c, h, w),
        variances=images.new_ones(v, components, 1, h, w),
        frames_seen=0,
    )


def _check_state(state: MixtureState, images: torch.Tensor) -> None:
    v, c, h, w = images.shape
    vs, _, cs, hs, ws = state.means.shape
    if (vs, cs, hs, ws) != (v, c, h, w):
        raise ValueError(
            f"expected images [V={vs}, C={cs}, H={hs}, W={ws}] like the background model, "
            f"got {list(images.shape)}"
        )


def _sq_distance(state: MixtureState, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """diff [V, K, C, H, W] = x - mu and d2 [V, K, 1, H, W] = |x - mu|^2 / C."""
    diff = images.unsqueeze(1) - state.means
    return diff, diff.square().mean(dim=2, keepdim=True)


def _first_extreme(x: torch.Tensor, largest: bool) -> torch.Tensor:
    """One-hot [V, K, ...] bool of the first maximum (or minimum) over dim 1.

    (Same as a one-hot argmax; written with amax/amin, which are much faster on the CPU for a
    reduction over a short, strided dimension.)
    """
    extreme = x.amax(dim=1, keepdim=True) if largest else x.amin(dim=1, keepdim=True)
    hit = x == extreme
    return hit & (hit.cumsum(dim=1) == 1)


def update_mixture(state: MixtureState, images: torch.Tensor, params: MixtureParams) -> MixtureState:
    """Learn one frame (see the module docstring for the rule).

    Args:
        state: the current model of V views (K components, C channels, H x W pixels).
        images: [V, C, H, W] float in [0, 1].
        params: the model's parameters.

    Returns:
        The new state; ``state`` itself is not modified.
    """
    alpha = max(params.learning_rate, 1.0 / (state.frames_seen + 1))
    weights, means, variances = state.weights, state.means, state.variances
    diff, d2 = _sq_distance(state, images)
    alive = weights > 0
    match = alive & (d2 < params.match_threshold**2 * variances)  # [V, K, 1, H, W]
    any_match = match.amax(dim=1, keepdim=True)  # [V, 1, 1, H, W] bool
    owner = _first_extreme(torch.where(match, weights, -1.0), largest=True)
    owner = owner & any_match  # [V, K, 1, H, W]: the heaviest matching component

    new_w = weights + alpha * (owner.to(weights.dtype) - weights) - alpha * params.complexity_prior
    new_w = torch.where(alive, new_w.clamp(min=0.0), 0.0)
    rho = (alpha / new_w.clamp(min=alpha * 1e-3)).clamp(max=1.0)

    # Nothing matched: the weakest (or an unused) component restarts at the sample.
    replace = _first_extreme(new_w, largest=False) & ~any_match
    new_w = torch.where(replace, alpha, new_w)
    # One pass over the [V, K, C, H, W] means: mu += step (x - mu), step = rho (owner),
    # 1 (replaced: mu = x), 0 (others).
    step = torch.where(owner, rho, replace.to(rho.dtype))
    means = torch.addcmul(means, step, diff)
    variances = torch.where(
        owner,
        (variances + rho * (d2 - variances)).clamp(params.variance_min, params.variance_max),
        torch.where(replace, params.variance_init, variances),
    )
    new_w = new_w / new_w.sum(dim=1, keepdim=True)
    return MixtureState(new_w, means, variances, state.frames_seen + 1)


@dataclass(frozen=True)
class BackgroundComponents:
    """What the foreground test needs of a fitted state, computed once per state.

    Attributes:
        is_bg: [V, K, 1, H, W] bool, the background components of every pixel.
        means: [V, M, C, H, W], variances: [V, M, 1, H, W], valid: [V, M, 1, H, W] bool: the
            background components gathered, M = the most any pixel has (usually 1-2 of K).
    """

    is_bg: torch.Tensor
    means: torch.Tensor
    variances: torch.Tensor
    valid: torch.Tensor


def background_components(state: MixtureState, params: MixtureParams) -> BackgroundComponents:
    """The background components of every pixel of ``state`` (see :func:`classify_foreground`)."""
    w_sorted, order = state.weights.sort(dim=1, descending=True)
    heavier = w_sorted.cumsum(dim=1) - w_sorted
    is_bg_sorted = (heavier < params.background_ratio) & (w_sorted > 0)   # a prefix of the sorted order
    is_bg = torch.zeros_like(is_bg_sorted).scatter(1, order, is_bg_sorted)  # [V, K, 1, H, W]
    m = max(int(is_bg_sorted.sum(dim=1).max()), 1)
    index = order[:, :m]                                                   # [V, M, 1, H, W]
    C = state.means.shape[2]
    means = state.means.gather(1, index.expand(-1, -1, C, -1, -1))
    return BackgroundComponents(is_bg, means, state.variances.gather(1, index), is_bg_sorted[:, :m])


def classify_foreground(state: MixtureState, images: torch.Tensor, params: MixtureParams,
                        with_shadows: bool = False, components: BackgroundComponents | None = None,
                        native_ok: bool = True):
    """Raw per-pixel foreground test, before any clean-up.

    Args:
        state: a model of V views with at least one frame learnt.
        images: [V, C, H, W] float in [0, 1].
        params: the model's parameters (background_ratio, match_threshold, shadows).

        with_shadows: also return the test without shadow suppression (one pass for both).
        components: :func:`background_components` of ``state`` (computed here where None; a
            model that classifies many frames keeps them).
        native_ok: float32 on the CPU, the C++ operator ``torchtrack::mixture_foreground`` (the
            same test in one pass over the pixels, equal results, tested) where it is available;
            False: the torch reference below.

    Returns:
        [V, 1, H, W] bool, True where no background component explains the pixel (and, with
        ``with_shadows``, the same without the shadow test).
    """
    variances = state.variances
    comp = background_components(state, params) if components is None else components
    is_bg = comp.is_bg
    if (native_ok and images.dtype == torch.float32 and state.means.dtype == torch.float32
            and images.device.type == "cpu" and native.available()):
        both = torch.ops.torchtrack.mixture_foreground(images, state.means, variances, is_bg,
                                                       params.match_threshold**2, bool(params.shadows),
                                                       params.shadow_tau)
        return (both[0], both[1]) if with_shadows else both[0]
    thr2 = params.match_threshold**2
    # the distance to the background components only (the same d2 = |x - mu|^2 / C as
    # _sq_distance, for the M <= K components that can make a pixel background)
    d2 = (images.unsqueeze(1) - comp.means).square().mean(dim=2, keepdim=True)   # [V, M, 1, H, W]
    background = (comp.valid & (d2 < thr2 * comp.variances)).amax(dim=1)      # [V, 1, H, W] bool
    if params.shadows:
        # the shadow test, on the pixels no background component explains only (a small share
        # of the image: the test's [K, C] arithmetic per pixel is the costly part)
        cand = ~background[:, 0]                                              # [V, H, W]
        x = images.permute(0, 2, 3, 1)[cand][:, None, :]                      # [P, 1, C]
        mu = state.means.permute(0, 3, 4, 1, 2)[cand]                         # [P, K, C]
        var = variances.permute(0, 3, 4, 1, 2)[cand]                          # [P, K, 1]
        bg_k = is_bg.permute(0, 3, 4, 1, 2)[cand]                             # [P, K, 1]
        ratio = (x * mu).sum(dim=-1, keepdim=True) / mu.square().sum(dim=-1, keepdim=True).clamp(min=1e-12)
        distortion = (x - ratio * mu).square().mean(dim=-1, keepdim=True)
        shadow = bg_k & (ratio >= params.shadow_tau) & (ratio <= 1.0) & (distortion < thr2 * ratio.square() * var)
        shadow_pixels = torch.zeros_like(cand)
        shadow_pixels[cand] = shadow.amax(dim=1)[:, 0]
        plain = background
        background = background | shadow_pixels[:, None]
        if with_shadows:
            return ~background, ~plain
    if with_shadows:
        return ~background, ~background
    return ~background


def _iter_frames(frames) -> Iterable[torch.Tensor]:
    if isinstance(frames, torch.Tensor):
        if frames.dim() == 4:
            raise ValueError(
                "expected frames [T, V, C, H, W] or an iterable of [V, C, H, W], got one "
                f"[V, C, H, W] tensor {list(frames.shape)}; use update() for a single frame"
            )
        if frames.dim() != 5:
            raise ValueError(f"expected frames [T, V, C, H, W], got {list(frames.shape)}")
        return frames.unbind(0)
    return frames


class BackgroundModel:
    """A per-pixel Gaussian-mixture background model with foreground clean-up.

    The defaults are the tracker's (:class:`~torchtrack.observe.ObserveSettings`;
    :meth:`from_settings` builds one from those settings).

    Args:
        components .. shadow_tau: see :class:`MixtureParams` (``shadows``: on).
        morph_kernel: square kernel side of the opening (and of the closing unless
            ``close_kernel`` is given; 0 or 1: none); 3 removes speckle and keeps thin limbs.
        close_kernel: square kernel side of the closing (None: ``morph_kernel``; 7 bridges gaps).
        fill_holes: fill holes inside the blobs (on: a textured shirt that matches the wall).
        shadow_value: foreground value of pixels removed only by the shadow test (0.5: ambiguous;
            0: binary).
        min_blob_area: remove foreground blobs smaller than this many pixels (0: keep all).
        keep_largest: keep only this many of the largest blobs per view (1: one person; None:
            keep all).

    The state (:class:`MixtureState`) is created by the first learnt frame, on that frame's
    device and dtype; :meth:`to` moves it.

    Example:
        >>> import torch
        >>> plates = torch.rand(10, 2, 3, 32, 32) * 0.02 + 0.5    # [T, V, C, H, W]
        >>> model = BackgroundModel(components=3, morph_kernel=1).fit(plates)
        >>> frame = plates[0].clone(); frame[:, :, 8:16, 8:16] = 0.0
        >>> fg = model.foreground(frame)                            # [V, 1, H, W]
        >>> int(fg[0, 0].sum())
        64
    """

    def __init__(
        self,
        components: int = 5,
        learning_rate: float = 0.005,
        match_threshold: float = 3.0,
        background_ratio: float = 0.9,
        variance_init: float = (15.0 / 255.0) ** 2,
        variance_min: float = (4.0 / 255.0) ** 2,
        variance_max: float = (50.0 / 255.0) ** 2,
        complexity_prior: float = 0.05,
        shadows: bool = True,
        shadow_tau: float = 0.5,
        morph_kernel: int = 3,
        min_blob_area: int = 0,
        keep_largest: int | None = 1,
        close_kernel: int | None = 7,
        fill_holes: bool = True,
        shadow_value: float = 0.5,
    ):
        self.params = MixtureParams(
            components=components,
            learning_rate=learning_rate,
            match_threshold=match_threshold,
            background_ratio=background_ratio,
            variance_init=variance_init,
            variance_min=variance_min,
            variance_max=variance_max,
            complexity_prior=complexity_prior,
            shadows=shadows,
            shadow_tau=shadow_tau,
        )
        if morph_kernel < 0:
            raise ValueError(f"expected morph_kernel >= 0, got {morph_kernel}")
        if min_blob_area < 0:
            raise ValueError(f"expected min_blob_area >= 0, got {min_blob_area}")
        if keep_largest is not None and keep_largest < 1:
            raise ValueError(f"expected keep_largest >= 1 or None, got {keep_largest}")
        self.morph_kernel = int(morph_kernel)
        self.close_kernel = None if close_kernel is None else int(close_kernel)
        self.fill_holes = bool(fill_holes)
        if not 0.0 <= shadow_value <= 1.0:
            raise ValueError(f"expected shadow_value in [0, 1], got {shadow_value}")
        self.shadow_value = float(shadow_value)
        self.min_blob_area = int(min_blob_area)
        self.keep_largest = keep_largest
        self.state: MixtureState | None = None

    @classmethod
    def from_settings(cls, settings) -> BackgroundModel:
        """The model an :class:`~torchtrack.observe.ObserveSettings` describes (its
        ``background_components``, ``morph_kernel``, ``close_kernel``, ``fill_holes``,
        ``keep_largest`` (0: all), ``shadows`` and ``shadow_value``)."""
        return cls(components=settings.background_components, morph_kernel=settings.morph_kernel,
                   close_kernel=settings.close_kernel, fill_holes=settings.fill_holes,
                   keep_largest=settings.keep_largest if settings.keep_largest > 0 else None,
                   shadows=settings.shadows, shadow_value=settings.shadow_value)

    def __repr__(self) -> str:
        seen = 0 if self.state is None else self.state.frames_seen
        return (
            f"BackgroundModel({self.params}, morph_kernel={self.morph_kernel}, "
            f"min_blob_area={self.min_blob_area}, keep_largest={self.keep_largest}, frames_seen={seen})"
        )

    def _components(self) -> BackgroundComponents:
        """:func:`background_components` of the current state, kept until the state changes."""
        cached = getattr(self, "_cache", None)
        if cached is None or cached[0] is not self.state:
            cached = self._cache = (self.state, background_components(self.state, self.params))
        return cached[1]

    def reset(self) -> "BackgroundModel":
        """Forget everything learnt."""
        self.state = None
        return self

    def update(self, images: torch.Tensor) -> "BackgroundModel":
        """Learn one frame online.

        Args:
            images: [V, C, H, W] float in [0, 1], the same V, C, H, W for every frame.
        """
        _check_images(images)
        if self.state is None:
            self.state = init_mixture(images, self.params.components)
        _check_state(self.state, images)
        self.state = update_mixture(self.state, images.to(self.state.means.dtype), self.params)
        return self

    def fit(self, frames) -> "BackgroundModel":
        """Learn a sequence of (normally empty-scene) frames, after what was learnt so far.

        Args:
            frames: [T, V, C, H, W] tensor, or an iterable of [V, C, H, W] tensors.
        """
        n = 0
        for images in _iter_frames(frames):
            self.update(images)
            n += 1
        if n == 0:
            raise ValueError("expected at least one frame to fit the background model, got none")
        return self

    def foreground_raw(self, images: torch.Tensor) -> torch.Tensor:
        """[V, 1, H, W] bool: the per-pixel test, before clean-up (see :func:`classify_foreground`)."""
        _check_images(images)
        if self.state is None:
            raise RuntimeError("the background model has learnt nothing yet: call fit() or update() first")
        _check_state(self.state, images)
        return classify_foreground(self.state, images.to(self.state.means.dtype), self.params,
                                   components=self._components())

    def foreground(self, images: torch.Tensor, native_ok: bool = True, floor=None) -> torch.Tensor:
        """The cleaned-up foreground (``native_ok``: see :func:`classify_foreground`).

        With shadow suppression and ``shadow_value`` > 0, pixels that only the shadow test
        removes (a floor shadow, but also dark hair or clothes in front of a lighter wall) get
        ``shadow_value`` instead of 0: they are ambiguous, not background.

        Args:
            images: [V, C, H, W] float in [0, 1].
            floor: a :class:`~torchtrack.observe.shadows.FloorShadows` of the rig: the shadow
                test removes only the pixels that the views agree are shadows on the floor (the
                others, such as skin in front of a similar floor, stay foreground). None: every
                pixel the per-pixel test calls a shadow.

        Returns:
            [V, 1, H, W] in {0, shadow_value, 1}, in the images' dtype and device.
        """
        _check_images(images)
        if self.state is None:
            raise RuntimeError("the background model has learnt nothing yet: call fit() or update() first")
        _check_state(self.state, images)
        raw, raw_all = classify_foreground(self.state, images.to(self.state.means.dtype), self.params,
                                           with_shadows=True, components=self._components(), native_ok=native_ok)
        if floor is not None and self.params.shadows:
            raw = floor.keep(raw, raw_all)
        mask = clean_mask(raw, self.morph_kernel, self.min_blob_area, self.keep_largest,
                          close_kernel=self.close_kernel, holes=self.fill_holes).to(images.dtype)
        if self.params.shadows and self.shadow_value > 0:
            loose = clean_mask(raw_all, self.morph_kernel, 0, None, close_kernel=self.close_kernel)
            near = dilate(mask > 0.5, 15)                    # only around the kept blob(s)
            mask = torch.maximum(mask, self.shadow_value * (loose & near).to(images.dtype))
        return mask

    def to(self, device=None, dtype=None) -> "BackgroundModel":
        """Move the learnt state to ``device`` / ``dtype`` (in place; returns self)."""
        if self.state is not None:
            self.state = self.state.to(device=device, dtype=dtype)
        return self
