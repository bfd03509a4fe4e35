"""Box limits of the search space."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class Bounds:
    """Per-DOF box limits ``lower <= x <= upper`` (mm for translations, rad for angles).

    Infinite limits are allowed (that DOF is unbounded; its velocity clamp in PSO is then
    inactive). Both tensors share one device and dtype; :meth:`like` moves them onto a pose's.

    Attributes:
        lower: [D] lower limits.
        upper: [D] upper limits, ``upper >= lower`` elementwise.
    """

    lower: Tensor
    upper: Tensor

    def __post_init__(self) -> None:
        lower, upper = self.lower, self.upper
        if not isinstance(lower, Tensor) or not isinstance(upper, Tensor):
            raise TypeError(
                f"expected Bounds(lower: Tensor [D], upper: Tensor [D]), "
                f"got {type(lower).__name__} and {type(upper).__name__}"
            )
        if lower.ndim != 1 or upper.shape != lower.shape:
            raise ValueError(
                f"expected lower [D] and upper [D] of one shape, got {list(lower.shape)} "
                f"and {list(upper.shape)}"
            )
        if not lower.is_floating_point() or lower.dtype != upper.dtype:
            raise ValueError(
                f"expected lower and upper of one floating dtype, got {lower.dtype} and "
                f"{upper.dtype}"
            )
        if lower.device != upper.device:
            raise ValueError(
                f"expected lower and upper on one device, got {lower.device} and {upper.device}"
            )
        if bool(torch.isnan(lower).any() | torch.isnan(upper).any()):
            raise ValueError("expected bounds without NaN")
        bad = lower > upper
        if bool(bad.any()):
            idx = bad.nonzero().flatten().tolist()
            raise ValueError(f"expected lower <= upper, violated at DOF indices {idx}")

    @property
    def dim(self) -> int:
        """D, the number of DOFs."""
        return int(self.lower.shape[0])

    @property
    def width(self) -> Tensor:
        """[D] ``upper - lower`` (each DOF's range; inf where unbounded)."""
        return self.upper - self.lower

    @property
    def device(self) -> torch.device:
        return self.lower.device

    @property
    def dtype(self) -> torch.dtype:
        return self.lower.dtype

    def clamp(self, x: Tensor) -> Tensor:
        """[..., D] -> [..., D] each DOF clamped into ``[lower, upper]``."""
        return torch.clamp(x, self.lower, self.upper)

    def contains(self, x: Tensor) -> Tensor:
        """[..., D] -> [...] bool, True where every DOF lies inside the limits."""
        return ((x >= self.lower) & (x <= self.upper)).all(dim=-1)

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> "Bounds":
        """A copy on another device and/or floating dtype (self where nothing changes)."""
        lower = self.lower.to(device=device, dtype=dtype)
        if lower is self.lower:
            return self
        return Bounds(lower, self.upper.to(device=device, dtype=dtype))

    def like(self, x: Tensor) -> "Bounds":
        """These bounds on ``x``'s device and dtype (self where they already are)."""
        if self.lower.device == x.device and self.lower.dtype == x.dtype:
            return self
        return self.to(device=x.device, dtype=x.dtype)
