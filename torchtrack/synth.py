"""`python -m torchtrack.synth`: render a synthetic multi-view benchmark sequence from mocap.

    python -m torchtrack.synth --motion builtin:walk --frames 0:60 --out /tmp/walk
    python -m torchtrack.synth --motion ../shared/data/mocap/deepmimic/humanoid3d_kick.txt \\
        --fps 30 --views 4 --size 640x480 --seed 0 --background-frames 20 --out ~/kick30

The motion is resampled to --fps first (if given), then --frames a:b (Python slice of the
resampled frames) is taken; the result is placed in the middle of the room, the tracker's body
shape and oracle poses are fitted to it, and the frames are rendered and written frame by frame
(see `torchtrack.experiments.synthetic.pipeline`). `torchtrack.data.load_sequence(OUT)` reads it.

Exit codes (:mod:`torchtrack.cli`): 0 done, 1 a data or environment error (an unreadable
motion, an --out that already holds a sequence without --overwrite or cannot be written, a full
disk), 2 a usage error (a flag, a --motion no reader takes), 130 interrupted (rerun with
--overwrite).
"""
from __future__ import annotations

import argparse
import errno
import re
import sys
from pathlib import Path

from torchtrack.cli import add_threads_flag, parse_size

__all__ = ["main", "parse_frames", "parse_size", "build_parser"]


def parse_frames(text: str) -> slice:
    """'a:b', 'a:', ':b' or 'a:b:step' (Python slice semantics, integers) -> slice."""
    m = re.fullmatch(r"\s*(-?\d*)\s*:\s*(-?\d*)\s*(?::\s*(\d*)\s*)?", text or "")
    if not m:
        raise argparse.ArgumentTypeError(f"expected --frames a:b (e.g. 0:120, 30:, :60), got {text!r}")
    start, stop, step = (int(g) if g else None for g in m.groups())
    if step == 0:
        raise argparse.ArgumentTypeError(f"--frames step must be positive, got {text!r}")
    return slice(start, stop, step)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchtrack.synth",
                                description="Render a synthetic multi-view sequence with exact "
                                            "3D ground truth from motion capture.")
    p.add_argument("--motion", required=True,
                   help="motion file (.bvh, DeepMimic .txt/.json, AMP .npy) or builtin:walk / builtin:wave")
    p.add_argument("--out", required=True, type=Path, help="sequence folder to write")
    add_threads_flag(p)
    p.add_argument("--frames", type=parse_frames, default=None,
                   help="frames a:b of the (resampled) motion, Python slice semantics")
    p.add_argument("--fps", type=_positive_float, default=None, help="resample the motion to N Hz")
    p.add_argument("--views", type=int, default=4, help="cameras, 1..8 (default 4)")
    p.add_argument("--size", type=parse_size, default=(640, 480), help="image size WxH (default 640x480)")
    p.add_argument("--distance", type=_positive_float, default=None,
                   help="corner cameras' distance to the room's centre at 1 m height, mm "
                        "(default: the 5 x 5 m room's rig, about 3580)")
    p.add_argument("--fov", type=_positive_float, default=65.0,
                   help="horizontal field of view, degrees (default 65)")
    p.add_argument("--seed", type=int, default=0, help="noise / lighting seed (default 0)")
    p.add_argument("--background-frames", type=int, default=20,
                   help="empty-scene plates to write (default 20)")
    p.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:N or auto")
    p.add_argument("--no-shadow", action="store_true", help="no shadow on the floor")
    p.add_argument("--noise", type=float, default=None, help="sensor noise std on [0, 1] (default 0.008)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing sequence in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (see the module docstring)."""
    from torchtrack.cli import guarded

    parser = build_parser()
    args = parser.parse_args(argv)
    if not 1 <= args.views <= 8:
        parser.error(f"--views must be in 1..8, got {args.views}")
    if args.background_frames < 0:
        parser.error(f"--background-frames must be >= 0, got {args.background_frames}")
    if args.noise is not None and args.noise < 0:
        parser.error(f"--noise must be >= 0, got {args.noise}")
    return guarded(lambda: _main(parser, args), "python -m torchtrack.synth")


def _main(parser, args) -> int:
    import torch

    from torchtrack.cli import Interrupted, UsageError, set_threads
    set_threads(args.threads)
    from torchtrack.data.errors import SequenceError
    from torchtrack.experiments.mocap import MotionSpecError, load_motion
    from torchtrack.experiments.synthetic import RenderSettings, synthesize
    from torchtrack.track.results import prepare_run_folder

    if args.device == "auto":
        device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    else:
        try:
            device = torch.device(args.device)
        except RuntimeError as err:
            parser.error(f"--device: {err}")
        if device.type == "cuda" and not torch.cuda.is_available():
            parser.error("--device cuda: CUDA is not available here")
    out = args.out.expanduser()
    if (out / "sequence.yaml").exists() and not args.overwrite:
        raise FileExistsError(errno.EEXIST, "--out already holds a sequence; pass --overwrite to replace it", str(out))
    try:
        motion = load_motion(args.motion)
    except MotionSpecError as err:
        raise UsageError(f"--motion: {err}") from None
    except (FileNotFoundError, IsADirectoryError, ValueError, KeyError) as err:
        text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
        raise SequenceError(text if str(Path(args.motion)) in text else f"--motion {args.motion}: {text}") from None
    if args.fps is not None:
        motion = motion.resample(args.fps)
    if args.frames is not None:
        total = len(motion)
        motion = motion[args.frames]
        if len(motion) == 0:
            parser.error(f"--frames {args.frames.start}:{args.frames.stop} selects no frames of "
                         f"the motion's {total}")
    settings = RenderSettings()
    changes = {}
    if args.no_shadow:
        changes["shadow"] = False
    if args.noise is not None:
        changes["noise_std"] = args.noise
    if changes:
        settings = RenderSettings(**{**settings.__dict__, **changes})
    prepare_run_folder(out, "--out", "sequence folder")
    try:
        out = synthesize(motion, out, views=args.views, size=args.size,
                         seed=args.seed, background_frames=args.background_frames,
                         settings=settings, device=device, overwrite=args.overwrite,
                         progress=not args.quiet, source=str(args.motion),
                         distance_mm=args.distance, fov_deg=args.fov)
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted: {out} is incomplete (complete: false); run again with "
                          f"--overwrite to render it whole") from None
    if not args.quiet:
        print(f"wrote {len(motion)} frames x {args.views} views to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
