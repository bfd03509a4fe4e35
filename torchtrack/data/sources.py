"""Per-view frame sources (image folders, videos) and their stack over V views.

A `ViewStack` is what a `Sequence` reads its images, masks and background plates from:
`read(t)` gives frame t of every view as one uint8 array [V, H, W, C]; nothing is read before
it is asked for (image headers and video headers aside, for the sizes).
"""
from __future__ import annotations

from collections.abc import Sequence as SequenceABC
from pathlib import Path

import numpy as np
import torch

from torchtrack.data.errors import FrameIndexError, SequenceError
from torchtrack.data.images import image_info, numbered_files, read_image
from torchtrack.data.video import VideoReader

__all__ = ["ImageFolderSource", "VideoSource", "ViewStack", "to_float_images", "view_source"]


class ImageFolderSource:
    """One view stored as numbered image files (see `torchtrack.data.images.numbered_files`)."""

    def __init__(self, files: SequenceABC[Path], origin: Path | None = None):
        if not files:
            raise SequenceError(f"{origin}: no frame files")
        self.files = [Path(f) for f in files]
        self.origin = Path(origin) if origin is not None else self.files[0].parent
        width, height, channels = image_info(self.files[0])
        self.size = (width, height)
        self.channels = channels
        self.exact_length = True

    @classmethod
    def from_folder(cls, folder: str | Path) -> "ImageFolderSource":
        return cls(numbered_files(folder), folder)

    def __len__(self) -> int:
        return len(self.files)

    def name(self, t: int) -> str:
        return str(self.files[t]) if 0 <= t < len(self.files) else f"{self.origin} frame {t}"

    def read(self, t: int, grey: bool = False) -> np.ndarray:
        """[H, W, C] uint8 frame t; its size must be the first frame's."""
        if not 0 <= t < len(self.files):
            raise FrameIndexError(f"{self.origin}: frame {t} out of range (0..{len(self) - 1})")
        array = read_image(self.files[t], grey=grey)
        if (array.shape[1], array.shape[0]) != self.size:
            raise SequenceError(
                f"{self.files[t]}: image size {array.shape[1]}x{array.shape[0]} differs from the "
                f"view's {self.size[0]}x{self.size[1]} (width x height) in {self.files[0].name}")
        return array


class VideoSource:
    """One view stored as a video file (see `torchtrack.data.video.VideoReader`)."""

    def __init__(self, path: str | Path):
        self.reader = VideoReader(path)
        self.origin = self.reader.path
        self.size = self.reader.size
        self.channels = 3
        self.exact_length = False

    def __len__(self) -> int:
        return len(self.reader)

    def name(self, t: int) -> str:
        return f"{self.origin} frame {t}"

    def read(self, t: int, grey: bool = False) -> np.ndarray:
        frame = self.reader.read(t)
        if grey:
            # ITU-R 601 luma, rounded, as PIL's "L" conversion.
            luma = frame.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
            return np.clip(np.rint(luma), 0, 255).astype(np.uint8)[..., None]
        return frame


def view_source(path: Path) -> ImageFolderSource | VideoSource:
    """A folder of numbered images or a video file."""
    if path.is_dir():
        return ImageFolderSource.from_folder(path)
    if path.is_file():
        return VideoSource(path)
    raise SequenceError(f"{path}: expected a folder of numbered images or a video file")


def to_float_images(array: np.ndarray) -> torch.Tensor:
    """uint8 [V, H, W, C] -> float32 [V, C, H, W] in [0, 1]: exactly float32(k) / 255."""
    tensor = torch.from_numpy(np.ascontiguousarray(array)).permute(0, 3, 1, 2).contiguous()
    return tensor.to(torch.float32) / 255.0


class ViewStack:
    """V per-view sources read together.

    Args:
        sources: one source per view.
        what: what the frames are ("images", "masks", ...), for messages.
        length: the frame count where the layout states it (trusted; a view that ends earlier
            fails when read); else the views' common length: image folders must agree
            exactly, videos (which lose or gain a frame at the ends in real recordings) give
            their shortest length.
        grey: read one channel (masks).

    Raises:
        SequenceError: image sizes differ between views, or image folders hold different
            numbers of frames (names the view and its missing file).
    """

    def __init__(self, sources: SequenceABC, what: str = "images", length: int | None = None,
                 grey: bool = False):
        if not sources:
            raise SequenceError(f"no views given for the {what}")
        self.sources = list(sources)
        self.what = what
        self.grey = grey
        first = self.sources[0]
        for source in self.sources[1:]:
            if source.size != first.size:
                raise SequenceError(
                    f"{source.name(0)}: {what} size {source.size[0]}x{source.size[1]} differs from "
                    f"{first.size[0]}x{first.size[1]} (width x height) of {first.name(0)}; all "
                    f"views must have one image size")
        self.size = first.size
        self.channels = 1 if grey else max(s.channels for s in self.sources)
        self._length = length
        if length is None and all(s.exact_length for s in self.sources):
            self._length = self._check_equal_lengths()
        elif length is not None:
            for source in self.sources:
                if source.exact_length and len(source) < length:
                    raise SequenceError(f"{source.name(len(source))}: missing {what} frame (expected "
                                        f"{length} frames, {source.origin} has {len(source)})")

    def _check_equal_lengths(self) -> int:
        lengths = [len(s) for s in self.sources]
        longest = max(lengths)
        for source, n in zip(self.sources, lengths):
            if n != longest:
                other = self.sources[lengths.index(longest)]
                raise SequenceError(
                    f"{source.name(n)}: missing {self.what} frame: {source.origin} has {n} frames "
                    f"but {other.origin} has {longest}")
        return longest

    @property
    def num_views(self) -> int:
        return len(self.sources)

    def __len__(self) -> int:
        if self._length is None:
            self._length = min(len(s) for s in self.sources)
        return self._length

    @property
    def known_length(self) -> int | None:
        """The frame count where known without counting video frames, else None."""
        return self._length

    def read(self, t: int) -> np.ndarray:
        """Frame t of every view: [V, H, W, C] uint8 (grey views repeated to RGB where the
        other views are RGB)."""
        arrays = []
        for source in self.sources:
            array = source.read(t, grey=self.grey)
            if array.shape[2] != self.channels:
                array = np.repeat(array, self.channels, axis=2)
            arrays.append(array)
        return np.stack(arrays)

    def read_float(self, t: int) -> torch.Tensor:
        """Frame t as float32 [V, C, H, W] in [0, 1] on the CPU."""
        return to_float_images(self.read(t))
