"""Foreground without plates, measured on real recordings.

    python scripts/bench_foreground.py                 # both measurements below
    python scripts/bench_foreground.py --only utrecht4

- ``utrecht4``: the plate-free foreground (:class:`~torchtrack.observe.plate.RecordingBackground`
  estimated from the video itself) against the plate-based one (the mixture model learnt from
  ``background.avi``), IoU per view over evenly spaced frames.
- ``pose2sim_multi``: the share of the reference skeleton (``reference/man_0-100.trc``, its 21
  markers and 40 points along each bone, projected with ``Calib.qca.txt``) that lies on the
  plate-free foreground, per view, with the per-pixel shadow test and with the multi-view
  floor-shadow check (:mod:`torchtrack.observe.shadows`).

With the 2D keypoint detector (``--detector``, the default where MediaPipe imports), each
plate-free foreground also gets the detector's person mask, as tracking adds it
(:func:`torchtrack.track.detect.detect_person`): on utrecht4 the person is cut out as on a first
frame (their visual hull on the plate-free foreground, or each view whole where it shows
nobody); on pose2sim_multi around the reference skeleton, standing in for the pose tracked last.

Reads ``../shared/data`` in place; prints a Markdown table per data set.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "multiview"
sys.path.insert(0, str(ROOT))

from torchtrack.observe.plate import PlateSettings, RecordingBackground  # noqa: E402


def _table(title: str, names, label: str, values) -> None:
    print(f"\n### {title}\n")
    print("| view | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    print(f"| {label} | " + " | ".join(values) + " |")


def with_person_mask(detector, foreground: torch.Tensor, images: torch.Tensor, cameras, joints=None) -> torch.Tensor:
    """``foreground`` [V, 1, H, W] with the detector's person mask added, the person cut out
    around the bones of ``joints`` [15, 3] (mm, the cone model's order) or, without them, as on a
    tracker's first frame."""
    from torchtrack.observe.observation import Observation
    from torchtrack.track.detect import detect_person
    from torchtrack.track.locate import locate_person, scene_centre

    V, _, H, W = foreground.shape
    observation = Observation(edges=torch.zeros_like(foreground), foreground=foreground.float(), image_size=(H, W),
                              foreground_source="background")
    # as tracking looks for them: around the pose tracked last (0.9 m), or near the scene centre (2.5 m)
    near, extent = (scene_centre(cameras), 2500.0) if joints is None else (joints[0].to(cameras.dtype), 900.0)
    location = locate_person(observation.foreground, cameras, misses=1, near=near, half_extent_mm=extent)
    location = location if location.found else None
    return detect_person(detector, observation, images, cameras, location, joints).foreground


def utrecht(frames: int, settings: PlateSettings, every: int = 2, detector=None) -> None:
    from torchtrack.data import load_sequence
    from torchtrack.track import ObserveConfig, Tracker
    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.track import make_optimiser

    seq = load_sequence(DATA / "utrecht4")
    tracker = Tracker(BodyModel(BodyShape.default()), seq.cameras, make_optimiser("hpso"), observe_config=ObserveConfig())
    t0 = time.perf_counter()
    tracker.fit_background(seq)
    with_plates = tracker.background
    t1 = time.perf_counter()
    plate_free = RecordingBackground.from_sequence(seq, settings)
    t2 = time.perf_counter()
    picks = RecordingBackground.sample_indices(len(seq), frames)
    inter = torch.zeros(seq.num_views)
    union = torch.zeros(seq.num_views)
    for t in picks:
        images = seq[t].images
        a = with_plates.foreground(images) > 0.5
        b = plate_free.foreground(images)
        if detector is not None:
            b = with_person_mask(detector, b, images, seq.cameras)
        b = b > 0.5
        inter += (a & b).flatten(1).sum(1).float()
        union += (a | b).flatten(1).sum(1).float()
    iou = inter / union.clamp_min(1)
    with_mask = ", with the detector's person mask" if detector is not None else ""
    _table(f"utrecht4: plate-free{with_mask} against plate-based foreground ({len(picks)} frames; plates fitted in "
           f"{t1 - t0:.1f} s, plate-free estimate in {t2 - t1:.1f} s)", seq.cameras.names, "IoU",
           [f"{float(v):.3f}" for v in iou])
    still_share(seq, with_plates, plate_free, picks, every)


def still_share(seq, with_plates, plate_free, picks, every: int) -> None:
    """How much of the plate-based foreground ever differs from the video's own plate.

    A pixel whose colour passes the plate-free test (``foreground_raw`` without the shadow test:
    within the noise of the recording's plate) in every frame of the video looks the same in every frame, so no model
    built from the frames alone (a median, a mode, a mixture, motion) can tell it from the
    background: the share of the plate-based foreground that differs in at least one frame
    bounds any such model's recall, and so its IoU against the plate-based foreground.
    """
    picked = torch.zeros(seq.num_views, 1, *seq.image_size, dtype=torch.bool)
    for t in picks:
        picked |= with_plates.foreground(seq[t].images) > 0.5
    ever = torch.zeros_like(picked)
    test = plate_free.with_settings(shadows=False)          # any change counts, darker ones too
    for t in range(0, len(seq), every):
        ever |= test.foreground_raw(seq[t].images).to(torch.bool)
    share = (ever & picked).flatten(1).sum(1).float() / picked.flatten(1).sum(1).float().clamp_min(1)
    _table(f"utrecht4: share of the plate-based foreground (union over the {len(picks)} frames) that "
           f"differs from the video's own plate in at least one frame (every {every}th of {len(seq)}): "
           f"the ceiling of any plate-free recall from the frames alone", seq.cameras.names, "ever differs",
           [f"{float(v):.3f}" for v in share])


def pose2sim(frames: int, scale: float, settings: PlateSettings, detector=None) -> None:
    from torchtrack.cameras import load_cameras
    from torchtrack.data.recording import load_recording
    from torchtrack.eval.coverage import bone_points, points_on_foreground
    from torchtrack.eval.keypoints import load_keypoints

    root = DATA / "pose2sim_multi"
    seq = load_recording(root / "videos", load_cameras(root / "calibration" / "Calib.qca.txt"), scale=scale)
    keypoints = load_keypoints(root / "reference" / "man_0-100.trc")
    names = list(keypoints.names)
    t0 = time.perf_counter()
    background = RecordingBackground.from_sequence(seq, settings)
    seconds = time.perf_counter() - t0
    picks = RecordingBackground.sample_indices(len(seq), frames)
    from torchtrack.observe.shadows import FloorShadows
    floor = FloorShadows(seq.cameras.to(dtype=torch.float32))
    on = torch.zeros(2, seq.num_views)
    count = torch.zeros(seq.num_views)
    for t in picks:
        p = keypoints.positions[keypoints.frame_numbers.index(seq.frame_numbers[t])]
        pts = torch.cat([p, bone_points(p, names)])          # the markers and 40 points a bone
        images = seq[t].images
        masks = [background.foreground(images), background.foreground(images, floor=floor)]
        if detector is not None:
            from torchtrack.body import JOINT_NAMES
            from torchtrack.eval.keypoints import to_eval_joints
            joints = to_eval_joints(keypoints)[0][keypoints.frame_numbers.index(seq.frame_numbers[t])]
            assert joints.shape[0] == len(JOINT_NAMES)
            masks = [with_person_mask(detector, m, images, seq.cameras, joints) for m in masks]
        for k, fg in enumerate(masks):
            hits, seen = points_on_foreground(pts, seq.cameras, fg)
            on[k] += hits.float()
            count += seen.float() if k == 0 else 0.0
    share = on / count.clamp_min(1)
    with_mask = ", with the detector's person mask" if detector is not None else ""
    for k, label in enumerate(("on foreground (per-pixel shadow test)", "on foreground (with the floor check)")):
        _table(f"pose2sim_multi: share of the reference skeleton on the plate-free foreground{with_mask} ({len(picks)} "
               f"frames, scale {scale}; plate estimated in {seconds:.1f} s)", seq.cameras.names, label,
               [f"{float(v):.2f}" for v in share[k]])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", choices=("utrecht4", "pose2sim_multi"))
    p.add_argument("--frames", type=int, default=20, help="frames measured per data set")
    p.add_argument("--scale", type=float, default=0.25, help="pose2sim_multi image scale")
    p.add_argument("--method", default=PlateSettings.method, help="plate statistic: mode (the default) | median")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--detector", choices=("on", "off"), default="on",
                   help="add the 2D detector's person mask (where MediaPipe imports; default on)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    settings = PlateSettings(method=args.method)
    detector = None
    from torchtrack.observe.detector import PoseDetector, detector_available
    if args.detector == "on" and detector_available():
        detector = PoseDetector()
    elif args.detector == "on":
        print("MediaPipe does not import here: measuring without the detector", file=sys.stderr)
    if args.only in (None, "utrecht4"):
        utrecht(args.frames, settings, detector=detector)
    if args.only in (None, "pose2sim_multi"):
        pose2sim(args.frames, args.scale, settings, detector=detector)


if __name__ == "__main__":
    main()
