"""From the run folders' metrics to every number of the report (``results.json``)."""
from __future__ import annotations

import math

import numpy as np

from .constants import (AUTO_INIT_THRESHOLD_MM, NOMINAL_EVALUATIONS, PAPER_HPSO_SECONDS, PAPER_JOINT_ERROR_MM,
                        PAPER_OVERLAP, RECOVERY_TOLERANCE_MM)
from .data import SweepData
from .specs import PaperConfig, RunSpec, budget, rate_label


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and not math.isnan(x)], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def _paper_motion(motion: str) -> str | None:
    """The paper's motion a name stands for (``kick_60hz_...`` -> ``kick``)."""
    for key in PAPER_OVERLAP:
        if motion == key or motion.startswith(key + "_") or motion.startswith(key + "-"):
            return key
    return None


def _run_entry(spec: RunSpec, metrics: dict, hz: int) -> dict:
    frames = metrics["frames"]
    return {
        "kind": spec.kind, "motion": spec.motion, "rate_hz": hz, "step": spec.step, "algo": spec.algo,
        "setup": spec.setup, "trial": spec.trial, "start": spec.start, "summary": metrics["summary"],
        "index": [f["index"] for f in frames],
        "error_mm": [f.get("error_mm") for f in frames],
        "overlap": [f.get("overlap") for f in frames],
        "cost": [f.get("cost") for f in frames],
        "seconds": [f.get("seconds") for f in frames],
        "observe_seconds": [f.get("observe_seconds") or 0.0 for f in frames],
        "evaluations": [f.get("evaluations") for f in frames],
    }


def oracle_floor(data: SweepData, motion: str, step: int, frames: int) -> float | None:
    """Mean oracle residual (mm) over the tracked frames after the first, at ``step``."""
    res = data.oracle.get(motion)
    if res is None:
        return None
    idx = np.arange(step, step * frames, step)
    idx = idx[idx < res.shape[0]]
    return float(res[idx].mean()) if idx.size else float(res[:1].mean())


def build_results(pc: PaperConfig, data: SweepData, specs: list[RunSpec], metrics: dict[str, dict],
                  meta: dict) -> dict:
    """Every number of the sweep: the tables, the experiments and each run's per-frame series.

    Errors and overlaps pool every tracked frame after the first (which is the given start pose)
    over the trials: mean +- std over frames and trials, as in the paper.
    """
    runs = {}
    for s in specs:
        m = metrics.get(s.name)
        if m is not None:
            runs[s.name] = _run_entry(s, m, rate_label(data.fps[s.motion], s.step))
    track = {n: r for n, r in runs.items() if r["kind"] == "track"}

    def series(motion, hz, algo, setup, key):
        use_setup = setup if setup == "A" or algo != "hpso" or "A" not in pc.setups else "A"
        vals = []
        for r in track.values():
            if (r["motion"], r["rate_hz"], r["algo"], r["setup"]) == (motion, hz, algo, use_setup):
                vals += [v for i, v in zip(r["index"], r[key]) if i > 0] or r[key]
        return vals

    motions = {}
    for motion in data.sequences:
        motions[motion] = {"sequence": data.sequences[motion], "fps": data.fps[motion],
                           "frames": data.lengths[motion],
                           "oracle_mm": {str(rate_label(data.fps[motion], st)): oracle_floor(data, motion, st, pc.frames)
                                         for st in pc.steps}}
    # Table 3: budgets, evaluations and seconds a frame measured here.
    table3 = []
    for setup in pc.setups:
        for algo in pc.algorithms:
            use = "A" if algo == "hpso" and "A" in pc.setups else setup
            rs = [r for r in track.values() if r["algo"] == algo and r["setup"] == use]
            table3.append({
                "setup": setup, "algo": algo, "nominal_evaluations": NOMINAL_EVALUATIONS[(setup, algo)],
                "budget": budget(setup, algo, pc.budget_scale, pc.hpso_passes),
                "evaluations_per_frame": _stats([r["summary"].get("evaluations_per_frame") for r in rs])["mean"],
                "seconds_per_frame": _stats([r["summary"].get("seconds_per_frame") for r in rs])["mean"],
                "search_seconds_per_frame": _stats([
                    s - o for r in rs for i, s, o in zip(r["index"], r["seconds"], r["observe_seconds"])
                    if i > 0 and s is not None])["mean"],
                "paper_seconds_per_frame": PAPER_HPSO_SECONDS if algo == "hpso" else None,
                "runs": len(rs)})
    # Table 4: joint error by rate, with the oracle floor and the paper's numbers.
    table4 = []
    for motion in data.sequences:
        for st in pc.steps:
            hz = rate_label(data.fps[motion], st)
            for setup in pc.setups:
                for algo in pc.algorithms:
                    s = _stats(series(motion, hz, algo, setup, "error_mm"))
                    paper = PAPER_JOINT_ERROR_MM.get(hz, {}).get(algo)
                    table4.append({"motion": motion, "rate_hz": hz, "setup": setup, "algo": algo, **s,
                                   "oracle_mm": motions[motion]["oracle_mm"][str(hz)],
                                   "paper_mean": paper[0] if paper else None, "paper_std": paper[1] if paper else None})
    # Table 5: overlap O_n at the sequence's rate, Setup A (or the first setup).
    setup5 = "A" if "A" in pc.setups else pc.setups[0]
    table5 = []
    for motion in data.sequences:
        hz = rate_label(data.fps[motion], pc.steps[0])
        pm = _paper_motion(motion)
        for algo in pc.algorithms:
            s = _stats(series(motion, hz, algo, setup5, "overlap"))
            err = _stats(series(motion, hz, algo, setup5, "error_mm"))
            table5.append({"motion": motion, "rate_hz": hz, "setup": setup5, "algo": algo, **s,
                           "error_mm": err["mean"], "oracle_mm": motions[motion]["oracle_mm"][str(hz)],
                           "paper": PAPER_OVERLAP[pm][algo] if pm else None})
    # Recovery.
    recovery = []
    for s in specs:
        if s.kind != "recovery" or s.name not in runs or s.reference not in runs:
            continue
        rec, ref = runs[s.name], runs[s.reference]
        k = rec["summary"].get("perturb_frame", s.perturb_frame)
        ref_err = dict(zip(ref["index"], ref["error_mm"]))
        gaps = [(i, None if e is None or ref_err.get(i) is None else abs(e - ref_err[i]))
                for i, e in zip(rec["index"], rec["error_mm"]) if i > k]
        back = next((i - k for i, g in gaps if g is not None and g <= RECOVERY_TOLERANCE_MM), None)
        recovery.append({"motion": s.motion, "algo": s.algo, "setup": s.setup, "limb": s.perturb_limb,
                         "perturb_frame": k, "offset_mm": s.perturb_mm,
                         "displacement_mm": rec["summary"].get("displacement_mm"),
                         "thrown_error_mm": rec["summary"].get("thrown_error_mm"),
                         "first_gap_mm": gaps[0][1] if gaps else None,
                         "frames_to_recover": back, "frames_after": len(gaps),
                         "run": s.name, "reference": s.reference})
    # Automatic initialisation.
    auto = [runs[s.name] for s in specs if s.kind == "autoinit" and s.name in runs]
    pairs = [(r["motion"], r["error_mm"][0]) for r in auto if r["error_mm"] and r["error_mm"][0] is not None]
    errors = [e for _, e in pairs]
    autoinit = {"threshold_mm": AUTO_INIT_THRESHOLD_MM, "runs": len(auto),
                "errors_mm": errors,
                "cases": [{"motion": r["motion"], "start": r["start"], "seed": r["trial"],
                           "error_mm": r["error_mm"][0] if r["error_mm"] else None,
                           "seconds": r["seconds"][0] if r["seconds"] else None,
                           "evaluations": r["evaluations"][0] if r["evaluations"] else None} for r in auto],
                "share_found": (float(np.mean([e <= AUTO_INIT_THRESHOLD_MM for e in errors])) if errors else None),
                "percentiles_mm": ({str(p): float(np.percentile(errors, p)) for p in (0, 25, 50, 75, 100)}
                                   if errors else None),
                "by_motion": {m: _stats([e for mm, e in pairs if mm == m])
                              for m in data.sequences}}
    return {"meta": meta, "notes": list(data.notes), "motions": motions, "table3": table3, "table4": table4,
            "table5": table5, "recovery": recovery, "autoinit": autoinit, "runs": runs}
