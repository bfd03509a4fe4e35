"""The shadow test against the true masks of rendered sequences, with and without the floor check.

    python scripts/bench_shadows.py ~/.cache/torchtrack/wide/dm_walk_30hz ~/.cache/torchtrack/wide/cmu_walk_30hz

For every 5th frame of each sequence (empty-scene plates and ``ground_truth/masks`` needed: the
sequences of ``scripts/make_benchmark.py``) and every view: recall and precision of the per-pixel
foreground (before the clean-up) against the true mask, and the recall of the true mask's thin
parts (what a 9 x 9 opening removes: forearms, hands, lower legs), for the mixture model's
shadow test alone, with the multi-view floor check (:mod:`torchtrack.observe.shadows`), and
with no shadow test; then the IoU of the cleaned-up foreground and the check's time per frame.
Prints one Markdown table.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchtrack.data import load_sequence  # noqa: E402
from torchtrack.observe import BackgroundModel, ObserveSettings  # noqa: E402
from torchtrack.observe.background import classify_foreground  # noqa: E402
from torchtrack.observe.morphology import dilate, erode  # noqa: E402
from torchtrack.observe.shadows import FloorShadows  # noqa: E402


def _true_mask(folder: Path, view: str, t: int) -> torch.Tensor:
    from PIL import Image
    m = np.array(Image.open(folder / "ground_truth" / "masks" / view / f"{t:06d}.png"))
    return torch.from_numpy((m[..., 0] if m.ndim == 3 else m) > 127)


def measure(folder: Path, step: int) -> dict:
    seq = load_sequence(folder)
    if seq.background is None:
        raise SystemExit(f"{folder}: no empty-scene plates")
    model = BackgroundModel.from_settings(ObserveSettings())
    model.fit(seq.background[k].images for k in range(len(seq.background)))
    floor = FloorShadows(seq.cameras.to(dtype=torch.float32))
    sums = {}
    seconds, frames = 0.0, 0

    def add(key, value):
        sums.setdefault(key, []).append(float(value))

    for t in range(0, len(seq), step):
        images = seq[t].images
        raw, changed = classify_foreground(model.state, images, model.params, with_shadows=True,
                                           components=model._components())
        t0 = time.perf_counter()
        checked = floor.keep(raw, changed)
        seconds += time.perf_counter() - t0
        frames += 1
        plain_clean = model.foreground(images) > 0.5
        checked_clean = model.foreground(images, floor=floor) > 0.5
        for v, name in enumerate(seq.cameras.names):
            gt = _true_mask(folder, name, t)
            g = gt[None, None]
            thin = gt & ~dilate(erode(g, 9), 9)[0, 0]
            for key, mask in (("test", raw[v, 0]), ("floor", checked[v, 0]), ("none", changed[v, 0])):
                add(f"{key} recall", (mask & gt).sum() / gt.sum().clamp(min=1))
                add(f"{key} precision", (mask & gt).sum() / mask.sum().clamp(min=1))
                add(f"{key} thin", (mask & thin).sum() / thin.sum().clamp(min=1))
            for key, mask in (("test", plain_clean[v, 0]), ("floor", checked_clean[v, 0])):
                add(f"{key} IoU", (mask & gt).sum() / (mask | gt).sum().clamp(min=1))
    out = {k: float(np.mean(v)) for k, v in sums.items()}
    out["ms"] = 1e3 * seconds / max(frames, 1)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sequences", nargs="+", type=Path)
    p.add_argument("--step", type=int, default=5, help="every step-th frame")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    print("| sequence | shadow test: recall / precision / thin | floor check: recall / precision / thin | "
          "no shadow test: recall / precision / thin | cleaned IoU, test -> floor check | check ms a frame |")
    print("|---|---|---|---|---|---|")
    for folder in args.sequences:
        r = measure(folder.expanduser(), args.step)
        cells = [" / ".join(f"{r[f'{k} {m}']:.3f}" for m in ("recall", "precision", "thin")) for k in ("test", "floor", "none")]
        print(f"| `{folder.name}` | " + " | ".join(cells) + f" | {r['test IoU']:.3f} -> {r['floor IoU']:.3f} | {r['ms']:.0f} |")


if __name__ == "__main__":
    main()
