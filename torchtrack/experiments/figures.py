"""The report's figures: paper Figure 3 (joint error over the frames), recovery and auto-init."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .constants import AUTO_INIT_THRESHOLD_MM
from .tables import NAMES


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _finish(plt, fig, ax, out: Path, name: str, xlabel: str, ylabel: str, title: str,
            legend_size: int = 8, grid: bool = True) -> str:
    """Label, lay out, write ``out / name`` (100 dpi) and close the figure; returns ``name``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if grid:
        ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(out / name, dpi=100)
    plt.close(fig)
    return name


def _mean_series(runs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices [T] and the error [T] averaged over the runs (trials)."""
    by = {}
    for r in runs:
        for i, e in zip(r["index"], r["error_mm"]):
            if e is not None:
                by.setdefault(i, []).append(e)
    idx = np.array(sorted(by))
    return idx, np.array([np.mean(by[i]) for i in idx])


def figure3(results: dict, out: Path) -> list[str]:
    """One PNG per (motion, rate): the three algorithms' joint error over the frames (Setup A)."""
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    track = [r for r in results["runs"].values() if r["kind"] == "track"]
    setup = "A" if any(r["setup"] == "A" for r in track) else (track[0]["setup"] if track else "A")
    files = []
    for motion, info in results["motions"].items():
        for hz_text, oracle in info["oracle_mm"].items():
            hz = int(hz_text)
            fig, ax = plt.subplots(figsize=(6.4, 3.2))
            plotted = False
            for algo in ("pf", "apf", "hpso"):
                rs = [r for r in track if (r["motion"], r["rate_hz"], r["algo"]) == (motion, hz, algo)
                      and (r["setup"] == setup or algo == "hpso")]
                if not rs:
                    continue
                idx, err = _mean_series(rs)
                ax.plot(idx, err, lw=1.5, label=NAMES[algo])
                plotted = True
            if not plotted:
                plt.close(fig)
                continue
            if oracle is not None:
                ax.axhline(oracle, color="k", ls=":", lw=1, label="oracle floor")
            files.append(_finish(plt, fig, ax, out, f"figure3_{motion}_{hz}hz.png",
                                 f"frame (of the {info['fps']:g} Hz sequence)", "mean joint error (mm)",
                                 f"{motion}, {hz} Hz, Setup {setup}"))
    return files


def recovery_figure(results: dict, out: Path) -> list[str]:
    if not results["recovery"]:
        return []
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    for r in results["recovery"]:
        rec, ref = results["runs"][r["run"]], results["runs"][r["reference"]]
        line, = ax.plot(rec["index"], rec["error_mm"], lw=1.5, label=f"{r['motion']} {NAMES[r['algo']]} thrown")
        ax.plot(ref["index"], ref["error_mm"], lw=1, ls="--", color=line.get_color())
        ax.axvline(r["perturb_frame"] + 0.5, color="grey", lw=0.8)
    return [_finish(plt, fig, ax, out, "recovery.png", "frame", "mean joint error (mm)",
                    "recovery (dashed: undisturbed)", legend_size=7)]


def autoinit_figure(results: dict, out: Path) -> list[str]:
    errors = results["autoinit"]["errors_mm"]
    if not errors:
        return []
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.0))
    ax.hist(errors, bins=min(20, max(5, len(errors))), color="tab:blue", alpha=0.8)
    ax.axvline(AUTO_INIT_THRESHOLD_MM, color="k", ls=":", lw=1, label=f"{AUTO_INIT_THRESHOLD_MM:g} mm")
    return [_finish(plt, fig, ax, out, "autoinit.png", "first-frame mean joint error (mm)", "cases",
                    "automatic initialisation", grid=False)]


def all_figures(results: dict, out: Path) -> list[str]:
    """Writes every figure into ``out``; returns their file names."""
    out.mkdir(parents=True, exist_ok=True)
    return figure3(results, out) + recovery_figure(results, out) + autoinit_figure(results, out)
