"""Build the synthetic benchmark set: the paper's motions rendered at 60 and 30 Hz.

    python scripts/make_benchmark.py [--out ~/.cache/torchtrack/benchmark] [--frames 0:120]
        [--size 640x480] [--views 4] [--seed 0] [--background-frames 20] [--overwrite]

Reads the DeepMimic mocap in ../shared/data/mocap/deepmimic (walk, kick and punch, the
motions of the paper's experiments; their files are humanoid3d_<motion>.txt), renders each at
60 Hz and resampled to 30 Hz (60 -> 30 keeps every other frame) into
<out>/<motion>_<fps>hz in torchtrack's own layout, outside the repository. A motion whose file
is absent is skipped with the reason printed; the script fails only if none could be built.
The --frames slice applies after resampling. Sequences that exist and are complete are kept
unless --overwrite.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "mocap" / "deepmimic"
DEFAULT_OUT = Path("~/.cache/torchtrack/benchmark")
MOTIONS = ("walk", "kick", "punch")
RATES = (60.0, 30.0)


def main(argv=None) -> int:
    from torchtrack.synth import parse_frames, parse_size

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help="DeepMimic motion folder")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="benchmark folder (created)")
    p.add_argument("--motions", nargs="+", default=list(MOTIONS), help="motions to build")
    p.add_argument("--rates", nargs="+", type=float, default=list(RATES), help="frame rates, Hz")
    p.add_argument("--frames", type=parse_frames, default=None, help="frames a:b after resampling")
    p.add_argument("--size", type=parse_size, default=(640, 480), help="WxH (default 640x480)")
    p.add_argument("--views", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--background-frames", type=int, default=20)
    p.add_argument("--device", default="cpu")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    import torch

    from torchtrack.data.mocap import load_motion
    from torchtrack.data.synthetic import synthesize

    out_root = args.out.expanduser().resolve()
    if out_root == ROOT or ROOT in out_root.parents:
        p.error(f"--out {out_root} lies inside the repository; choose a folder outside it")
    if not args.data.is_dir():
        print(f"skipped all: mocap folder {args.data} not found (a fresh clone has no ../shared)")
        return 1
    built = 0
    for name in args.motions:
        path = args.data / f"humanoid3d_{name}.txt"
        if not path.exists():
            print(f"skipped {name}: {path} not found")
            continue
        source = load_motion(path)
        for fps in args.rates:
            motion = source.resample(fps) if abs(fps - source.fps) > 1e-6 else source
            if args.frames is not None:
                motion = motion[args.frames]
            if len(motion) == 0:
                print(f"skipped {name} at {fps:g} Hz: --frames selects no frames of {len(source)}")
                continue
            target = out_root / f"{name}_{fps:g}hz"
            index = target / "sequence.yaml"
            if index.exists() and not args.overwrite:
                info = yaml.safe_load(index.read_text()) or {}
                if info.get("complete"):
                    print(f"kept {target} (complete; --overwrite to rebuild)")
                    built += 1
                    continue
            synthesize(motion, target, views=args.views, size=args.size, seed=args.seed,
                       background_frames=args.background_frames, device=torch.device(args.device),
                       overwrite=True, source=str(path))
            print(f"built {target}: {len(motion)} frames at {fps:g} Hz, {args.views} views "
                  f"{args.size[0]}x{args.size[1]}")
            built += 1
    return 0 if built else 1


if __name__ == "__main__":
    sys.exit(main())
