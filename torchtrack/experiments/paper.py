"""The paper sweep: prepare the data, run every single run (cached), gather, report."""
from __future__ import annotations

import sys
import time
from pathlib import Path

import torch

from .analysis import build_results
from .data import prepare_data
from .execute import (barrier, distributed, execute_all, finish_distributed, gather_metrics, observation_seconds,
                      run_status)
from .report import write_report
from .specs import PaperConfig, plan_runs
from .truth import truth_check


def run_paper(pc: PaperConfig, device: torch.device, workers: int = 1, threads: int | None = None,
              progress: bool = True) -> dict | None:
    """Run the sweep ``pc``; returns the results (rank 0) or None (other torchrun ranks).

    Under ``torchrun`` (WORLD_SIZE > 1) rank r runs the planned runs r, r + W, ...; rank 0 renders
    the data first (the others then find it cached on a shared disk, or render their own copy),
    gathers every rank's metrics and writes the report.
    """
    t0 = time.perf_counter()
    threads = torch.get_num_threads() if threads is None else int(threads)
    torch.set_num_threads(max(1, threads))
    rank, world = distributed()
    log = sys.stderr if progress and rank == 0 else None
    if rank == 0:
        data = prepare_data(pc, progress=progress)
    barrier(world)
    if rank != 0:
        data = prepare_data(pc, progress=False)
    specs = plan_runs(pc, data.sequences, data.fps, data.lengths)
    cached = sum(run_status(s) == "done" for s in specs) if rank == 0 else 0
    mine = specs[rank::world]
    execute_all(mine, device, workers=workers, threads=threads, log=log if world == 1 else
                (sys.stderr if progress else None))
    metrics = gather_metrics(mine, world)
    results = None
    if rank == 0:
        meta = {"quick": pc.quick, "budget_scale": pc.budget_scale, "trials": pc.trials, "frames": pc.frames,
                "views": pc.views, "size": list(pc.size), "motions": list(data.sequences),
                "sequences": list(pc.sequences), "steps": list(pc.steps), "setups": list(pc.setups),
                "algorithms": list(pc.algorithms), "settings": list(pc.settings), "device": str(device),
                "threads": threads, "workers": workers, "world_size": world, "runs": len(specs),
                "observation_seconds_per_frame": observation_seconds(specs),
                "cached_runs": cached,
                "run_seconds": sum(float(m["summary"].get("wall_seconds") or 0.0) for m in metrics.values() if m),
                "wall_seconds": time.perf_counter() - t0}
        results = build_results(pc, data, specs, metrics, meta)
        results["truth"] = truth_check(pc, data, specs, results["runs"])
        paths = write_report(results, Path(pc.out))
        if progress:
            print(f"report: {paths['md']} ({paths['html'].name}, {paths['json'].name}); "
                  f"{meta['wall_seconds']:.0f} s", file=sys.stderr)
    finish_distributed(world)
    return results
