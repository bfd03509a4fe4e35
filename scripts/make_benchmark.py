"""Build the synthetic benchmark: mocap motions rendered at several rates, distances, sizes, views.

    python scripts/make_benchmark.py [--out ~/.cache/torchtrack/benchmark] [--frames 0:120]
        [--size 640x480] [--views 4] [--seed 0] [--background-frames 20] [--overwrite]
    python scripts/make_benchmark.py --split heldout --rates 30 --count 30 \
        [--distances 3000 4000] [--sizes 640x480 320x240] [--views 4 2] [--out DIR]
    python scripts/make_benchmark.py --motions dm_walk amp_hop --rates 30 60 --count 30

Without --split and with the paper's motion names (walk, kick, punch: the default) it builds
the paper's benchmark: each DeepMimic motion of ../shared/data/mocap/deepmimic at 60 Hz and
resampled to 30 Hz into <out>/<motion>_<fps>hz, the --frames slice taken after resampling.

With --split (tune, heldout, unseen or all) or benchmark motion names (``dm_walk``,
``amp_hop``, ``cmu_walk``; see ``torchtrack.experiments.benchmark``, the split fixed in
docs/benchmark.md) it builds the wider benchmark: every motion's window (its start in seconds,
--count frames at each rate) for every combination of --rates, --distances (the corner
cameras' distance to the room's centre in mm; none given: the default rig, about 3.58 m),
--sizes and --views, into <out>/<name> (``torchtrack.experiments.benchmark.sequence_name``:
dm_walk_30hz, amp_hop_30hz_d5000_320x240_2v). A motion whose file is absent is skipped with the
reason printed; the script fails only if none could be built. Sequences that exist and are
complete are kept unless --overwrite. Each built sequence's subject height in pixels is printed
(and stored in its sequence.yaml).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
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
    p.add_argument("--views", type=int, nargs="+", default=[4], help="views (several: one sequence each)")
    p.add_argument("--split", choices=("tune", "heldout", "unseen", "all"), default=None,
                   help="build the wider benchmark's motions of this split")
    p.add_argument("--count", type=int, default=30, help="wider benchmark: frames a sequence (default 30)")
    p.add_argument("--distances", nargs="+", type=float, default=None,
                   help="wider benchmark: corner cameras' distances to the room centre, mm")
    p.add_argument("--sizes", nargs="+", type=parse_size, default=None,
                   help="wider benchmark: image sizes WxH (default --size)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--background-frames", type=int, default=20)
    p.add_argument("--device", default="cpu")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)

    import torch

    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic import synthesize

    out_root = args.out.expanduser().resolve()
    if out_root == ROOT or ROOT in out_root.parents:
        p.error(f"--out {out_root} lies inside the repository; choose a folder outside it")
    if not args.data.is_dir():
        print(f"skipped all: mocap folder {args.data} not found (a fresh clone has no ../shared)")
        return 1
    from torchtrack.experiments import benchmark as bm
    if args.split is not None or any(m in bm.MOTIONS for m in args.motions):
        return _wide(args, out_root, p)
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
            synthesize(motion, target, views=args.views[0], size=args.size, seed=args.seed,
                       background_frames=args.background_frames, device=torch.device(args.device),
                       overwrite=True, source=str(path), progress=not args.quiet)
            print(f"built {target}: {len(motion)} frames at {fps:g} Hz, {args.views[0]} views "
                  f"{args.size[0]}x{args.size[1]}")
            built += 1
    return 0 if built else 1


def _complete(index: Path) -> bool:
    return index.exists() and bool((yaml.safe_load(index.read_text()) or {}).get("complete"))


def _wide(args, out_root: Path, parser) -> int:
    """The wider benchmark (see the module docstring)."""
    import torch

    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic import synthesize
    from torchtrack.experiments import benchmark as bm

    if args.count < 1:
        parser.error(f"--count: expected at least 1 frame, got {args.count}")
    if args.split is not None:
        names = bm.motion_names(None if args.split == "all" else args.split)
    else:
        unknown = [m for m in args.motions if m not in bm.MOTIONS]
        if unknown:
            parser.error(f"--motions: unknown benchmark motions {unknown}; expected names of {sorted(bm.MOTIONS)}")
        names = list(args.motions)
    root = args.data.parent if args.data == DEFAULT_DATA else args.data
    distances = args.distances or [None]
    sizes = args.sizes or [args.size]
    built = 0
    for name in names:
        entry = bm.MOTIONS[name]
        path = entry.path(root)
        if not path.exists():
            print(f"skipped {name}: {path} not found")
            continue
        source = load_motion(path)
        for fps in args.rates:
            motion = source.resample(fps) if abs(fps - source.fps) > 1e-6 else source
            first = int(round(entry.start_s * fps))
            motion = motion[first:first + args.count]
            if len(motion) == 0:
                print(f"skipped {name} at {fps:g} Hz: the window from {entry.start_s} s is past its end")
                continue
            if len(motion) < args.count:
                print(f"note {name} at {fps:g} Hz: {len(motion)} frames only (the file is "
                      f"{len(source) / source.fps:.2f} s long)")
            for distance in distances:
                for size in sizes:
                    for views in args.views:
                        target = out_root / bm.sequence_name(name, fps, distance, size, views)
                        if _complete(target / "sequence.yaml") and not args.overwrite:
                            print(f"kept {target} (complete; --overwrite to rebuild)")
                            built += 1
                            continue
                        synthesize(motion, target, views=views, size=size, seed=args.seed,
                                   background_frames=args.background_frames,
                                   device=torch.device(args.device), overwrite=True, source=str(path),
                                   distance_mm=distance, progress=not args.quiet)
                        meta = yaml.safe_load((target / "sequence.yaml").read_text()) or {}
                        tall = ((meta.get("metadata") or {}).get("synthetic") or {}).get("subject_height_px") or {}
                        print(f"built {target}: {len(motion)} frames at {fps:g} Hz, {views} views "
                              f"{size[0]}x{size[1]}, subject {tall.get('median', float('nan')):.0f} px "
                              f"tall (median; {tall.get('min', float('nan')):.0f}-{tall.get('max', float('nan')):.0f})",
                              flush=True)
                        built += 1
    return 0 if built else 1


if __name__ == "__main__":
    sys.exit(main())
