"""The likelihood at the estimates against at the truth, over a paper sweep's tracking runs.

    python scripts/cost_at_truth.py --sweep runs/paper [--setup A] [--rate 60]

For every motion and algorithm of the sweep (``python -m torchtrack.experiments paper``) it prints
the mean cost of the estimates (the run's own likelihood, lower is better), the mean cost of the
oracle poses on the same frames (the cone model's best fit to the ground-truth joints, written by
the synthetic renderer as ``ground_truth/oracle_poses.npy``) and the mean joint error. The first
frame (the given start pose) is left out. An algorithm whose estimates cost less than the truth
while their joint error is larger has found what the likelihood prefers: the error is then the
likelihood's, not the search's. Observations are read from the sweep's store
(``OUT/observations``) or computed there.
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", required=True, help="the sweep folder (holds results.json and runs/)")
    ap.add_argument("--setup", default="A")
    ap.add_argument("--rate", type=int, default=60, help="frame rate in Hz of the runs to read")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.config import load_config
    from torchtrack.data import load_sequence
    from torchtrack.run import parse_frames
    from torchtrack.track import Tracker

    sweep = Path(args.sweep)
    results_path = sweep / "results.json"
    if not results_path.exists():
        raise SystemExit(f"error: expected a paper sweep folder with results.json, got {sweep}")
    results = json.loads(results_path.read_text())
    runs = {n: r for n, r in results["runs"].items()
            if r["kind"] == "track" and r["setup"] == args.setup and r["rate_hz"] == args.rate}
    if not runs:
        raise SystemExit(f"error: no tracking runs of Setup {args.setup} at {args.rate} Hz in {sweep}")
    truth_cost: dict[tuple[str, int], float] = {}
    table = defaultdict(lambda: {"cost": [], "truth": [], "error": []})
    for name, r in sorted(runs.items()):
        folder = sweep / "runs" / name
        cfg = load_config((str(folder / "config.yaml"),), ())
        sequence = load_sequence(cfg.data)[parse_frames(cfg.frames)]
        oracle_path = Path(cfg.data) / "ground_truth" / "oracle_poses.npy"
        if not oracle_path.exists():
            print(f"skip {name}: {oracle_path} not found (not a rendered benchmark sequence)")
            continue
        oracle = np.load(oracle_path)
        dtype = getattr(torch, cfg.dtype)
        shape = sequence.body_shape if sequence.body_shape is not None else BodyShape.default()
        tracker = Tracker(BodyModel(shape).to(dtype=dtype), sequence.cameras, None, likelihood=cfg.likelihood,
                          observe_config=cfg.observe, observations=sweep / "observations")
        frames = json.loads((folder / "metrics.json").read_text())["frames"]
        for f in frames:
            t = int(f["index"])
            if t == 0 or f["cost"] is None or f["error_mm"] is None:
                continue
            number = sequence.frame_numbers[t]
            key = (r["motion"], number)
            if key not in truth_cost:
                observation = tracker.observation(sequence, t)
                pose = torch.as_tensor(oracle[number], dtype=dtype)[None]
                truth_cost[key] = float(tracker.cost(observation)(pose)[0])
            row = table[(r["motion"], r["algo"])]
            row["cost"].append(float(f["cost"]))
            row["truth"].append(truth_cost[key])
            row["error"].append(float(f["error_mm"]))
    print(f"Setup {args.setup}, {args.rate} Hz: mean over frames and trials (the first frame left out)")
    print("| motion | algorithm | cost of the estimates | cost of the truth (oracle poses) | joint error (mm) |")
    print("|---|---|---|---|---|")
    for (motion, algo), row in table.items():
        print(f"| {motion} | {algo.upper()} | {np.mean(row['cost']):.4f} | {np.mean(row['truth']):.4f} | "
              f"{np.mean(row['error']):.1f} |")


if __name__ == "__main__":
    main()
