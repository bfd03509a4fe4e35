"""One multi-view frame of a sequence."""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Frame:
    """One time step seen by V cameras.

    Attributes:
        images: [V, C, H, W] float in [0, 1] (C = 1 grey or 3 RGB), never flipped.
        masks: [V, 1, H, W] float in {0, 1} given foreground masks, or None.
        index: the frame's index in its sequence (0-based).
    """

    images: torch.Tensor
    masks: torch.Tensor | None
    index: int

    @property
    def num_views(self) -> int:
        return int(self.images.shape[0])

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W) of the images."""
        return int(self.images.shape[-2]), int(self.images.shape[-1])

    def to(self, device=None, dtype=None) -> "Frame":
        """A copy on another device/dtype (dtype applies to images and masks)."""
        masks = None if self.masks is None else self.masks.to(device=device, dtype=dtype)
        return Frame(self.images.to(device=device, dtype=dtype), masks, self.index)
