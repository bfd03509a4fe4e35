"""Speed of the likelihood `PoseCost` on a real 4-view 640x480 observation (name=value lines).

Usage: python scripts/bench_likelihood.py [--sizes 10 100 1000 10000] [--threads 2]
       [--modes eager compiled cpp cpp_compiled native] [--dtype float32] [--device cpu|cuda]
       [--bidirectional 0 3] [--synthetic]

The observation is the golden ``brown_layout`` frame (its own masks, through
``torchtrack.observe``), or with ``--synthetic`` the golden synthetic scene (observation.npz).
Particles are the sequence's initial pose perturbed like a tracker's search (0.1 rad, 50 mm).

Lines:
- ``evals_per_s.<device>.<mode>.N<n>``: particles evaluated per second (median call);
- ``ms_per_call.<device>.<mode>.N<n>``: the same as milliseconds per call;
  ``cpu_ms_per_call``: process CPU milliseconds per call (all threads together); with a
  two-way term (``--bidirectional``, weight w > 0) the mode is named ``<mode>.bw<w>``;
- ``stage_ms.<device>.N<n>.<stage>``: per-stage times in eager mode: ``fk`` (forward
  kinematics), ``trapezoids`` (outline corners + projection), ``guard_counts_torch`` (the
  torch path's guard and segment counts, i.e. the rest of sample generation),
  ``sums_torch`` (lookups and sums on the dense grids), ``sums_cpp`` (the C++ kernel: guard,
  counts, lookups and sums), ``geometry_test``, ``native_cost`` (the whole cost in one C++
  call, no two-way term);
- ``compile_s.<device>.<mode>``: first-call (compile) time of the compiled modes;
- ``load_1min``: the host's load average when the run started (timings are only comparable
  inside one run: compare modes as ratios).

Modes: ``eager`` (torch sums, no compile), ``compiled`` (torch sums, compile=True), ``cpp``
(C++ sums, eager geometry), ``cpp_compiled`` (C++ sums, compiled geometry graph), ``native``
(the whole cost in one C++ call: ``backend="native"``, the CPU default).
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from types import SimpleNamespace

import torch

from torchtrack.body import BodyModel
from torchtrack.body.geometry import self_intersecting
from torchtrack.likelihood import PoseCost, native
from torchtrack.likelihood import fused
from torchtrack.likelihood.trapezoids import guard_trapezoids, project_trapezoids

GOLDEN = Path("/work/shared/data/golden/brown_layout")
MODES = {"eager": ("torch", False), "compiled": ("torch", True), "cpp": ("cpp", False),
         "cpp_compiled": ("cpp", True), "native": ("native", False)}


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, device: torch.device, budget: float = 0.5, min_reps: int = 3, cpu: bool = False):
    """Median seconds of ``fn()`` over repeats filling about ``budget`` seconds (after a
    warm-up); with ``cpu`` also the median process CPU seconds (robust to a loaded host when
    one thread is used)."""
    fn()
    _sync(device)
    times: list[float] = []
    cpu_times: list[float] = []
    start = time.perf_counter()
    while len(times) < min_reps or (time.perf_counter() - start < budget and len(times) < 200):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
    if cpu:
        return statistics.median(times), statistics.median(cpu_times)
    return statistics.median(times)


def load_scene(synthetic: bool, device, dtype):
    """(BodyModel, Cameras, observation, initial pose [31]) of the benchmark frame."""
    from torchtrack.data import load_sequence
    from torchtrack.observe import observe

    seq = load_sequence(GOLDEN)
    model = BodyModel(seq.body_shape).to(device=device, dtype=dtype)
    pose = seq.initial_pose.to(device=device, dtype=dtype)
    cams = seq.cameras.to(device=device, dtype=dtype)
    if synthetic:   # the golden synthetic scene: its cameras, shape, maps and true pose
        import numpy as np
        from types import SimpleNamespace

        from torchtrack.body import BodyShape
        from torchtrack.cameras import load_cameras

        root = GOLDEN.parent
        ob = np.load(root / "observation.npz")
        model = BodyModel(BodyShape.from_file(root / "body_shape.txt")).to(device=device, dtype=dtype)
        cams = load_cameras(root / "cal").to(device=device, dtype=dtype)
        pose = torch.tensor(np.load(root / "likelihood.npz")["poses"][60], device=device, dtype=dtype)
        obs = SimpleNamespace(edges=torch.tensor(ob["edges"], device=device, dtype=dtype)[:, None] / 255,
                              foreground=torch.tensor(ob["fg"], device=device, dtype=dtype)[:, None])
    else:
        obs = observe(seq[0].to(device=device, dtype=dtype))
    return model, cams, obs, pose


def particles_around(pose: torch.Tensor, n: int) -> torch.Tensor:
    """[n, 31] the pose perturbed by 0.1 rad / 50 mm (fixed seed)."""
    g = torch.Generator().manual_seed(0)
    std = torch.full((31,), 0.1, dtype=torch.float64)
    std[3:6] = 50.0
    noise = torch.randn(n, 31, generator=g, dtype=torch.float64) * std
    return pose[None] + noise.to(device=pose.device, dtype=pose.dtype)


def stage_times(cost: PoseCost, x: torch.Tensor, device) -> dict[str, float]:
    """Eager per-stage milliseconds of one call on particles ``x`` [N, 31]."""
    H, W = cost.edges.shape[-2:]
    C = cost.cameras
    state = cost.model(x)
    project = lambda: project_trapezoids(state, cost._eyes, C.R, C.t, C.K, C.dist, cost._outline)  # noqa: E731
    raw = project()

    def guard_and_count():
        t = guard_trapezoids(raw, H, W)
        return (t, fused.edge_counts(t, cost.edge_step, cost.min_segments),
                *fused.silhouette_counts(t, cost.silhouette_step, cost.min_segments))

    traps, edge_n, rows, cols = guard_and_count()
    out = {"fk": timed(lambda: cost.model(x), device),
           "trapezoids": timed(project, device),
           "guard_counts_torch": timed(guard_and_count, device),
           "geometry_test": timed(lambda: self_intersecting(state, cost._pairs), device)}
    backend = cost.backend
    cost.backend = "torch"
    out["sums_torch"] = timed(lambda: cost._nearest_terms(traps, edge_n, rows, cols), device)
    if device.type == "cpu" and native.available():      # guard + counts + sums in one pass
        cost.backend = "cpp"
        out["sums_cpp"] = timed(lambda: cost._nearest_terms(raw, None, None, None), device)
    cost.backend = backend
    if device.type == "cpu" and native.available() and x.dtype in (torch.float32, torch.float64):
        whole = PoseCost(cost.model, cost._cameras_given, SimpleNamespace(
            edges=cost.edges[:, None], foreground=cost.foreground[:, None]), backend="native")
        out["native_cost"] = timed(lambda: native.native_cost(whole._native_pack, x), device)
    return {k: 1e3 * v for k, v in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 1000, 10000])
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    parser.add_argument("--device", nargs="+", default=None, help="default: cpu, and cuda when present")
    parser.add_argument("--synthetic", action="store_true", help="a rendered frame instead of the golden one")
    parser.add_argument("--budget", type=float, default=0.5, help="seconds of repeats per measurement")
    parser.add_argument("--bidirectional", type=float, nargs="+", default=[0.0],
                        help="two-way term weights to measure each mode with (0: off)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    devices = args.device or (["cpu"] + (["cuda"] if torch.cuda.is_available() else []))
    print(f"load_1min={os.getloadavg()[0]:.2f}")
    print(f"threads={torch.get_num_threads()}")
    print(f"dtype={args.dtype}")
    print(f"cpp_available={int(native.available())}")
    for dev in devices:
        device = torch.device(dev)
        model, cams, obs, pose = load_scene(args.synthetic, device, dtype)
        for n in args.sizes:
            x = particles_around(pose, n)
            base = PoseCost(model, cams, obs, backend="torch")
            for stage, ms in stage_times(base, x, device).items():
                print(f"stage_ms.{dev}.N{n}.{stage}={ms:.4g}")
        for weight in args.bidirectional:
            for mode in args.modes:
                backend, compile_ = MODES[mode]
                if backend in ("cpp", "native") and (device.type != "cpu" or not native.available()):
                    continue
                name = mode if weight == 0 else f"{mode}.bw{weight:g}"
                cost = PoseCost(model, cams, obs, backend=backend, compile=compile_,
                                bidirectional_weight=weight)
                for n in args.sizes:
                    x = particles_around(pose, n)
                    if compile_:
                        t0 = time.perf_counter()
                        cost(x)
                        _sync(device)
                        print(f"compile_s.{dev}.{name}.N{n}={time.perf_counter() - t0:.3g}")
                    sec, cpu_sec = timed(lambda: cost(x), device, args.budget, cpu=True)
                    print(f"ms_per_call.{dev}.{name}.N{n}={1e3 * sec:.4g}")
                    print(f"cpu_ms_per_call.{dev}.{name}.N{n}={1e3 * cpu_sec:.4g}")
                    print(f"evals_per_s.{dev}.{name}.N{n}={n / sec:.4g}", flush=True)
    print(f"load_1min_end={os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
