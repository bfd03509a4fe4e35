"""Edge maps of the Brown/HumanEva framework (PARSEC bodytrack ``ImageMeasurements``).

The framework turns each grey image into a smooth edge map in three steps:

1. Sobel gradients ``sx``, ``sy`` (kernel ``[-1 0 1; -2 0 2; -1 0 1]`` and its transpose) on
   the 0-255 integer grey image. A pixel is an edge (255) where ``(sx / 8)^2 + (sy / 8)^2 >=
   threshold`` (16 in the framework, i.e. ``sx^2 + sy^2 >= 1024``) and 0 elsewhere; the 1-px
   image border is 0. This step is exact in integers.
2. A separable 7-tap Gaussian (sigma about 4 px, :data:`FRAMEWORK_GAUSSIAN`), first along the
   rows (horizontal pass), then along the columns (vertical pass). Each pass computes only the
   "valid" output pixels; the 3-px border in that pass's direction is 0.
3. Each pass accumulates in float32, tap by tap in kernel order, and truncates to uint8.

``exact=True`` reproduces those numbers bit for bit (the golden ``observation.npz`` edge maps of
the framework). ``exact=False`` uses kornia's filters (``spatial_gradient`` and ``filter2d``),
which accumulate in another order; the result then differs by at most 1 grey level on a few
pixels (at most 0.1 %, usually about 0.02 %).

The map handed to the likelihood is ``value / 255`` in [0, 1]: 1 on edges, falling off with
the distance to the nearest edge.
"""
from __future__ import annotations

import math

import kornia.filters as KF
import torch

from torchtrack import native

__all__ = [
    "FRAMEWORK_GAUSSIAN",
    "FRAMEWORK_EDGE_THRESHOLD",
    "LUMA_BT601",
    "to_grey255",
    "sobel_edges",
    "edge_map",
]

#: The framework's 7-tap Gaussian (ImageMeasurements.cpp), symmetric, sums to 1 (+1e-14).
FRAMEWORK_GAUSSIAN: tuple[float, ...] = (
    0.12149085090552,
    0.14203719483447,
    0.15599734045770,
    0.16094922760463,
    0.15599734045770,
    0.14203719483447,
    0.12149085090552,
)

#: The framework's edge threshold on the squared Sobel magnitude scaled by 1/8, 0-255 scale.
FRAMEWORK_EDGE_THRESHOLD: float = 16.0

#: ITU-R BT.601 luma weights (R, G, B), the ones OpenCV's RGB->GRAY uses.
LUMA_BT601: tuple[float, float, float] = (0.299, 0.587, 0.114)


def _check_images(images: torch.Tensor) -> None:
    if not isinstance(images, torch.Tensor):
        raise TypeError(f"expected images as a torch.Tensor [V, C, H, W], got {type(images).__name__}")
    if images.dim() != 4 or images.shape[1] not in (1, 3):
        raise ValueError(f"expected images [V, C, H, W] with C = 1 or 3, got {list(images.shape)}")
    if not images.is_floating_point():
        raise TypeError(f"expected floating-point images in [0, 1], got dtype {images.dtype}")
    if images.shape[-2] < 7 or images.shape[-1] < 7:
        raise ValueError(f"expected images of at least 7 x 7 pixels, got {list(images.shape)}")


def to_grey255(images: torch.Tensor) -> torch.Tensor:
    """The 0-255 integer grey image the framework works on.

    Grey input (C = 1): ``round(255 x)``. Colour input (C = 3, RGB): ``round(255 (0.299 R +
    0.587 G + 0.114 B))`` (BT.601 luma, :data:`LUMA_BT601`, computed in the input's dtype).
    Rounding is to nearest (ties to even); values are clipped to [0, 255].

    Args:
        images: [V, C, H, W] float in [0, 1], C = 1 or 3.

    Returns:
        [V, 1, H, W] int32 grey levels in 0..255, on the images' device.
    """
    _check_images(images)
    if images.shape[1] == 3:
        luma = images.new_tensor(LUMA_BT601).view(1, 3, 1, 1)
        grey = (images * luma).sum(dim=1, keepdim=True)
    else:
        grey = images
    return torch.round(grey * 255.0).clamp_(0, 255).to(torch.int32)


def sobel_edges(grey255: torch.Tensor, threshold: float = FRAMEWORK_EDGE_THRESHOLD) -> torch.Tensor:
    """Binary Sobel edges, exact in integers.

    Args:
        grey255: [V, 1, H, W] integer grey levels (any integer dtype, 0..255).
        threshold: edge where ``(sx / 8)^2 + (sy / 8)^2 >= threshold`` (0-255 scale).

    Returns:
        [V, 1, H, W] uint8, 255 on edges and 0 elsewhere; the 1-px border is 0.
    """
    g = grey255.to(torch.int32)
    # Neighbours of the interior pixels [1:-1, 1:-1] (rows r-1, r, r+1 and columns c-1, c, c+1).
    top, mid, bot = g[..., :-2, :], g[..., 1:-1, :], g[..., 2:, :]
    # Horizontal gradient: column difference, weighted [1, 2, 1] over rows.
    col = top + 2 * mid + bot
    sx = col[..., 2:] - col[..., :-2]
    # Vertical gradient: row difference, weighted [1, 2, 1] over columns.
    row = g[..., :-2] + 2 * g[..., 1:-1] + g[..., 2:]
    sy = row[..., 2:, :] - row[..., :-2, :]
    # sx^2 + sy^2 <= 2 * 1020^2 fits in int32; compare with the smallest integer >= 64 threshold.
    energy = sx * sx + sy * sy
    limit = math.ceil(64.0 * float(threshold))
    out = torch.zeros_like(g, dtype=torch.uint8)
    out[..., 1:-1, 1:-1] = (energy >= limit).to(torch.uint8) * 255
    return out


def _blur_pass_exact(x: torch.Tensor, taps: torch.Tensor, dim: int) -> torch.Tensor:
    """One valid-only Gaussian pass along ``dim`` in float32, tap by tap, truncated to uint8.

    Args:
        x: [V, 1, H, W] float32 holding integer values 0..255.
        taps: [k] float32 kernel (k odd).
        dim: -1 (along rows, horizontal) or -2 (along columns, vertical).
    """
    k = taps.shape[0]
    n = x.shape[dim]
    half = k // 2
    acc = torch.zeros_like(x.narrow(dim, 0, n - k + 1))
    for j in range(k):  # kernel order; separate multiply and add, no fused multiply-add
        acc = acc + taps[j] * x.narrow(dim, j, n - k + 1)
    out = torch.zeros_like(x)
    out.narrow(dim, half, n - k + 1).copy_(torch.floor(acc).clamp_(0, 255))
    return out


def _blur_pass_kornia(x: torch.Tensor, taps: torch.Tensor, dim: int) -> torch.Tensor:
    """The same pass with kornia's ``filter2d`` (another accumulation order)."""
    k = taps.shape[0]
    half = k // 2
    kernel = taps.view(1, 1, k) if dim == -1 else taps.view(1, k, 1)
    valid = KF.filter2d(x, kernel, padding="valid")
    out = torch.zeros_like(x)
    out.narrow(dim, half, x.shape[dim] - k + 1).copy_(torch.floor(valid).clamp_(0, 255))
    return out


def edge_map(
    images: torch.Tensor,
    threshold: float = FRAMEWORK_EDGE_THRESHOLD,
    kernel: tuple[float, ...] | torch.Tensor = FRAMEWORK_GAUSSIAN,
    exact: bool = True,
    native_ok: bool = True,
) -> torch.Tensor:
    """The framework's smoothed edge map, batched over views.

    On the CPU the exact map comes from the C++ operator ``torchtrack::edge_map_exact`` (the
    same bits, several times faster) where it is available (:mod:`torchtrack.native`), else
    from the torch passes below, which are its reference.

    Args:
        images: [V, C, H, W] float in [0, 1], C = 1 (grey) or 3 (RGB; BT.601 luma, see
            :func:`to_grey255`). Any device, any float dtype.
        threshold: Sobel threshold on ``(sx / 8)^2 + (sy / 8)^2``, 0-255 scale (framework: 16).
        kernel: [k] odd-length 1-D blur kernel, applied along rows then columns
            (framework: :data:`FRAMEWORK_GAUSSIAN`).
        exact: True reproduces the framework bit for bit (float32, tap by tap, truncation after
            each pass); False uses kornia's filters (faster on large batches; at most 1 grey
            level off on at most 0.1 % of the pixels).
        native_ok: False forces the torch passes (the reference the operator is tested against).

    Returns:
        [V, 1, H, W] edge map ``uint8 value / 255`` in [0, 1], in the images' dtype and device.
        The 1-px border of the edge image and the ``k // 2``-px border of each blur pass are 0.
    """
    _check_images(images)
    if float(threshold) < 0:
        raise ValueError(f"expected a threshold >= 0, got {threshold}")
    taps = torch.as_tensor(kernel, dtype=torch.float32).to(images.device)
    if taps.dim() != 1 or taps.shape[0] % 2 != 1:
        raise ValueError(f"expected an odd-length 1-D kernel [k], got shape {list(taps.shape)}")
    if taps.shape[0] > min(images.shape[-2:]):
        raise ValueError(
            f"expected a kernel no longer than the image side, got {taps.shape[0]} taps for "
            f"images {list(images.shape[-2:])}"
        )
    if exact and native_ok and images.device.type == "cpu" and native.available():
        # float32 images go in whole (the grey levels are computed in the operator, the same
        # numbers as to_grey255's); other dtypes as to_grey255's levels
        image = images if images.dtype == torch.float32 else to_grey255(images)
        limit = math.ceil(64.0 * float(threshold))
        return torch.ops.torchtrack.edge_map_exact(image, limit, taps).to(images.dtype) / 255.0
    grey = to_grey255(images)
    if exact:
        binary = sobel_edges(grey, threshold).to(torch.float32)
        blur = _blur_pass_exact
    else:
        g = grey.to(torch.float32)
        grad = KF.spatial_gradient(g, mode="sobel", order=1, normalized=True)  # [V, 1, 2, H, W]
        energy = (grad * grad).sum(dim=2)  # multiples of 1/64: exact in float32
        binary = torch.zeros_like(g)
        binary[..., 1:-1, 1:-1] = (energy[..., 1:-1, 1:-1] >= float(threshold)).to(g.dtype) * 255.0
        blur = _blur_pass_kornia
    rows = blur(binary, taps, dim=-1)
    both = blur(rows, taps, dim=-2)
    return both.to(images.dtype) / 255.0
