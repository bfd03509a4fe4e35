"""Test helper: read a few frames of a video as [T, C, H, W] float tensors in [0, 1]."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import imageio
import numpy as np
import torch


def read_video_frames(path: str | Path, indices: Sequence[int]) -> torch.Tensor:
    """Frames ``indices`` (0-based, any order) of a video, decoded with imageio's ffmpeg reader.

    Decoding runs sequentially and stops after the largest index, so only the needed prefix of
    the video is read.

    Returns:
        [T, 3, H, W] float32 RGB in [0, 1], T = len(indices), in the order of ``indices``.
    """
    wanted = sorted(set(int(i) for i in indices))
    if not wanted or wanted[0] < 0:
        raise ValueError(f"expected non-negative frame indices, got {list(indices)}")
    got: dict[int, np.ndarray] = {}
    reader = imageio.get_reader(str(path), "ffmpeg")
    try:
        for i, frame in enumerate(reader):
            if i in wanted:
                got[i] = frame[..., :3]
            if i >= wanted[-1]:
                break
    finally:
        reader.close()
    missing = [i for i in wanted if i not in got]
    if missing:
        raise IndexError(f"video {path} has no frames {missing}")
    stack = np.stack([got[int(i)] for i in indices])  # [T, H, W, 3] uint8
    return torch.from_numpy(stack).permute(0, 3, 1, 2).float() / 255.0
