"""Automatic initialisation on one frame: error, facing and time over seeds.

For each seed, the tracker's ``init="auto"`` search runs on frame ``--frame`` of a sequence and
the result is compared with the reference: the sequence's ground-truth joints where it has them
(synthetic), else the joints of its initial pose (a Brown-layout ``InitialPose.txt``, the
framework's reference pose for frame 0). Prints ``name=value`` lines per seed and a summary:

    python scripts/bench_autoinit.py --data ../shared/data/golden/brown_layout --seeds 0:4
    python scripts/bench_autoinit.py --data runs/bench/kick_60hz --seeds 0:2 --set auto_keep=2
    python scripts/bench_autoinit.py --data ~/.cache/torchtrack/wide/*_30hz --frames 0,6,12,18,24 \
        --seeds 0:1 --out runs/autoinit.md   # the success rate over motions and start frames

``facing_ok`` is whether the found heading is within 90 degrees of the reference pose's (only
where the reference is a pose). The cost of the reference pose under the same likelihood is
printed beside the found one, and so is the cost at the bottom of the reference's basin
(``cost_reference_basin``: the reference pose descended by the same gradient refinement as the
search's last stage; the oracle poses of the synthetic benchmark are fitted to the mocap joints,
not to the images, so they sit on the slope of their basin). ``fault`` names who is to blame for
a start more than 60 mm off: the search where the found cost is above the basin's, else the
likelihood (it prefers a wrong pose to the reference's best neighbour).
With several sequences or start frames it also prints (and with ``--out`` writes) a Markdown
table: per sequence, the runs within 60 mm of the truth, the median error and time, and the
success rate over all of them.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _reference(data: Path, seq, model, frame: int):
    """(reference pose [31] or None, reference joints [15, 3]) of ``frame``."""
    oracle = data / "ground_truth" / "oracle_poses.npy"
    if oracle.exists():
        ref_pose = torch.as_tensor(np.load(oracle))[frame].float()
    elif frame == 0 and seq.initial_pose is not None:
        ref_pose = seq.initial_pose.float()
    else:
        ref_pose = None
    if seq.ground_truth is not None:
        return ref_pose, seq.ground_truth[frame].float()
    if ref_pose is not None:
        return ref_pose, model(ref_pose[None]).joints[0]
    raise SystemExit(f"{data}: the sequence has neither ground truth nor an initial pose to compare with")


def _basin_cost(tracker, observation, exact, ref_pose, cfg) -> float:
    """``exact`` cost of ``ref_pose`` [31] descended on ``observation``'s smooth likelihood (the
    auto search's weights and refinement, within a tracked frame's window around it)."""
    smooth = tracker.cost(observation, bidirectional_weight=cfg.auto_bidirectional_weight, lookup="bilinear")
    bounds = tracker.tracking_bounds(ref_pose.to(tracker.bounds.lower))   # a later frame's window around it
    start = bounds.clamp(ref_pose[None].to(bounds.lower))
    descent = tracker.init_searches.descent(steps=max(int(cfg.auto_descent_steps), 1))
    found, _ = descent.run(smooth, start, bounds)
    return float(torch.minimum(exact(found), exact(start)).min())


def _seeds(text: str) -> range:
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise SystemExit(f"--seeds: expected a:b (e.g. 0:5), got {text!r}") from None
    if b <= a:
        raise SystemExit(f"--seeds: expected a:b with b > a, got {text!r}")
    return range(a, b)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, nargs="+", type=Path,
                    help="sequence folders (any layout load_sequence reads)")
    ap.add_argument("--frame", type=int, default=0, help="the start frame (see --frames)")
    ap.add_argument("--frames", default=None, help="comma list of start frames (default: --frame)")
    ap.add_argument("--seeds", default="0:3", help="a:b, seeds a..b-1")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="TrackerConfig override, e.g. auto_headings=12 (repeatable)")
    ap.add_argument("--out", type=Path, default=None, help="write the summary table (Markdown) here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.config import ConfigError, merge, parse_setting
    from torchtrack.data import load_sequence
    from torchtrack.track import make_optimiser
    from torchtrack.track import Tracker, TrackerConfig

    try:
        cfg = TrackerConfig(init="auto")
        for item in args.set:
            cfg = merge(cfg, parse_setting(item), "tracker")
        frames = [args.frame] if args.frames is None else [int(f) for f in args.frames.split(",")]
    except ConfigError as err:
        raise SystemExit(str(err)) from None
    except ValueError:
        raise SystemExit(f"--frames: expected a comma list of frame numbers, got {args.frames!r}") from None
    seeds = _seeds(args.seeds)
    rows, everything = [], []
    for data in args.data:
        data = data.expanduser()
        seq = load_sequence(data)
        model = BodyModel(seq.body_shape if seq.body_shape is not None else BodyShape.default()).float()
        errors, facing, seconds = [], [], []
        for frame in frames:
            if frame >= len(seq):
                print(f"# {data.name}: frame {frame} skipped (the sequence has {len(seq)} frames)", flush=True)
                continue
            ref_pose, ref_joints = _reference(data, seq, model, frame)
            for seed in seeds:
                tracker = Tracker(model, seq.cameras, make_optimiser("hpso"), config=replace(cfg, seed=seed),
                                  motion_std=seq.pose_std)
                t0 = time.perf_counter()
                (result,) = tracker.track(seq, [frame])
                dt = time.perf_counter() - t0
                err = float((result.joints - ref_joints).norm(dim=-1).mean())
                line = (f"sequence={data.name} frame={frame} seed={seed} error_mm={err:.1f} seconds={dt:.1f} "
                        f"evaluations={result.evaluations}")
                observation = tracker.observe(seq[frame])
                cost = tracker.cost(observation, bidirectional_weight=cfg.auto_bidirectional_weight)
                line += f" cost_found={float(cost(result.pose[None])[0]):.4f}"
                if ref_pose is not None:
                    turn = (float(result.pose[2]) - float(ref_pose[2]) + math.pi) % (2 * math.pi) - math.pi
                    ok = abs(turn) < math.pi / 2
                    facing.append(ok)
                    found_cost, basin = float(cost(result.pose[None])[0]), _basin_cost(tracker, observation, cost, ref_pose, cfg)
                    line += (f" cost_reference={float(cost(ref_pose[None])[0]):.4f} cost_reference_basin={basin:.4f}"
                             f" heading_error_rad={turn:.2f} facing_ok={ok}")
                    if err > 60:
                        line += " fault=" + ("search" if found_cost > basin else "likelihood")
                runs = [step for step in tracker.init_trace if "pose" in step]
                if runs:      # auto_restarts > 1: each run's error and cost
                    each = torch.tensor([step["pose"] for step in runs], dtype=torch.float32)
                    run_err = (model(each).joints - ref_joints).norm(dim=-1).mean(-1)
                    line += " runs=" + ",".join(f"{float(e):.1f}@{step['best_cost']:.4f}"
                                                for e, step in zip(run_err, runs))
                print(line, flush=True)
                errors.append(err)
                seconds.append(dt)
        if not errors:
            continue
        everything += errors
        rows.append((data.name, sum(e <= 60 for e in errors), len(errors), statistics.median(errors),
                     statistics.mean(seconds)))
        print(f"sequence={data.name} median_error_mm={statistics.median(errors):.1f} "
              f"within_60mm={sum(e <= 60 for e in errors)}/{len(errors)}"
              + (f" facing_ok={sum(facing)}/{len(facing)}" if facing else "")
              + f" mean_seconds={statistics.mean(seconds):.1f}", flush=True)
    if len(rows) > 1 or len(frames) > 1:
        lines = ["| sequence | within 60 mm | median error (mm) | mean time (s) |", "|---|---|---|---|"]
        lines += [f"| {name} | {ok}/{n} | {med:.1f} | {sec:.1f} |" for name, ok, n, med, sec in rows]
        ok = sum(e <= 60 for e in everything)
        lines.append(f"\nsuccess (within 60 mm): {ok}/{len(everything)} = {100 * ok / max(len(everything), 1):.0f} %; "
                     f"start frames {','.join(map(str, frames))}, seeds {args.seeds}, {args.threads} threads")
        print("\n".join(lines))
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
