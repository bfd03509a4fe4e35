"""The wider benchmark's catalogue, split and rig variants."""
import math

import pytest
import torch

from torchtrack.experiments.synthetic import default_rig, default_room
from torchtrack.experiments.synthetic.rig import DEFAULT_DISTANCE_MM, distance_rig
from torchtrack.experiments import benchmark as bm


def test_split_is_fixed_and_disjoint():
    tune, held, unseen = (set(bm.motion_names(s)) for s in bm.SPLITS)
    assert len(tune) >= 3 and len(held) >= 3 and len(unseen) >= 2
    assert not (tune & held) and not (tune & unseen) and not (held & unseen)
    assert {"dm_walk", "dm_kick", "dm_punch"} <= tune                 # the paper's motions are tuned on
    assert {bm.MOTIONS[m].file.split("/")[0] for m in unseen}.isdisjoint(
        {bm.MOTIONS[m].file.split("/")[0] for m in tune | held})     # a source of its own
    assert bm.split_of("amp_hop_30hz_d5000_320x240_2v") == "heldout"
    assert bm.split_of("dm_dance_a_30hz") == "tune"
    with pytest.raises(KeyError, match="not a benchmark motion"):
        bm.split_of("walk_60hz")


def test_sequence_names_leave_the_defaults_out():
    assert bm.sequence_name("dm_walk", 30.0) == "dm_walk_30hz"
    assert bm.sequence_name("amp_hop", 60.0, 5000.0, (320, 240), 2) == "amp_hop_60hz_d5000_320x240_2v"


@pytest.mark.parametrize("distance", [2500.0, DEFAULT_DISTANCE_MM, 5000.0])
def test_distance_rig_puts_the_corner_cameras_at_the_distance(distance):
    cams, room = distance_rig(4, (64, 48), distance_mm=distance)
    target = torch.tensor([0.0, 0.0, 1000.0], dtype=cams.centres.dtype)
    d = (cams.centres - target).norm(dim=1)
    assert torch.allclose(d, torch.full_like(d, distance), atol=1e-6)
    assert float(cams.centres[:, :2].abs().max()) == pytest.approx(room / 2 - 200.0)


def test_default_distance_is_the_default_rig():
    a = default_rig(4, (64, 48))
    b, room = distance_rig(4, (64, 48), distance_mm=DEFAULT_DISTANCE_MM)
    assert room == pytest.approx(5000.0) and torch.allclose(a.centres, b.centres, atol=1e-6)
    assert DEFAULT_DISTANCE_MM == pytest.approx(math.hypot(2300 * math.sqrt(2), 1500))


def test_room_furniture_moves_with_the_walls():
    small, big = default_room(), default_room(size_mm=8000.0)
    assert big.half_size_mm == 4000.0 and small.half_size_mm == 2500.0
    assert big.boxes.shape == small.boxes.shape
    size = lambda b: b[:, 1] - b[:, 0]   # noqa: E731
    assert torch.allclose(size(big.boxes), size(small.boxes))     # same furniture
    inner = lambda r: (r.half_size_mm - r.boxes[:, :, :2].abs().amax((1, 2)))   # noqa: E731
    assert torch.allclose(inner(big), inner(small))               # against its wall still
    with pytest.raises(ValueError, match="size_mm"):
        default_room(size_mm=500.0)
    with pytest.raises(ValueError, match="distance_mm > 1600"):
        distance_rig(4, (64, 48), distance_mm=1000.0)
