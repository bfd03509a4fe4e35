"""``python -m torchtrack.experiments paper``: the paper's experiments in one command.

    python -m torchtrack.experiments paper --quick                       # smoke size, a few minutes
    python -m torchtrack.experiments paper --motions walk,kick,punch --trials 5 --workers 2 --out runs/paper
    python -m torchtrack.experiments paper --sequence ~/kick_60hz --rates 60 --setups A --trials 1 --frames 30
    torchrun --nproc_per_node 2 -m torchtrack.experiments paper --out /shared/paper   # ranks split the runs

Every single run is its own run folder under OUT/runs (cached: a second invocation resumes
where the first stopped). OUT gets report.md, report.html (images inline), results.json and
figures/.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

from .specs import QUICK, PaperConfig


def _csv(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def build_parser() -> argparse.ArgumentParser:
    from torchtrack.cli import parse_size

    p = argparse.ArgumentParser(prog="python -m torchtrack.experiments", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    q = sub.add_parser("paper", help="Tables 3-5, Figure 3, recovery and auto-initialisation")
    q.add_argument("--quick", action="store_true", help="smoke size: walk, 4 frames, one trial, budgets x 0.1, "
                                                        "160x120 x 3 views (other flags still apply)")
    q.add_argument("--config", action="append", default=[], metavar="FILE.yaml",
                   help="YAML of PaperConfig fields (e.g. configs/experiments/paper.yaml)")
    q.add_argument("--motions", type=_csv, help="benchmark motions, e.g. walk,kick,punch")
    q.add_argument("--sequence", action="append", default=[], metavar="DIR",
                   help="run on this sequence folder instead of the benchmark (repeatable)")
    q.add_argument("--rates", type=_csv, help="frame rates in Hz of a 60 Hz sequence: 60,30 (30 = every other frame)")
    q.add_argument("--setups", type=_csv, help="A,B")
    q.add_argument("--algorithms", type=_csv, help="pf,apf,hpso")
    q.add_argument("--trials", type=int)
    q.add_argument("--frames", type=int, help="frames tracked a run (default 30)")
    q.add_argument("--size", type=parse_size, help="WxH of the rendered benchmark")
    q.add_argument("--views", type=int)
    q.add_argument("--budget-scale", type=float, help="budgets x this (0 < s <= 1)")
    q.add_argument("--hpso-passes", type=int, help="HPSO passes a frame, 60/passes iterations a step "
                   "(default 3, the tracking default; 1 = the paper's schedule)")
    q.add_argument("--no-recovery", action="store_true", help="skip the recovery experiment")
    q.add_argument("--no-autoinit", action="store_true", help="skip the auto-initialisation experiment")
    q.add_argument("--no-observation-cache", action="store_true",
                   help="observe every frame afresh in every run (default: each frame's observation is "
                        "computed once, kept under OUT/observations and shared by all runs)")
    q.add_argument("--autoinit-seeds", type=int)
    q.add_argument("--autoinit-starts", type=int)
    q.add_argument("--recovery-limb", help="HPSO group thrown off, e.g. right_upper_arm")
    q.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="run-config override for every run, e.g. likelihood.edge_step=8")
    q.add_argument("--autoinit-set", action="append", default=[], metavar="KEY=VALUE",
                   help="run-config override of the auto-initialisation runs only")
    q.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    q.add_argument("--threads", type=int, help="torch threads in all (split among the workers)")
    q.add_argument("--device", default="cpu", help="auto|cpu|cuda (default cpu)")
    q.add_argument("--out", help="sweep folder (default runs/paper, --quick: runs/paper_quick)")
    q.add_argument("--data-cache", help="rendered sequences (default ~/.cache/torchtrack/benchmark)")
    q.add_argument("--mocap", help="DeepMimic folder (default ../shared/data/mocap/deepmimic)")
    q.add_argument("--quiet", action="store_true")
    return p


def paper_config(args) -> PaperConfig:
    """The sweep from the defaults (or QUICK), the YAML files, then the flags."""
    pc = QUICK if args.quick else PaperConfig()
    names = {f.name for f in dataclasses.fields(PaperConfig)}
    from torchtrack.config import ConfigError, read_yaml_file

    for f in args.config:
        data = read_yaml_file(f, "--config")
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"--config {f}: unknown keys {unknown}; valid: {sorted(names)}")
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        try:
            pc = dataclasses.replace(pc, **data)
        except (TypeError, ValueError) as err:
            raise ConfigError(f"--config {f}: {err}") from None
    flags = {"motions": args.motions, "setups": args.setups, "algorithms": args.algorithms,
             "trials": args.trials, "frames": args.frames, "size": args.size, "views": args.views,
             "budget_scale": args.budget_scale, "hpso_passes": args.hpso_passes,
             "autoinit_seeds": args.autoinit_seeds,
             "autoinit_starts": args.autoinit_starts, "recovery_limb": args.recovery_limb,
             "out": args.out, "data_cache": args.data_cache, "mocap": args.mocap}
    changes = {k: v for k, v in flags.items() if v is not None}
    if args.algorithms:
        changes["algorithms"] = tuple(a.lower() for a in args.algorithms)
    if args.setups:
        changes["setups"] = tuple(s.upper() for s in args.setups)
    if args.rates:
        try:
            changes["steps"] = tuple(max(1, int(round(60.0 / float(r)))) for r in args.rates)
        except (ValueError, ZeroDivisionError):
            raise ConfigError(f"--rates: expected Hz such as 60,30, got {args.rates}") from None
    if args.sequence:
        changes["sequences"] = tuple(args.sequence)
    if args.no_recovery:
        changes["recovery"] = False
    if args.no_autoinit:
        changes["autoinit"] = False
    if args.no_observation_cache:
        changes["observation_cache"] = False
    if args.set:
        changes["settings"] = pc.settings + tuple(args.set)
    if args.autoinit_set:
        changes["autoinit_settings"] = pc.autoinit_settings + tuple(args.autoinit_set)
    try:
        return dataclasses.replace(pc, **changes)
    except (TypeError, ValueError) as err:
        raise ConfigError(str(err)) from None


def main(argv=None) -> int:
    """The command line; exit codes as every torchtrack command (:mod:`torchtrack.cli`): 0 done,
    1 a data or environment error, 2 a usage error (a flag, an unknown motion), 130 interrupted
    (run again: finished runs are kept, a partial one resumes)."""
    from torchtrack.cli import guarded

    args = build_parser().parse_args(argv)
    if args.workers < 1:
        print(f"error: --workers must be at least 1, got {args.workers}", file=sys.stderr)
        return 2
    return guarded(lambda: _main(args), "python -m torchtrack.experiments")


def _main(args) -> int:
    from torchtrack.cli import Interrupted
    from torchtrack.track.api import pick_device

    from .paper import run_paper

    pc = paper_config(args)
    try:
        run_paper(pc, pick_device(args.device), workers=args.workers, threads=args.threads,
                  progress=not args.quiet)
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted: run the same command again to continue (finished runs in "
                          f"{pc.out}/runs are kept)") from None
    return 0


if __name__ == "__main__":
    sys.exit(main())
