"""Run folders: results streamed frame by frame, resumable, and a short report at the end.

Layout of a run folder:

- ``config.yaml``: the resolved configuration;
- ``frames.jsonl``: one JSON line per tracked frame, appended (and flushed) as soon as the
  frame is found: index, pose [31], joints [15][3] mm, cost, edge, silhouette, overlap,
  seconds, evaluations, lost, error_mm, observe_seconds (the part of seconds spent on the
  observation), researches, suspect and restarted (the failed-search check), moved_mm and
  revised (the backward re-track, which writes the frames it replaces again);
- ``checkpoint.pt``: the last frame's pose and optimiser state (for ``--resume``);
- ``.lock``: held while a process writes the folder (:class:`RunLock`: an advisory ``fcntl``
  lock, the owner's pid and host inside); a second writer is refused;
- at the end: ``poses.npy`` [T, 31] (framework order), ``joints.npy`` [T, 15, 3] mm,
  ``metrics.json`` (per frame and a summary), ``error.png`` (or ``overlap.png``),
  ``overlays/frame_XXXXXX.png`` and ``report.md``;
- where the sequence and model are given to :meth:`RunWriter.finish`: the timing (the
  summary's ``fps``, the tracked rate, and ``source_fps``, the recording's; each per-frame
  entry's ``frame``, its frame number in the source), ``body_shape.txt`` (the subject's
  shape, the framework's ``BodyShapeParameters.txt`` layout) and ``cameras.yaml`` (the
  cameras tracked with, torchtrack's own format): what exporters and viewers read back.

Every final file is written whole (a temporary file renamed into place) and ``metrics.json``
last: a folder with ``metrics.json`` is a finished run. Resuming (``resume=True``) drops a
last line cut by an interruption; a damaged line before it is an error naming the file and
line; an unreadable ``checkpoint.pt`` is noted and the run is tracked again from its first
frame (the same result: frames are seeded by their index). The configuration must be the same
except for ``out``: a folder resumed under another spelling of its path, or moved, is the same
run.
"""
from __future__ import annotations

import errno
import json
import math
import os
import socket
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch


@dataclass(frozen=True)
class FrameResult:
    """One tracked frame.

    Attributes:
        index: frame index in the tracked sequence.
        pose: [31] estimate (framework order); joints: [15, 3] mm.
        cost, edge, silhouette, overlap: the likelihood's terms at the estimate.
        seconds: wall time of the frame (its observation included); evaluations: cost
            evaluations spent (0: a lost frame, or a start that was given, not searched).
        lost: True when the person was not seen (pose kept from the previous frame).
        error_mm: mean joint error against the ground truth, or None.
    """

    index: int
    pose: torch.Tensor
    joints: torch.Tensor
    cost: float
    edge: float
    silhouette: float
    overlap: float
    seconds: float
    evaluations: int
    lost: bool
    error_mm: float | None = None
    observe_seconds: float = 0.0    # of ``seconds``: the observation (computed, or read from a store)
    researches: int = 0             # re-searches after a failed search (torchtrack.track.recovery)
    suspect: bool = False           # the estimate still failed that check after them
    moved_mm: float = 0.0           # how far (largest joint, mm) a restart or re-search moved the estimate
    revised: bool = False           # replaced by a backward re-track (torchtrack.track.backtrack)
    restarted: bool = False         # a lost track's frame, searched afresh (RecoverySettings.restart_after)


def _finite_or_none(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _result_to_json(r: FrameResult) -> dict:
    """One frame as strict JSON (non-finite numbers, e.g. of a frame never seen, become null)."""
    d = {k: _finite_or_none(v) for k, v in asdict(r).items() if k not in ("pose", "joints")}
    d["pose"] = [_finite_or_none(x) for x in r.pose.detach().cpu().double().tolist()]
    d["joints"] = [[_finite_or_none(x) for x in j] for j in r.joints.detach().cpu().double().tolist()]
    return d


def _result_from_json(d: dict) -> FrameResult:
    d = {k: (math.nan if v is None and k not in ("error_mm",) else v) for k, v in d.items()}
    nan = math.nan
    d["pose"] = torch.tensor([nan if x is None else x for x in d["pose"]], dtype=torch.float64)
    d["joints"] = torch.tensor([[nan if x is None else x for x in j] for j in d["joints"]], dtype=torch.float64)
    if d["pose"].shape != (31,) or d["joints"].shape != (15, 3) or not isinstance(d["index"], int):
        raise ValueError(f"expected index, pose [31] and joints [15, 3], got pose {list(d['pose'].shape)}, "
                         f"joints {list(d['joints'].shape)}")
    return FrameResult(**d)


def _named(err: OSError, path) -> OSError:
    """``err`` naming ``path`` where it names no file (a write's ENOSPC names none)."""
    if err.filename is not None:
        return err
    return type(err)(err.errno, err.strerror or str(err), str(path))


def atomic_write(path: str | Path, write) -> None:
    """Write ``path`` whole or not at all: ``write(tmp_path)`` fills a temporary file in the same
    folder, which is then renamed onto ``path``. An OSError names ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as err:
        raise _named(err, path) from None
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def atomic_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write` of a text file."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def prepare_run_folder(out: str | Path, flag: str = "--out", what: str = "run folder") -> Path:
    """Create the run folder ``out`` (and its parents) or check the existing one: a clear
    OSError where it is a file, lies under a file or cannot be written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, f"{flag} is a file, expected a {what}", str(out))
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, f"{flag} lies under {parent}, which is a file, "
                                         f"not a folder", str(out))
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise type(err)(err.errno, f"{flag} cannot be created ({err.strerror or err})", str(out)) from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"{flag} is not writable", str(out))
    return out


class RunLockedError(OSError):
    """The run folder is being written by another process."""


#: run folders this process holds: resolved path -> [file descriptor, count]
_HELD: dict[str, list] = {}


class RunLock:
    """One writer per run folder: an advisory ``fcntl`` lock on ``FOLDER/.lock``.

    The lock file holds the owner's pid, host and start time. The lock is released when the
    owner exits, however it ends (``kill -9`` included): a lock file left by a dead process is
    taken over, with a note on stderr. Re-entrant within a process (``run`` and the command
    line around it both hold it). Where ``fcntl`` is missing (Windows) the lock file's pid is
    checked instead.

    Raises:
        RunLockedError: another live process holds the folder.
    """

    NAME = ".lock"

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / self.NAME
        self._held = False

    @property
    def key(self) -> str:
        return str(self.folder.resolve())

    def acquire(self) -> "RunLock":
        if self._held:
            return self
        key = self.key
        if key in _HELD:
            _HELD[key][1] += 1
            self._held = True
            return self
        try:
            import fcntl
        except ImportError:            # pragma: no cover - Windows
            fcntl = None
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as err:
                raise type(err)(err.errno, f"cannot create the run folder's lock file "
                                f"({err.strerror or err})", str(self.path)) from None
            try:
                previous = os.read(fd, 512).decode(errors="replace").split()
                if fcntl is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except BlockingIOError:
                        raise RunLockedError(errno.EBUSY, self._owner_text(previous), str(self.folder)) from None
                elif previous and _pid_alive(previous[0]) and previous[0] != str(os.getpid()):
                    raise RunLockedError(errno.EBUSY, self._owner_text(previous), str(self.folder))
                if os.fstat(fd).st_ino != os.stat(self.path).st_ino:   # replaced meanwhile: again
                    os.close(fd)
                    continue
            except FileNotFoundError:
                os.close(fd)
                continue
            except BaseException:
                os.close(fd)
                raise
            break
        if previous and previous[:2] != [str(os.getpid()), socket.gethostname()]:
            print(f"note: {self.folder}: taking over the lock left by process {previous[0]} on "
                  f"{previous[1] if len(previous) > 1 else 'an unknown host'}, which no longer holds it",
                  file=sys.stderr)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()} {socket.gethostname()} {time.strftime('%Y-%m-%dT%H:%M:%S')}\n".encode())
        _HELD[key] = [fd, 1]
        self._held = True
        return self

    def release(self) -> None:
        if not self._held:
            return
        self._held = False
        key = self.key
        entry = _HELD.get(key)
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _HELD[key]
        try:
            os.remove(self.path)
        except OSError:
            pass
        os.close(entry[0])

    def _owner_text(self, previous: list[str]) -> str:
        who = f"process {previous[0]} on {previous[1]}" if len(previous) >= 2 else "another process"
        since = f" (since {previous[2]})" if len(previous) >= 3 else ""
        return (f"run folder in use by {who}{since}: wait for it to finish, or use another --out")

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _pid_alive(text: str) -> bool:   # pragma: no cover - Windows only
    try:
        os.kill(int(text), 0)
    except (ValueError, ProcessLookupError):
        return False
    except PermissionError:
        return True
    return True


def _same_config(old: dict, new: dict) -> list[str]:
    """The top-level keys in which two run configurations differ (``out`` is not compared)."""
    keys = sorted(k for k in set(old) | set(new) if k != "out" and old.get(k) != new.get(k))
    return keys


class RunWriter:
    """Writes a run folder as the tracker goes.

    Args:
        out: the run folder.
        config: the resolved configuration as a plain dict (written to ``config.yaml``).
        resume: continue the run already in ``out`` (its configuration must be the same).
    """

    def __init__(self, out: str | Path, config: dict, resume: bool = False):
        import yaml

        self.out = prepare_run_folder(out)
        self.lock = RunLock(self.out).acquire()
        self.frames_path = self.out / "frames.jsonl"
        self.checkpoint_path = self.out / "checkpoint.pt"
        cfg_path = self.out / "config.yaml"
        text = yaml.safe_dump(config, sort_keys=False)
        self.previous: list[FrameResult] = []
        try:
            if resume:
                if not cfg_path.exists():
                    raise FileNotFoundError(f"--resume: no run to resume in {self.out} (no config.yaml)")
                try:
                    old = yaml.safe_load(cfg_path.read_text())
                except (yaml.YAMLError, UnicodeDecodeError) as err:
                    raise ValueError(f"{cfg_path}: not a run configuration ({str(err).splitlines()[0]}); "
                                     f"run without --resume to start afresh") from None
                if not isinstance(old, dict):
                    raise ValueError(f"{cfg_path}: not a run configuration; run without --resume to start afresh")
                diff = _same_config(old, yaml.safe_load(text))
                if diff:
                    raise ValueError(f"--resume: the configuration differs from the run in {self.out} "
                                     f"(keys {diff}); use another --out or the same settings")
                if self.frames_path.exists():
                    self.previous = self._read_frames()
                    self._rewrite_frames()
            else:
                # an earlier run's results go first: nothing here may pass for this run's
                for path in (self.frames_path, self.checkpoint_path, self.out / "metrics.json",
                             self.out / "poses.npy", self.out / "joints.npy"):
                    if path.exists():
                        path.unlink()
            atomic_text(cfg_path, text)
        except BaseException:
            self.lock.release()
            raise

    def _read_frames(self) -> list[FrameResult]:
        """The frames of ``frames.jsonl``; a last line cut by an interruption is dropped, a
        damaged line before it is an error naming the line."""
        try:
            lines = self.frames_path.read_text().splitlines()
        except UnicodeDecodeError:
            raise ValueError(f"{self.frames_path}: not a text file of frame records; run without "
                             f"--resume to start afresh") from None
        numbered = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip()]
        out = []
        for k, (number, line) in enumerate(numbered):
            try:
                out.append(_result_from_json(json.loads(line)))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as err:
                if k == len(numbered) - 1:         # a line cut by an interruption: drop it
                    break
                raise ValueError(f"{self.frames_path} line {number}: not a frame record "
                                 f"({type(err).__name__}: {str(err)[:80]}); the run folder is damaged: "
                                 f"run without --resume to start afresh") from None
        return out

    def _rewrite_frames(self) -> None:
        atomic_text(self.frames_path, "".join(json.dumps(_result_to_json(r)) + "\n" for r in self.previous))

    def start_state(self):
        """``(previous_pose, optimiser_state)`` to continue from, or None for a fresh run.

        Frames written after the last checkpoint (an interruption between a frame's line and
        its checkpoint) are dropped from ``previous`` and frames.jsonl, to be tracked again:
        call this before reading ``previous``.
        """
        ck = self._load_checkpoint()
        written = [r.index for r in self.previous]
        if ck is not None and ck["index"] in written[:-1]:
            # interrupted between a frame's line and its checkpoint: redo the frames after it
            self._keep(written.index(ck["index"]) + 1)
        elif ck is None and self.previous:
            self._keep(0)                       # a line but no checkpoint yet: start afresh
        if not self.previous:
            return None
        if ck["index"] != self.previous[-1].index:
            raise ValueError(f"--resume: checkpoint of frame {ck['index']} does not match the last "
                             f"written frame {self.previous[-1].index} in {self.frames_path}")
        return ck["pose"], ck["state"]

    def _load_checkpoint(self):
        """The checkpoint, or None where there is none; an unreadable one is noted, removed and
        the run tracked again from its first frame (None)."""
        if not self.checkpoint_path.exists():
            return None
        try:
            ck = torch.load(self.checkpoint_path, weights_only=False)
            if not isinstance(ck, dict) or not {"index", "pose", "state"} <= set(ck):
                raise ValueError("not a run checkpoint")
            return ck
        except Exception as err:  # noqa: BLE001 - any damage: recompute
            print(f"note: {self.checkpoint_path} is damaged ({type(err).__name__}: {str(err).splitlines()[0][:80] if str(err) else ''}); "
                  f"tracking the run again from its first frame", file=sys.stderr)
            self.checkpoint_path.unlink()
            return None

    def _keep(self, count: int) -> None:
        """Keep the first ``count`` written frames (in memory and in frames.jsonl)."""
        self.previous = self.previous[:count]
        self._rewrite_frames()

    @property
    def last_index(self) -> int | None:
        """The index of the last frame on disk (None: none yet)."""
        written = getattr(self, "_last", None)
        if written is not None:
            return written
        return self.previous[-1].index if self.previous else None

    def write(self, result: FrameResult, carry) -> None:
        """Append one frame (and the state needed to resume after it). An OSError (a full
        disk) names the file; what was written before stays intact."""
        try:
            with open(self.frames_path, "a") as f:
                f.write(json.dumps(_result_to_json(result)) + "\n")
                f.flush()
                os.fsync(f.fileno())
        except OSError as err:
            raise _named(err, self.frames_path) from None
        pose, state = carry
        atomic_write(self.checkpoint_path,
                     lambda tmp: torch.save({"index": result.index, "pose": pose, "state": state}, tmp))
        self._last = result.index

    def revise(self, revised: list[FrameResult]) -> None:
        """Replace frames already written by their revised results (a backward re-track,
        :mod:`torchtrack.track.backtrack`): ``frames.jsonl`` is written again whole."""
        by = {r.index: r for r in revised}
        self.previous = [by.get(r.index, r) for r in self.previous]
        frames = [by.get(r.index, r) for r in self._read_frames()]
        try:
            atomic_text(self.frames_path, "".join(json.dumps(_result_to_json(r)) + "\n" for r in frames))
        except OSError as err:
            raise _named(err, self.frames_path) from None

    def close(self) -> None:
        """Release the run folder (:class:`RunLock`); :meth:`finish` does it too."""
        self.lock.release()

    # ------------------------------------------------------------------ finish
    def finish(self, results: list[FrameResult], *, sequence=None, model=None, cameras=None,
               overlays: int = 3, title: str = "torchtrack run", extra: dict | None = None) -> dict:
        """Write the arrays, metrics, plot, overlays and report; returns the summary."""
        try:
            return self._finish(results, sequence=sequence, model=model, cameras=cameras, overlays=overlays,
                                title=title, extra=extra)
        finally:
            self.close()

    def _finish(self, results, *, sequence, model, cameras, overlays, title, extra) -> dict:
        results = sorted({r.index: r for r in self.previous + results}.values(), key=lambda r: r.index)
        if not results:
            raise ValueError(f"{self.out}: no frame was tracked")
        poses = np.stack([r.pose.cpu().double().numpy() for r in results])
        joints = np.stack([r.joints.cpu().double().numpy() for r in results])
        atomic_write(self.out / "poses.npy", lambda tmp: np.save(tmp, poses))
        atomic_write(self.out / "joints.npy", lambda tmp: np.save(tmp, joints))
        errors = [r.error_mm for r in results if r.error_mm is not None and not math.isnan(r.error_mm)]
        tracked = [r for r in results if not math.isnan(r.cost)]
        summary = {
            "frames": len(results),
            "lost_frames": sum(r.lost for r in results),
            "researched_frames": sum(r.researches > 0 for r in results),   # tracker.recovery re-searched
            "suspect_frames": sum(r.suspect for r in results),             # and still failed its check
            "restarted_frames": sum(r.restarted for r in results),         # a lost track started afresh
            "revised_frames": sum(r.revised for r in results),             # replaced by a backward re-track
            "mean_error_mm": float(np.mean(errors)) if errors else None,
            "std_error_mm": float(np.std(errors)) if errors else None,
            "mean_overlap": float(np.mean([r.overlap for r in tracked])) if tracked else None,
            "mean_cost": float(np.mean([r.cost for r in tracked])) if tracked else None,
            "seconds_per_frame": float(np.mean([r.seconds for r in results[1:]] or [results[0].seconds])),
            "first_frame_seconds": float(results[0].seconds),
            "observe_seconds_per_frame": float(np.mean([r.observe_seconds for r in results[1:]]
                                                       or [results[0].observe_seconds])),
            "evaluations_per_frame": float(np.mean([r.evaluations for r in results[1:]] or [0])),
        }
        summary.update(extra or {})
        per_frame = [{k: v for k, v in _result_to_json(r).items() if k not in ("pose", "joints")} for r in results]
        if sequence is not None:
            self._timing(summary, per_frame, sequence)
        if model is not None:
            atomic_write(self.out / "body_shape.txt", model.shape.to_file)
        if cameras is not None or sequence is not None:
            from torchtrack.cameras import save_cameras
            cams = cameras if cameras is not None else sequence.cameras
            atomic_write(self.out / "cameras.yaml", lambda tmp: save_cameras(cams, tmp))
        try:
            figures = [self._plot(results)]
            if sequence is not None and model is not None and overlays > 0:
                figures += self._overlays(results, sequence, model, cameras or sequence.cameras, overlays)
            self._report(title, summary, figures)
        except OSError as err:
            raise _named(err, self.out) from None
        # last: a folder with metrics.json is a finished run
        atomic_text(self.out / "metrics.json", json.dumps({"summary": summary, "frames": per_frame}, indent=1))
        return summary

    @staticmethod
    def _timing(summary: dict, per_frame: list[dict], sequence) -> None:
        """Record the rates and each frame's source frame number (see the module docstring)."""
        numbers = sequence.frame_numbers
        summary["fps"] = float(sequence.fps)
        summary["source_fps"] = float(sequence.fps) * numbers.step
        for row in per_frame:
            row["frame"] = int(numbers[row["index"]])

    def _plot(self, results) -> str:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        has_gt = any(r.error_mm is not None for r in results)
        x = [r.index for r in results]
        y = [r.error_mm if has_gt else r.overlap for r in results]
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.plot(x, y, lw=1.5)
        from matplotlib.ticker import MaxNLocator
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("frame")
        ax.set_ylabel("mean joint error (mm)" if has_gt else "overlap O_n")
        ax.grid(alpha=0.3)
        name = "error.png" if has_gt else "overlap.png"
        fig.tight_layout()
        fig.savefig(self.out / name, dpi=100)
        plt.close(fig)
        return name

    def _overlays(self, results, sequence, model, cameras, count) -> list[str]:
        from torchtrack.vis import save_overlay
        (self.out / "overlays").mkdir(exist_ok=True)
        picks = sorted(set(np.linspace(0, len(results) - 1, min(count, len(results))).round().astype(int).tolist()))
        names = []
        for i in picks:
            r = results[i]
            if math.isnan(r.cost):
                continue
            pose = r.pose.to(device=model.device, dtype=model.dtype)
            state = model(pose[None])
            frame = sequence[r.index]
            name = f"overlays/frame_{r.index:06d}.png"
            save_overlay(self.out / name, frame.to(device=model.device, dtype=model.dtype),
                         cameras.to(device=model.device, dtype=model.dtype), state)
            names.append(name)
        return names

    def _report(self, title, summary, figures) -> None:
        lines = [f"# {title}", "", "| metric | value |", "|---|---|"]
        for k, v in summary.items():
            lines.append(f"| {k} | {v:.4g} |" if isinstance(v, float) else f"| {k} | {v} |")
        lines.append("")
        for f in figures:
            lines.append(f"![{f}]({f})")
            lines.append("")
        (self.out / "report.md").write_text("\n".join(lines))


def read_run_timing(run: str | Path, count: int) -> tuple[float | None, list[int]]:
    """A run folder's tracked rate and the source frame number of each of its ``count`` frames.

    Read from ``metrics.json`` (``summary.fps`` and each frame's ``frame``); a run that did not
    record them gets its numbers from ``config.yaml``'s ``frames: a:b:step`` (``a + step *
    index``) and no rate.
    """
    import yaml

    run = Path(run)
    metrics_path = run / "metrics.json"
    if not metrics_path.exists():
        raise FileNotFoundError(f"{run}: no metrics.json (not a finished run folder)")
    try:
        metrics = json.loads(metrics_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{metrics_path}: not a run's metrics (not JSON: {str(err)[:80]})") from None
    if not isinstance(metrics, dict) or not isinstance(metrics.get("frames"), list):
        raise ValueError(f"{metrics_path}: not a run's metrics (no 'frames' list)")
    frames = metrics.get("frames", [])
    if len(frames) != count:
        raise ValueError(f"{metrics_path}: {len(frames)} frames, but the run's arrays hold {count}")
    fps = metrics.get("summary", {}).get("fps")
    if frames and all("frame" in f for f in frames):
        return fps, [int(f["frame"]) for f in frames]
    start, step = 0, 1
    cfg_path = run / "config.yaml"
    text = (yaml.safe_load(cfg_path.read_text()) or {}).get("frames") if cfg_path.exists() else None
    if text:
        parts = (str(text).split(":") + ["", ""])[:3]
        start = int(parts[0]) if parts[0].strip() else 0
        step = int(parts[2]) if parts[2].strip() else 1
        if start < 0:
            raise ValueError(f"{cfg_path}: frames {text!r} counts from the end; the run does not record "
                             f"its source frame numbers")
    return fps, [start + step * int(f["index"]) for f in frames]
