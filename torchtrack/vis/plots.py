"""Figures of a run: per-joint error over time."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch


def plot_joint_errors(path: str | Path, frames, errors: torch.Tensor, joints, title: str = "") -> Path:
    """Per-joint error over time (one line a joint, the per-frame mean in black), as a PNG.

    Args:
        path: the PNG to write.
        frames: F source frame numbers (the x axis, integer ticks).
        errors: [F, J] mm, NaN where a joint is missing (a gap in its line).
        joints: J joint names (the legend).
        title: the figure's title.
    Returns:
        The path written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    errors = torch.as_tensor(errors, dtype=torch.float64).numpy()
    frames = np.asarray(list(frames))
    if errors.shape != (len(frames), len(joints)):
        raise ValueError(f"plot_joint_errors: expected errors [{len(frames)}, {len(joints)}], "
                         f"got {list(errors.shape)}")
    fig, ax = plt.subplots(figsize=(8, 3.6))
    cmap = plt.get_cmap("tab20")
    for j, name in enumerate(joints):
        ax.plot(frames, errors[:, j], lw=1.0, color=cmap(j % 20), label=name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)         # a frame with no joint present
        mean = np.nanmean(errors, axis=1)
    ax.plot(frames, mean, lw=2.0, color="black", label="mean")
    ax.set_xlabel("frame")
    ax.set_ylabel("joint error (mm)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save_search_progress(trace: list[dict], out: str | Path) -> Path:
    """The first-frame search's progress: ``out/init.json`` (the stages as given) and
    ``out/init.png`` (the best cost after each stage against the evaluations spent so far).

    Args:
        trace: one dict a stage: ``stage`` (name), ``best_cost``, ``hypotheses``, ``evaluations``
            (cumulative), as :attr:`torchtrack.track.Tracker.init_trace` records them.
        out: the run folder.
    Returns:
        the path of the figure.
    """
    import json

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "init.json.tmp"
    tmp.write_text(json.dumps(trace, indent=1))
    tmp.replace(out / "init.json")
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    runs, stages = [], []          # with restarts, a row holding a "pose" closes each run's stages
    for row in trace:
        if "pose" in row:
            runs.append((stages, row))
            stages = []
        else:
            stages.append(row)
    if stages or not runs:
        runs.append((stages, None))
    for number, (stages, result) in enumerate(runs, start=1):
        line, = ax.plot([row["evaluations"] for row in stages], [row["best_cost"] for row in stages], marker="o",
                        label=f"search {number}" if len(runs) > 1 else None)
        for row in stages:
            ax.annotate(f"{row['stage']} ({row['hypotheses']})", (row["evaluations"], row["best_cost"]),
                        textcoords="offset points", xytext=(4, 4), fontsize=7)
        if result is not None:
            ax.plot([result["evaluations"]], [result["best_cost"]], marker="*", markersize=12, color=line.get_color())
    if len(runs) > 1:
        ax.legend(fontsize=7, title="the cheapest run's pose is kept (stars: each run's result)",
                  title_fontsize=7)
    ax.set_xlabel("likelihood evaluations spent")
    ax.set_ylabel("best cost (lower is better)")
    ax.set_title("first-frame search (--init auto)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "init.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
