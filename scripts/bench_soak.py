"""Soak: a long tracking run keeps its memory flat (name=value lines; not part of CI).

Usage:
    python scripts/bench_soak.py [--frames 10000] [--size 160x120] [--views 2] [--particles 10]
        [--algo pf] [--cache DIR] [--out DIR] [--at 500] [--tolerance 0.10] [--threads 1]

Renders ``--frames`` frames of ``--motion`` (default ``builtin:wave``: a person standing and
waving, who stays in view however long the run; the walk leaves the room after a few seconds) once (small images, 3 empty-scene plates) into
``--cache``, tracks them with ``python -m torchtrack.run``'s own ``run`` (a ``--particles``
filter from the given pose, no overlays, no video) and samples the process's resident memory
(``VmRSS`` of /proc/self/status) as each frame is written. Prints:

- ``rss_mb_at_{k}``: RSS at frames 1, ``--at``, then every tenth of the run, and the last;
- ``rss_growth``: RSS at the last frame over RSS at frame ``--at``, minus 1;
- ``seconds_per_frame``, ``frames``, ``lost_frames``;
- ``soak_ok``: whether the growth is within ``--tolerance`` (exit code 1 where not).

The issue's criterion is 10 000 frames with RSS at the last frame within 10 % of frame 500.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rss_mb() -> float:
    """Resident memory of this process in MB (Linux /proc; else the peak from resource)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=10000)
    p.add_argument("--size", default="160x120")
    p.add_argument("--views", type=int, default=2)
    p.add_argument("--particles", type=int, default=10)
    p.add_argument("--algo", default="pf")
    p.add_argument("--motion", default="builtin:wave")
    p.add_argument("--cache", default=str(Path.home() / ".cache" / "torchtrack" / "soak"))
    p.add_argument("--out", default=None, help="run folder (default CACHE/run_<motion>_<frames>)")
    p.add_argument("--at", type=int, default=500, help="the frame the last one is compared with")
    p.add_argument("--tolerance", type=float, default=0.10)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)

    import torch

    from torchtrack.config import load_config, merge
    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic.pipeline import synthesize
    from torchtrack.track.api import run
    from torchtrack.synth import parse_size
    from torchtrack.track.results import RunWriter

    torch.set_num_threads(args.threads)
    w, h = parse_size(args.size)
    kind = args.motion.replace(":", "_").replace("/", "_")
    seq = Path(args.cache).expanduser() / f"{kind}_{args.frames}f_{args.views}v_{w}x{h}"
    if not (seq / "sequence.yaml").exists() or "complete: true" not in (seq / "sequence.yaml").read_text():
        t0 = time.perf_counter()
        motion = load_motion(args.motion, frames=args.frames) if args.motion.startswith("builtin:") else \
            load_motion(args.motion)[: args.frames]
        synthesize(motion, seq, views=args.views, size=(w, h), seed=0,
                   background_frames=3, overwrite=True, progress=False, source=args.motion)
        print(f"render_seconds={time.perf_counter() - t0:.1f}")
    out = Path(args.out) if args.out else seq.parent / f"run_{kind}_{args.frames}"
    cfg = load_config(settings=[f"optim.particles={args.particles}", "overlays=0",
                                "observe.background_frames=3"])
    cfg = merge(cfg, {"data": str(seq), "algo": args.algo, "out": str(out), "tracker": {"init": "given"}})

    marks = sorted({1, args.at, args.frames} | {max(1, args.frames * k // 10) for k in range(1, 11)})
    samples: dict[int, float] = {}
    write = RunWriter.write

    def sampling(self, result, carry):
        write(self, result, carry)
        done = result.index + 1
        if done in marks:
            samples[done] = rss_mb()

    RunWriter.write = sampling
    t0 = time.perf_counter()
    summary = run(cfg, torch.device("cpu"), progress=False)
    wall = time.perf_counter() - t0
    RunWriter.write = write

    for k in sorted(samples):
        print(f"rss_mb_at_{k}={samples[k]:.1f}")
    base, last = samples.get(args.at), samples.get(max(samples))
    growth = (last / base - 1.0) if base else float("nan")
    print(f"frames={summary['frames']}")
    print(f"lost_frames={summary['lost_frames']}")
    print(f"seconds_per_frame={wall / max(summary['frames'], 1):.4f}")
    print(f"rss_growth={growth:.4f}")
    ok = base is not None and growth <= args.tolerance
    print(f"soak_ok={ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    sys.exit(main())
