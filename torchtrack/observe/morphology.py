"""Binary-mask morphology of the foreground: opening, closing, blobs, holes.

Square flat structuring elements as separable running maxima (the same values as
kornia.morphology's with a square kernel, and far faster on the CPU), 8-connected blob labelling
(``scipy.ndimage.label`` on the host, or a torch propagation on any device), and the clean-up
:func:`clean_mask` the background models apply to their raw per-pixel test.
"""
from __future__ import annotations

import torch

__all__ = ["clean_mask", "connected_components", "connected_components_torch", "dilate", "erode",
           "fill_holes", "filter_blobs", "keep_largest_blob"]


def connected_components(mask: torch.Tensor, max_iterations: int = 10_000) -> torch.Tensor:
    """8-connected components of binary masks [V, 1, H, W] -> int64 labels (-1 on background).

    CPU masks are labelled by ``scipy.ndimage.label`` (well under a millisecond per coarse view)
    and relabelled to this module's convention (each blob's label is its smallest flat pixel
    index); masks on another device (CUDA) by the pure-torch union-find
    :func:`connected_components_torch` on that device, with identical labels and no copy to the
    host.
    """
    if mask.dim() != 4 or mask.shape[1] != 1:
        raise ValueError(f"expected mask [V, 1, H, W], got {list(mask.shape)}")
    if mask.device.type != "cpu":
        return connected_components_torch(mask, max_iterations)
    try:
        from scipy import ndimage
    except ImportError:                                   # pragma: no cover - scipy is a dependency
        return connected_components_torch(mask, max_iterations)
    import numpy as np
    fg = mask.bool().cpu().numpy()[:, 0]
    v, h, w = fg.shape
    out = np.full((v, h * w), -1, dtype=np.int64)
    for i in range(v):                                    # per view: scipy labels one image at a time
        lab, n = ndimage.label(fg[i], structure=np.ones((3, 3), dtype=bool))
        flat = lab.reshape(-1)
        if n:
            first = np.full(n + 1, h * w, dtype=np.int64)
            np.minimum.at(first, flat, np.arange(h * w))
            out[i] = np.where(flat > 0, first[flat], -1)
    return torch.from_numpy(out).view(v, 1, h, w).to(mask.device)


def connected_components_torch(mask: torch.Tensor, max_iterations: int = 10_000) -> torch.Tensor:
    """8-connected components of binary masks, batched over views, on the masks' device.

    Union-find in parallel: every foreground pixel holds a parent label (a flat pixel index of
    its blob, never larger than its own); each round takes the minimum label of the 3 x 3
    neighbourhood, hooks the parent onto it (``scatter_reduce`` amin) and compresses paths by
    pointer jumping. Rounds repeat until nothing changes, typically a few dozen for a person.

    Args:
        mask: [V, 1, H, W] bool (or 0/1 numbers).
        max_iterations: a safety cap on the rounds.

    Returns:
        [V, 1, H, W] int64 labels: -1 on the background, else the smallest flat pixel index
        (row * W + column) of the pixel's blob.
    """
    if mask.dim() != 4 or mask.shape[1] != 1:
        raise ValueError(f"expected mask [V, 1, H, W], got {list(mask.shape)}")
    fg = mask.bool()
    v, _, h, w = fg.shape
    sink = h * w  # background pixels point to an extra slot that points to itself
    fg_flat = fg.view(v, sink)
    index = torch.arange(sink, device=fg.device, dtype=torch.int64).expand(v, sink)
    labels = torch.full((v, sink + 1), sink, device=fg.device, dtype=torch.int64)
    labels[:, :sink] = torch.where(fg_flat, index, sink)
    for _ in range(max_iterations):
        grid = labels[:, :sink].view(v, 1, h, w)
        padded = torch.nn.functional.pad(grid, (1, 1, 1, 1), value=sink)
        m = torch.minimum(torch.minimum(padded[..., :-2], padded[..., 1:-1]), padded[..., 2:])
        m = torch.minimum(torch.minimum(m[..., :-2, :], m[..., 1:-1, :]), m[..., 2:, :])
        m = torch.where(fg_flat, m.view(v, sink), sink)
        new = labels.clone()
        new.scatter_reduce_(1, labels[:, :sink], m, reduce="amin")  # hook the parents
        new[:, :sink] = torch.minimum(new[:, :sink], m)
        for _ in range(8):  # path compression
            jumped = new.gather(1, new)
            if torch.equal(jumped, new):
                break
            new = jumped
        if torch.equal(new, labels):
            break
        labels = new
    return torch.where(fg_flat, labels[:, :sink], -1).view(v, 1, h, w)


def filter_blobs(mask: torch.Tensor, min_area: int = 0, keep_largest: int | None = None) -> torch.Tensor:
    """Drop small 8-connected blobs and/or keep only the largest ones, per view.

    Args:
        mask: [V, 1, H, W] bool.
        min_area: blobs with fewer pixels are removed (0 keeps all).
        keep_largest: keep only this many of the largest blobs per view (None keeps all).

    Returns:
        [V, 1, H, W] bool.
    """
    if min_area <= 0 and keep_largest is None:
        return mask.bool()
    if keep_largest is not None and keep_largest < 1:
        raise ValueError(f"expected keep_largest >= 1 or None, got {keep_largest}")
    labels = connected_components(mask)
    v, _, h, w = labels.shape
    flat = labels.view(v, -1)
    slot = torch.where(flat >= 0, flat, torch.full_like(flat, h * w))  # background -> last slot
    sizes = torch.zeros(v, h * w + 1, dtype=torch.int64, device=flat.device)
    sizes.scatter_add_(1, slot, torch.ones_like(slot))
    sizes[:, -1] = 0
    keep = sizes >= max(int(min_area), 1)
    if keep_largest is not None:
        top = sizes.topk(min(int(keep_largest), h * w), dim=1).indices
        largest = torch.zeros_like(keep).scatter(1, top, True)
        keep = keep & largest
    return keep.gather(1, slot).view(v, 1, h, w)


def _pad_replicate(x: torch.Tensor, lo: int, hi: int, dim: int) -> torch.Tensor:
    """``x`` with its first and last slices along ``dim`` repeated ``lo`` and ``hi`` times (any
    dtype, bool included)."""
    n = x.shape[dim]
    parts = [x.narrow(dim, 0, 1).expand(*[lo if d == dim % x.dim() else -1 for d in range(x.dim())])] if lo else []
    parts.append(x)
    if hi:
        parts.append(x.narrow(dim, n - 1, 1).expand(*[hi if d == dim % x.dim() else -1 for d in range(x.dim())]))
    return torch.cat(parts, dim)


def _running(x: torch.Tensor, size: int, reduce) -> torch.Tensor:
    """The running ``reduce`` (max or min) over ``size`` x ``size`` squares of the edge-replicated
    map, one separable pass a dimension. Each pass doubles its window (1, 2, 4, ... up to the
    largest power of two ``w <= size``) and combines two overlapping windows of ``w`` into one
    of ``size``: about ``log2(size) + 1`` elementwise ops instead of ``size - 1`` (max and min
    are exact, so the values equal the plain running maximum's)."""
    lo, hi = size // 2, size - 1 - size // 2
    for dim in (-1, -2):
        n = x.shape[dim]
        cur = _pad_replicate(x, lo, hi, dim)             # length n + size - 1
        w = 1
        while 2 * w <= size:                             # cur[i] = reduce of the padded [i, i + 2w)
            length = cur.shape[dim] - w
            cur = reduce(cur.narrow(dim, 0, length), cur.narrow(dim, w, length))
            w *= 2
        x = reduce(cur.narrow(dim, 0, n), cur.narrow(dim, size - w, n))
    return x


def dilate(x: torch.Tensor, size: int) -> torch.Tensor:
    """Binary (bool) or grey dilation with a square ``size`` x ``size`` element, [V, 1, H, W].

    The element is separable: a running maximum along the rows, then the columns, of the
    edge-replicated map (the same values as ``size`` x ``size`` max-pooling of the padded map,
    several times faster on the CPU; bool masks stay bool, 1 byte a pixel). Plain tensor ops:
    no host round trip on any device.
    """
    if size <= 1:
        return x
    return _running(x, int(size), torch.logical_or if x.dtype == torch.bool else torch.maximum)


def erode(x: torch.Tensor, size: int) -> torch.Tensor:
    """Erosion with a square element (the running minimum), [V, 1, H, W], bool or grey."""
    if size <= 1:
        return x
    return _running(x, int(size), torch.logical_and if x.dtype == torch.bool else torch.minimum)


def _coarse(mask: torch.Tensor, factor: int) -> torch.Tensor:
    """[V, 1, H, W] bool -> [V, 1, h, w] bool, a cell is set when any of its pixels is."""
    if factor <= 1:
        return mask
    return torch.nn.functional.max_pool2d(mask.float(), factor, stride=factor, ceil_mode=True) > 0.5


def _fine(coarse: torch.Tensor, factor: int, size: tuple[int, int]) -> torch.Tensor:
    if factor <= 1:
        return coarse
    up = coarse.repeat_interleave(factor, -2).repeat_interleave(factor, -1)
    return up[..., : size[0], : size[1]]


def keep_largest_blob(mask: torch.Tensor, count: int = 1, factor: int = 4) -> torch.Tensor:
    """Keep the ``count`` largest 8-connected blobs per view, labelled on a grid ``factor`` times
    coarser (a coarse cell is set when any of its pixels is; thin limbs stay connected), then
    cut back to the full-resolution mask.

    Args:
        mask: [V, 1, H, W] bool.
    Returns:
        [V, 1, H, W] bool.
    """
    keep = filter_blobs(_coarse(mask, factor), 0, count)
    return mask & _fine(keep, factor, mask.shape[-2:])


def fill_holes(mask: torch.Tensor, factor: int = 1) -> torch.Tensor:
    """Fill the holes of binary masks: background regions that do not touch the image border.

    With ``factor`` > 1 the holes are found on a grid that many times coarser (background cells
    are those with no foreground pixel), which misses holes narrower than a cell.

    Args:
        mask: [V, 1, H, W] bool.
    Returns:
        [V, 1, H, W] bool.
    """
    if factor > 1:
        coarse_fg = ~_coarse(~mask.bool(), factor)          # a cell is foreground when all of it is
        hole = fill_holes(coarse_fg) & ~coarse_fg
        return mask.bool() | _fine(hole, factor, mask.shape[-2:])
    return _fill_holes_exact(mask)


def _fill_holes_exact(mask: torch.Tensor) -> torch.Tensor:
    """Fill the holes of binary masks: background regions that do not touch the image border.

    Args:
        mask: [V, 1, H, W] bool.
    Returns:
        [V, 1, H, W] bool.
    """
    bg = ~mask.bool()
    labels = connected_components(bg)                                   # -1 on the foreground
    v, _, h, w = labels.shape
    border = torch.zeros(h, w, dtype=torch.bool, device=mask.device)
    border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    flat = labels.view(v, -1)
    slot = torch.where(flat >= 0, flat, torch.full_like(flat, h * w))
    touches = torch.zeros(v, h * w + 1, dtype=torch.bool, device=mask.device)
    touches.scatter_(1, torch.where(border.view(1, -1), slot, torch.full_like(slot, h * w)), True)
    hole = bg.view(v, -1) & ~touches.gather(1, slot)
    return (mask.bool().view(v, -1) | hole).view(v, 1, h, w)


def clean_mask(
    mask: torch.Tensor, kernel_size: int = 3, min_area: int = 0, keep_largest: int | None = None,
    close_kernel: int | None = None, holes: bool = False, coarse_factor: int = 4,
) -> torch.Tensor:
    """Morphological opening then closing (square kernels), :func:`filter_blobs`, hole filling.

    Args:
        mask: [V, 1, H, W] bool or float in {0, 1}.
        kernel_size: side of the opening's square structuring element (0 or 1: no opening).
        min_area: see :func:`filter_blobs`.
        keep_largest: see :func:`filter_blobs`.
        close_kernel: side of the closing's element (None: ``kernel_size``; 0 or 1: none).
        holes: fill holes (background regions not touching the border) after the blob filter.
        coarse_factor: blob labelling (``keep_largest``) and hole filling run on a grid this many
            times coarser (1: full resolution; see :func:`keep_largest_blob`, :func:`fill_holes`).

    Returns:
        [V, 1, H, W] bool.
    """
    close_kernel = kernel_size if close_kernel is None else close_kernel
    out = mask > 0.5 if mask.is_floating_point() else mask.bool()
    # Square flat elements: opening and closing as running minima and maxima on the bool mask
    # (equal to kornia.morphology with a square kernel, and far faster on the CPU).
    if kernel_size > 1:
        out = dilate(erode(out, kernel_size), kernel_size)
    if close_kernel > 1:
        out = erode(dilate(out, close_kernel), close_kernel)
    if min_area > 0:
        out = filter_blobs(out, min_area, None)
    if keep_largest is not None:
        out = keep_largest_blob(out, keep_largest, factor=coarse_factor)
    return fill_holes(out, factor=coarse_factor) if holes else out
