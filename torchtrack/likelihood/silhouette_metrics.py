"""Silhouette comparisons: the overlap measure O_n, IoU, the bidirectional error, mask pooling.

Masks are float in [0, 1] (or bool), [V, 1, H, W] or [V, H, W], on the rendered grid; use
:func:`downsample_mask` to bring full-resolution foreground masks to a low render resolution
(area pooling, the same pixel mapping as the renderer).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["bidirectional_silhouette_error", "downsample_mask", "overlap_measure",
           "silhouette_iou", "soft_silhouette_iou"]


def _shape(x) -> str:
    return str(list(x.shape)) if isinstance(x, Tensor) else type(x).__name__


def _check_rendered(rendered: Tensor, where: str) -> Tensor:
    if not isinstance(rendered, Tensor) or rendered.ndim != 4:
        raise ValueError(f"{where}: expected rendered [N, V, H, W], got {_shape(rendered)}")
    if not rendered.is_floating_point():
        raise TypeError(f"{where}: expected floating rendered silhouettes, got {rendered.dtype}")
    return rendered


def _check_masks(masks: Tensor, rendered: Tensor, where: str) -> Tensor:
    """[V, 1, H, W] or [V, H, W] -> [V, H, W] in the rendered dtype."""
    V, H, W = rendered.shape[1:]
    if not isinstance(masks, Tensor):
        raise TypeError(f"{where}: expected masks as a tensor, got {type(masks).__name__}")
    m = masks[:, 0] if masks.ndim == 4 and masks.shape[1] == 1 else masks
    if m.ndim != 3 or tuple(m.shape) != (V, H, W):
        raise ValueError(f"{where}: expected masks [V, 1, H, W] or [V, H, W] = {[V, H, W]} "
                         f"(the rendered grid), got {_shape(masks)}")
    if not (m.is_floating_point() or m.dtype == torch.bool):
        raise TypeError(f"{where}: expected float masks in [0, 1] or bool, got {m.dtype}")
    return m.to(device=rendered.device, dtype=rendered.dtype)


def overlap_measure(edge_mean: Tensor, silhouette_mean: Tensor) -> Tensor:
    """The overlap measure O_n of the paper (eq. 5): 2 - (edge mean + silhouette mean).

    Args:
        edge_mean: [N] the likelihood's edge term (mean of (1 - E)^2 over samples).
        silhouette_mean: [N] its silhouette term (mean of (1 - F)^2).
    Returns:
        [N] overlap in [0, 2]; bigger is better, 2 is perfect.
    """
    for name, x in (("edge_mean", edge_mean), ("silhouette_mean", silhouette_mean)):
        if not isinstance(x, Tensor) or x.ndim != 1:
            raise ValueError(f"overlap_measure: expected {name} [N], got {_shape(x)}")
    if edge_mean.shape != silhouette_mean.shape:
        raise ValueError(f"overlap_measure: expected edge_mean and silhouette_mean of one shape "
                         f"[N], got {_shape(edge_mean)} and {_shape(silhouette_mean)}")
    return 2.0 - (edge_mean + silhouette_mean)


def silhouette_iou(rendered: Tensor, masks: Tensor, threshold: float = 0.5) -> Tensor:
    """Intersection over union of binarised silhouettes and masks.

    Both are binarised with ``> threshold`` (bool masks as they are). Where both are empty in
    a view the IoU is 1 (they agree).

    Args:
        rendered: [N, V, H, W] rendered silhouettes in [0, 1].
        masks: [V, 1, H, W] or [V, H, W] target masks on the same grid.
        threshold: binarisation threshold.
    Returns:
        [N, V] IoU in [0, 1] (dtype of rendered); not differentiable.
    """
    where = "silhouette_iou"
    rendered = _check_rendered(rendered, where)
    m = _check_masks(masks, rendered, where) > threshold               # [V, H, W]
    r = rendered > threshold                                           # [N, V, H, W]
    inter = (r & m).sum((-2, -1)).to(rendered.dtype)
    union = (r | m).sum((-2, -1)).to(rendered.dtype)
    return torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union))


def soft_silhouette_iou(rendered: Tensor, masks: Tensor, eps: float = 1e-6) -> Tensor:
    """Differentiable IoU: sum(r m) / sum(r + m - r m) per view (1 where both are empty).

    Args:
        rendered: [N, V, H, W] soft silhouettes in [0, 1].
        masks: [V, 1, H, W] or [V, H, W] targets in [0, 1] on the same grid.
        eps: added to numerator and denominator (empty views give 1).
    Returns:
        [N, V] soft IoU.
    """
    where = "soft_silhouette_iou"
    rendered = _check_rendered(rendered, where)
    m = _check_masks(masks, rendered, where)
    inter = (rendered * m).sum((-2, -1))
    union = (rendered + m - rendered * m).sum((-2, -1))
    return (inter + eps) / (union + eps)


def bidirectional_silhouette_error(rendered: Tensor, foreground: Tensor,
                                   normalize: str = "union", eps: float = 1.0) -> Tensor:
    """Two-way silhouette error: model not on foreground plus foreground not covered.

    Per view, with soft model r and foreground f in [0, 1],
    ``e_v = (sum r (1 - f) + sum f (1 - r)) / A_v``; A_v is the soft union
    ``sum (r + f - r f)`` (``normalize="union"``: e_v = 1 - soft IoU, in [0, 1], 0 perfect) or
    the foreground area ``sum f`` (``"foreground"``: the error in units of the subject's image
    size, which does not reward a model that grows). ``eps`` (pixels) keeps empty views finite.
    The result is the mean over views.

    Args:
        rendered: [N, V, H, W] rendered silhouettes.
        foreground: [V, 1, H, W] or [V, H, W] foreground on the same grid (e.g. from
            :func:`downsample_mask`).
        normalize: "union" or "foreground".
        eps: pixels added to the denominator.
    Returns:
        [N] error (lower is better), differentiable w.r.t. rendered.
    """
    where = "bidirectional_silhouette_error"
    rendered = _check_rendered(rendered, where)
    f = _check_masks(foreground, rendered, where)
    if normalize not in ("union", "foreground"):
        raise ValueError(f"{where}: normalize must be 'union' or 'foreground', got {normalize!r}")
    rf = rendered * f
    r_sum = rendered.sum((-2, -1))                                     # [N, V]
    f_sum = f.sum((-2, -1))                                            # [V]
    both = rf.sum((-2, -1))                                            # [N, V]
    mismatch = (r_sum - both) + (f_sum - both)                         # r(1-f) + f(1-r)
    denom = (r_sum + f_sum - both) if normalize == "union" else f_sum.expand_as(r_sum)
    return (mismatch / (denom + eps)).mean(-1)


def downsample_mask(mask: Tensor, size: tuple[int, int]) -> Tensor:
    """Area-pool masks to a render resolution (the fraction of each output pixel covered).

    Output pixel (c, r) averages the input pixels in its area, so its centre maps to
    ((c + 0.5) W_in / W - 0.5, ...), the renderer's mapping. Exact area pooling for integer
    factors (640x480 -> 160x120); other factors use adaptive average pooling's bins.

    Args:
        mask: [V, 1, H, W] (or [V, H, W]) float in [0, 1] or bool.
        size: (h, w) output size.
    Returns:
        [V, 1, h, w] coverage in [0, 1] (float32 for bool input, else the input dtype).
    """
    where = "downsample_mask"
    if not isinstance(mask, Tensor) or mask.ndim not in (3, 4) or \
            (mask.ndim == 4 and mask.shape[1] != 1):
        raise ValueError(f"{where}: expected mask [V, 1, H, W] or [V, H, W], got {_shape(mask)}")
    if not (mask.is_floating_point() or mask.dtype == torch.bool):
        raise TypeError(f"{where}: expected float masks in [0, 1] or bool, got {mask.dtype}")
    try:
        h, w = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected size (h, w), got {size!r}") from None
    if h <= 0 or w <= 0:
        raise ValueError(f"{where}: expected a positive size (h, w), got {size!r}")
    m = mask if mask.ndim == 4 else mask[:, None]
    m = m.float() if m.dtype == torch.bool else m
    if tuple(m.shape[-2:]) == (h, w):
        return m.clone()
    return F.adaptive_avg_pool2d(m, (h, w))
