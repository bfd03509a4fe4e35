"""2D body keypoints of one chosen person in every view, from a learnt detector.

The silhouette and edge cues of a real recording are ambiguous where the person's limbs lie
against their own body or against clutter (an arm hanging or raised in front of a textured
wall costs nearly the same). A 2D keypoint detector settles which pixel holds which joint. The
tracker uses its detections for the first frame's start and the subject's body (triangulated,
:mod:`torchtrack.cameras.triangulate`, then fitted), for a term of every frame's likelihood
(:mod:`torchtrack.likelihood.keypoints`) and, with ``segment``, for the person's mask, added to
a foreground estimated without plates (:mod:`torchtrack.track.detect`).

The detector is MediaPipe Pose (BlazePose, "full" model), whose weights ship inside the
``mediapipe`` package (a dependency of torchtrack on Python 3.8-3.12): nothing is downloaded at
run time. BlazePose finds one person per image, so each view's image is cut to the chosen
person first (:func:`person_boxes`: the box around the person's points, their visual hull or
the bones of the pose tracked last), with the pixels of the hull's other parts (another person
beside them) greyed out, so that the person detected is the chosen one.

Detections are the cone model's 15 joints (:data:`torchtrack.body.JOINT_NAMES`) as
``[V, 15, 3]`` (u, v, confidence) in the image's pixels. Knees, ankles, elbows, wrists, hips
and shoulders are BlazePose's own; the pelvis and thorax are the midpoints of the hips and of
the shoulders (as :mod:`torchtrack.eval.markersets` maps them), with the lower of the two
confidences; the head top has no BlazePose keypoint and gets confidence 0.
"""
from __future__ import annotations

import contextlib
import os
import sys
import warnings
from dataclasses import dataclass

import numpy as np
import torch

from torchtrack.body.model import JOINT_NAMES

__all__ = ["BLAZEPOSE_NAMES", "DETECTORS", "DetectorSettings", "PoseDetector", "detector_available",
           "person_boxes"]

#: MediaPipe Pose's 33 landmarks, in its order.
BLAZEPOSE_NAMES = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
    "left_foot_index", "right_foot_index")

#: Detector names of :class:`DetectorSettings`.
DETECTORS = ("auto", "none", "mediapipe")

#: For each of the 15 joints, the BlazePose landmarks it is the mean of (empty: none).
_SOURCES: dict[str, tuple[str, ...]] = {
    "pelvis": ("left_hip", "right_hip"), "thorax": ("left_shoulder", "right_shoulder"), "head_top": (),
    **{j: (j.replace("l_", "left_", 1) if j.startswith("l_") else j.replace("r_", "right_", 1),)
       for j in JOINT_NAMES if j[:2] in ("l_", "r_")},
}


@dataclass(frozen=True)
class DetectorSettings:
    """Options of the 2D keypoint detector (:class:`PoseDetector`).

    Attributes:
        name: ``"mediapipe"`` (MediaPipe Pose; installed with torchtrack), ``"none"`` (no
            detector) or ``"auto"``: a recording given as videos (``python -m torchtrack.run
            --videos``) gets MediaPipe where it is installed, anything else none (a prepared
            sequence, the paper's experiments, a :class:`~torchtrack.track.Tracker` built in code).
        min_confidence: detections below this confidence (BlazePose's visibility) are dropped.
        margin: the person's box is widened by this fraction of its size on every side.
        min_crop: the cut is enlarged to at least this many pixels on its longer side before
            detection (BlazePose reads a 256-pixel input; a person 100 pixels tall at a small
            working scale is detected from an upsampled cut).
        segment: also take MediaPipe's person mask in each cut and add it to a foreground
            estimated without plates (:func:`torchtrack.track.detect.detect_person`): a person
            who keeps still is part of the recording's own background, but not of the mask.
    """

    name: str = "auto"
    min_confidence: float = 0.5
    margin: float = 0.15
    min_crop: int = 384
    segment: bool = True

    def __post_init__(self):
        if self.name not in DETECTORS:
            raise ValueError(f"DetectorSettings.name: expected one of {', '.join(DETECTORS)}, got {self.name!r}")
        if not 0.0 <= self.min_confidence < 1.0:
            raise ValueError(f"DetectorSettings.min_confidence: expected a value in [0, 1), got {self.min_confidence}")
        if not 0.0 <= self.margin <= 1.0:
            raise ValueError(f"DetectorSettings.margin: expected a value in [0, 1], got {self.margin}")
        if self.min_crop < 64:
            raise ValueError(f"DetectorSettings.min_crop: expected at least 64 pixels, got {self.min_crop}")

    @property
    def enabled(self) -> bool:
        """Whether these settings run a detector (``name`` is ``"mediapipe"``; ``"auto"`` is
        resolved for recordings by :func:`torchtrack.track.api.recording_defaults`)."""
        return self.name == "mediapipe"


@contextlib.contextmanager
def _quiet_stderr():
    """File descriptor 2 to /dev/null for the block: MediaPipe's C++ start-up notes (TensorFlow
    Lite's delegate, absl's log warnings) are written there, past Python's ``sys.stderr``."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            sys.stderr.flush()
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def detector_available() -> bool:
    """Whether MediaPipe Pose can be imported (installed with torchtrack on Python 3.8-3.12)."""
    try:
        import mediapipe.python.solutions.pose  # noqa: F401
    except Exception:   # ImportError, or a broken install's own error
        return False
    return True


def _discs(points: torch.Tensor, cameras, image_size: tuple[int, int], radius_mm: float):
    """Each view's pixels within ``radius_mm`` of a point's projection ([V, H, W] bool: a square
    around each, its half-side the points' median radius in pixels in that view), and the points' box
    widened by it ([V, 4] x0, y0, x1, y1, clipped; x1 <= x0 where no point is seen)."""
    H, W = image_size
    V = cameras.num_views
    mask = torch.zeros(V, 1, H, W, dtype=torch.float32)
    boxes = torch.zeros(V, 4, dtype=torch.float64)
    if points is None or points.shape[0] == 0:
        return mask[:, 0].bool(), boxes
    proj = cameras.project(points.to(cameras.K)[None])
    uv, depth, inside = proj.uv[:, 0].cpu(), proj.depth[:, 0].cpu(), proj.inside[:, 0].cpu()   # [V, P, 2], [V, P]
    focal = cameras.K[:, 0, 0].abs().cpu()
    for v in range(V):
        seen = inside[v]
        if not bool(seen.any()):
            continue
        p = uv[v][seen]
        r = float((focal[v] * float(radius_mm) / depth[v][seen].clamp(min=1.0)).median())
        col = torch.trunc(p[:, 0] + 0.5).long().clamp(0, W - 1)
        row = torch.trunc(p[:, 1] + 0.5).long().clamp(0, H - 1)
        mask[v, 0, row, col] = 1.0
        lo, hi = p.min(0).values - r, p.max(0).values + r
        boxes[v] = torch.stack([lo[0].clamp(0, W), lo[1].clamp(0, H), hi[0].clamp(0, W), hi[1].clamp(0, H)]).double()
        k = 2 * max(1, int(round(r))) + 1      # a square of side k: two 1-D passes, not one k x k
        grown = torch.nn.functional.max_pool2d(mask[v:v + 1], (1, k), stride=1, padding=(0, k // 2))
        mask[v:v + 1] = torch.nn.functional.max_pool2d(grown, (k, 1), stride=1, padding=(k // 2, 0))
    return mask[:, 0] > 0, boxes


def person_boxes(points: torch.Tensor, cameras, image_size: tuple[int, int], others: torch.Tensor | None = None,
                 radius_mm: float = 150.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Each view's box of one person given by 3D points, and the pixels kept in it.

    Args:
        points: [P, 3] world mm on the person (their visual hull's voxels, points of the pose
            tracked last).
        cameras: the V cameras (the points are cast to their dtype).
        image_size: (H, W) of the images.
        others: [P', 3] world mm on other people or clutter (the hull's other parts), or None.
        radius_mm: each point stands for a ball of this radius (limbs the points miss).
    Returns:
        boxes [V, 4] (x0, y0, x1, y1) pixels, clipped to the image (x1 <= x0 in a view that sees
        none of the points), and keep [V, H, W] bool: every pixel but those of ``others``
        (within ``radius_mm`` of their projection) outside the person's own.
    """
    own, boxes = _discs(points, cameras, image_size, radius_mm)
    theirs, _ = _discs(others, cameras, image_size, radius_mm * 0.5)
    return boxes, own | ~theirs


class PoseDetector:
    """MediaPipe Pose on each view's cut of one person (see the module docstring).

    Args:
        settings: :class:`DetectorSettings` (``name`` must be ``"mediapipe"``).
    Raises:
        RuntimeError: MediaPipe is not installed (the message says how to install it).
    """

    def __init__(self, settings: DetectorSettings = DetectorSettings(name="mediapipe")):
        if settings.name != "mediapipe":
            raise ValueError(f"PoseDetector: expected settings.name 'mediapipe', got {settings.name!r}")
        if not detector_available():
            raise RuntimeError("observe.detector.name=mediapipe needs MediaPipe, which does not import here "
                               "(pip install mediapipe==0.10.14, on Python 3.8-3.12)")
        from mediapipe.python.solutions.pose import Pose

        self.settings = settings
        with warnings.catch_warnings(), _quiet_stderr():
            warnings.simplefilter("ignore")
            self._pose = Pose(static_image_mode=True, model_complexity=1, enable_segmentation=bool(settings.segment))
            self._pose.process(np.zeros((64, 64, 3), np.uint8))    # TensorFlow Lite's start-up notes, here
        index = {n: i for i, n in enumerate(BLAZEPOSE_NAMES)}
        self._sources = [[index[s] for s in _SOURCES[j]] for j in JOINT_NAMES]

    def close(self) -> None:
        self._pose.close()

    def landmarks(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray | None] | None:
        """BlazePose on one RGB uint8 image [h, w, 3]: ([33, 3] (x, y, visibility), x and y from
        the image's top-left corner (its pixels' edges, not their centres) in pixels; the person
        mask [h, w] in [0, 1], None unless ``settings.segment``), or None where it finds nobody."""
        with warnings.catch_warnings():     # protobuf's deprecation warning, at every call
            warnings.simplefilter("ignore")
            result = self._pose.process(np.ascontiguousarray(image))
        if result.pose_landmarks is None:
            return None
        h, w = image.shape[:2]
        points = np.array([[p.x * w, p.y * h, p.visibility] for p in result.pose_landmarks.landmark])
        mask = result.segmentation_mask if self.settings.segment else None
        return points, mask

    def detect(self, images: torch.Tensor, boxes: torch.Tensor, regions: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The person's joints in every view, and their mask.

        Args:
            images: [V, C, H, W] in [0, 1] (C = 3, or 1: grey).
            boxes: [V, 4] (x0, y0, x1, y1) pixels of the person (:func:`person_boxes`).
            regions: [V, H, W] bool, the pixels kept (:func:`person_boxes`); the rest of the
                box is greyed out. None: the whole box is kept.
        Returns:
            keypoints [V, 15, 3] float64 (u, v, confidence) in the images' pixels, joints in
            :data:`~torchtrack.body.JOINT_NAMES` order, confidence 0 where nothing was found;
            masks [V, 1, H, W] float32 in [0, 1], the person's mask in each cut (0 outside it
            and in its greyed-out pixels), or None unless ``settings.segment``.
        """
        import cv2

        V, C, H, W = images.shape
        out = torch.zeros(V, len(JOINT_NAMES), 3, dtype=torch.float64)
        masks = torch.zeros(V, 1, H, W, dtype=torch.float32) if self.settings.segment else None
        s = self.settings
        for v in range(V):
            x0, y0, x1, y1 = (float(b) for b in boxes[v])
            if x1 - x0 < 8 or y1 - y0 < 8:
                continue
            mx, my = s.margin * (x1 - x0), s.margin * (y1 - y0)
            x0, y0 = int(max(0, x0 - mx)), int(max(0, y0 - my))
            x1, y1 = int(min(W, np.ceil(x1 + mx))), int(min(H, np.ceil(y1 + my)))
            cut = images[v, :, y0:y1, x0:x1].detach().float().cpu()
            if regions is not None:
                keep = regions[v, y0:y1, x0:x1].cpu()
                cut = torch.where(keep, cut, torch.full_like(cut, 0.5))
            picture = (cut.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
            if C == 1:
                picture = np.repeat(picture, 3, axis=2)
            zoom = max(1.0, s.min_crop / max(picture.shape[:2]))
            if zoom > 1.0:
                picture = cv2.resize(picture, (round(picture.shape[1] * zoom), round(picture.shape[0] * zoom)),
                                     interpolation=cv2.INTER_LINEAR)
            result = self.landmarks(picture)
            if result is None:
                continue
            found, mask = result
            if masks is not None and mask is not None:
                mask = torch.from_numpy(cv2.resize(np.ascontiguousarray(mask, dtype=np.float32), (x1 - x0, y1 - y0),
                                                   interpolation=cv2.INTER_LINEAR)).clamp(0, 1)
                if regions is not None:
                    mask = mask * keep.to(mask.dtype)
                masks[v, 0, y0:y1, x0:x1] = mask
            sx, sy = (x1 - x0) / picture.shape[1], (y1 - y0) / picture.shape[0]
            # BlazePose's coordinates run from the cut's left edge, pixel x0's edge at x0 - 0.5
            uv = np.stack([x0 - 0.5 + found[:, 0] * sx, y0 - 0.5 + found[:, 1] * sy], 1)
            conf = found[:, 2]
            for j, src in enumerate(self._sources):
                if not src:
                    continue
                c = float(conf[src].min())
                if c < s.min_confidence:
                    continue
                out[v, j, :2] = torch.from_numpy(uv[src].mean(0))
                out[v, j, 2] = c
        return out, masks
