"""Faults: outputs that cannot be written (a file in the way, a read-only or full disk), a
second writer on a run folder, stale locks, and ``kill -9`` at points of tracking, synth,
export and the sweep followed by a rerun or ``--resume``. Each: one clear line naming the file,
exit code 1, earlier output intact; or bit-identical results after the rerun."""
from __future__ import annotations

import builtins
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from torchtrack import run, synth
from torchtrack.track import results as results_module

from .conftest import FAST, assert_clear_error, cli

ROOT = Path(__file__).resolve().parents[2]


def _run(seq, out, *extra):
    return cli(run.main, ["--data", seq, "--out", out, *FAST, *extra])


def _same_poses(a, b):
    return np.array_equal(np.load(Path(a) / "poses.npy"), np.load(Path(b) / "poses.npy"))


# ------------------------------------------------------------------ --out that cannot be written
def test_out_is_an_existing_file(tiny_seq, tmp_path):
    (tmp_path / "out").write_text("keep me")
    assert_clear_error(_run(tiny_seq, tmp_path / "out"), 1, tmp_path / "out", "is a file")
    assert (tmp_path / "out").read_text() == "keep me"


def test_out_under_a_file(tiny_seq, tmp_path):
    (tmp_path / "file").write_text("x")
    assert_clear_error(_run(tiny_seq, tmp_path / "file" / "run"), 1, tmp_path / "file")


def test_out_on_a_read_only_file_system(tiny_seq, tmp_path, monkeypatch):
    target = tmp_path / "ro" / "run"
    mkdir = Path.mkdir

    def read_only(self, *args, **kwargs):
        if str(self).startswith(str(tmp_path / "ro")):
            raise OSError(errno.EROFS, "Read-only file system", str(self))
        return mkdir(self, *args, **kwargs)

    monkeypatch.setattr(Path, "mkdir", read_only)
    assert_clear_error(_run(tiny_seq, target), 1, target, "read-only")


@pytest.mark.skipif(not Path("/sys").is_dir(), reason="no /sys (not Linux)")
def test_out_where_nothing_can_be_created(tiny_seq):
    outcome = _run(tiny_seq, "/sys/torchtrack_reliability_run")
    assert_clear_error(outcome, 1, "/sys/torchtrack_reliability_run", "cannot be created")


# ------------------------------------------------------------------ full disks
def _dev_full_for(monkeypatch, module, name: str):
    """``open`` in ``module`` writes ``name`` to /dev/full (ENOSPC on flush), others as usual."""
    def full(path, mode="r", *args, **kwargs):
        if str(path).endswith(name) and any(m in mode for m in "aw"):
            return builtins.open("/dev/full", mode, *args, **kwargs)
        return builtins.open(path, mode, *args, **kwargs)
    monkeypatch.setattr(module, "open", full, raising=False)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_disk_full_while_tracking_keeps_earlier_frames(tiny_seq, tmp_path, monkeypatch, reference_run):
    out = tmp_path / "run"
    writes = {"n": 0}
    original = results_module.RunWriter.write

    def second_fills_the_disk(self, result, carry):
        writes["n"] += 1
        if writes["n"] == 2:
            _dev_full_for(monkeypatch, results_module, "frames.jsonl")
        return original(self, result, carry)

    monkeypatch.setattr(results_module.RunWriter, "write", second_fills_the_disk)
    line = assert_clear_error(_run(tiny_seq, out), 1, out / "frames.jsonl", "disk full")
    assert "Traceback" not in line
    monkeypatch.undo()
    lines = (out / "frames.jsonl").read_text().splitlines()
    assert json.loads(lines[0])["index"] == 0                 # the first frame intact
    assert not (out / "poses.npy").exists()
    assert _run(tiny_seq, out, "--resume").rc == 0              # space freed: --resume continues
    assert _same_poses(out, reference_run)


def test_disk_full_in_synth_keeps_earlier_frames(tmp_path, monkeypatch):
    from PIL import Image
    save = Image.Image.save
    calls = {"n": 0}

    def filling(self, fp, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 8:      # 2 plates x 2 views, then frame 0: its 2 true masks and its 2 views
            raise OSError(errno.ENOSPC, "No space left on device")
        return save(self, fp, *args, **kwargs)

    monkeypatch.setattr(Image.Image, "save", filling)
    out = tmp_path / "seq"
    outcome = cli(synth.main, ["--motion", "builtin:walk", "--frames", "0:3", "--views", "2", "--size", "64x48",
                               "--background-frames", "2", "--quiet", "--out", out])
    line = assert_clear_error(outcome, 1, "disk full", str(out))
    assert ".png" in line
    monkeypatch.undo()
    from torchtrack.data import load_sequence
    seq = load_sequence(out)                                     # readable up to its last complete frame
    assert len(seq) == 1 and seq[0].images.shape[0] == 2


def test_disk_full_in_the_observation_cache(tiny_seq, tmp_path, monkeypatch):
    import torch
    save = torch.save
    cache = tmp_path / "cache"

    def full(obj, f, *args, **kwargs):
        if str(f).startswith(str(cache)):
            raise OSError(errno.ENOSPC, "No space left on device")
        return save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full)
    line = assert_clear_error(_run(tiny_seq, tmp_path / "run", "--observation-cache", cache), 1,
                              "observation cache", str(cache), "disk full")
    assert "frame_000000.pt" in line
    assert not list(cache.rglob("*.tmp"))                         # no partial cache file left


# ------------------------------------------------------------------ one writer per run folder
def _hold_lock(folder: Path) -> subprocess.Popen:
    code = ("import sys, time; from torchtrack.track.results import RunLock; "
            "RunLock(sys.argv[1]).acquire(); print('held', flush=True); time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(folder)], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_second_writer_is_refused_then_a_dead_owner_is_taken_over(tiny_seq, tmp_path, reference_run):
    out = tmp_path / "run"
    out.mkdir()
    holder = _hold_lock(out)
    try:
        assert_clear_error(_run(tiny_seq, out), 1, str(out), f"process {holder.pid}", "in use")
        assert not (out / "frames.jsonl").exists()               # the second writer wrote nothing
    finally:
        holder.kill()                                            # kill -9: the lock file stays behind
        holder.wait()
    assert (out / ".lock").read_text().split()[0] == str(holder.pid)
    outcome = _run(tiny_seq, out)
    assert outcome.rc == 0, outcome.err
    assert f"taking over the lock left by process {holder.pid}" in outcome.err
    assert _same_poses(out, reference_run)
    assert not (out / ".lock").exists()                          # released at the end


def test_resume_is_refused_while_another_run_writes(tiny_seq, tmp_path):
    out = tmp_path / "run"
    assert _run(tiny_seq, out).rc == 0
    holder = _hold_lock(out)
    try:
        assert_clear_error(_run(tiny_seq, out, "--resume"), 1, "in use")
    finally:
        holder.kill()
        holder.wait()


# ------------------------------------------------------------------ kill -9, then rerun / resume
def _kill_when(cmd, ready, timeout=120.0):
    """Start ``cmd``, SIGKILL it once ``ready()`` is true; returns whether it was killed
    (False: it finished first)."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)})
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < timeout:
        if ready():
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            return True
        time.sleep(0.005)
    proc.wait(timeout=timeout)
    return False


def _lines(path: Path) -> int:
    try:
        return len(path.read_text().splitlines())
    except (OSError, UnicodeDecodeError):
        return 0


RUN_CMD = [sys.executable, "-m", "torchtrack.run", *FAST]


@pytest.mark.slow
@pytest.mark.parametrize("after", [0, 1])
def test_kill_9_while_tracking_then_resume(tiny_seq, tmp_path, after, reference_run):
    out = tmp_path / "run"
    argv = [*RUN_CMD, "--data", str(tiny_seq), "--out", str(out)]
    killed = _kill_when(argv, lambda: _lines(out / "frames.jsonl") > after)
    if killed:
        assert not (out / "metrics.json").exists() or _same_poses(out, reference_run)
    assert _run(tiny_seq, out, "--resume").rc == 0
    assert _same_poses(out, reference_run)
    assert _lines(out / "frames.jsonl") == 2


@pytest.mark.slow
def test_kill_9_during_synth_then_rerun(tmp_path):
    out, ref = tmp_path / "seq", tmp_path / "ref"
    args = ["--motion", "builtin:walk", "--frames", "0:4", "--views", "2", "--size", "64x48",
            "--background-frames", "2", "--quiet"]
    assert cli(synth.main, [*args, "--out", ref]).rc == 0
    killed = _kill_when([sys.executable, "-m", "torchtrack.synth", *args, "--out", str(out)],
                        lambda: len(list((out / "images").rglob("*.png"))) >= 3)
    assert killed
    from torchtrack.data import load_sequence
    partial = load_sequence(out)                                 # readable: complete frames only
    assert len(partial) < 4
    assert cli(synth.main, [*args, "--out", out, "--overwrite"]).rc == 0
    for a, b in zip(sorted((ref / "images").rglob("*.png")), sorted((out / "images").rglob("*.png"))):
        assert a.read_bytes() == b.read_bytes()


@pytest.mark.slow
def test_kill_9_during_export_then_rerun(reference_run, tmp_path):
    from torchtrack.export.__main__ import main as export_main
    run_dir = tmp_path / "run"
    shutil.copytree(reference_run, run_dir)
    ref = tmp_path / "ref_export"
    assert cli(export_main, [run_dir, "--out", ref]).rc == 0
    out = run_dir / "export"
    _kill_when([sys.executable, "-m", "torchtrack.export", str(run_dir)],
               lambda: (out / "motion.trc").exists())
    for f in out.glob("*") if out.exists() else ():          # what is there is whole
        if f.is_file() and not f.name.startswith("."):
            assert f.read_bytes() == (ref / f.name).read_bytes(), f.name
    assert cli(export_main, [run_dir]).rc == 0
    for name in ("motion.trc", "motion.c3d", "motion.bvh", "motion.json", "motion.csv"):
        assert (out / name).read_bytes() == (ref / name).read_bytes(), name
    assert sorted(p.name for p in (out / "keypoints3d").iterdir()) == \
        sorted(p.name for p in (ref / "keypoints3d").iterdir())


SWEEP = ["paper", "--motions", "walk", "--rates", "60", "--setups", "A", "--trials", "1", "--frames", "3",
         "--size", "160x120", "--views", "2", "--budget-scale", "0.01", "--no-recovery", "--no-autoinit",
         "--threads", "1", "--quiet"]


@pytest.mark.slow
def test_kill_9_during_the_sweep_then_rerun(tmp_path):
    from torchtrack.experiments.__main__ import main as sweep_main
    common = ["--data-cache", tmp_path / "cache", "--mocap", tmp_path / "no_mocap"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    assert cli(sweep_main, [*SWEEP, *common, "--out", ref]).rc == 0
    runs = out / "runs"
    killed = _kill_when([sys.executable, "-m", "torchtrack.experiments", *SWEEP, *map(str, common), "--out", str(out)],
                        lambda: runs.is_dir() and sum(_lines(p / "frames.jsonl") for p in runs.iterdir()) >= 4)
    assert killed
    assert not (out / "results.json").exists()
    assert cli(sweep_main, [*SWEEP, *common, "--out", out]).rc == 0
    for folder in sorted((ref / "runs").iterdir()):
        assert _same_poses(folder, out / "runs" / folder.name), folder.name
    a, b = (json.loads((d / "results.json").read_text()) for d in (ref, out))
    assert sorted(a["runs"]) == sorted(b["runs"])
    for name in a["runs"]:
        assert a["runs"][name]["error_mm"] == b["runs"][name]["error_mm"], name
    assert a["table4"] == b["table4"]


# ------------------------------------------------------------------ Ctrl-C in the other commands
def test_ctrl_c_during_synth_is_one_line(tmp_path, monkeypatch):
    from torchtrack.experiments.synthetic.render import SceneRenderer

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(SceneRenderer, "render", interrupted)
    out = tmp_path / "seq"
    outcome = cli(synth.main, ["--motion", "builtin:walk", "--frames", "0:2", "--views", "1", "--size", "32x24",
                               "--background-frames", "1", "--quiet", "--out", out])
    assert outcome.rc == 130 and "Traceback" not in outcome.err
    assert len(outcome.err.strip().splitlines()) == 1 and "--overwrite" in outcome.err


def test_ctrl_c_during_the_sweep_is_one_line(tmp_path, monkeypatch):
    from torchtrack.experiments import paper
    from torchtrack.experiments.__main__ import main as sweep_main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(paper, "prepare_data", interrupted)
    outcome = cli(sweep_main, [*SWEEP, "--out", tmp_path / "out", "--mocap", tmp_path / "none"])
    assert outcome.rc == 130 and "Traceback" not in outcome.err
    assert "interrupted" in outcome.err and len(outcome.err.strip().splitlines()) == 1


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes here")
def test_config_that_is_a_pipe_does_not_hang(tiny_seq, tmp_path):
    fifo = tmp_path / "config.yaml"
    os.mkfifo(fifo)
    assert_clear_error(_run(tiny_seq, tmp_path / "run", "--config", fifo), 2, fifo, "not a regular file")
