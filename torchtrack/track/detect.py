"""The tracked person's 2D keypoints in a frame: where to look, and the detector's answer.

:func:`detect_person` cuts each view to the person (:func:`~torchtrack.observe.detector.person_boxes`):
on the first frame the visual hull of the chosen person (:class:`~torchtrack.track.locate.PersonLocation`),
on later frames points along the bones of the pose tracked last, and greys out the rest of the
hull that lies more than :data:`OTHERS_MM` from them (another person, clutter). The detections
go into the observation (``Observation.keypoints``), which the likelihood's keypoint term reads;
with ``segment`` (:class:`~torchtrack.observe.detector.DetectorSettings`) the detector's person
mask is added to a foreground computed from a background model (not to masks the user gave): a
person who keeps still is part of a background estimated from the recording itself.
"""
from __future__ import annotations

import dataclasses

import torch

from torchtrack.body import BONES, JOINT_NAMES
from torchtrack.eval.coverage import bone_points

__all__ = ["OTHERS_MM", "detect_person", "tracked_keypoints"]

#: Hull voxels this far (mm) from the person's points belong to someone or something else.
OTHERS_MM = 400.0

#: The cone model's bones by joint name, for :func:`~torchtrack.eval.coverage.bone_points`.
_MODEL_BONES = tuple((JOINT_NAMES[a], JOINT_NAMES[b]) for a, b in BONES)


def detect_person(detector, observation, images: torch.Tensor, cameras, location, joints: torch.Tensor | None = None):
    """``observation`` with the person's keypoints (``keypoints`` [V, 15, 3]).

    Args:
        detector: a :class:`~torchtrack.observe.detector.PoseDetector`.
        observation: the frame's :class:`~torchtrack.observe.Observation`.
        images: [V, C, H, W] the frame's images in [0, 1].
        cameras: the V cameras.
        location: the person's :class:`~torchtrack.track.locate.PersonLocation` in this frame
            (its hull, and the hull's other parts), or None.
        joints: [15, 3] the joints of the pose tracked last (None: the first frame, whose
            person is ``location``'s hull; with neither, each view is searched whole, for a
            person the foreground does not show: one who keeps still in front of a background
            estimated from the recording).
    Returns:
        the observation, with keypoints (and the person mask added to its foreground, see the
        module docstring) where the person could be placed, else unchanged.
    """
    found = location is not None and location.found
    points = None
    if joints is not None and bool(torch.isfinite(joints).all()):
        points = bone_points(joints.to(cameras.K), JOINT_NAMES, _MODEL_BONES, samples=8)
    elif found:
        points = location.points
    others = None
    if found:
        hull = torch.cat([location.points, location.others]).to(points)
        if hull.shape[0]:
            far = torch.cdist(hull, points).min(1).values > OTHERS_MM
            others = hull[far]
    from torchtrack.observe.detector import person_boxes

    if points is None:                   # nobody placed yet: every view whole
        H, W = observation.image_size
        boxes, keep = torch.tensor([[0.0, 0.0, float(W), float(H)]] * cameras.num_views, dtype=torch.float64), None
    else:
        boxes, keep = person_boxes(points, cameras, observation.image_size, others)
    keypoints, masks = detector.detect(images, boxes, keep)
    changes = {"keypoints": keypoints}
    if masks is not None and observation.foreground_source == "background":
        fg = observation.foreground
        changes["foreground"] = torch.maximum(fg, (masks > 0.5).to(device=fg.device, dtype=fg.dtype))
    return dataclasses.replace(observation, **changes)


def tracked_keypoints(tracker, observation, sequence, t: int, location=None, previous_pose=None):
    """:func:`detect_person` for a :class:`~torchtrack.track.Tracker`'s frame ``t`` of ``sequence``:
    its detector (``tracker.detector``, made from ``observe_config.detector`` when first needed),
    cameras and model. The person is ``location``'s (the first frame) or the one around
    ``previous_pose`` [31] (later frames; the hull located near them gives the other parts);
    where fewer than ``config.lost_min_views`` views show anyone in those cuts, every view whole.
    Unchanged where the settings run no detector (``"none"``, or ``"auto"`` outside a recording)
    or there is no sequence to read images from."""
    if not tracker.observe_config.detector.enabled or sequence is None:
        return observation
    if tracker.detector is None:
        from torchtrack.observe.detector import PoseDetector
        tracker.detector = PoseDetector(tracker.observe_config.detector)
    joints = None
    if previous_pose is not None:
        joints = tracker.model(previous_pose[None].to(device=tracker.device, dtype=tracker.dtype)).joints[0]
        location = tracker.locate(observation)
    images = sequence[t].images
    found = detect_person(tracker.detector, observation, images, tracker.cameras, location, joints)
    seen = 0 if found.keypoints is None else int((found.keypoints[..., 2] > 0).any(-1).sum())
    if (joints is not None or location is not None) and seen < tracker.config.lost_min_views:
        # the cut around the last pose or the hull showed nobody: every view whole
        found = detect_person(tracker.detector, observation, images, tracker.cameras, None, None)
    return found
