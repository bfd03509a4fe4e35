"""python -m torchtrack.run --videos DIR --calibration FILE on a short real clip."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.shared_data import shared_path
from torchtrack.run import main


def test_videos_without_calibration_is_a_usage_error(tmp_path, capsys):
    assert main(["--videos", str(tmp_path), "--out", str(tmp_path / "run")]) == 2
    assert "--calibration" in capsys.readouterr().err


def test_data_and_videos_together_is_a_usage_error(tmp_path, capsys):
    assert main(["--data", str(tmp_path), "--videos", str(tmp_path), "--calibration", "x.toml"]) == 2
    assert "either --data" in capsys.readouterr().err


@pytest.mark.slow
def test_recording_from_keypoints(tmp_path, capsys):
    root = shared_path("multiview", "pose2sim_multi")
    trc = root / "reference" / "man_0-100.trc"
    out = tmp_path / "run"
    code = main(["--videos", str(root / "videos"), "--calibration", str(root / "calibration" / "Calib.qca.txt"),
                 "--scale", "0.125", "--init", f"keypoints:{trc}", "--frames", "0:2", "--quiet",
                 "--set", "optim.passes=1", "--set", "optim.inertia_c=5", "--set", "recording.scale=0.125",
                 "--set", "observe.plate.samples=8", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "cam01.mp4 -> cam01" in err and "fitted to the keypoints" in err and "scene centre" in err
    joints = np.load(out / "joints.npy")
    assert joints.shape == (2, 15, 3) and np.isfinite(joints).all()
    assert (out / "body_shape.txt").is_file()
    assert (out / "overlay.mp4").stat().st_size > 1000 and (out / "viewer.html").stat().st_size > 1000
    config = json.loads(json.dumps(__import__("yaml").safe_load((out / "config.yaml").read_text())))
    assert config["recording"]["scale"] == 0.125 and config["observe"]["edge_gate"] == 6


def test_recordings_get_the_detector_where_it_is_installed(monkeypatch, capsys):
    from torchtrack.config import RunConfig, merge
    from torchtrack.observe import detector
    from torchtrack.track.api import recording_defaults

    monkeypatch.setattr(detector, "detector_available", lambda: True)
    assert recording_defaults(RunConfig()).observe.detector.name == "mediapipe"
    assert "MediaPipe Pose's 2D keypoints" in capsys.readouterr().err
    chosen = merge(RunConfig(), {"observe": {"detector": {"name": "none"}}})
    assert recording_defaults(chosen).observe.detector.name == "none"     # the user's choice is kept
    assert RunConfig().observe.detector.name == "auto" and not RunConfig().observe.detector.enabled
    monkeypatch.setattr(detector, "detector_available", lambda: False)
    assert recording_defaults(RunConfig()).observe.detector.name == "none"
    assert "pip install mediapipe==0.10.14" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("first", [0, 40])
def test_recording_starts_from_the_detector(tmp_path, capsys, first):
    """--init auto on three frames of Pose2Sim's demo: the start and the body come from the
    detector's triangulated keypoints, and the man's limbs end near the reference. From frame 40
    the plate-free foreground has no hull of the man (he keeps still) and a phantom of clutter
    nearer the scene centre; the detector finds him in a cut of the floor."""
    from torchtrack.observe.detector import detector_available
    if not detector_available():
        pytest.skip("MediaPipe is not installed (pip install mediapipe==0.10.14, Python 3.8-3.12)")
    from torchtrack.body import JOINT_NAMES
    from torchtrack.track.start import keypoint_joints

    root = shared_path("multiview", "pose2sim_multi")
    out = tmp_path / "run"
    code = main(["--videos", str(root / "videos"), "--calibration", str(root / "calibration" / "Calib.qca.txt"),
                 "--scale", "0.25", "--init", "auto", "--frames", f"{first}:{first + 3}", "--quiet",
                 "--set", "observe.plate.samples=16", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0, err
    if first == 0:          # three frames whose joints three views agree on: the body is fitted to them
        assert "body shape fitted to the detector's keypoints" in err
    joints = np.load(out / "joints.npy")
    reference = keypoint_joints(root / "reference" / "man_0-100.trc", [first, first + 1, first + 2]).numpy()
    limbs = [JOINT_NAMES.index(n) for n in ("l_elbow", "l_wrist", "r_elbow", "r_wrist",
                                            "l_knee", "l_ankle", "r_knee", "r_ankle")]
    error = np.linalg.norm(joints[:, limbs] - reference[:, limbs], axis=-1).mean()
    assert error < 90.0, (first, error)


def test_a_hull_too_tall_for_a_person_gives_the_default_body(monkeypatch):
    """Where the visual hull's height is not a person's (clutter joined to them, or a phantom),
    the body stays the default adult and the line says why; a person's height scales it."""
    from torchtrack.body import BodyShape
    from torchtrack.body.fit import estimate_stature
    from torchtrack.config import RunConfig, merge
    from torchtrack.track import api

    cfg = merge(RunConfig(), {"recording": {"videos": "v", "calibration": "c"},
                              "observe": {"detector": {"name": "none"}}})
    monkeypatch.setattr(api, "hull_stature", lambda tracker, sequence: (2400.0, 8))
    shape, line = api.recording_shape(cfg, sequence=None, tracker=object())
    assert shape.lengths.tolist() == BodyShape.default().lengths.tolist()
    assert "2.40 m, is not a person's" in line
    monkeypatch.setattr(api, "hull_stature", lambda tracker, sequence: (1600.0, 8))
    shape, line = api.recording_shape(cfg, sequence=None, tracker=object())
    assert abs(estimate_stature(shape.lengths) - 1600.0) < 50.0 and "1.60 m" in line
