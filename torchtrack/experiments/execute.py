"""Running the sweep's single runs: cached, resumable, in N processes or across torchrun ranks."""
from __future__ import annotations

import json
import os
import sys
import time
from datetime import timedelta

import torch
import yaml

from torchtrack.config import to_dict
from torchtrack.eval.metrics import joint_error

from .specs import RunSpec


def resolved_config(spec: RunSpec) -> dict:
    """The plain dict a run folder's ``config.yaml`` holds for ``spec`` (as ``run`` writes it)."""
    d = to_dict(spec.cfg)
    d["data"] = spec.cfg.data
    if spec.kind == "recovery":
        d["recovery"] = {"frame": spec.perturb_frame, "limb": spec.perturb_limb, "offset_mm": spec.perturb_mm}
    return yaml.safe_load(yaml.safe_dump(d, sort_keys=False))


def run_status(spec: RunSpec) -> str:
    """``done`` (metrics.json of the same configuration), ``partial`` (resumable) or ``new``."""
    out = spec.out
    cfg_path = out / "config.yaml"
    if not cfg_path.exists():
        return "new"
    try:
        same = yaml.safe_load(cfg_path.read_text()) == resolved_config(spec)
    except yaml.YAMLError:
        same = False
    if not same:
        return "new"
    if (out / "metrics.json").exists():
        return "done"
    if spec.kind != "recovery" and (out / "frames.jsonl").exists() and (out / "checkpoint.pt").exists():
        try:        # resumable only where the checkpoint is of the last written frame
            lines = [ln for ln in (out / "frames.jsonl").read_text().splitlines() if ln.strip()]
            last = json.loads(lines[-1])["index"]
            ck = torch.load(out / "checkpoint.pt", weights_only=False)
            return "partial" if ck["index"] == last else "new"
        except (IndexError, KeyError, ValueError, OSError, RuntimeError):
            return "new"
    return "new"


def load_metrics(spec: RunSpec) -> dict | None:
    path = spec.out / "metrics.json"
    return json.loads(path.read_text()) if path.exists() else None


def _recovery(spec: RunSpec, device: torch.device) -> dict:
    """Track with the limb thrown off after frame ``spec.perturb_frame`` (the filters' clouds too)."""
    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.data import load_sequence
    from torchtrack.track.api import make_optimiser_for, parse_frames
    from torchtrack.track import Tracker
    from torchtrack.track.results import RunWriter

    from .perturb import shift_state, throw_limb

    cfg = spec.cfg
    dtype = getattr(torch, cfg.dtype)
    sequence = load_sequence(cfg.data)[parse_frames(cfg.frames)]
    shape = sequence.body_shape if sequence.body_shape is not None else BodyShape.default()
    model = BodyModel(shape).to(device=device, dtype=dtype)
    tracker = Tracker(model, sequence.cameras, make_optimiser_for(cfg, sequence, dtype), config=cfg.tracker,
                      likelihood=cfg.likelihood, observe_config=cfg.observe, motion_std=sequence.pose_std,
                      observations=spec.observations or None)
    writer = RunWriter(cfg.out, resolved_config(spec))

    class Capture:
        carry = None

        @property
        def previous(self):       # the frames a resumed run had written (Tracker.track reads them)
            return writer.previous

        def write(self, result, carry):
            writer.write(result, carry)
            Capture.carry = carry

    k = min(spec.perturb_frame, len(sequence) - 2)
    t0 = time.perf_counter()
    first = tracker.track(sequence, range(k + 1), writer=Capture())
    pose, state = Capture.carry
    thrown = throw_limb(model, pose, spec.perturb_limb, spec.perturb_mm, tracker.bounds.lower, tracker.bounds.upper)
    gt = sequence.ground_truth
    thrown_error = None
    if gt is not None:
        with torch.no_grad():
            j = model(thrown.pose[None]).joints[0].cpu().double()
        thrown_error = float(joint_error(j, gt[k].double())[0])
    rest = tracker.track(sequence, range(k + 1, len(sequence)), writer=Capture(),
                         start_state=(thrown.pose, shift_state(state, thrown.delta)))
    extra = {"algo": cfg.algo, "device": str(device), "wall_seconds": time.perf_counter() - t0, "data": cfg.data,
             "perturb_frame": k, "perturb_limb": spec.perturb_limb, "perturb_mm": spec.perturb_mm,
             "displacement_mm": thrown.displacement_mm, "thrown_error_mm": thrown_error}
    return writer.finish(first + rest, extra=extra)


def execute(spec: RunSpec, device: torch.device) -> tuple[str, dict]:
    """Run ``spec`` unless its folder already holds it (resuming a partial run)."""
    from torchtrack.track.api import run

    status = run_status(spec)
    if status == "done":
        return spec.name, load_metrics(spec)["summary"]
    if spec.kind == "recovery":
        summary = _recovery(spec, device)
    else:
        summary = run(spec.cfg, device, resume=status == "partial", progress=False,
                      observations=spec.observations or None)
    return spec.name, summary


# ---------------------------------------------------------------------- shared observations
def _stores(specs: list[RunSpec]) -> list[tuple]:
    """The observation stores ``specs`` read, as ``(store, data, observe options, dtype, source frame
    numbers read)``, one per (store root, sequence, options, dtype)."""
    from torchtrack.data import load_sequence
    from torchtrack.observe import ObservationStore
    from torchtrack.track.api import parse_frames

    wanted: dict[tuple, tuple] = {}
    for spec in specs:
        if not spec.observations:
            continue
        cfg = spec.cfg
        key = (spec.observations, cfg.data, repr(cfg.observe), cfg.dtype)
        sequence = load_sequence(cfg.data)
        if key not in wanted:
            store = ObservationStore.for_sequence(spec.observations, sequence, cfg.observe, getattr(torch, cfg.dtype))
            wanted[key] = (store, cfg.data, cfg.observe, cfg.dtype, set())
        wanted[key][4].update(sequence[parse_frames(cfg.frames)].frame_numbers)
    return list(wanted.values())


def observation_jobs(specs: list[RunSpec], chunks: int = 1) -> list[tuple]:
    """The observations ``specs`` will read from their stores and that are not stored yet, as
    jobs ``(store root, data, frame numbers, observe options, dtype)``: one sequence's missing
    frames split into up to ``chunks`` parts (each part fits the background model once)."""
    jobs = []
    for store, data, options, dtype, numbers in _stores(specs):
        todo = sorted(n for n in numbers if n not in store)
        size = max(10, -(-len(todo) // max(1, chunks)))
        jobs += [(str(store.folder.parent), data, tuple(todo[i:i + size]), options, dtype)
                 for i in range(0, len(todo), size)]
    return jobs


def observation_seconds(specs: list[RunSpec]) -> float | None:
    """Mean wall time it took to compute the stored observations ``specs`` read (None: none stored
    with a time)."""
    seconds = [store.seconds(n) for store, *_, numbers in _stores(specs) for n in sorted(numbers)]
    seconds = [float(x) for x in seconds if x is not None]
    return sum(seconds) / len(seconds) if seconds else None


def store_observations(job) -> tuple[str, int, float]:
    """Compute and store one job of :func:`observation_jobs`; returns (data, frames, seconds)."""
    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.data import load_sequence
    from torchtrack.track import Tracker

    root, data, numbers, options, dtype = job
    t0 = time.perf_counter()
    sequence = load_sequence(data)
    shape = sequence.body_shape if sequence.body_shape is not None else BodyShape.default()
    model = BodyModel(shape).to(dtype=getattr(torch, dtype))
    tracker = Tracker(model, sequence.cameras, None, observe_config=options, observations=root)
    index = {n: t for t, n in enumerate(sequence.frame_numbers)}
    done = tracker.store_observations(sequence, [index[n] for n in numbers])
    return data, done, time.perf_counter() - t0


def _worker_init(threads: int) -> None:
    torch.set_num_threads(max(1, threads))


def _worker(job):
    spec, device = job
    return execute(spec, torch.device(device))


def _prepare(pending: list[RunSpec], workers: int, threads: int, log) -> None:
    """Compute the observations the pending runs share, before the runs (in ``workers`` processes)."""
    jobs = observation_jobs(pending, chunks=workers)
    if not jobs:
        return
    frames = sum(len(j[2]) for j in jobs)
    t0 = time.perf_counter()
    if log is not None:
        print(f"observing {frames} frames once for all runs ({len(jobs)} jobs)", file=log, flush=True)
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            store_observations(job)
    else:
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_worker_init,
                                          initargs=(max(1, threads // workers),)) as pool:
            list(pool.imap_unordered(store_observations, jobs))
    if log is not None:
        print(f"observed {frames} frames in {time.perf_counter() - t0:.0f} s", file=log, flush=True)


def _line(i: int, n: int, name: str, summary: dict) -> str:
    err = summary.get("mean_error_mm")
    what = f"{err:.1f} mm" if err is not None else f"O_n {summary.get('mean_overlap') or float('nan'):.3f}"
    return f"[{i}/{n}] {name}: {summary['frames']} frames, {what}, {summary['seconds_per_frame']:.2f} s/frame"


def execute_all(specs: list[RunSpec], device: torch.device, workers: int = 1, threads: int | None = None,
                log=sys.stderr) -> dict[str, dict]:
    """Run every pending spec (``workers`` spawned processes); returns name -> summary of all."""
    threads = torch.get_num_threads() if threads is None else threads
    pending = [s for s in specs if run_status(s) != "done"]
    summaries = {s.name: load_metrics(s)["summary"] for s in specs if run_status(s) == "done"}
    if log is not None:
        print(f"{len(specs)} runs: {len(summaries)} cached, {len(pending)} to do"
              + (f" in {workers} processes" if workers > 1 and pending else ""), file=log, flush=True)
    _prepare(pending, workers, threads, log)
    if workers <= 1 or len(pending) <= 1:
        for i, spec in enumerate(pending, 1):
            name, summary = execute(spec, device)
            summaries[name] = summary
            if log is not None:
                print(_line(i, len(pending), name, summary), file=log, flush=True)
        return summaries
    import multiprocessing as mp
    ctx = mp.get_context("spawn")
    with ctx.Pool(min(workers, len(pending)), initializer=_worker_init,
                  initargs=(max(1, threads // workers),)) as pool:
        for i, (name, summary) in enumerate(pool.imap_unordered(_worker, [(s, str(device)) for s in pending]), 1):
            summaries[name] = summary
            if log is not None:
                print(_line(i, len(pending), name, summary), file=log, flush=True)
    return summaries


# ---------------------------------------------------------------------- torchrun
def distributed() -> tuple[int, int]:
    """``(rank, world_size)``; joins the torchrun process group (gloo) where WORLD_SIZE > 1."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    import torch.distributed as dist
    if not dist.is_initialized():
        backend = os.environ.get("TORCHTRACK_DIST_BACKEND", "gloo")
        dist.init_process_group(backend, timeout=timedelta(hours=24))
    return dist.get_rank(), dist.get_world_size()


def barrier(world: int) -> None:
    if world > 1:
        import torch.distributed as dist
        dist.barrier()


def gather_metrics(specs: list[RunSpec], world: int) -> dict[str, dict]:
    """name -> metrics.json content of ``specs`` (this rank's), gathered from every rank."""
    mine = {s.name: load_metrics(s) for s in specs}
    if world <= 1:
        return mine
    import torch.distributed as dist
    every = [None] * world
    dist.all_gather_object(every, mine)
    merged = {}
    for part in every:
        merged.update({k: v for k, v in part.items() if v is not None})
    return merged


def finish_distributed(world: int) -> None:
    if world > 1:
        import torch.distributed as dist
        dist.barrier()
        dist.destroy_process_group()
