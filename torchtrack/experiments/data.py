"""The sweep's sequences: the paper's motions rendered once into a cache, or given folders."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .specs import PaperConfig

BENCHMARK_FPS = 60.0


@dataclass(frozen=True)
class SweepData:
    """The sequences a sweep runs on.

    Attributes:
        sequences: motion name -> sequence folder.
        fps: motion name -> its frame rate (Hz).
        lengths: motion name -> frames in the folder.
        oracle: motion name -> [T] per-frame oracle residual in mm (``fit_pose``: the best the
            cone model can do), or None where the folder has none.
        notes: lines for the report (fallbacks, skipped motions).
    """

    sequences: dict
    fps: dict
    lengths: dict
    oracle: dict
    notes: tuple


def _complete(folder: Path, source: str) -> bool:
    """Whether ``folder`` holds a finished render of the motion from ``source`` (the render's
    stored source must match: a built-in walk and the mocap walk share a folder name)."""
    import yaml
    index = folder / "sequence.yaml"
    if not index.exists():
        return False
    meta = yaml.safe_load(index.read_text()) or {}
    stored = ((meta.get("metadata") or {}).get("synthetic") or {}).get("source")
    return bool(meta.get("complete")) and stored == source


def _oracle(folder: Path):
    path = folder / "ground_truth" / "oracle_residual.npy"
    return np.load(path).astype(np.float64).reshape(-1) if path.exists() else None


def available_motions(mocap: Path) -> list[str]:
    """The motion names of a DeepMimic folder (``humanoid3d_<name>.txt``), sorted."""
    if not mocap.is_dir():
        return []
    return sorted(p.stem.removeprefix("humanoid3d_") for p in mocap.glob("humanoid3d_*.txt"))


def _motions(pc: PaperConfig) -> tuple[list[tuple[str, object, str]], list[str]]:
    """``[(name, Motion, source)]`` at 60 Hz, ``render_frames`` long, and report notes.

    A motion is the mocap folder's ``humanoid3d_<name>.txt``, else a built-in procedural motion
    of that name (a fallback, printed on stderr and noted in the report); any other name is a
    ConfigError listing the motions there are."""
    from torchtrack.config import ConfigError
    from torchtrack.experiments.mocap import BUILTIN_MOTIONS, builtin_motion, load_motion

    mocap = Path(pc.mocap).expanduser()
    found = available_motions(mocap)
    unknown = [m for m in pc.motions if m not in found and m not in BUILTIN_MOTIONS]
    if unknown:
        where = (f"the mocap folder {mocap} has {found}" if mocap.is_dir()
                 else f"the mocap folder {mocap} is not there (--mocap DIR)")
        raise ConfigError(f"--motions: unknown motion(s) {unknown}: {where}; built-in: {list(BUILTIN_MOTIONS)}")
    notes, out = [], []
    for m in pc.motions:
        if m not in found:
            why = f"{mocap / f'humanoid3d_{m}.txt'} not found" if mocap.is_dir() else f"mocap folder {mocap} not found"
            note = f"{why}: {m} is the built-in procedural motion (not the paper's mocap)"
            print(f"note: {note}", file=sys.stderr)
            notes.append(note)
            out.append((m, builtin_motion(m, frames=pc.render_frames, fps=BENCHMARK_FPS), f"builtin:{m}"))
            continue
        path = mocap / f"humanoid3d_{m}.txt"
        motion = load_motion(path)
        if abs(motion.fps - BENCHMARK_FPS) > 1e-6:
            motion = motion.resample(BENCHMARK_FPS)
        out.append((m, motion[: pc.render_frames], str(path.resolve())))
    return out, notes


def prepare_data(pc: PaperConfig, progress: bool = True) -> SweepData:
    """Render (once, cached under ``pc.data_cache``) or read the sweep's sequences."""
    from torchtrack.data import load_sequence

    sequences, notes = {}, []
    if pc.sequences:
        for folder in pc.sequences:
            path = Path(folder).expanduser().resolve()
            if not path.is_dir():
                raise FileNotFoundError(f"--sequence {folder}: not a folder")
            name = path.name
            if name in sequences:
                name = f"{name}_{len(sequences)}"
            sequences[name] = str(path)
    else:
        import torch

        from torchtrack.experiments.synthetic.pipeline import synthesize

        motions, notes = _motions(pc)
        cache = Path(pc.data_cache).expanduser()
        w, h = pc.size
        for name, motion, source in motions:
            key = (f"{name}_{BENCHMARK_FPS:g}hz_{len(motion)}f_{pc.views}v_{w}x{h}"
                   f"_s{pc.render_seed}_b{pc.background_frames}")
            folder = cache / key
            if not _complete(folder, source):
                if progress:
                    print(f"rendering {len(motion)} frames of {name} into {folder}", file=sys.stderr)
                synthesize(motion, folder, views=pc.views, size=(w, h), seed=pc.render_seed,
                           background_frames=pc.background_frames, device=torch.device("cpu"),
                           overwrite=True, progress=False, source=source)
            sequences[name] = str(folder)
        if not sequences:
            raise FileNotFoundError("no benchmark motion could be prepared: " + "; ".join(notes))
    fps, lengths, oracle = {}, {}, {}
    for name, folder in sequences.items():
        seq = load_sequence(folder)
        if seq.ground_truth is None:
            raise ValueError(f"sequence {folder} has no ground truth: the paper sweep needs joints to "
                             f"score against")
        if seq.initial_pose is None:
            raise ValueError(f"sequence {folder} has no initial pose (initial_pose.txt): the tracking "
                             f"runs start from it (init='given')")
        fps[name], lengths[name], oracle[name] = float(seq.fps), len(seq), _oracle(Path(folder))
    return SweepData(sequences, fps, lengths, oracle, tuple(notes))
