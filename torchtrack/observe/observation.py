"""The per-frame observation the likelihood samples: edge and foreground maps of every view.

It is computed once per frame (:func:`observe`), never per particle.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from torchtrack.data.frame import Frame
from torchtrack.observe.background import BackgroundModel
from torchtrack.observe.edges import FRAMEWORK_EDGE_THRESHOLD, FRAMEWORK_GAUSSIAN, edge_map

__all__ = ["Observation", "observe"]


@dataclass(frozen=True)
class Observation:
    """Edge and foreground maps of one multi-view frame.

    Attributes:
        edges: [V, 1, H, W] framework edge map in [0, 1] (1 on edges, see
            :func:`torchtrack.observe.edges.edge_map`).
        foreground: [V, 1, H, W] foreground map in [0, 1] (given masks, or the background
            model's cleaned-up binary mask, to which a detector may add its person mask:
            :func:`torchtrack.track.detect.detect_person`).
        image_size: (H, W).
        index: the frame's index in its sequence.
        foreground_source: ``"masks"`` (the frame's own masks) or ``"background"`` (computed by
            a :class:`~torchtrack.observe.background.BackgroundModel`).
        keypoints: [V, 15, 3] a 2D detector's joints of the tracked person (u, v, confidence;
            :mod:`torchtrack.observe.detector`), or None: no detector.
    """

    edges: torch.Tensor
    foreground: torch.Tensor
    image_size: tuple[int, int]
    index: int = 0
    foreground_source: str = "masks"
    keypoints: torch.Tensor | None = None

    @property
    def num_views(self) -> int:
        return int(self.edges.shape[0])

    def to(self, device=None, dtype=None) -> "Observation":
        """A copy with the maps on ``device`` / in ``dtype``."""
        moved = {
            f.name: getattr(self, f.name).to(device=device, dtype=dtype)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }
        return dataclasses.replace(self, **moved)


def _check_frame(frame: Frame) -> None:
    if not isinstance(frame, Frame):
        raise TypeError(f"expected a torchtrack.data.frame.Frame, got {type(frame).__name__}")
    images = frame.images
    if not isinstance(images, torch.Tensor) or images.dim() != 4 or images.shape[1] not in (1, 3):
        shape = list(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
        raise ValueError(f"expected frame.images [V, C, H, W] with C = 1 or 3, got {shape}")
    if not images.is_floating_point():
        raise TypeError(f"expected floating-point frame.images in [0, 1], got dtype {images.dtype}")
    masks = frame.masks
    if masks is not None:
        v, _, h, w = images.shape
        if not isinstance(masks, torch.Tensor) or tuple(masks.shape) != (v, 1, h, w):
            shape = list(masks.shape) if isinstance(masks, torch.Tensor) else type(masks).__name__
            raise ValueError(f"expected frame.masks [V={v}, 1, H={h}, W={w}], got {shape}")
        lo, hi = float(masks.min()), float(masks.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"expected frame.masks in [0, 1], got values in [{lo}, {hi}]")


def observe(
    frame: Frame,
    background: BackgroundModel | None = None,
    *,
    edge_threshold: float = FRAMEWORK_EDGE_THRESHOLD,
    edge_kernel: tuple[float, ...] | torch.Tensor = FRAMEWORK_GAUSSIAN,
    exact_edges: bool = True,
    update_background: bool = False,
    edge_gate: int = 0,
    floor=None,
) -> Observation:
    """Edge and foreground maps of one frame.

    Args:
        frame: images [V, C, H, W] in [0, 1]; masks [V, 1, H, W] in [0, 1] or None.
        background: a fitted background model, used where ``frame.masks`` is None (the frame's
            own masks take precedence).
        edge_threshold: Sobel threshold on ``(S / 8)^2``, 0-255 scale (framework: 16).
        edge_kernel: [k] blur kernel (framework: the 7-tap Gaussian).
        exact_edges: bit-exact framework edge maps (True) or kornia's filters (False).
        update_background: after computing the foreground, let the background model learn this
            frame (online adaptation; off by default, since a still person would slowly become
            background).
        edge_gate: where > 0, the edge map is kept only within this many pixels of the
            foreground (multiplied by the foreground dilated by a square of side
            ``2 * edge_gate + 1``): in a cluttered room the edges of furniture and other people
            otherwise attract the model's outline. 0: the framework's ungated edge map.
        floor: a :class:`~torchtrack.observe.shadows.FloorShadows` passed to the background
            model's ``foreground`` (the multi-view floor-shadow check; None: the per-pixel
            shadow test alone).

    Returns:
        An :class:`Observation` in the images' device and dtype.

    Raises:
        ValueError: when the frame has no masks and no background model is given, or on bad
            shapes.
    """
    _check_frame(frame)
    images = frame.images
    if frame.masks is not None:
        foreground = frame.masks.to(device=images.device, dtype=images.dtype)
        source = "masks"
    elif background is not None:
        foreground = background.foreground(images) if floor is None else background.foreground(images, floor=floor)
        source = "background"
        if update_background:
            background.update(images)
    else:
        raise ValueError(
            "observe() needs a foreground: the frame has no masks (frame.masks is None) and no "
            "background model was given (pass background=BackgroundModel(...).fit(plates))"
        )
    edges = edge_map(images, threshold=edge_threshold, kernel=edge_kernel, exact=exact_edges)
    if edge_gate > 0:
        from torchtrack.observe.morphology import dilate
        edges = edges * dilate((foreground > 0).to(edges.dtype), 2 * int(edge_gate) + 1)
    return Observation(
        edges=edges,
        foreground=foreground,
        image_size=frame.image_size,
        index=int(frame.index),
        foreground_source=source,
    )
