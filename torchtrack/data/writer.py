"""`SequenceWriter`: writes torchtrack's own layout frame by frame.

See `torchtrack.data.own_layout` for the files. ``sequence.yaml`` is written when the writer
opens and rewritten (atomically, a small file) after every frame, so a sequence that is still
being written, or whose writer died, is readable up to its last complete frame.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import torch
import yaml

from torchtrack.body import BodyShape
from torchtrack.cameras import Cameras, save_cameras
from torchtrack.data.errors import SequenceError
from torchtrack.data.images import write_png
from torchtrack.data.own_layout import FORMAT_NAME, FORMAT_VERSION, INDEX_FILE

__all__ = ["SequenceWriter", "to_uint8"]

_SAFE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def to_uint8(images: torch.Tensor, what: str) -> np.ndarray:
    """[..., C, H, W] float in [0, 1] -> [..., H, W, C] uint8, round(x * 255) (so k / 255 -> k)."""
    if not isinstance(images, torch.Tensor) or not images.is_floating_point():
        got = images.dtype if isinstance(images, torch.Tensor) else type(images).__name__
        raise ValueError(f"SequenceWriter: expected {what} as a float tensor in [0, 1], got {got}")
    x = images.detach().to("cpu", torch.float64)
    if x.numel() and not (torch.isfinite(x).all() and x.min() >= 0 and x.max() <= 1):
        raise ValueError(f"SequenceWriter: expected {what} in [0, 1], got values in "
                         f"[{x.min().item():.4g}, {x.max().item():.4g}]")
    return (x * 255).round().to(torch.uint8).movedim(-3, -1).numpy()


class SequenceWriter:
    """Write a sequence in torchtrack's own layout, one frame at a time.

    Args:
        path: the sequence folder (created).
        cameras: V cameras; their names are the view folders, their image sizes the size
            every frame must have (one size for all views).
        fps: frame rate in Hz.
        name: the sequence's name (default: the folder's name).
        overwrite: allow a folder that already holds a sequence.yaml.
        compress_level: PNG zlib level 0-9 (1: fast, files somewhat larger).

    Use as a context manager, or call `close` (which writes ground truth, body shape and
    metadata); leaving the ``with`` block without `close` marks the sequence complete with
    what was written.

    Example::

        with SequenceWriter(out, cameras, fps=60) as writer:
            for images, masks in frames:       # [V, C, H, W], [V, 1, H, W] in [0, 1]
                writer.write_frame(images, masks)
            writer.close(ground_truth=joints)  # [T, 15, 3] mm
    """

    def __init__(self, path: str | Path, cameras: Cameras, fps: float, *, name: str | None = None,
                 overwrite: bool = False, compress_level: int = 1):
        if not isinstance(cameras, Cameras):
            raise TypeError(f"SequenceWriter: expected Cameras, got {type(cameras).__name__}")
        if not fps > 0:
            raise ValueError(f"SequenceWriter: expected fps > 0, got {fps}")
        bad = [n for n in cameras.names if not _SAFE_NAME.match(n)]
        if bad:
            raise ValueError(f"SequenceWriter: view names must be usable as folder names "
                             f"([A-Za-z0-9_.-]), got {bad}")
        sizes = {tuple(s) for s in cameras.image_size.tolist()}
        if len(sizes) != 1:
            raise ValueError(f"SequenceWriter: all views must have one image size, got "
                             f"{cameras.image_size.tolist()}")
        self.path = Path(path)
        if (self.path / INDEX_FILE).exists() and not overwrite:
            raise SequenceError(f"{self.path / INDEX_FILE}: a sequence exists here (pass "
                                f"overwrite=True to replace it)")
        self.path.mkdir(parents=True, exist_ok=True)
        self.cameras = cameras
        self.fps = float(fps)
        self.name = name or self.path.name
        self.compress_level = int(compress_level)
        self.width, self.height = sizes.pop()
        self.num_frames = 0
        self.num_background = 0
        self.num_ground_truth_masks = 0
        self._channels: int | None = None
        self._has_masks: bool | None = None
        self._closed = False
        self._index = {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "name": self.name,
            "fps": self.fps, "num_frames": 0, "complete": False,
            "views": list(cameras.names), "cameras": "cameras.yaml", "images": "images",
            "masks": None, "background": None, "background_frames": None,
            "ground_truth": {"joints": None, "masks": None},
            "body_shape": None, "initial_pose": None, "pose_std": None, "pose_limits": None,
            "metadata": {},
        }
        save_cameras(cameras, self.path / "cameras.yaml")
        self._write_index()

    # --------------------------------------------------------------------- helpers
    def _write_index(self) -> None:
        tmp = self.path / f".{INDEX_FILE}.tmp"
        tmp.write_text(yaml.safe_dump(self._index, sort_keys=False, default_flow_style=None,
                                      width=100), encoding="utf-8")
        os.replace(tmp, self.path / INDEX_FILE)

    def _check_open(self) -> None:
        if self._closed:
            raise SequenceError(f"{self.path}: the writer is closed")

    def _check_shape(self, x: torch.Tensor, what: str, channels: tuple[int, ...]) -> None:
        V = self.cameras.num_views
        ok = (isinstance(x, torch.Tensor) and x.ndim == 4 and x.shape[0] == V
              and x.shape[1] in channels and tuple(x.shape[2:]) == (self.height, self.width))
        if not ok:
            got = list(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            c = "1" if channels == (1,) else "C in {1, 3}"
            raise ValueError(f"SequenceWriter: expected {what} [V, {c}, H, W] = [{V}, ., "
                             f"{self.height}, {self.width}], got {got}")

    def _write_views(self, folder: str, index: int, array: np.ndarray) -> None:
        for view, image in zip(self.cameras.names, array):
            target = self.path / folder / view
            target.mkdir(parents=True, exist_ok=True)
            write_png(target / f"{index:06d}.png", image, self.compress_level)

    # ---------------------------------------------------------------------- frames
    def write_frame(self, images: torch.Tensor, masks: torch.Tensor | None = None) -> int:
        """Append one frame.

        Args:
            images: [V, C, H, W] float in [0, 1], C = 1 or 3 (the same for every frame).
            masks: [V, 1, H, W] float in [0, 1], given with every frame or with none.
        Returns:
            The frame's index.
        """
        self._check_open()
        self._check_shape(images, "images", (1, 3))
        if self._channels is not None and images.shape[1] != self._channels:
            raise ValueError(f"SequenceWriter: expected {self._channels} channels as in frame 0, "
                             f"got {images.shape[1]}")
        if self._has_masks is not None and (masks is not None) != self._has_masks:
            raise ValueError("SequenceWriter: give masks with every frame or with none (frame 0 "
                             f"{'had' if self._has_masks else 'had no'} masks)")
        if masks is not None:
            self._check_shape(masks, "masks", (1,))
        image_array = to_uint8(images, "images")
        mask_array = to_uint8(masks, "masks") if masks is not None else None
        t = self.num_frames
        self._write_views("images", t, image_array)
        if mask_array is not None:
            self._write_views("masks", t, mask_array)
            self._index["masks"] = "masks"
        self._channels, self._has_masks = int(images.shape[1]), masks is not None
        self.num_frames = t + 1
        self._index["num_frames"] = self.num_frames
        self._write_index()
        return t

    def write_background(self, images: torch.Tensor) -> None:
        """Append empty-scene plates: [V, C, H, W] (one) or [K, V, C, H, W] (K), in [0, 1]."""
        self._check_open()
        batch = images if isinstance(images, torch.Tensor) and images.ndim == 5 else None
        for plate in (batch if batch is not None else [images]):
            self._check_shape(plate, "background images", (1, 3))
            self._write_views("background", self.num_background, to_uint8(plate, "background"))
            self.num_background += 1
        self._index["background"] = "background"
        self._index["background_frames"] = self.num_background
        self._write_index()

    def write_ground_truth_masks(self, masks: torch.Tensor) -> None:
        """The true foreground masks of the next frame in order: [V, 1, H, W] in [0, 1] (kept
        apart from the given masks under ground_truth/masks/)."""
        self._check_open()
        self._check_shape(masks, "ground-truth masks", (1,))
        self._write_views("ground_truth/masks", self.num_ground_truth_masks,
                          to_uint8(masks, "ground-truth masks"))
        self.num_ground_truth_masks += 1
        self._index["ground_truth"]["masks"] = "ground_truth/masks"
        self._write_index()

    # ----------------------------------------------------------------------- close
    def close(self, ground_truth: torch.Tensor | np.ndarray | None = None,
              body_shape: BodyShape | None = None, initial_pose=None, pose_std=None,
              pose_limits=None, **metadata) -> Path:
        """Finish the sequence: write the arrays and mark it complete.

        Args:
            ground_truth: [T, 15, 3] joints in world mm, T = frames written.
            body_shape: the subject's BodyShape.
            initial_pose: [31] pose of frame 0.
            pose_std: [31] per-DOF standard deviations.
            pose_limits: ([31] lower, [31] upper).
            **metadata: free extra information, stored under ``metadata`` in sequence.yaml
                (plain YAML values: numbers, strings, lists, mappings).
        Returns:
            The sequence folder.
        """
        self._check_open()
        if self.num_frames == 0:
            raise SequenceError(f"{self.path}: no frames were written")
        try:
            yaml.safe_dump(dict(metadata))
        except yaml.YAMLError as err:
            raise ValueError(f"SequenceWriter.close: metadata must be plain YAML values (numbers, "
                             f"strings, lists, mappings; convert arrays with .tolist()): {err}") \
                from None
        if self.num_ground_truth_masks not in (0, self.num_frames):
            raise SequenceError(f"{self.path}: {self.num_ground_truth_masks} ground-truth masks "
                                f"written for {self.num_frames} frames")
        if ground_truth is not None:
            joints = np.asarray(torch.as_tensor(ground_truth).detach().cpu(), dtype=np.float64)
            if joints.shape != (self.num_frames, 15, 3):
                raise ValueError(f"SequenceWriter.close: expected ground_truth [{self.num_frames}, "
                                 f"15, 3], got {list(joints.shape)}")
            (self.path / "ground_truth").mkdir(exist_ok=True)
            np.save(self.path / "ground_truth" / "joints.npy", joints)
            self._index["ground_truth"]["joints"] = "ground_truth/joints.npy"
        if body_shape is not None:
            if not isinstance(body_shape, BodyShape):
                raise TypeError(f"SequenceWriter.close: expected a BodyShape, got "
                                f"{type(body_shape).__name__}")
            body_shape.to_file(self.path / "body_shape.txt")
            self._index["body_shape"] = "body_shape.txt"
        for key, value, count in (("initial_pose", initial_pose, 31), ("pose_std", pose_std, 31),
                                  ("pose_limits", pose_limits, 62)):
            if value is None:
                continue
            if key == "pose_limits":
                value = [np.asarray(torch.as_tensor(v).cpu(), np.float64).ravel() for v in value]
                values = np.concatenate(value) if len(value) == 2 else np.zeros(0)
            else:
                values = np.asarray(torch.as_tensor(value).detach().cpu(), np.float64).ravel()
            if values.size != count:
                raise ValueError(f"SequenceWriter.close: expected {key} of {count} numbers"
                                 f"{' (31 lower, 31 upper)' if count == 62 else ' [31]'}, got "
                                 f"{values.size}")
            rows = values.reshape(-1, 31)
            text = "\n".join(" ".join(repr(float(v)) for v in row) for row in rows) + "\n"
            (self.path / f"{key}.txt").write_text(text)
            self._index[key] = f"{key}.txt"
        self._index["metadata"] = dict(metadata)
        self._index["complete"] = True
        self._write_index()
        self._closed = True
        return self.path

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> "SequenceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._closed and exc_type is None and self.num_frames:
            self.close()
