"""Track benchmark sequences and say where the errors come from.

    python scripts/bench_wide.py SEQ [SEQ ...] [--frames 0:30] [--init given|auto] [--algo hpso]
    python scripts/bench_wide.py --split heldout [--root ~/.cache/torchtrack/wide] [--rate 30] ...
        [--set key=value ...] [--config FILE] [--seed 0] [--threads 1] [--out runs/wide/NAME]
        [--observations ~/.cache/torchtrack/wide_observations]

``--split`` takes the split's sequences (``torchtrack.experiments.benchmark``: tune, heldout,
unseen) at ``--rate`` under ``--root``, as ``scripts/make_benchmark.py --split ... --rates ...
--out ROOT`` built them. For every sequence (a folder of ``scripts/make_benchmark.py``): the mean, median and per-joint
joint error (mm), the frames more than 2x the sequence's median error (frames marked lost or
suspect apart), the re-searches of ``tracker.recovery``, the frames the backward re-track
(``tracker.backtrack``) revised, those a lost track's fresh start replaced and, for every frame, the estimate's
cost against the truth's (the oracle pose, ``ground_truth/oracle_poses.npy``, under the same
likelihood): where a frame is off by more than 60 mm and its estimate costs less than the
truth, the likelihood prefers the wrong pose (its fault); where it costs more, the search did
not find the truth's better cost (the search's fault). Writes ``OUT/<sequence>.json`` and
``OUT/summary.md`` and prints the table.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BAD_MM = 60.0


def track_one(seq_dir: Path, cfg, observations: Path | None, threads: int) -> dict:
    import numpy as np
    import torch

    from torchtrack.body import JOINT_NAMES, BodyModel
    from torchtrack.data import load_sequence
    from torchtrack.track.api import make_optimiser_for, parse_frames
    from torchtrack.track import Tracker

    torch.set_num_threads(threads)
    dtype = getattr(torch, cfg.dtype)
    full = load_sequence(seq_dir)
    frames = parse_frames(cfg.frames)
    sequence = full[frames]
    model = BodyModel(sequence.body_shape).to(dtype=dtype)
    tracker = Tracker(model, sequence.cameras, make_optimiser_for(cfg, sequence, dtype), config=cfg.tracker,
                      likelihood=cfg.likelihood, observe_config=cfg.observe, motion_std=sequence.pose_std,
                      observations=str(observations) if observations else None)
    t0 = time.perf_counter()
    results = tracker.track(sequence)
    seconds = time.perf_counter() - t0
    oracle_all = np.load(seq_dir / "ground_truth" / "oracle_poses.npy")
    oracle = torch.tensor(oracle_all[list(range(len(full)))[frames]], dtype=dtype)
    gt = sequence.ground_truth.double()
    rows = []
    for r in results:
        t = r.index
        obs = tracker.observation(sequence, t)
        cost = tracker.cost(obs)
        truth = cost.terms(oracle[t][None])
        mine = cost.terms(r.pose[None].to(dtype))

        def parts(x):   # the likelihood's terms: edge, silhouette, two-way, geometry (total - the rest)
            bi = float(x.bidirectional[0]) * cost.bidirectional_weight if x.bidirectional is not None else 0.0
            return [round(float(x.edge[0]), 4), round(float(x.silhouette[0]), 4), round(bi, 4),
                    round(float(x.total[0]) - float(x.edge[0]) - float(x.silhouette[0]) - bi, 4)]
        err = (r.joints.double().cpu() - gt[t]).norm(dim=-1)
        rows.append({"t": t, "error_mm": float(err.mean()), "joint_mm": [round(float(e), 1) for e in err],
                     "cost": r.cost, "truth_cost": float(truth.total[0]), "truth_valid": bool(truth.valid[0]),
                     "terms": parts(mine), "truth_terms": parts(truth),
                     "researches": r.researches, "suspect": r.suspect, "lost": r.lost, "revised": r.revised,
                     "restarted": r.restarted})
    errors = np.array([x["error_mm"] for x in rows])
    joint = np.array([x["joint_mm"] for x in rows])
    flagged = np.array([x["suspect"] or x["lost"] for x in rows])
    median = float(np.median(errors))
    spikes = [x["t"] for x, f in zip(rows, flagged) if not f and x["error_mm"] > 2 * median]
    bad = [x for x in rows if x["error_mm"] > BAD_MM]
    out = {
        "sequence": seq_dir.name, "frames": len(rows), "mean_mm": float(errors.mean()), "median_mm": median,
        "max_mm": float(errors.max()), "first_mm": float(errors[0]),
        "per_joint_mm": {n: round(float(v), 1) for n, v in zip(JOINT_NAMES, joint.mean(0))},
        "spikes_over_2x_median": spikes, "flagged": int(flagged.sum()),
        "researched_frames": int(sum(x["researches"] > 0 for x in rows)),
        "revised_frames": int(sum(x["revised"] for x in rows)),
        "restarted_frames": int(sum(x["restarted"] for x in rows)),
        "truth_invalid_frames": int(sum(not x["truth_valid"] for x in rows)),
        "bad_frames": len(bad),
        "bad_likelihood_fault": int(sum(x["cost"] <= x["truth_cost"] for x in bad)),
        "bad_search_fault": int(sum(x["cost"] > x["truth_cost"] for x in bad)),
        "seconds_per_frame": seconds / max(len(rows), 1),
        "rows": rows,
    }
    out["poses"] = torch.stack([r.pose for r in results]).double().cpu().tolist()
    return out


def main(argv=None) -> int:
    from torchtrack.config import load_config, merge

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sequences", nargs="*", type=Path)
    p.add_argument("--split", choices=["tune", "heldout", "unseen"], default=None,
                   help="track this split's sequences (under --root, at --rate)")
    p.add_argument("--root", type=Path, default=Path("~/.cache/torchtrack/wide"))
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--frames", default="0:30")
    p.add_argument("--init", default="given")
    p.add_argument("--algo", default="hpso")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", action="append", default=[])
    p.add_argument("--set", dest="settings", action="append", default=[])
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("runs/wide/latest"))
    p.add_argument("--observations", type=Path, default=Path("~/.cache/torchtrack/wide_observations"))
    args = p.parse_args(argv)
    if args.split is not None:
        from torchtrack.experiments.benchmark import motion_names, sequence_name
        args.sequences = [*args.sequences, *(args.root / sequence_name(m, args.rate) for m in motion_names(args.split))]
    if not args.sequences:
        p.error("give sequence folders or --split")
    missing = [str(q) for q in args.sequences if not (q.expanduser() / "sequence.yaml").is_file()]
    if missing:
        p.error(f"not a benchmark sequence (no sequence.yaml): {', '.join(missing)}; build them with "
                f"python scripts/make_benchmark.py --split ... --rates ... --out ROOT")

    cfg = load_config(args.config, args.settings)
    cfg = merge(cfg, {"algo": args.algo, "frames": args.frames, "tracker": {"init": args.init, "seed": args.seed}})
    if cfg.algo == "hpso" and not {"passes", "inertia_c"} & set(cfg.optim):   # as python -m torchtrack.run
        from torchtrack.optim.hpso import HPSO_TRACKING
        cfg = merge(cfg, {"optim": {**HPSO_TRACKING, **dict(cfg.optim)}})
    args.out.mkdir(parents=True, exist_ok=True)
    summaries = []
    for seq in args.sequences:
        seq = seq.expanduser()
        res = track_one(seq, cfg, args.observations.expanduser(), args.threads)
        (args.out / f"{seq.name}.json").write_text(json.dumps(res, indent=1))
        summaries.append(res)
        j = res["per_joint_mm"]
        print(f"{res['sequence']}: mean {res['mean_mm']:.1f} mm, median {res['median_mm']:.1f}, max "
              f"{res['max_mm']:.1f}, first {res['first_mm']:.1f}; >2x median {res['spikes_over_2x_median']}; "
              f"re-searched {res['researched_frames']}, flagged {res['flagged']}, revised {res['revised_frames']}, "
              f"started afresh {res['restarted_frames']}; truth invalid "
              f"{res['truth_invalid_frames']}; >60 mm frames {res['bad_frames']} (likelihood "
              f"{res['bad_likelihood_fault']}, search {res['bad_search_fault']}); wrists "
              f"{j['l_wrist']:.0f}/{j['r_wrist']:.0f}, elbows {j['l_elbow']:.0f}/{j['r_elbow']:.0f}; "
              f"{res['seconds_per_frame']:.1f} s/frame", flush=True)
    lines = ["| sequence | mean | median | max | first | >2x median | re-searched | revised | L/R wrist | L/R elbow | "
             "bad frames (likelihood / search) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in summaries:
        j = r["per_joint_mm"]
        lines.append(f"| {r['sequence']} | {r['mean_mm']:.1f} | {r['median_mm']:.1f} | {r['max_mm']:.1f} | "
                     f"{r['first_mm']:.1f} | {len(r['spikes_over_2x_median'])} | {r['researched_frames']} | {r['revised_frames']} | "
                     f"{j['l_wrist']:.0f} / {j['r_wrist']:.0f} | {j['l_elbow']:.0f} / {j['r_elbow']:.0f} | "
                     f"{r['bad_frames']} ({r['bad_likelihood_fault']} / {r['bad_search_fault']}) |")
    mean = sum(r["mean_mm"] for r in summaries) / len(summaries)
    lines.append(f"\nmean over sequences: {mean:.1f} mm; command: python scripts/bench_wide.py "
                 + " ".join(sys.argv[1:] if argv is None else argv))
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
