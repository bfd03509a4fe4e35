"""Procedural textures: table-hash value noise, stripes and grids, batched over points.

Everything is a pure function of surface coordinates (mm), so a texture sticks to its
surface, is identical on every device, and needs no image files.
"""
from __future__ import annotations

import functools

import torch
from torch import Tensor

__all__ = ["hash2", "value_noise", "fractal_noise", "stripes", "grid_lines", "smoothstep"]

_SIDE = 256


@functools.lru_cache(maxsize=64)
def _table(seed: int, device: str, dtype: torch.dtype) -> Tensor:
    """[256 * 256] uniform values in [0, 1) for `seed`, drawn by a seeded CPU generator."""
    gen = torch.Generator().manual_seed(0x5EED + int(seed))
    values = torch.rand(_SIDE * _SIDE, generator=gen, dtype=torch.float64)
    return values.to(device=device, dtype=dtype)


def hash2(ix: Tensor, iy: Tensor, seed: int = 0, dtype: torch.dtype = torch.float64) -> Tensor:
    """A pseudo-random value in [0, 1) per integer lattice point (period 256 per axis).

    A lookup into a seeded 256 x 256 table of uniform values: the same on every device.

    Args:
        ix, iy: [...] int64 lattice coordinates (any range).
        seed: selects an independent pattern.
        dtype: of the result.

    Returns:
        [...] values in [0, 1).
    """
    table = _table(int(seed), str(ix.device), dtype)
    return table[(ix & (_SIDE - 1)) * _SIDE + (iy & (_SIDE - 1))]


def _corners(ix: Tensor, iy: Tensor, seed: int, dtype: torch.dtype) -> tuple[Tensor, ...]:
    """hash2 at (ix, iy), (ix+1, iy), (ix, iy+1), (ix+1, iy+1) with one index computation."""
    table = _table(int(seed), str(ix.device), dtype)
    m = _SIDE - 1
    row0, row1 = (ix & m) * _SIDE, ((ix + 1) & m) * _SIDE
    col0, col1 = iy & m, (iy + 1) & m
    return table[row0 + col0], table[row1 + col0], table[row0 + col1], table[row1 + col1]


def smoothstep(x: Tensor) -> Tensor:
    """3x^2 - 2x^3 of x clamped to [0, 1]."""
    x = x.clamp(0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def value_noise(x: Tensor, y: Tensor, seed: int = 0) -> Tensor:
    """Smooth value noise in [0, 1] with unit lattice spacing.

    Args:
        x, y: [...] float coordinates in lattice units.

    Returns:
        [...] noise in the dtype of `x`.
    """
    fx, fy = torch.floor(x), torch.floor(y)
    ix, iy = fx.long(), fy.long()
    sx, sy = smoothstep(x - fx), smoothstep(y - fy)
    dtype = x.dtype
    v00, v10, v01, v11 = _corners(ix, iy, seed, dtype)
    top = v00 + (v10 - v00) * sx
    bottom = v01 + (v11 - v01) * sx
    return top + (bottom - top) * sy


def fractal_noise(x: Tensor, y: Tensor, seed: int = 0, octaves: int = 3) -> Tensor:
    """Sum of `octaves` value noises at doubling frequencies, normalised to [0, 1]."""
    total = torch.zeros_like(x)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        scale = float(2 ** o)
        total = total + amp * value_noise(x * scale, y * scale, seed + 17 * o)
        norm += amp
        amp *= 0.5
    return total / norm


def stripes(x: Tensor, period: float, duty: float = 0.5, soft: float = 0.08) -> Tensor:
    """Soft square-wave stripes in [0, 1]: 1 on the first `duty` fraction of each period.

    Args:
        x: [...] coordinate (mm).
        period: stripe period in the units of x.
        soft: edge softness as a fraction of the period (anti-aliasing).
    """
    phase = torch.remainder(x / period, 1.0)
    rise = smoothstep(phase / soft)
    fall = smoothstep((duty - phase) / soft)
    return torch.minimum(rise, fall)


def grid_lines(x: Tensor, y: Tensor, period_x: float, period_y: float, width: float,
               offset_rows: bool = False) -> Tensor:
    """1 on grid lines (`width` wide) of a rectangular grid, 0 inside the cells.

    With `offset_rows`, every other row of cells is shifted by half a cell (planks, bricks).

    Args:
        x, y: [...] coordinates in mm.

    Returns:
        [...] in [0, 1] (soft over one `width`).
    """
    row = torch.floor(y / period_y)
    if offset_rows:
        x = x + 0.5 * period_x * torch.remainder(row, 2.0)
    dx = torch.remainder(x, period_x)
    dy = torch.remainder(y, period_y)
    dx = torch.minimum(dx, period_x - dx)
    dy = torch.minimum(dy, period_y - dy)
    d = torch.minimum(dx, dy)
    return 1.0 - smoothstep((d - 0.5 * width) / width + 0.5)
