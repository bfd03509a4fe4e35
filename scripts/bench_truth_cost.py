"""The likelihood at the truth on a real recording: the reference pose against the tracker's estimate.

    python scripts/bench_truth_cost.py RUN --reference FILE [--frames 0:20] [--threads 2]

``RUN`` is a run folder of ``python -m torchtrack.run --videos ... --calibration ...``; ``FILE``
another tool's 3D keypoints of the same person (``.trc``, ``.c3d``, ... as
``python -m torchtrack.evaluate`` reads them). The run's recording, foreground and likelihood are
rebuilt from its ``config.yaml`` and its body from ``body_shape.txt``; for every tracked frame the
reference pose is the cone body fitted to the keypoints (:func:`torchtrack.track.start.pose_from_keypoints`:
the keypoints' hips, shoulders and neck sit a few centimetres from the cone model's). Printed per
frame: the estimate's and the reference pose's cost under the run's likelihood (with a detector:
its keypoints of the person cut out around the estimate), and their error
on knees, ankles, elbows and wrists; then the share of frames where the reference costs less
(where it costs more, a better search would not find it: the likelihood prefers the wrong pose).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LIMBS = ("l_knee", "r_knee", "l_ankle", "r_ankle", "l_elbow", "r_elbow", "l_wrist", "r_wrist")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path)
    p.add_argument("--reference", required=True, type=Path)
    p.add_argument("--frames", default=None, help="a:b of the run's tracked frames (default all)")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from torchtrack.body import JOINT_NAMES, BodyModel, BodyShape
    from torchtrack.config import load_config
    from torchtrack.track import Tracker
    from torchtrack.track.api import load_recording_sequence, parse_frames, recording_defaults
    from torchtrack.track.start import keypoint_joints, pose_from_keypoints

    cfg_path = args.run / "config.yaml"
    if not cfg_path.is_file():
        raise SystemExit(f"{args.run}: not a run folder (no config.yaml)")
    cfg = load_config([cfg_path])
    if cfg.recording.videos is None:
        raise SystemExit(f"{cfg_path}: not a run of a recording (recording.videos is empty)")
    cfg = recording_defaults(cfg)
    sequence = load_recording_sequence(cfg)
    shape = BodyShape.from_file(args.run / "body_shape.txt") if (args.run / "body_shape.txt").is_file() \
        else BodyShape.default()
    dtype = getattr(torch, cfg.dtype)
    model = BodyModel(shape).to(dtype=dtype)
    tracker = Tracker(model, sequence.cameras, None, config=cfg.tracker, likelihood=cfg.likelihood,
                      observe_config=cfg.observe, motion_std=sequence.pose_std)
    tracker.fit_background(sequence)
    frames = [json.loads(line) for line in (args.run / "frames.jsonl").read_text().splitlines() if line.strip()]
    if args.frames is not None:
        frames = frames[parse_frames(args.frames)]
    numbers = [int(sequence.frame_numbers[f["index"]]) for f in frames]
    reference = keypoint_joints(args.reference, numbers)
    limbs = [JOINT_NAMES.index(n) for n in LIMBS]
    rows = []
    print("| frame | estimate cost | reference cost | edge est / ref | silhouette est / ref | two-way est / ref | "
          "keypoints est / ref | estimate limbs (mm) | reference pose limbs (mm) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for f, joints in zip(frames, reference):
        if not bool(torch.isfinite(joints).all()):
            continue
        estimate = torch.tensor(f["pose"], dtype=dtype)[None]
        observation = tracker.with_keypoints(tracker.observe(sequence[f["index"]]), sequence, f["index"],
                                             previous_pose=estimate[0])
        cost = tracker.cost(observation)
        truth = pose_from_keypoints(shape, joints).to(dtype)[None]
        t_est, t_ref = cost.terms(estimate), cost.terms(truth)
        c_est, c_ref = float(t_est.total[0]), float(t_ref.total[0])
        two = [float(x.bidirectional[0]) * cost.bidirectional_weight if x.bidirectional is not None else 0.0
               for x in (t_est, t_ref)]
        kp = [float(x.keypoint[0]) * cost.keypoint_weight if x.keypoint is not None else 0.0 for x in (t_est, t_ref)]
        e_est = float((model(estimate).joints[0].double() - joints)[limbs].norm(dim=-1).mean())
        e_ref = float((model(truth).joints[0].double() - joints)[limbs].norm(dim=-1).mean())
        rows.append((c_est, c_ref))
        print(f"| {numbers[len(rows) - 1]} | {c_est:.3f} | {c_ref:.3f} | {float(t_est.edge[0]):.3f} / "
              f"{float(t_ref.edge[0]):.3f} | {float(t_est.silhouette[0]):.3f} / {float(t_ref.silhouette[0]):.3f} | "
              f"{two[0]:.3f} / {two[1]:.3f} | {kp[0]:.3f} / {kp[1]:.3f} | {e_est:.0f} | {e_ref:.0f} |", flush=True)
    if not rows:
        raise SystemExit(f"{args.reference}: no tracked frame has keypoints for all 15 joints")
    cheaper = sum(r < e for e, r in rows)
    est, ref = np.array(rows).T
    print(f"\nreference cheaper on {cheaper}/{len(rows)} frames; mean cost estimate {est.mean():.3f}, "
          f"reference {ref.mean():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
