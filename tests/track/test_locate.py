"""locate_person: the coarse visual hull on the golden Brown-layout frame and on empty masks."""
from __future__ import annotations

import pytest
import torch

from shared_data import shared_path
from torchtrack.data import load_sequence
from torchtrack.track.locate import PersonLocation, locate_person


@pytest.fixture(scope="module")
def brown():
    return load_sequence(shared_path("golden", "brown_layout"))


def test_golden_masks_locate_the_person(brown, device):
    frame = brown[0].to(device=device)
    cameras = brown.cameras.to(device=device)
    loc = locate_person(frame.masks, cameras)
    assert isinstance(loc, PersonLocation)
    assert loc.found and loc.views == 4 and loc.voxels > 50
    assert loc.centre.shape == (3,) and loc.centre.device.type == device.type
    pelvis = brown.initial_pose[3:6].to(loc.centre)                   # true pelvis, mm
    assert float((loc.centre[:2] - pelvis[:2]).norm()) < 150.0
    # the true pose's feet are ~40 mm and its head top ~1690 mm above the floor
    assert -150.0 <= loc.bottom <= 250.0
    assert 1450.0 <= loc.top <= 1950.0
    assert loc.bottom < float(loc.centre[2]) < loc.top


def test_empty_masks_are_not_found(brown):
    masks = torch.zeros_like(brown[0].masks)
    loc = locate_person(masks, brown.cameras)
    assert not loc.found and loc.views == 0 and loc.voxels == 0
    assert loc.centre.shape == (3,)


def test_one_view_is_not_enough(brown):
    masks = brown[0].masks.clone()
    masks[1:] = 0                       # only the first view still sees the person
    loc = locate_person(masks, brown.cameras, min_views=2)
    assert not loc.found and loc.views == 1
    assert locate_person(brown[0].masks, brown.cameras, min_views=4).found


def test_small_blobs_are_below_min_pixels(brown):
    masks = brown[0].masks
    counts = masks.flatten(1).sum(1)
    loc = locate_person(masks, brown.cameras, min_pixels=int(counts.max()) + 1)
    assert not loc.found and loc.views == 0


def test_the_first_search_for_a_chosen_person_reaches_past_a_metre(brown):
    """``person_near`` 1.5 m from the person: the first frame still finds them (the search
    looks 2.5 m around the point), and once tracked the search narrows to where they were."""
    from torchtrack.body import BodyModel
    from torchtrack.track import Tracker, TrackerConfig
    pelvis = brown.initial_pose[3:6].double()
    near = (float(pelvis[0]) + 1500.0, float(pelvis[1]), 1000.0)
    tracker = Tracker(BodyModel(brown.body_shape), brown.cameras, None, config=TrackerConfig(person_near=near))
    from types import SimpleNamespace
    frame = SimpleNamespace(foreground=brown[0].masks)      # an observation's foreground
    loc = tracker.locate(frame)
    assert loc.found and float((loc.centre[:2] - pelvis[:2].to(loc.centre)).norm()) < 150.0
    tracker._last_centre = pelvis.to(tracker.cameras.dtype) + torch.tensor([1500.0, 0.0, 0.0], dtype=tracker.cameras.dtype)
    assert not tracker.locate(frame).found        # 1.5 m from where they were: not the same person
    # the same 0.9 m search around a point given for one call (the motion cue's later frame)
    tracker._last_centre = None
    away = pelvis.to(tracker.cameras.dtype) + torch.tensor([1500.0, 0.0, 0.0], dtype=tracker.cameras.dtype)
    assert not tracker.locate(frame, near_person=away).found
    assert tracker.locate(frame, near_person=pelvis.to(tracker.cameras.dtype)).found
