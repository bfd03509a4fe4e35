"""torchtrack's own layout: SequenceWriter round trip, partial sequences, slicing, errors."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml

from shared_data import shared_path
from torchtrack.body import BodyShape
from torchtrack.cameras import Cameras, load_cameras, save_cameras
from torchtrack.data import FrameIndexError, SequenceError, SequenceWriter, load_sequence

V, H, W, T = 3, 12, 16, 5


def make_cameras(width: int = W, height: int = H) -> Cameras:
    K = torch.tensor([[20.0, 0.0, width / 2], [0.0, 20.0, height / 2], [0.0, 0.0, 1.0]],
                     dtype=torch.float64).expand(V, 3, 3).clone()
    R = torch.eye(3, dtype=torch.float64).expand(V, 3, 3).clone()
    t = torch.tensor([[0.0, 0.0, 3000.0 + 100 * v] for v in range(V)], dtype=torch.float64)
    return Cameras(K=K, dist=torch.zeros(V, 5, dtype=torch.float64), R=R, t=t,
                   image_size=torch.tensor([[width, height]] * V), names=("left", "mid", "right"))


def levels(generator: torch.Generator, *shape: int) -> torch.Tensor:
    """Random images whose values are exactly k / 255."""
    return torch.randint(0, 256, shape, generator=generator).to(torch.float32) / 255


@pytest.fixture
def written(tmp_path):
    g = torch.Generator().manual_seed(7)
    data = {
        "images": levels(g, T, V, 3, H, W), "masks": levels(g, T, V, 1, H, W),
        "gt_masks": (levels(g, T, V, 1, H, W) > 0.5).float(),
        "background": levels(g, 2, V, 3, H, W),
        "joints": torch.randn(T, 15, 3, generator=g, dtype=torch.float64) * 500,
        "pose": torch.randn(31, generator=g, dtype=torch.float64),
        "std": torch.rand(31, generator=g, dtype=torch.float64),
        "limits": (-torch.rand(31, generator=g, dtype=torch.float64),
                   torch.rand(31, generator=g, dtype=torch.float64)),
    }
    shape = BodyShape.from_file(shared_path("golden", "body_shape.txt"))
    path = tmp_path / "seq"
    writer = SequenceWriter(path, make_cameras(), fps=60, name="walk")
    for t in range(T):
        assert writer.write_frame(data["images"][t], data["masks"][t]) == t
        writer.write_ground_truth_masks(data["gt_masks"][t])
    writer.write_background(data["background"][0])
    writer.write_background(data["background"][1:])
    writer.close(ground_truth=data["joints"], body_shape=shape, initial_pose=data["pose"],
                 pose_std=data["std"], pose_limits=data["limits"], renderer="test", seed=7)
    return path, data, shape


def test_round_trip(written):
    path, data, shape = written
    seq = load_sequence(path)
    assert seq.layout == "torchtrack" and seq.name == "walk" and seq.fps == 60
    assert len(seq) == T and seq.num_views == V and seq.image_size == (H, W)
    assert seq.view_names == ("left", "mid", "right")
    assert torch.equal(seq.cameras.K, make_cameras().K)
    for t, frame in enumerate(seq):
        assert frame.index == t
        assert frame.images.dtype == torch.float32
        assert torch.equal(frame.images, data["images"][t])
        assert torch.equal(frame.masks, data["masks"][t])
        assert torch.equal(seq.ground_truth_masks(t), data["gt_masks"][t])
    assert torch.equal(seq.ground_truth, data["joints"])
    assert torch.equal(seq.initial_pose, data["pose"])
    assert torch.equal(seq.pose_std, data["std"])
    assert torch.equal(seq.pose_limits[0], data["limits"][0])
    assert torch.equal(seq.pose_limits[1], data["limits"][1])
    assert torch.equal(seq.body_shape.limbs, shape.limbs)
    assert torch.equal(seq.body_shape.lengths, shape.lengths)
    assert seq.metadata == {"renderer": "test", "seed": 7}
    background = seq.background
    assert len(background) == 2 and background.ground_truth is None
    assert torch.equal(background[1].images, data["background"][1])
    assert background[0].masks is None
    index = yaml.safe_load((path / "sequence.yaml").read_text())
    assert index["complete"] is True and index["num_frames"] == T
    assert (path / "images" / "mid" / "000004.png").is_file()


def test_slicing(written):
    path, data, _ = written
    seq = load_sequence(path)
    part = seq[1:4]
    assert len(part) == 3 and part.fps == 60 and part.frame_numbers == range(1, 4)
    assert torch.equal(part.ground_truth, data["joints"][1:4])
    assert part[0].index == 0 and torch.equal(part[0].images, data["images"][1])
    every_other = seq[::2]
    assert len(every_other) == 3 and every_other.fps == 30
    assert torch.equal(every_other.ground_truth, data["joints"][::2])
    assert torch.equal(every_other[2].images, data["images"][4])
    nested = every_other[1:]
    assert nested.frame_numbers == range(2, 5, 2) and nested.fps == 30
    assert torch.equal(nested[-1].masks, data["masks"][4])
    assert torch.equal(seq[-1].images, data["images"][-1]) and seq[-1].index == T - 1
    assert len(seq[10:]) == 0 and seq[10:].ground_truth.shape == (0, 15, 3)
    assert torch.equal(part.ground_truth_masks(0), data["gt_masks"][1])
    assert len(part.background) == 2
    with pytest.raises(FrameIndexError, match="frame 3 out of range"):
        part[3]
    with pytest.raises(SequenceError, match="positive slice step"):
        seq[::-1]
    with pytest.raises(TypeError, match="int frame index or a slice"):
        seq["0"]


def test_partial_sequence_is_readable(tmp_path):
    g = torch.Generator().manual_seed(1)
    images = levels(g, 3, V, 1, H, W)
    writer = SequenceWriter(tmp_path / "s", make_cameras(), fps=25)
    with pytest.raises(SequenceError, match="no frames yet"):
        load_sequence(tmp_path / "s")
    writer.write_frame(images[0])
    writer.write_frame(images[1])
    seq = load_sequence(tmp_path / "s" / "sequence.yaml")
    assert len(seq) == 2 and seq[1].masks is None
    assert seq[0].images.shape == (V, 1, H, W)
    assert torch.equal(seq[1].images, images[1])
    assert yaml.safe_load((tmp_path / "s" / "sequence.yaml").read_text())["complete"] is False
    # A frame file written ahead of the index (a writer that died mid-frame) is ignored.
    (tmp_path / "s" / "images" / "left" / "000002.png").write_bytes(
        (tmp_path / "s" / "images" / "left" / "000000.png").read_bytes())
    assert len(load_sequence(tmp_path / "s")) == 2
    with writer:
        writer.write_frame(images[2])
    assert writer.closed and len(load_sequence(tmp_path / "s")) == 3


def test_writer_bad_input(tmp_path):
    writer = SequenceWriter(tmp_path / "s", make_cameras(), fps=30)
    with pytest.raises(ValueError, match=r"expected images \[V, C in \{1, 3\}, H, W\] = \[3, ., 12, 16\], got \[2, 3, 12, 16\]"):
        writer.write_frame(torch.zeros(2, 3, H, W))
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        writer.write_frame(torch.full((V, 3, H, W), 1.5))
    with pytest.raises(ValueError, match="float tensor"):
        writer.write_frame(torch.zeros(V, 3, H, W, dtype=torch.uint8))
    writer.write_frame(torch.zeros(V, 3, H, W))
    with pytest.raises(ValueError, match="with every frame or with none"):
        writer.write_frame(torch.zeros(V, 3, H, W), torch.zeros(V, 1, H, W))
    with pytest.raises(ValueError, match="expected 3 channels"):
        writer.write_frame(torch.zeros(V, 1, H, W))
    with pytest.raises(ValueError, match=r"expected ground_truth \[1, 15, 3\], got \[2, 15, 3\]"):
        writer.close(ground_truth=torch.zeros(2, 15, 3))
    with pytest.raises(ValueError, match=r"initial_pose of 31 numbers"):
        writer.close(initial_pose=torch.zeros(30))
    with pytest.raises(ValueError, match="metadata must be plain YAML values"):
        writer.close(scale=np.float32(2.0))
    writer.close()
    with pytest.raises(SequenceError, match="closed"):
        writer.write_frame(torch.zeros(V, 3, H, W))
    with pytest.raises(SequenceError, match="a sequence exists here"):
        SequenceWriter(tmp_path / "s", make_cameras(), fps=30)
    SequenceWriter(tmp_path / "s", make_cameras(), fps=30, overwrite=True)
    with pytest.raises(ValueError, match="fps > 0"):
        SequenceWriter(tmp_path / "t", make_cameras(), fps=0)


def _small_sequence(tmp_path):
    g = torch.Generator().manual_seed(3)
    with SequenceWriter(tmp_path / "s", make_cameras(), fps=30) as writer:
        writer.write_frame(levels(g, V, 3, H, W))
    return tmp_path / "s"


def test_reader_errors(tmp_path):
    path = _small_sequence(tmp_path)
    save_cameras(make_cameras(width=W + 2), path / "cameras.yaml")
    with pytest.raises(SequenceError, match=r"left.000000\.png: images are 16x12.*calibrated for 18x12"):
        load_sequence(path)
    save_cameras(make_cameras(), path / "cameras.yaml")
    index = yaml.safe_load((path / "sequence.yaml").read_text())
    index["views"] = ["left", "mid", "right", "top"]
    (path / "sequence.yaml").write_text(yaml.safe_dump(index))
    with pytest.raises(SequenceError, match=r"cameras\.yaml: no camera for views \['top'\]"):
        load_sequence(path)
    index["views"] = ["left", "mid"]
    (path / "sequence.yaml").write_text(yaml.safe_dump(index))
    seq = load_sequence(path)  # a subset of the cameras is a valid choice of views
    assert seq.num_views == 2 and seq.cameras.names == ("left", "mid")
    index["views"] = ["left", "mid", "right"]
    index["num_frames"] = 2
    (path / "sequence.yaml").write_text(yaml.safe_dump(index))
    with pytest.raises(SequenceError, match=r"missing images frame \(expected 2 frames"):
        load_sequence(path)
    index["num_frames"] = 1
    (path / "sequence.yaml").write_text(yaml.safe_dump(index))
    (path / "images" / "mid" / "000000.png").rename(path / "images" / "mid.png")
    with pytest.raises(SequenceError, match=r"images.mid: no numbered image files"):
        load_sequence(path)


def test_reader_bad_index_file(tmp_path):
    path = _small_sequence(tmp_path)
    (path / "sequence.yaml").write_text("format: something.else\n")
    with pytest.raises(SequenceError, match=r"sequence\.yaml: expected format: torchtrack\.sequence"):
        load_sequence(path)
    (path / "sequence.yaml").write_text("format: torchtrack.sequence\nversion: 9\n")
    with pytest.raises(SequenceError, match="unsupported version 9"):
        load_sequence(path)


def test_golden_cameras_round_trip(tmp_path):
    """Real calibration with distortion survives the writer exactly (float64)."""
    cameras = load_cameras(shared_path("golden", "cal"), image_size=(W, H))
    with SequenceWriter(tmp_path / "g", cameras, fps=60) as writer:
        writer.write_frame(torch.ones(4, 1, H, W))
    seq = load_sequence(tmp_path / "g")
    assert torch.equal(seq.cameras.dist, cameras.dist) and torch.equal(seq.cameras.R, cameras.R)
    assert torch.equal(seq[0].images, torch.ones(4, 1, H, W))


def test_views_stored_as_videos(tmp_path):
    """images/<view>.mp4 instead of a frame folder: read frame by index, sliced lazily."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    width, height, frames = 32, 16, 4
    path = _small_sequence(tmp_path)
    save_cameras(make_cameras(width, height), path / "cameras.yaml")
    index = yaml.safe_load((path / "sequence.yaml").read_text())
    index.update(images="videos", num_frames=frames)
    (path / "sequence.yaml").write_text(yaml.safe_dump(index))
    (path / "videos").mkdir()
    expected = []
    for view in ("left", "mid", "right"):
        writer = imageio_ffmpeg.write_frames(str(path / "videos" / f"{view}.mp4"), (width, height),
                                             fps=30, codec="libx264", macro_block_size=1,
                                             pix_fmt_out="yuv444p", output_params=["-qp", "0"])
        writer.send(None)
        clip = []
        for t in range(frames):
            image = np.full((height, width, 3), 40 * t + 20, np.uint8)
            image[:, : width // 2, 0] = 200 - 30 * t  # some structure, one frame apart
            writer.send(np.ascontiguousarray(image))
            clip.append(image)
        writer.close()
        expected.append(np.stack(clip))
    expected = torch.from_numpy(np.stack(expected, 1)).permute(0, 1, 4, 2, 3).float() / 255
    seq = load_sequence(path)
    assert len(seq) == frames and seq[0].images.shape == (V, 3, height, width)
    # Lossless H.264 in YUV: RGB -> YUV -> RGB rounding only (frames differ by >= 30 levels).
    for t in (2, 0, 3):  # ahead, back, ahead
        assert (seq[t].images - expected[t]).abs().max() <= 6 / 255, t
    assert (seq[1::2][1].images - expected[3]).abs().max() <= 6 / 255


def test_frame_after_looks_past_the_slice(written):
    path, data, _ = written
    seq = load_sequence(path)
    one = seq[1:2]                       # a one-frame --frames slice of the 60 Hz recording
    frame, seconds = one.frame_after(0, 0.25)
    assert torch.equal(frame.images, data["images"][T - 1]) and torch.equal(frame.masks, data["masks"][T - 1])
    assert seconds == pytest.approx((T - 2) / 60)             # capped at the recording's last frame
    frame, seconds = seq[::2].frame_after(0, 1 / 30)           # 30 Hz view: one of its frames ahead
    assert torch.equal(frame.images, data["images"][2]) and seconds == pytest.approx(2 / 60)
    frame, seconds = seq.frame_after(0, 0.0)                   # at least one frame ahead
    assert torch.equal(frame.images, data["images"][1]) and seconds == pytest.approx(1 / 60)
    assert seq.frame_after(T - 1, 0.25) is None and seq[-1:].frame_after(0, 0.25) is None
