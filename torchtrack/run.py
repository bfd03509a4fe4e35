"""``python -m torchtrack.run``: track a person through a sequence (or the built-in demo).

    python -m torchtrack.run                                    # demo: renders the built-in walk, tracks it
    python -m torchtrack.run --data SEQ --algo hpso --out runs/x
    python -m torchtrack.run --data SEQ --config configs/apf_setup_b.yaml --set optim.particles=800
    python -m torchtrack.run --videos DIR --calibration Calib.qca.txt --scale 0.25 --out runs/mine

The device is chosen here, once (``--device auto|cpu|cuda``); nothing else picks one.

Exit codes (:mod:`torchtrack.cli`): 0 done, 1 a data or environment error (the message names the
file), 2 a usage error (a flag or setting), 130 interrupted (``--resume`` continues).

A sequence's ``pose_limits`` (``pose_limits.txt``, Brown ``PoseParameters.txt`` minima and
maxima) are not used by default: the framework never enforces its file's box and real poses lie
outside it, so the search keeps to the anatomical limits (a note says so);
``--set tracker.pose_limits=sequence`` searches within the sequence's box instead. Inverted
limits are an error either way.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
import sys
from pathlib import Path


from torchtrack.cli import add_threads_flag, set_threads
from torchtrack.config import ConfigError, RunConfig, load_config, merge
from torchtrack.track.api import (RECORDING_DEFAULTS, check_rig, load_recording_sequence,  # noqa: F401
                                  make_optimiser_for, parse_frames, pick_device, recording_defaults,
                                  recording_shape, run, search_limits)
from torchtrack.track.optimisers import optimiser_defaults

ALGOS = ("hpso", "apf", "pf", "pso")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchtrack.run", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", help="sequence folder (Brown/HumanEva, torchtrack or utrecht layout); "
                                  "omitted: the built-in demo")
    p.add_argument("--config", action="append", default=[], metavar="FILE.yaml",
                   help="YAML config (several are applied in order)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field by its dotted name, e.g. optim.particles=20")
    p.add_argument("--algo", help=f"optimiser: {'|'.join(ALGOS)} (pf/apf default to Setup A)")
    p.add_argument("--device", default="auto", help="auto|cpu|cuda (default auto)")
    p.add_argument("--frames", help="a:b[:step] frames to track")
    p.add_argument("--init", help="auto|canonical|given|keypoints:FILE (3D keypoints of another tool: .trc, "
                                  ".c3d, EasyMocap JSON, .npy + names)")
    p.add_argument("--seed", type=int)
    p.add_argument("--out", help="run folder (default runs/latest)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    add_threads_flag(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    rec = p.add_argument_group("an ordinary recording (instead of --data)")
    rec.add_argument("--videos", metavar="DIR", help="folder with one video (or image folder) per camera")
    rec.add_argument("--calibration", metavar="FILE", help="the cameras: any calibration file load_cameras reads")
    rec.add_argument("--scale", type=float, help="image scale on reading, e.g. 0.25 (default 1)")
    rec.add_argument("--fps", type=float, help="frame rate of image folders (videos give their own)")
    rec.add_argument("--masks", metavar="DIR", help="optional folder of per-view mask folders, used as given")
    rec.add_argument("--shape", help="auto|default|FILE (BodyShapeParameters.txt); default auto")
    rec.add_argument("--height", type=float, help="the subject's stature in metres")
    rec.add_argument("--near", metavar="X,Y,Z", help="track the person nearest this world point (mm); "
                                                     "default: the cameras' scene centre")
    rec.add_argument("--person", type=int, metavar="N", help="start on the N-th nearest person to that point "
                                                             "(0: the nearest, the default)")
    p.add_argument("--observation-cache", metavar="DIR",
                   help="keep each frame's observation (edge and foreground maps) under DIR and reuse it "
                        "in later runs on the same frames with the same observation options")
    p.add_argument("--export", metavar="FORMATS", type=_export_formats,
                   help="at the end, export the run (python -m torchtrack.export): a comma list of "
                        "trc,c3d,bvh,json,csv or all, into OUT/export")
    p.add_argument("--overlay-video", choices=("on", "off"), default="on",
                   help="at the end, write OUT/overlay.mp4 (every tracked frame, all views, the model "
                        "drawn; default on); OUT/viewer.html (a 3D viewer of the motion) is always written")
    return p


def _export_formats(text: str) -> tuple[str, ...]:
    from torchtrack.export import parse_formats
    try:
        return parse_formats(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def resolve_config(args) -> RunConfig:
    cfg = load_config(args.config, args.set)
    flags = {}
    if args.data is not None:
        flags["data"] = args.data
    if args.algo is not None:
        if args.algo.lower() not in ALGOS:
            raise ConfigError(f"unknown --algo {args.algo!r}; valid: {list(ALGOS)}")
        flags["algo"] = args.algo.lower()
    if args.frames is not None:
        flags["frames"] = args.frames
    if args.out is not None:
        flags["out"] = args.out
    tracker = {}
    if args.init is not None:
        tracker["init"] = args.init
    if args.seed is not None:
        tracker["seed"] = args.seed
    if args.near is not None:
        try:
            tracker["person_near"] = [float(v) for v in args.near.split(",")]
        except ValueError:
            raise ConfigError(f"--near: expected X,Y,Z in mm, got {args.near!r}") from None
        if len(tracker["person_near"]) != 3:
            raise ConfigError(f"--near: expected X,Y,Z in mm, got {args.near!r}")
    if args.person is not None:
        if args.person < 0:
            raise ConfigError(f"--person: expected 0 (the nearest person) or more, got {args.person}")
        tracker["person"] = args.person
    if tracker:
        flags["tracker"] = tracker
    recording = {k: getattr(args, k) for k in ("videos", "calibration", "scale", "masks", "shape", "height", "fps")
                 if getattr(args, k) is not None}
    if recording:
        if args.data is not None and args.videos is not None:
            raise ConfigError("give either --data SEQUENCE or --videos DIR --calibration FILE, not both")
        flags["recording"] = recording
    cfg = merge(cfg, flags)
    if cfg.recording.videos is not None:
        cfg = recording_defaults(cfg)
    if cfg.data is None and cfg.recording.videos is None and args.init is None:
        # the demo's own start (demo.init), unless a config or --set chose tracker.init
        if cfg.tracker.init == RunConfig().tracker.init and cfg.tracker.init != cfg.demo.init:
            print(f"demo: starting from its rendered pose (demo.init={cfg.demo.init}; --init auto to "
                  f"initialise itself)", file=sys.stderr)
            cfg = merge(cfg, {"tracker": {"init": cfg.demo.init}})
    if cfg.algo not in ALGOS:
        raise ConfigError(f"unknown algo {cfg.algo!r}; valid: {list(ALGOS)}")
    cfg = replace(cfg, optim=optimiser_defaults(cfg.algo, cfg.optim))   # HPSO_TRACKING's schedule, recorded
    if cfg.dtype not in ("float32", "float64"):
        raise ConfigError(f"dtype must be float32 or float64, got {cfg.dtype!r}")
    parse_frames(cfg.frames)
    return cfg


def demo_sequence(cfg: RunConfig, device, progress: bool = True) -> Path:
    """Render (once, cached) the demo's synthetic sequence and return its folder."""
    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic.pipeline import synthesize

    d = cfg.demo
    key = f"{d.motion.replace(':', '_').replace('/', '_')}_{d.frames}f_{d.views}v_{d.size[0]}x{d.size[1]}_s{d.seed}"
    folder = Path(d.cache).expanduser() / key
    done = folder / "sequence.yaml"
    if done.exists():
        import yaml
        meta = yaml.safe_load(done.read_text()) or {}
        if meta.get("complete") and meta.get("num_frames") == d.frames:
            return folder
    motion = load_motion(d.motion)
    motion = motion[: d.frames]
    print(f"demo: rendering {d.frames} frames of {d.motion} into {folder}", file=sys.stderr)
    synthesize(motion, folder, views=d.views, size=tuple(d.size), seed=d.seed, overwrite=True,
               progress=progress, source=d.motion)
    return folder


def main(argv=None) -> int:
    """The command line; returns the exit code (see the module docstring)."""
    from torchtrack.cli import guarded

    args = build_parser().parse_args(argv)
    return guarded(lambda: _main(args), "python -m torchtrack.run")


def _main(args) -> int:
    from torchtrack.track.results import RunLock, prepare_run_folder

    cfg = resolve_config(args)
    set_threads(args.threads)
    device = pick_device(args.device)
    if cfg.data is None and cfg.recording.videos is None:     # the demo: rendered here, once
        cfg = merge(cfg, {"data": str(demo_sequence(cfg, device, progress=not args.quiet))})
    with RunLock(prepare_run_folder(cfg.out)):
        summary = run(cfg, device, resume=args.resume, progress=not args.quiet,
                      observations=args.observation_cache)
        if args.export:
            from torchtrack.export import export_run
            export_run(cfg.out, args.export)
        from torchtrack.vis import write_run_views
        write_run_views(cfg.out, video=args.overlay_video == "on")
    err = summary.get("mean_error_mm")
    line = f"{summary['frames']} frames ({summary['lost_frames']} lost), {summary['seconds_per_frame']:.2f} s/frame"
    if err is not None:
        line += f", mean joint error {err:.1f} mm (std {summary['std_error_mm']:.1f})"
    elif summary.get("mean_overlap") is not None:
        line += f", mean overlap {summary['mean_overlap']:.3f}"
    else:
        line += ": the person was never found (every frame lost)"
    print(line)
    print(f"results in {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
