"""Shared pieces of the bad-input suite: one tiny rendered sequence (2 frames of the built-in
walk, 2 views at 160x120, 3 empty-scene plates), copied where a case damages it, and a helper
that runs a command line in-process and checks the outcome's form (exit code, one line on
stderr, no traceback)."""
from __future__ import annotations

import contextlib
import io
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

#: flags of a fast run on the tiny sequence (10-particle PF from the given pose, no figures)
FAST = ["--algo", "pf", "--set", "optim.particles=10", "--init", "given", "--device", "cpu", "--quiet",
        "--overlay-video", "off", "--set", "overlays=0", "--set", "observe.background_frames=3"]


@pytest.fixture(autouse=True)
def _single_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def tiny_seq(tmp_path_factory) -> Path:
    """The tiny sequence (read-only: copy it with ``seq_copy`` to change it)."""
    from torchtrack.experiments.mocap import load_motion
    from torchtrack.experiments.synthetic.pipeline import synthesize

    out = tmp_path_factory.mktemp("tiny") / "walk"
    synthesize(load_motion("builtin:walk")[:2], out, views=2, size=(160, 120), seed=0,
               background_frames=3, progress=False, source="builtin:walk")
    return out


@pytest.fixture
def seq_copy(tiny_seq, tmp_path) -> Path:
    """A private copy of the tiny sequence to damage."""
    dst = tmp_path / "seq"
    shutil.copytree(tiny_seq, dst)
    return dst


@dataclass
class Outcome:
    rc: int
    out: str
    err: str

    @property
    def error_lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines() if ln.startswith("error:")]


def cli(main, argv) -> Outcome:
    """Run ``main(argv)`` in-process; SystemExit (argparse) is an exit code like any other."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main([str(a) for a in argv])
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    return Outcome(rc, out.getvalue(), err.getvalue())


def assert_clear_error(outcome: Outcome, rc: int, *names: str) -> str:
    """The outcome failed with exit code ``rc``, in one ``error:`` line without a traceback,
    naming each of ``names`` (file paths or flags); returns that line."""
    assert "Traceback" not in outcome.err, outcome.err
    assert outcome.rc == rc, (outcome.rc, outcome.err)
    lines = outcome.error_lines if rc != 2 or outcome.error_lines else \
        [ln for ln in outcome.err.splitlines() if "error:" in ln]
    assert len(lines) == 1, outcome.err
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


def run_main():
    from torchtrack import run
    return run.main


@pytest.fixture(scope="session")
def reference_run(tiny_seq, tmp_path_factory) -> Path:
    """An uninterrupted fast run on the tiny sequence (the results others must equal)."""
    from torchtrack import run
    out = tmp_path_factory.mktemp("reference") / "run"
    outcome = cli(run.main, ["--data", tiny_seq, "--out", out, *FAST])
    assert outcome.rc == 0, outcome.err
    return out


def interrupt_at(monkeypatch, frame: int):
    """Make tracking raise KeyboardInterrupt (Ctrl-C) when it reaches ``frame``; returns an undo."""
    from torchtrack.track.tracker import Tracker
    original = Tracker.track_frame

    def interrupted(self, f, previous_pose, previous_state, t, sequence=None, **kwargs):
        if t == frame:
            raise KeyboardInterrupt
        return original(self, f, previous_pose, previous_state, t, sequence, **kwargs)

    monkeypatch.setattr(Tracker, "track_frame", interrupted)
    return lambda: monkeypatch.setattr(Tracker, "track_frame", original)
