"""Seconds per tracked frame of the paper's setups on a synthetic 4-view sequence (name=value lines).

Usage:
    python scripts/bench_tracking.py [--data SEQ] [--cache DIR] [--tracked 3] [--size 640x480]
        [--threads 2] [--devices cpu,cuda] [--setups hpso_sequential,hpso_two_pass,hpso_parallel,apf_a,pf_a]
        [--bidirectional-weight W] [--descent-steps N] [--compile]

Without ``--data`` the first ``1 + tracked`` frames of ``builtin:walk`` are rendered once
(4 views, ``--size``, 5 empty-scene plates) into ``--cache`` and reused. Each setup is read from
its preset in ``configs/`` and tracks frames 0..tracked with ``init="given"``: frame 0 only
takes the given pose, the timed frames are the ones after it. The per-frame gradient polish
(``tracker.descent_steps``) is off unless ``--descent-steps`` is given, so the figures are the
paper's setups' searches. Per setup and device:

First lines: ``date``, ``machine`` (CPU model from /proc/cpuinfo), ``cpus``, ``threads``,
``torch``, ``load_1min`` (the host's load average), ``likelihood_backend`` (PoseCost's, on the
CPU) and ``simd`` (the operator's sums). Per setup and device:

- ``{dev}_{setup}_s_per_frame``: wall seconds of a tracked frame (observation + search + the
  estimate's terms), ``..._cpu_s_per_frame`` the same in process CPU time (all threads
  together: robust to a loaded host; CPU only);
- ``..._observe_s``, ``..._search_s``: the observation and the optimiser's ``run``;
- ``..._cost_s``, ``..._cost_calls``: time inside cost calls during the search and their number;
  ``..._cost_cpu_s``: the same in process CPU time (CPU only);
- ``..._cost_share``: cost / search time; ``..._overhead_s``: search - cost (the optimiser's
  own work: sampling, velocity updates, resampling, bookkeeping);
- ``..._evaluations``, ``..._error_mm``: cost rows evaluated and mean joint error per frame;
- ``..._evals_per_cpu_s``: evaluations per process CPU second of the whole frame, and
  ``..._cost_evals_per_cpu_s`` per CPU second inside the cost calls (CPU only).

Also per device: ``{dev}_cost_call_n{N}_ms``, the median wall time of one PoseCost call of
N rows near the true pose on frame 1 (N = 1, 10 and 1440; ``..._min_ms`` the fastest of the
repeats: on a loaded host the median mostly measures thread contention), on the CPU
``..._cpu_ms`` its median process CPU time and ``..._evals_per_cpu_s``, and
``{dev}_observe_ms``.
"""
from __future__ import annotations

import argparse
from dataclasses import replace
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench_likelihood import machine_lines  # noqa: E402  (scripts/, this script's folder)
from torchtrack.body import BodyModel, BodyShape  # noqa: E402
from torchtrack.config import load_config  # noqa: E402
from torchtrack.data import load_sequence  # noqa: E402
from torchtrack.observe import ObserveSettings  # noqa: E402
from torchtrack.track.api import make_optimiser_for  # noqa: E402
from torchtrack.track.tracker import LikelihoodConfig, Tracker, TrackerConfig  # noqa: E402

SETUPS = {   # name -> preset
    "hpso_sequential": "hpso.yaml",
    "hpso_two_pass": "hpso_two_pass.yaml",
    "hpso_parallel": "hpso_parallel.yaml",
    "apf_a": "apf_setup_a.yaml",
    "pf_a": "pf_setup_a.yaml",
}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class Clock:
    """Accumulated wall seconds and call counts of the timed parts of one frame."""

    def __init__(self, device: torch.device):
        self.device = device
        self.reset()

    def reset(self) -> None:
        self.cost_s = self.cost_cpu_s = self.search_s = self.observe_s = 0.0
        self.cost_calls = 0

    def timed(self, fn, *args, **kwargs):
        out, wall, _ = self.timed_cpu(fn, *args, **kwargs)
        return out, wall

    def timed_cpu(self, fn, *args, **kwargs):
        """(fn's result, wall seconds, process CPU seconds)."""
        _sync(self.device)
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(*args, **kwargs)
        _sync(self.device)
        return out, time.perf_counter() - t0, time.process_time() - c0


class TimedCost:
    """A PoseCost whose calls are timed (its other attributes, e.g. ``terms``, pass through)."""

    def __init__(self, cost, clock: Clock):
        self._cost, self._clock = cost, clock

    def __call__(self, particles: torch.Tensor) -> torch.Tensor:
        out, dt, cpu = self._clock.timed_cpu(self._cost, particles)
        self._clock.cost_s += dt
        self._clock.cost_cpu_s += cpu
        self._clock.cost_calls += 1
        return out

    def __getattr__(self, name):
        return getattr(self._cost, name)


class TimedOptimiser:
    """An optimiser whose ``run`` is timed (``budget`` etc. pass through)."""

    def __init__(self, optimiser, clock: Clock):
        self._optimiser, self._clock = optimiser, clock

    def run(self, *args, **kwargs):
        out, dt = self._clock.timed(self._optimiser.run, *args, **kwargs)
        self._clock.search_s += dt
        return out

    def __getattr__(self, name):
        return getattr(self._optimiser, name)


class TimedTracker(Tracker):
    """A Tracker that times its observation, its search and the search's cost calls."""

    clock: Clock

    def observe(self, frame):
        out, dt = self.clock.timed(super().observe, frame)
        self.clock.observe_s += dt
        return out

    def cost(self, observation, **overrides):
        return TimedCost(super().cost(observation, **overrides), self.clock)


def parse_size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def bench_sequence(cache: Path, frames: int, size: tuple[int, int]) -> Path:
    """The first ``frames`` frames of builtin:walk at ``size`` (rendered once into ``cache``)."""
    import yaml

    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic.pipeline import synthesize

    folder = cache.expanduser() / f"walk_{frames}f_4v_{size[0]}x{size[1]}"
    index = folder / "sequence.yaml"
    if index.exists():
        meta = yaml.safe_load(index.read_text()) or {}
        if meta.get("complete") and meta.get("num_frames") == frames:
            return folder
    print(f"# rendering {frames} frames of builtin:walk at {size[0]}x{size[1]} into {folder}",
          file=sys.stderr)
    synthesize(load_motion("builtin:walk")[:frames], folder, views=4, size=size, seed=0,
               background_frames=5, overwrite=True, progress=False, source="builtin:walk")
    return folder


def emit(name: str, value) -> None:
    print(f"{name}={value:.6g}" if isinstance(value, float) else f"{name}={value}", flush=True)


def likelihood_config(compile_geometry: bool, bidirectional_weight: float | None) -> LikelihoodConfig:
    """The tracker's default likelihood, with the geometry compiled and/or the two-way weight set."""
    base = LikelihoodConfig(compile=compile_geometry)
    if bidirectional_weight is None:
        return base
    return replace(base, bidirectional_weight=float(bidirectional_weight))


def bench_device(seq, device: torch.device, dtype: torch.dtype, setups, tracked: int,
                 compile_geometry: bool = False, bidirectional_weight: float | None = None,
                 background_model: str = "mixture", descent_steps: int = 0) -> None:
    dev = device.type + ("_compiled" if compile_geometry else "")
    shape = seq.body_shape if seq.body_shape is not None else BodyShape.default()
    model = BodyModel(shape).to(device=device, dtype=dtype)
    clock = Clock(device)
    tracker = TimedTracker(model, seq.cameras, None, config=TrackerConfig(init="given", descent_steps=descent_steps),
                           likelihood=likelihood_config(compile_geometry, bidirectional_weight),
                           observe_config=ObserveSettings(background_model=background_model))
    tracker.clock = clock
    tracker.fit_background(seq)

    # one observation and single cost calls on frame 1
    observation = tracker.observe(seq[1])
    frame = seq[1]
    c0 = time.process_time()
    _, observe_s = clock.timed(tracker.observe, frame)
    emit(f"{dev}_observe_ms", 1e3 * observe_s)
    if device.type == "cpu":
        emit(f"{dev}_observe_cpu_ms", 1e3 * (time.process_time() - c0))
    cost = Tracker.cost(tracker, observation)
    start = seq.initial_pose.to(device=device, dtype=dtype)
    noise = torch.randn(1440, 31, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    for n in (1, 10, 1440):
        x = start + 0.05 * noise[:n].to(device=device, dtype=dtype)
        cost(x)                                                        # warm-up
        runs = [clock.timed_cpu(cost, x)[1:] for _ in range(5 if n > 10 else 200)]
        times, cpus = [r[0] for r in runs], [r[1] for r in runs]
        emit(f"{dev}_cost_call_n{n}_ms", 1e3 * statistics.median(times))
        emit(f"{dev}_cost_call_n{n}_min_ms", 1e3 * min(times))
        if device.type == "cpu":
            cpu = statistics.median(cpus)
            emit(f"{dev}_cost_call_n{n}_cpu_ms", 1e3 * cpu)
            emit(f"{dev}_cost_call_n{n}_evals_per_cpu_s", n / cpu if cpu > 0 else float("nan"))

    frames = list(range(1 + tracked))
    gt = seq.ground_truth
    for name in setups:
        cfg = load_config([ROOT / "configs" / SETUPS[name]])
        optimiser = make_optimiser_for(cfg, seq, dtype)
        tracker.optimiser = TimedOptimiser(optimiser, clock)
        rows = []
        pose, state = None, None
        for t in frames:
            clock.reset()
            c0 = time.process_time()
            r, state = tracker.track_frame(seq[t], pose, state, t, seq)
            cpu_s = time.process_time() - c0
            pose = r.pose
            if t > 0:
                err = (float((r.joints.cpu().double() - gt[t]).norm(dim=-1).mean())
                       if gt is not None else float("nan"))
                rows.append((r.seconds, cpu_s, clock.observe_s, clock.search_s, clock.cost_s,
                             clock.cost_cpu_s, clock.cost_calls, r.evaluations, err))
        mean = [statistics.fmean(col) for col in zip(*rows)]
        frame_s, cpu_s, obs_s, search_s, cost_s, cost_cpu_s, calls, evals, err = mean
        p = f"{dev}_{name}"
        emit(f"{p}_s_per_frame", frame_s)
        if dev == "cpu":
            emit(f"{p}_cpu_s_per_frame", cpu_s)
        emit(f"{p}_observe_s", obs_s)
        emit(f"{p}_search_s", search_s)
        emit(f"{p}_cost_s", cost_s)
        emit(f"{p}_cost_calls", int(round(calls)))
        emit(f"{p}_cost_share", cost_s / search_s if search_s > 0 else float("nan"))
        emit(f"{p}_overhead_s", search_s - cost_s)
        emit(f"{p}_evaluations", int(round(evals)))
        emit(f"{p}_error_mm", err)
        if dev == "cpu":
            emit(f"{p}_cost_cpu_s", cost_cpu_s)
            emit(f"{p}_evals_per_cpu_s", evals / cpu_s if cpu_s > 0 else float("nan"))
            emit(f"{p}_cost_evals_per_cpu_s", evals / cost_cpu_s if cost_cpu_s > 0 else float("nan"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", help="a sequence folder with an initial pose (default: render)")
    parser.add_argument("--cache", type=Path, default=Path("~/.cache/torchtrack/bench"))
    parser.add_argument("--tracked", type=int, default=3, help="timed frames after the first")
    parser.add_argument("--size", type=parse_size, default=(640, 480), help="WxH of the render")
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--devices", default=None, help="comma list (default: cpu, and cuda if present)")
    parser.add_argument("--setups", default=",".join(SETUPS), help=f"comma list of {list(SETUPS)}")
    parser.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    parser.add_argument("--background-model", default="mixture", choices=["mixture", "median"],
                        help="observe.background_model of the plates")
    parser.add_argument("--bidirectional-weight", type=float, default=None,
                        help="weight of the two-way silhouette term (default: the tracker's, "
                             f"{LikelihoodConfig().bidirectional_weight}; 0: the framework's one-way likelihood)")
    parser.add_argument("--descent-steps", type=int, default=0,
                        help="the per-frame polish's gradient steps (default 0: the paper's searches alone; "
                             f"the tracker's default is {TrackerConfig().descent_steps})")
    parser.add_argument("--compile", action="store_true",
                        help="also time with the likelihood's geometry graph compiled (torch.compile)")
    args = parser.parse_args(argv)
    setups = [s for s in args.setups.split(",") if s]
    unknown = [s for s in setups if s not in SETUPS]
    if unknown:
        parser.error(f"unknown --setups {unknown}; valid: {list(SETUPS)}")
    if args.tracked < 1:
        parser.error("--tracked must be at least 1")
    if args.descent_steps < 0:
        parser.error("--descent-steps must be 0 or more")
    devices = (args.devices.split(",") if args.devices
               else ["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
    torch.set_num_threads(args.threads)
    folder = Path(args.data) if args.data else bench_sequence(args.cache, 1 + args.tracked, args.size)
    seq = load_sequence(folder)
    if len(seq) < 1 + args.tracked:
        parser.error(f"{folder} has {len(seq)} frames, --tracked {args.tracked} needs {1 + args.tracked}")
    if seq.initial_pose is None:
        parser.error(f"{folder} has no initial pose (init='given' needs one)")
    for line in machine_lines(torch.get_num_threads()):
        print(line, flush=True)
    from torchtrack.likelihood import op
    emit("likelihood_backend", "native" if op.available() else "torch")
    if op.available():
        emit("simd", op.simd())
    emit("sequence", str(folder))
    emit("size", f"{seq.image_size[1]}x{seq.image_size[0]}")          # image_size is (H, W)
    emit("views", seq.num_views)
    emit("tracked_frames", args.tracked)
    emit("bidirectional_weight", LikelihoodConfig().bidirectional_weight if args.bidirectional_weight is None
         else args.bidirectional_weight)
    dtype = getattr(torch, args.dtype)
    for name in devices:
        device = torch.device(name)
        if device.type == "cuda":
            emit("cuda_device", torch.cuda.get_device_name(device).replace(" ", "_"))
        bench_device(seq, device, dtype, setups, args.tracked, bidirectional_weight=args.bidirectional_weight,
                     background_model=args.background_model, descent_steps=args.descent_steps)
        if args.compile and device.type == "cpu":
            bench_device(seq, device, dtype, setups, args.tracked, compile_geometry=True,
                         bidirectional_weight=args.bidirectional_weight, descent_steps=args.descent_steps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
