"""The 2D keypoint detector alone on a real recording: its triangulated joints against a reference.

    python scripts/bench_detector.py [--frames 0:100:10] [--scale 0.25] [--threads 2]

On ``../shared/data/multiview/pose2sim_multi``: for each chosen frame the man is cut out of each
view around the reference skeleton (``reference/man_0-100.trc``, standing in for the pose a
tracker found last; the rest of the visual hull more than 0.4 m from it greyed out, as tracking
does: :func:`torchtrack.track.detect.detect_person`), detected by MediaPipe Pose and triangulated
(:func:`torchtrack.cameras.triangulate.triangulate`). Printed per frame: the mean error of the
knees, ankles, elbows and wrists against the reference, the views each joint was triangulated
from, and the detector's time; then the means. This is what the detections give without the
body model, the search or the silhouettes: compare it with a run's error
(``python -m torchtrack.evaluate``).

Reads ``../shared/data`` in place.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "multiview" / "pose2sim_multi"
sys.path.insert(0, str(ROOT))

LIMBS = ("l_knee", "r_knee", "l_ankle", "r_ankle", "l_elbow", "r_elbow", "l_wrist", "r_wrist")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", default="0:100:10", help="a:b[:step] of the recording's frames")
    p.add_argument("--scale", type=float, default=0.25)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from torchtrack.body import JOINT_NAMES
    from torchtrack.cameras.triangulate import triangulate
    from torchtrack.data.recording import load_recording
    from torchtrack.observe.detector import PoseDetector, detector_available
    from torchtrack.observe.settings import ObserveSettings
    from torchtrack.track.api import parse_frames
    from torchtrack.track.detect import detect_person
    from torchtrack.track.locate import locate_person
    from torchtrack.track.observer import Observer
    from torchtrack.track.start import keypoint_joints

    if not DATA.is_dir():
        raise SystemExit(f"{DATA}: not found (the third-party data of ../shared/data)")
    if not detector_available():
        raise SystemExit("MediaPipe does not import here (pip install mediapipe==0.10.14, on Python 3.8-3.12)")
    sequence = load_recording(DATA / "videos", DATA / "calibration" / "Calib.qca.txt", scale=args.scale)
    picks = list(range(len(sequence)))[parse_frames(args.frames)]
    cameras = sequence.cameras
    observer = Observer(ObserveSettings(edge_gate=6), torch.device("cpu"), torch.float32, None, cameras=cameras)
    observer.fit_background(sequence)
    detector = PoseDetector()
    reference = keypoint_joints(DATA / "reference" / "man_0-100.trc", [sequence.frame_numbers[t] for t in picks])
    limbs = [JOINT_NAMES.index(n) for n in LIMBS]
    print("| frame | limbs (mm) | views per joint (mean) | detector (s) |")
    print("|---|---|---|---|")
    errors, seconds = [], []
    for t, truth in zip(picks, reference):
        frame = sequence[t]
        observation = observer.observe(frame)
        location = locate_person(observation.foreground, cameras, misses=1, near=truth[0], half_extent_mm=900.0)
        t0 = time.perf_counter()
        observed = detect_person(detector, observation, frame.images, cameras, location if location.found else None,
                                 truth)
        seconds.append(time.perf_counter() - t0)
        points, inliers = triangulate(cameras, observed.keypoints)
        error = (points[limbs] - truth[limbs]).norm(dim=-1)
        errors.append(error)
        print(f"| {sequence.frame_numbers[t]} | {float(error.nanmean()):.1f} | "
              f"{float(inliers[:, limbs].sum(0).double().mean()):.1f} | {seconds[-1]:.2f} |", flush=True)
    all_errors = torch.stack(errors)
    missing = int(all_errors.isnan().sum())
    print(f"\nmean over {len(picks)} frames: limbs {float(all_errors.nanmean()):.1f} mm "
          f"(median {float(all_errors.nanmedian()):.1f}; {missing} of {all_errors.numel()} joints not triangulated); "
          f"detector {sum(seconds) / len(seconds):.2f} s a frame ({cameras.num_views} views)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
