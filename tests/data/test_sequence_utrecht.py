"""utrecht4 layout: per-camera AVIs with empty-room plates and OpenCV XML calibration.

Only the first frames are decoded (the frame count needs one fast decoding pass per video).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from shared_data import shared_path
from torchtrack.data import FrameIndexError, load_sequence
from torchtrack.data.video import VideoReader


@pytest.fixture(scope="module")
def utrecht():
    return load_sequence(shared_path("multiview", "utrecht4"))


def test_layout(utrecht):
    assert utrecht.layout == "utrecht" and utrecht.name == "utrecht4"
    assert utrecht.num_views == 4 and utrecht.fps == 50
    assert utrecht.view_names == ("cam1", "cam2", "cam3", "cam4")
    assert utrecht.image_size == (486, 644)
    assert utrecht.cameras.image_size.tolist() == [[644, 486]] * 4
    assert utrecht.ground_truth is None and utrecht.body_shape is None


def test_first_frames(utrecht):
    frame = utrecht[0]
    assert frame.images.shape == (4, 3, 486, 644) and frame.images.dtype == torch.float32
    assert frame.masks is None and frame.index == 0
    assert 0 <= frame.images.min() and frame.images.max() <= 1
    assert frame.images.std() > 0.05  # real content, not a blank decode
    second = utrecht[1]
    assert second.index == 1 and not torch.equal(second.images, frame.images)


def test_frame_count(utrecht):
    # The AVI index lists 428 chunks, two of which are empty: 426 pictures decode (OpenCV's
    # reader returns the same 426).
    assert len(utrecht) == 426
    with pytest.raises(FrameIndexError, match="frame 426 out of range"):
        utrecht[426]


def test_background(utrecht):
    background = utrecht.background
    assert background is not None and background.num_views == 4 and background.fps == 50
    plate = background[0]
    assert plate.images.shape == (4, 3, 486, 644)
    assert not torch.equal(plate.images, utrecht[0].images)


def test_slice_is_lazy_view(utrecht):
    part = utrecht[100:200:4]
    assert len(part) == 25 and part.fps == 12.5
    assert part.frame_numbers[0] == 100 and part.ground_truth is None


def test_video_reader_index_exact():
    """Reading ahead, back and sequentially gives the same frames as OpenCV's decoder."""
    cv2 = pytest.importorskip("cv2")
    path = shared_path("multiview", "utrecht4", "cam2", "video.avi")
    capture = cv2.VideoCapture(str(path))
    reference = [capture.read()[1][..., ::-1].astype(np.int16) for _ in range(3)]
    capture.release()
    reader = VideoReader(path)
    assert reader.size == (644, 486) and reader.fps == 50
    order = [2, 0, 1, 2]  # ahead (skips 0, 1), back (restarts), then sequential
    frames = {t: reader.read(t).astype(np.int16) for t in order}
    for t in range(3):
        errors = [np.abs(frames[t] - ref).mean() for ref in reference]
        assert int(np.argmin(errors)) == t and errors[t] < 0.05, (t, errors)
    reader.close()
