"""The tracked person's 2D keypoints in a frame: where to look, and the detector's answer.

:func:`detect_person` cuts each view to the person (:func:`~torchtrack.observe.detector.person_boxes`):
on the first frame the visual hull of the chosen person (:class:`~torchtrack.track.locate.PersonLocation`),
on later frames points along the bones of the pose tracked last, and greys out the rest of the
hull that lies more than :data:`OTHERS_MM` from them (another person, clutter). The detections
go into the observation (``Observation.keypoints``), which the likelihood's keypoint term reads;
with ``segment`` (:class:`~torchtrack.observe.detector.DetectorSettings`) the detector's person
mask is added to a foreground computed from a background model (not to masks the user gave): a
person who keeps still is part of a background estimated from the recording itself.

:func:`first_person` chooses whom to track on the first frame: the person nearest the chosen
point whom the detector shows in a cut of a hull part, of the floor around that point, or of the
whole views. A foreground estimated without plates can break a still person's hull into pieces
and join clutter into a phantom; the detector tells them apart.
"""
from __future__ import annotations

import dataclasses

import torch

from torchtrack.body import BONES, JOINT_NAMES
from torchtrack.eval.coverage import bone_points

__all__ = ["CANDIDATES", "MIN_JOINTS", "OTHERS_MM", "SAME_PERSON_MM", "detect_person", "first_person", "floor_cuts", "tracked_keypoints"]

#: Hull voxels this far (mm) from the person's points belong to someone or something else.
OTHERS_MM = 400.0

#: Parts of the first frame's hull tried, nearest first, before the whole views are searched.
CANDIDATES = 4

#: Joints whose detections must triangulate (two or more views agreeing) for a cut to show a person.
MIN_JOINTS = 10

#: How far (mm, median over the joints) a view's detection rays may pass from a triangulated
#: skeleton and still show that person.
SAME_PERSON_MM = 150.0

#: Where :func:`first_person` also looks for people the hull misses: upright cylinders (radius
#: ``CUT_RADIUS_MM``, up to 2 m above z = 0) on rings every ``RING_MM`` out to ``REACH_MM``
#: around the chosen point, nearest first.
RING_MM, REACH_MM, CUT_RADIUS_MM = 600.0, 2400.0, 450.0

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


def _detector(tracker):
    """``tracker.detector``, made from ``observe_config.detector`` when first needed."""
    if tracker.detector is None:
        from torchtrack.observe.detector import PoseDetector
        tracker.detector = PoseDetector(tracker.observe_config.detector)
    return tracker.detector


def tracked_keypoints(tracker, observation, sequence, t: int, previous_pose: torch.Tensor):
    """:func:`detect_person` for a :class:`~torchtrack.track.Tracker`'s later frame ``t`` of
    ``sequence``: its detector, cameras and model, the person cut out around ``previous_pose``
    [31] (the hull located near them gives the other parts); where fewer than
    ``config.lost_min_views`` views show anyone in those cuts, every view whole. Unchanged where
    the settings run no detector (``"none"``, or ``"auto"`` outside a recording) or there is no
    sequence to read images from. The first frame's person is :func:`first_person`'s."""
    if not tracker.observe_config.detector.enabled or sequence is None:
        return observation
    detector = _detector(tracker)
    joints = tracker.model(previous_pose[None].to(device=tracker.device, dtype=tracker.dtype)).joints[0]
    location = tracker.locate(observation)
    images = sequence[t].images
    found = detect_person(detector, observation, images, tracker.cameras, location, joints)
    seen = 0 if found.keypoints is None else int((found.keypoints[..., 2] > 0).any(-1).sum())
    if seen < tracker.config.lost_min_views:     # the cut around the last pose showed nobody: every view whole
        found = detect_person(detector, observation, images, tracker.cameras, None, None)
    return found


def _confirmed(tracker, observation, near: torch.Tensor | None) -> torch.Tensor | None:
    """[15, 3] the observation's keypoints triangulated (NaN where unseen) where they show one
    person, else None: at least :data:`MIN_JOINTS` of them are seen by two agreeing views, and at
    least three views (all, with fewer) show that skeleton, their detections' rays passing within
    :data:`SAME_PERSON_MM` of its joints at the median. Two views can agree on a ghost: the
    joints of two people at the same height seen one in each, which the other views then
    contradict."""
    from torchtrack.cameras.triangulate import triangulate

    if observation.keypoints is None:
        return None
    points, _ = triangulate(tracker.cameras, observation.keypoints, near=near)
    found = torch.isfinite(points).all(-1)
    if int(found.sum()) < MIN_JOINTS:
        return None
    kp = observation.keypoints.to(points)
    origins, directions = tracker.cameras.rays(kp[..., :2])                           # [V, K, 3]
    miss = torch.linalg.cross(points[None] - origins, directions, dim=-1).norm(dim=-1)  # [V, K] mm
    seen = (kp[..., 2] > 0) & found[None]
    miss = torch.where(seen, miss, torch.full_like(miss, float("nan")))
    showing = (seen.sum(1) >= MIN_JOINTS // 2) & (miss.nanmedian(1).values < SAME_PERSON_MM)
    return points if int(showing.sum()) >= min(3, tracker.cameras.num_views) else None


def _cylinder(xy: torch.Tensor, low: float = 0.0, high: float = 2000.0) -> torch.Tensor:
    """[P, 3] points on an upright cylinder of radius :data:`CUT_RADIUS_MM` (less the 150 mm that
    :func:`~torchtrack.observe.detector.person_boxes` adds around each) about ``xy`` [2] world mm,
    from z = ``low`` to ``high``."""
    import math

    ring = torch.linspace(0.0, 2.0 * math.pi, 9, dtype=xy.dtype, device=xy.device)[:-1]
    offsets = torch.cat([xy.new_zeros(1, 2), (CUT_RADIUS_MM - 150.0) * torch.stack([ring.cos(), ring.sin()], 1)])
    heights = torch.linspace(low, high, max(2, int((high - low) // 250.0) + 1), dtype=xy.dtype, device=xy.device)
    flat = (xy + offsets)[:, None, :].expand(-1, len(heights), -1)
    return torch.cat([flat, heights[None, :, None].expand(len(offsets), -1, 1)], -1).reshape(-1, 3)


def floor_cuts(point: torch.Tensor, reach_mm: float = REACH_MM) -> list[tuple[float, torch.Tensor]]:
    """Upright cylinders (:func:`_cylinder`, up to 2 m above z = 0) to cut the views around,
    nearest ``point`` [3] (world mm, z up) first: ``(horizontal distance mm, [P, 3] points)``
    each, on rings :data:`RING_MM` apart out to ``reach_mm``."""
    import math

    cuts = []
    for k in range(int(reach_mm // RING_MM) + 1):
        count = max(1, round(2.0 * math.pi * k))            # about RING_MM apart on the ring
        for a in range(count):
            angle = 2.0 * math.pi * a / count
            xy = point[:2] + k * RING_MM * point.new_tensor([math.cos(angle), math.sin(angle)])
            cuts.append((k * RING_MM, _cylinder(xy)))
    return cuts


def first_person(tracker, observation, sequence, t: int, near: torch.Tensor | None = None):
    """The first frame's person: ``(observation with their keypoints, PersonLocation)``.

    The people are those the detector shows (:func:`_confirmed`) in these cuts of the views: the
    hull's :data:`CANDIDATES` parts nearest the chosen point (``near`` [3] world mm; default the
    tracker's chosen point or the scene centre); then upright cylinders on the floor around that
    point (:func:`floor_cuts`, in a world with z up and the cameras above z = 0), nearest first,
    as far out as one could hold someone nearer than those found (only the nearest ring where
    the whole views show nobody: an empty frame costs a few cuts); and where these show nobody,
    the whole views (the person MediaPipe picks in each). A foreground estimated without plates
    can miss a still person's hull and join clutter into phantoms; the detector tells them apart.
    The same person found twice counts once. They are ranked by how far their joints' centre lies
    from the point, and the ``tracker.config.person``-th (with ``near``: the nearest) is tracked:
    located by their hull on the foreground with their mask added (or, where that misses them,
    by a cylinder about their joints), and cut out again around all their joints for the
    detections returned. Where the detector shows nobody, or without a detector, the hull part
    :meth:`Tracker.locate` finds (which may be not found: nobody on the foreground).
    """
    from torchtrack.track.locate import PersonLocation, scene_centre

    if not tracker.observe_config.detector.enabled or sequence is None:
        return observation, tracker.locate(observation, near_person=near)
    _detector(tracker)
    images, cameras = sequence[t].images, tracker.cameras
    point = near if near is not None else tracker.config.person_near
    point = scene_centre(cameras) if point is None else torch.as_tensor(point).to(cameras.K)
    wanted = 0 if near is not None else int(tracker.config.person)
    people = []                          # (distance, observation, location or None, joints)

    def add(seen, location, hull_part: bool) -> None:
        joints = _confirmed(tracker, seen, location.points)
        if joints is None:
            return
        joints = joints[torch.isfinite(joints).all(-1)]
        centre = joints.mean(0)
        if all(float((centre - j.mean(0)).norm()) > OTHERS_MM for _, _, _, j in people):
            people.append((float((centre[:2] - point[:2]).norm()), seen, location if hull_part else None, joints))
            people.sort(key=lambda p: p[0])

    hull = None
    for rank in range(CANDIDATES):
        location = tracker.locate(observation, near_person=near, rank=rank)
        if not location.found:
            break
        hull = torch.cat([location.points, location.others]) if hull is None else hull
        add(detect_person(tracker.detector, observation, images, cameras, location), location, True)
    empty = point.new_zeros(0, 3)
    above = float(cameras.centres[:, 2].mean()) > 0.0       # a floor at z = 0, z up: the cuts hold people
    whole, reach = None, REACH_MM
    if len(people) <= wanted:          # the whole views: the person MediaPipe picks in each
        whole = detect_person(tracker.detector, observation, images, cameras, None, None)
        if int((whole.keypoints[..., 2] > 0).any(-1).sum()) < min(2, cameras.num_views):
            reach = RING_MM            # nobody in two whole views: only the nearest ring (an empty frame)
    for distance, points in floor_cuts(point, reach) if above else []:
        if len(people) > wanted and distance - CUT_RADIUS_MM > people[wanted][0]:
            break
        cut = PersonLocation(True, points.mean(0), 0.0, 2000.0, points.shape[0], cameras.num_views, points,
                             empty if hull is None else hull)
        add(detect_person(tracker.detector, observation, images, cameras, cut), cut, False)
    if len(people) <= wanted and whole is not None:
        add(whole, PersonLocation(True, point, 0.0, 0.0, 0, cameras.num_views, None, empty), False)
    if len(people) <= wanted:          # the detector confirms nobody: the hull part, as without it
        location = tracker.locate(observation, near_person=near)
        return (detect_person(tracker.detector, observation, images, cameras, location) if location.found
                else observation), location
    _, seen, location, joints = people[wanted]
    if location is None:          # found in a floor cut or the whole views: their hull, with their mask
        location = tracker.locate(seen, near_person=joints.mean(0))
        if not (location.found and bool((torch.cdist(joints, location.points).min(1).values < OTHERS_MM).all())):
            location = None
    z = joints[:, 2]
    body = _cylinder(joints.mean(0)[:2], min(0.0, float(z.min()) - 150.0), float(z.max()) + 350.0) if above \
        else joints
    if location is None:
        location = PersonLocation(True, joints.mean(0), float(z.min()), float(z.max()), joints.shape[0],
                                  cameras.num_views, body, empty if hull is None else hull)
    if not above:
        return seen, location
    # cut out again around all of them: a hull part or a cut can hold only some (a still person's
    # hull is broken up), and BlazePose then places the joints it does not see inside the cut
    cut = dataclasses.replace(location, points=torch.cat([location.points, body.to(location.points)]))
    again = detect_person(tracker.detector, seen, images, cameras, cut)
    return (again if _confirmed(tracker, again, cut.points) is not None else seen), location
