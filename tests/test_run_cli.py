"""`python -m torchtrack.run` end to end on a tiny synthetic sequence (3 frames, 160x120, 4 views).

The sequence is rendered once per module by the demo path itself (no ``--data``, with
``--set demo.frames=3 demo.size=[160,120] demo.cache=<tmp>``); that demo run is the module's
uninterrupted reference run, and the other tests track its rendered folder with ``--data``.
Every run uses a particle filter of 50 particles from the given initial pose and a background
model fitted on 3 of the 20 empty-scene plates, so that a frame costs about a second on two
CPU cores; one test (the pinned demo result) runs the demo's own settings on that render.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from torchtrack import run as run_module
from torchtrack.config import load_config
from torchtrack.track.tracker import Tracker

TINY = ["--algo", "pf", "--set", "optim.particles=50", "--init", "given", "--device", "cpu",
        "--set", "observe.background_frames=3", "--quiet"]
DEMO = ["--set", "demo.frames=3", "--set", "demo.size=[160,120]"]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """The demo, rendered into a fresh cache and tracked: (exit code, run folder, sequence, stderr)."""
    root = tmp_path_factory.mktemp("demo")
    cache, out = root / "cache", root / "run"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = run_module.main([*DEMO, "--set", f"demo.cache={cache}", "--out", str(out), *TINY])
    return rc, out, cache / "builtin_walk_3f_4v_160x120_s0", err.getvalue()


@pytest.fixture(scope="module")
def walk(full_run):
    """The rendered demo sequence (builtin:walk frames 0-2, 4 views at 160x120)."""
    return full_run[2]


def test_demo_renders_once(full_run, walk, capsys):
    rc, out, folder, err = full_run
    assert rc == 0
    assert "rendering 3 frames of builtin:walk" in err
    assert (folder / "sequence.yaml").is_file()
    assert len(list((folder / "background").rglob("*.png"))) == 20 * 4      # the demo's 20 plates
    # the same settings again reuse the rendered sequence
    cfg = load_config(settings=[DEMO[1], DEMO[3], f"demo.cache={folder.parent}"])
    assert run_module.demo_sequence(cfg, torch.device("cpu"), progress=False) == folder
    assert "rendering" not in capsys.readouterr().err


def test_run_folder(full_run, walk):
    rc, out, _, _ = full_run
    assert rc == 0
    for name in ("config.yaml", "frames.jsonl", "checkpoint.pt", "poses.npy", "joints.npy",
                 "metrics.json", "error.png", "report.md"):
        assert (out / name).is_file(), name
    cfg = yaml.safe_load((out / "config.yaml").read_text())
    assert cfg["algo"] == "pf" and cfg["optim"] == {"particles": 50}
    assert cfg["tracker"]["init"] == "given" and cfg["data"] == str(walk)
    assert "device" not in (out / "config.yaml").read_text()

    poses, joints = np.load(out / "poses.npy"), np.load(out / "joints.npy")
    assert poses.shape == (3, 31) and joints.shape == (3, 15, 3)
    assert np.isfinite(poses).all() and np.isfinite(joints).all()

    metrics = json.loads((out / "metrics.json").read_text())
    frames, summary = metrics["frames"], metrics["summary"]
    assert [f["index"] for f in frames] == [0, 1, 2]
    for f in frames:
        for key in ("cost", "overlap", "seconds", "error_mm"):
            assert isinstance(f[key], float) and math.isfinite(f[key]), key
        assert not f["lost"]
    # 50 particles a search, plus one evaluation for the failed-search check (tracker.recovery)
    # and one for each re-search's result, plus the polish (tracker.descent_steps: 26 to 201
    # gradient evaluations, stopped after 25 steps without gain, and the exact costs of the two
    # poses), again where a re-search changed the pose, plus the one-arm restarts
    # (tracker.arm_restarts: 10 hypotheses of 31 evaluations and their exact costs, and a polish)
    arms = 10 * 31 + 10
    for f in frames[1:]:
        searches = 51 + 51 * f["researches"]
        assert searches + 2 * 28 + arms <= f["evaluations"] <= searches + 3 * 203 + arms
    assert frames[0]["evaluations"] == 0
    assert summary["frames"] == 3 and summary["lost_frames"] == 0
    assert summary["researched_frames"] == sum(f["researches"] > 0 for f in frames)
    assert summary["suspect_frames"] == sum(f["suspect"] for f in frames)
    assert summary["revised_frames"] == sum(f["revised"] for f in frames)
    assert summary["restarted_frames"] == sum(f["restarted"] for f in frames)
    assert summary["mean_error_mm"] == pytest.approx(np.mean([f["error_mm"] for f in frames]))
    assert summary["mean_error_mm"] < 200.0         # a tracked walk, not a lost one
    assert summary["algo"] == "pf" and summary["device"] == "cpu"
    assert summary["evaluations_per_frame"] == np.mean([f["evaluations"] for f in frames[1:]])

    overlays = sorted(p.name for p in (out / "overlays").glob("*.png"))
    assert overlays == ["frame_000000.png", "frame_000001.png", "frame_000002.png"]
    report = (out / "report.md").read_text()
    assert "mean_error_mm" in report and "error.png" in report and "overlays/frame_000002.png" in report

    lines = (out / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 3
    streamed = np.array([json.loads(ln)["pose"] for ln in lines])
    assert np.array_equal(streamed, poses)


def interrupt_at(monkeypatch, frame: int):
    """Make Tracker.track_frame raise KeyboardInterrupt at ``frame``; returns the original."""
    track_frame = Tracker.track_frame

    def interrupted(self, frame_, previous_pose, previous_state, t, sequence=None, **kwargs):
        if t == frame:
            raise KeyboardInterrupt
        return track_frame(self, frame_, previous_pose, previous_state, t, sequence, **kwargs)

    monkeypatch.setattr(Tracker, "track_frame", interrupted)
    return track_frame


def test_resume_after_interruption_is_bitwise_identical(full_run, walk, tmp_path, monkeypatch):
    """Interrupt after 2 of 3 frames, resume: the same poses as the uninterrupted run."""
    full = full_run[1]
    out = tmp_path / "resumed"
    args = ["--data", str(walk), "--out", str(out), *TINY, "--set", "overlays=0"]
    track_frame = interrupt_at(monkeypatch, 2)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert run_module.main(args) == 130                  # Ctrl-C: one line, no traceback
    assert "interrupted after frame 1; --resume continues" in err.getvalue()
    assert "Traceback" not in err.getvalue()
    monkeypatch.setattr(Tracker, "track_frame", track_frame)
    assert len((out / "frames.jsonl").read_text().splitlines()) == 2
    assert not (out / "poses.npy").exists()

    assert run_module.main([*args, "--resume"]) == 0
    assert np.array_equal(np.load(out / "poses.npy"), np.load(full / "poses.npy"))
    assert np.array_equal(np.load(out / "joints.npy"), np.load(full / "joints.npy"))
    frames = json.loads((out / "metrics.json").read_text())["frames"]
    assert [f["index"] for f in frames] == [0, 1, 2]
    full_frames = json.loads((full / "metrics.json").read_text())["frames"]
    assert [f["evaluations"] for f in frames] == [f["evaluations"] for f in full_frames]
    assert [f["researches"] for f in frames] == [f["researches"] for f in full_frames]
    assert len((out / "frames.jsonl").read_text().splitlines()) == 3


def test_resume_with_other_settings_is_refused(full_run, walk, capsys, tmp_path):
    full = full_run[1]
    rc = run_module.main(["--data", str(walk), "--out", str(full), *TINY, "--frames", "0:2", "--resume"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "--resume" in err and "frames" in err
    rc = run_module.main(["--data", str(walk), "--out", str(tmp_path / "nothing"), *TINY, "--resume"])
    assert rc == 1 and "no run to resume" in capsys.readouterr().err


# ------------------------------------------------------------------ bad inputs
def _fails(argv, capsys, code):
    rc = run_module.main(argv)
    assert rc == code
    return capsys.readouterr().err


def test_unknown_algo(capsys):
    err = _fails(["--algo", "genetic", "--device", "cpu"], capsys, 2)
    assert "genetic" in err and all(a in err for a in run_module.ALGOS)


def test_unknown_set_key(capsys):
    err = _fails(["--set", "tracker.headings=4", "--device", "cpu"], capsys, 2)
    assert "tracker.headings" in err and "auto_headings" in err and "init" in err


def test_unknown_optimiser_field(walk, capsys):
    err = _fails(["--data", str(walk), *TINY, "--set", "optim.swarm=3"], capsys, 2)
    assert "swarm" in err and "particles" in err


@pytest.mark.parametrize("frames", ["1:x", "0:1:2:3", "0:3:0", "abc"])
def test_bad_frames(frames, capsys):
    err = _fails(["--frames", frames, "--device", "cpu"], capsys, 2)
    assert "--frames" in err


def test_frames_selecting_nothing(walk, capsys):
    err = _fails(["--data", str(walk), *TINY, "--frames", "10:20"], capsys, 2)
    assert "selects no frame" in err


def test_missing_data_folder(tmp_path, capsys):
    err = _fails(["--data", str(tmp_path / "absent"), *TINY], capsys, 1)
    assert "absent" in err and "not found" in err


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is present here")
def test_cuda_without_cuda(walk, capsys):
    err = _fails(["--data", str(walk), "--device", "cuda", "--quiet"], capsys, 2)
    assert "CUDA is not available" in err


def test_bad_device(capsys):
    err = _fails(["--device", "tpu", "--quiet"], capsys, 2)
    assert "auto, cpu or cuda" in err


def _resolved(argv):
    return run_module.resolve_config(run_module.build_parser().parse_args(argv))


def test_hpso_tracks_with_three_passes_unless_told_the_schedule():
    """``--algo hpso`` alone: the paper's 12 steps three times with 20 iterations (7200 evaluations);
    the paper's preset or any explicit schedule field is taken as given."""
    from torchtrack.track import HPSO_TRACKING, make_optimiser
    from torchtrack.track.optimisers import body_hpso

    default = _resolved(["--algo", "hpso"]).optim
    assert default == HPSO_TRACKING == {"passes": 3, "inertia_c": 20.0}
    assert make_optimiser("hpso", **default) == make_optimiser("hpso")       # the registry's default
    assert body_hpso(**default).budget == body_hpso().budget == 7200
    preset = str(Path(__file__).resolve().parents[1] / "configs" / "hpso.yaml")
    paper = _resolved(["--algo", "hpso", "--config", preset]).optim
    assert paper["passes"] == 1 and paper["inertia_c"] == 60
    assert _resolved(["--algo", "hpso", "--set", "optim.inertia_c=60"]).optim == {"inertia_c": 60}
    assert _resolved(["--algo", "pf"]).optim == {}


def test_export_at_the_end_of_a_run(walk, tmp_path):
    from torchtrack import load_keypoints, to_eval_joints
    from torchtrack.experiments.mocap.bvh import read_bvh

    out = tmp_path / "exp"
    rc = run_module.main(["--data", str(walk), "--out", str(out), *TINY, "--frames", "1:3",
                          "--export", "trc,bvh"])
    assert rc == 0
    import imageio.v3 as iio
    video = iio.imread(out / "overlay.mp4")
    assert video.shape[0] == 2 and video.shape[1] >= 2 * 120     # every tracked frame, views tiled
    assert "torchtrack-data" in (out / "viewer.html").read_text()
    assert (out / "joint_error.png").is_file()                     # the walk has ground truth
    joints = np.load(out / "joints.npy")
    assert sorted(p.name for p in (out / "export").iterdir()) == ["motion.bvh", "motion.trc"]
    kp = load_keypoints(out / "export" / "motion.trc")
    assert kp.frame_numbers == (1, 2) and kp.fps == 60.0       # the source frames, the walk's rate
    assert np.abs(to_eval_joints(kp)[0].numpy() - joints).max() < 0.1
    assert np.abs(read_bvh(out / "export" / "motion.bvh", units="mm").joints.numpy() - joints).max() < 1.0


def test_overlay_video_off(walk, tmp_path):
    out = tmp_path / "novideo"
    assert run_module.main(["--data", str(walk), "--out", str(out), *TINY, "--frames", "0:1",
                            "--overlay-video", "off"]) == 0
    assert not (out / "overlay.mp4").exists() and (out / "viewer.html").exists()


def test_bad_export_formats_are_a_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        run_module.main(["--export", "trc,fbx", "--quiet"])
    assert info.value.code == 2 and "unknown" in capsys.readouterr().err


def test_threads_never_more_than_the_cores(capsys):
    import torch

    from torchtrack.cli import UsageError, physical_cores, set_threads
    cores = physical_cores()
    before = torch.get_num_threads()
    try:
        assert set_threads(None) == cores and torch.get_num_threads() == cores
        assert set_threads(cores + 7) == cores
        assert "more than the" in capsys.readouterr().err
        assert set_threads(1) == 1 and torch.get_num_threads() == 1
        with pytest.raises(UsageError, match="--threads"):
            set_threads(0)
    finally:
        torch.set_num_threads(before)


def test_demo_start_is_explicit_and_overridable():
    from torchtrack.run import build_parser, resolve_config
    assert resolve_config(build_parser().parse_args([])).tracker.init == "given"
    assert resolve_config(build_parser().parse_args(["--set", "tracker.init=canonical"])).tracker.init == "canonical"
    assert resolve_config(build_parser().parse_args(["--init", "auto"])).tracker.init == "auto"


def test_predicted_search_resumes_bitwise_identical(full_run, walk, tmp_path, monkeypatch):
    """``tracker.predict``: frame 2's search is centred on the damped constant-velocity
    prediction from frames 0 and 1 (another result than the previous pose's), and a run
    interrupted before frame 2 resumes to the same poses (the pose before its start comes from
    the written frames)."""
    predict = ["--set", "tracker.predict=0.5", "--set", "overlays=0"]
    whole = tmp_path / "whole"
    assert run_module.main(["--data", str(walk), "--out", str(whole), *TINY, *predict]) == 0
    poses = np.load(whole / "poses.npy")
    plain = np.load(full_run[1] / "poses.npy")
    assert np.array_equal(poses[:2], plain[:2]) and not np.array_equal(poses[2], plain[2])
    out = tmp_path / "resumed"
    args = ["--data", str(walk), "--out", str(out), *TINY, *predict]
    track_frame = interrupt_at(monkeypatch, 2)
    with contextlib.redirect_stderr(io.StringIO()):
        assert run_module.main(args) == 130
    monkeypatch.setattr(Tracker, "track_frame", track_frame)
    assert run_module.main([*args, "--resume"]) == 0
    assert np.array_equal(np.load(out / "poses.npy"), poses)


def test_prediction_is_the_damped_step_within_the_limits(walk):
    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.data import load_sequence
    from torchtrack.track.tracker import TrackerConfig
    cams = load_sequence(walk).cameras
    tracker = Tracker(BodyModel(BodyShape.default()), cams, None, config=TrackerConfig(predict=0.5))
    prev, before = torch.zeros(31, dtype=tracker.dtype), torch.zeros(31, dtype=tracker.dtype)
    prev[3], before[3] = 100.0, 60.0                      # a translation (mm)
    assert tracker.predicted(prev, None) is prev
    assert float(tracker.predicted(prev, before)[3]) == pytest.approx(120.0)
    before[10] = 50.0                                     # a huge angular step: clamped to the limits
    out = tracker.predicted(prev, before)
    assert bool((out >= tracker.bounds.lower).all() and (out <= tracker.bounds.upper).all())
    assert float(out[10]) == float(tracker.bounds.lower[10])
    with pytest.raises(ValueError, match="tracker.predict"):
        TrackerConfig(predict=-1)


#: The demo's mean joint error on its 3-frame 160x120 render with the two-way term off (and so the
#: framework's hard geometry test, which the soft one needs the two-way term to replace), mm.
#: Regenerate (the full digits are ``summary.mean_error_mm`` in OUT/metrics.json):
#:     python -m torchtrack.run --set demo.frames=3 --set "demo.size=[160,120]" \
#:         --set likelihood.bidirectional_weight=0 --set likelihood.invalid_mode=hard --out /tmp/pin
#: The two-way silhouette term is off because its inner loop takes the widest vector code the
#: CPU has, with fused multiply-adds (torchtrack.likelihood.op), so its rounding, and through
#: the search the whole track, can differ between CPUs with and without AVX-512. Without it the
#: likelihood gives the same bits on either kernel set. With the per-pixel shadow test alone
#: and no failed-search check (``observe.shadow_floor=false tracker.recovery.enabled=false``) an
#: AVX-512 Xeon measured 77.26222 mm with the default kernels and 77.26218 mm with
#: TORCHTRACK_SIMD=scalar and ATEN_CPU_CAPABILITY=default (torch's non-vectorised kernels, which
#: round the observation's float32 sums differently), the same with 1 or 2 threads; with the
#: defaults, 33.38385 mm. The 0.5 mm tolerance is CPU-independent with a wide margin while still
#: catching any change to what the tracker does.
PINNED_DEMO_ERROR_MM = 33.3839


def test_demo_result_is_pinned(walk, tmp_path):
    """The demo's pipeline and settings (HPSO, 3 passes of 10 particles, the given start, the
    20-plate background model) on the fixed 3-frame render: the error the code produces."""
    out = tmp_path / "pinned"
    argv = [*DEMO, "--set", f"demo.cache={walk.parent}", "--set", "likelihood.bidirectional_weight=0",
            "--set", "likelihood.invalid_mode=hard", "--set", "overlays=0", "--overlay-video", "off", "--device", "cpu", "--quiet", "--out", str(out)]
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert run_module.main(argv) == 0
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["frames"] == 3 and summary["lost_frames"] == 0
    frames = json.loads((out / "metrics.json").read_text())["frames"]
    # 7200 a search, + 1 for the failed-search check (no frame is searched again here), + the
    # polish (tracker.descent_steps: up to 200 gradient steps and their start, stopped after 25
    # without gain, and the exact costs of the searched and the polished pose), + the one-arm
    # restarts (tracker.arm_restarts: 5 presets x 2 arms, 31 evaluations each and their exact
    # costs, then a polish of the cheapest)
    assert [f["researches"] for f in frames] == [0, 0, 0]
    polish, arms = (28, 203), 10 * 31 + 10
    assert summary["algo"] == "hpso"
    assert 7201 + 2 * polish[0] + arms <= summary["evaluations_per_frame"] <= 7201 + 2 * polish[1] + arms
    assert summary["mean_error_mm"] == pytest.approx(PINNED_DEMO_ERROR_MM, abs=0.5)


def test_bare_filters_get_the_bodys_spread(walk):
    """A PF() or APF() handed straight to the Tracker diffuses by the body's spread."""
    from torchtrack.body import BodyModel, BodyShape
    from torchtrack.data import load_sequence
    from torchtrack.optim.apf import APF
    from torchtrack.optim.pf import PF
    from torchtrack.track.optimisers import body_spread
    cams = load_sequence(walk).cameras
    for bare in (PF(particles=8), APF(particles=8, layers=2)):
        tracker = Tracker(BodyModel(BodyShape.default()), cams, bare)
        assert tuple(tracker.optimiser.noise_std) == tuple(body_spread())
    given = PF(particles=8, noise_std=0.5)
    assert Tracker(BodyModel(BodyShape.default()), cams, given).optimiser is given
