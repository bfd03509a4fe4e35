import hashlib

import numpy as np
import pytest
import torch

from torchtrack.data import load_sequence
from torchtrack.synth import main


def _digest(folder):
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture(scope="module")
def sequence_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "walk"
    rc = main(["--motion", "builtin:walk", "--frames", "10:13", "--size", "160x120",
               "--background-frames", "2", "--seed", "3", "--quiet", "--out", str(out)])
    assert rc == 0
    return out


def test_end_to_end_sequence(sequence_dir):
    seq = load_sequence(sequence_dir)
    assert len(seq) == 3 and seq.num_views == 4 and seq.fps == 60.0
    assert seq.ground_truth.shape == (3, 15, 3)
    assert seq.body_shape is not None and seq.initial_pose.shape == (31,)
    assert not seq.has_masks  # the tracker must build its own silhouettes
    assert len(seq.background) == 2
    frame = seq[0]
    assert frame.images.shape == (4, 3, 120, 160) and frame.masks is None
    gt_masks = seq.ground_truth_masks(0)
    assert gt_masks.shape == (4, 1, 120, 160) and float(gt_masks.mean()) > 0.01
    # ground truth in the cameras' world: joints project inside the true masks
    proj = seq.cameras.project(seq.ground_truth[0][None].to(seq.cameras.dtype))
    px = (proj.uv[:, 0] + 0.5).floor().long()
    v = torch.arange(4)[:, None].expand(-1, 15)
    assert float(gt_masks[v, 0, px[..., 1], px[..., 0]].mean()) >= 0.95
    # the person stands on the floor in the middle of the room
    assert float(seq.ground_truth[..., 2].min()) > 0 and float(seq.ground_truth[..., :2].abs().max()) < 1500
    oracle = np.load(sequence_dir / "ground_truth" / "oracle_poses.npy")
    assert oracle.shape == (3, 31)
    assert np.allclose(oracle[0], seq.initial_pose.numpy())
    residual = np.load(sequence_dir / "ground_truth" / "oracle_residual.npy")
    assert residual.shape == (3,) and float(residual.max()) < 30.0
    assert seq.metadata["synthetic"]["seed"] == 3


def test_same_seed_identical_files(sequence_dir, tmp_path):
    again = tmp_path / "again"
    assert main(["--motion", "builtin:walk", "--frames", "10:13", "--size", "160x120",
                 "--background-frames", "2", "--seed", "3", "--quiet", "--out", str(again)]) == 0
    assert _digest(again) == _digest(sequence_dir)


def test_other_seed_other_noise(tmp_path):
    args = ["--motion", "builtin:walk", "--frames", "0:1", "--size", "48x36",
            "--background-frames", "0", "--quiet"]
    assert main(args + ["--seed", "1", "--out", str(tmp_path / "a")]) == 0
    assert main(args + ["--seed", "2", "--out", str(tmp_path / "b")]) == 0
    a, b = load_sequence(tmp_path / "a")[0].images, load_sequence(tmp_path / "b")[0].images
    assert not torch.equal(a, b) and float((a - b).abs().mean()) < 0.05


@pytest.mark.parametrize("flag, value", [("--frames", "1-5"), ("--frames", "a:b"),
                                         ("--size", "640*480"), ("--size", "8x8"),
                                         ("--views", "9"), ("--fps", "-3")])
def test_bad_arguments_exit_2(flag, value, tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        main(["--motion", "builtin:walk", flag, value, "--out", str(tmp_path / "x")])
    assert err.value.code == 2
    assert flag in capsys.readouterr().err


def test_unknown_motion_and_empty_frames(tmp_path, capsys):
    assert main(["--motion", str(tmp_path / "nope.bvh"), "--out", str(tmp_path / "x")]) == 1   # a missing file
    assert "nope.bvh" in capsys.readouterr().err
    assert main(["--motion", "foo.xyz", "--out", str(tmp_path / "x")]) == 2
    assert "format" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--motion", "builtin:walk", "--frames", "5000:6000", "--out", str(tmp_path / "x")])
    assert "selects no frames" in capsys.readouterr().err
