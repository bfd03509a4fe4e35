"""Brown/bodytrack layout: the golden one-frame sequence and injected errors."""
from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from PIL import Image

from shared_data import shared_path
from torchtrack.body import BodyModel, BodyShape
from torchtrack.cameras import load_cameras
from torchtrack.data import FrameIndexError, SequenceError, load_sequence


@pytest.fixture(scope="module")
def brown_path():
    return shared_path("golden", "brown_layout")


@pytest.fixture(scope="module")
def brown(brown_path):
    return load_sequence(brown_path)


@pytest.fixture
def brown_copy(brown_path, tmp_path):
    target = tmp_path / "brown"
    shutil.copytree(brown_path, target)
    for p in target.rglob("*"):  # the shared data is read-only
        p.chmod(0o755 if p.is_dir() else 0o644)
    return target


def test_layout_and_sizes(brown, brown_path):
    assert brown.layout == "brown"
    assert len(brown) == 1 and brown.num_views == 4
    assert brown.image_size == (480, 640)
    assert brown.path == brown_path and brown.name == "brown_layout"
    assert brown.ground_truth is None and brown.background is None
    assert brown.cameras.image_size.tolist() == [[640, 480]] * 4


def test_images_and_masks_exact(brown):
    obs = np.load(shared_path("golden", "observation.npz"))
    frame = brown[0]
    assert frame.index == 0
    assert frame.images.shape == (4, 1, 480, 640) and frame.images.dtype == torch.float32
    expected = torch.from_numpy(obs["images"]).to(torch.float32) / 255
    assert torch.equal(frame.images[:, 0], expected)
    assert frame.masks.shape == (4, 1, 480, 640)
    assert torch.equal(frame.masks[:, 0], torch.from_numpy(obs["fg"]).to(torch.float32))


def test_cameras_equal_golden(brown):
    cams = np.load(shared_path("golden", "cameras.npz"))
    for key, ours in (("K", brown.cameras.K), ("dist", brown.cameras.dist),
                      ("R", brown.cameras.R), ("t", brown.cameras.t)):
        assert torch.equal(ours, torch.from_numpy(cams[key])), key
    golden_cal = load_cameras(shared_path("golden", "cal"))
    assert torch.equal(brown.cameras.K, golden_cal.K)


def test_body_and_pose_files(brown):
    shape = BodyShape.from_file(shared_path("golden", "body_shape.txt"))
    assert torch.equal(brown.body_shape.limbs, shape.limbs)
    assert torch.equal(brown.body_shape.lengths, shape.lengths)
    true_pose = torch.from_numpy(np.load(shared_path("golden", "observation.npz"))["true_pose"])
    assert brown.initial_pose.shape == (31,) and brown.initial_pose.dtype == torch.float64
    torch.testing.assert_close(brown.initial_pose, true_pose, atol=1e-9, rtol=0)
    values = np.loadtxt(shared_path("golden", "brown_layout", "PoseParameters.txt"))
    assert torch.equal(brown.pose_std, torch.from_numpy(values[:31]))
    lower, upper = brown.pose_limits
    assert torch.equal(lower, torch.from_numpy(values[31:62]))
    assert torch.equal(upper, torch.from_numpy(values[62:]))
    joints = BodyModel(brown.body_shape).double()(brown.initial_pose[None]).joints
    assert joints.shape == (1, 15, 3) and torch.isfinite(joints).all()


def test_frame_out_of_range(brown):
    with pytest.raises(FrameIndexError, match=r"frame 1 out of range"):
        brown[1]
    with pytest.raises(IndexError, match=r"frame -2 out of range"):
        brown[-2]
    assert brown[-1].index == 0
    assert [f.index for f in brown] == [0]


def test_missing_calibration_file(brown_copy):
    (brown_copy / "CALIB" / "Camera3.cal").unlink()
    with pytest.raises(SequenceError, match=r"Camera3\.cal.*not found.*CAM3"):
        load_sequence(brown_copy)


def test_extra_cam_folder(brown_copy):
    shutil.copytree(brown_copy / "CAM1", brown_copy / "CAM5")
    with pytest.raises(SequenceError, match=r"Camera5\.cal"):
        load_sequence(brown_copy)


def test_extra_calibration_file(brown_copy):
    shutil.rmtree(brown_copy / "CAM4")
    shutil.rmtree(brown_copy / "FG4")
    with pytest.raises(SequenceError, match=r"Camera4\.cal.*expected 3 cameras"):
        load_sequence(brown_copy)


def test_wrong_image_size(brown_copy):
    path = brown_copy / "CAM2" / "image0000.bmp"
    Image.new("L", (320, 240)).save(path)
    with pytest.raises(SequenceError, match=r"CAM2.image0000\.bmp.*320x240"):
        load_sequence(brown_copy)


def test_mask_size_differs(brown_copy):
    Image.new("L", (320, 240)).save(brown_copy / "FG3" / "image0000.bmp")
    with pytest.raises(SequenceError, match=r"FG3.image0000\.bmp"):
        load_sequence(brown_copy)


def test_truncated_bmp(brown_copy):
    path = brown_copy / "CAM3" / "image0000.bmp"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SequenceError, match=r"CAM3.image0000\.bmp.*truncated"):
        load_sequence(brown_copy)[0]


def test_missing_frame_in_one_view(brown_copy):
    for view in ("CAM1", "CAM2", "CAM3"):
        shutil.copy(brown_copy / view / "image0000.bmp", brown_copy / view / "image0001.bmp")
    with pytest.raises(SequenceError, match=r"CAM4.*1 frames.*has 2"):
        load_sequence(brown_copy)


def test_gap_in_numbering(brown_copy):
    for view in ("CAM1", "CAM2", "CAM3", "CAM4"):
        shutil.copy(brown_copy / view / "image0000.bmp", brown_copy / view / "image0002.bmp")
    with pytest.raises(SequenceError, match=r"image0001\.bmp: missing frame file"):
        load_sequence(brown_copy)


def test_bad_initial_pose(brown_copy):
    (brown_copy / "InitialPose.txt").write_text("0 " * 30)
    with pytest.raises(SequenceError, match=r"InitialPose\.txt: expected 31 numbers.*got 30"):
        load_sequence(brown_copy)


def test_optional_files_absent(brown_copy):
    for name in ("BodyShapeParameters.txt", "InitialPose.txt", "PoseParameters.txt"):
        (brown_copy / name).unlink()
    for view in range(1, 5):
        shutil.rmtree(brown_copy / f"FG{view}")
    seq = load_sequence(brown_copy)
    assert seq.body_shape is None and seq.initial_pose is None
    assert seq.pose_std is None and seq.pose_limits is None
    assert seq[0].masks is None


def test_not_a_sequence(tmp_path):
    with pytest.raises(SequenceError, match=r"no known sequence layout"):
        load_sequence(tmp_path)
    with pytest.raises(SequenceError, match=r"not found"):
        load_sequence(tmp_path / "nothing")
