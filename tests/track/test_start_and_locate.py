"""Starting a recording (shape and pose from keypoints), locating the person nearest a point,
and the edge map gated by the foreground."""
from __future__ import annotations

import pytest
import torch

from tests.shared_data import shared_path
from torchtrack.body import BodyModel, BodyShape, canonical_pose
from torchtrack.data.frame import Frame
from torchtrack.observe import observe
from torchtrack.track.locate import locate_person, scene_centre
from torchtrack.track.start import keypoint_joints, pose_from_keypoints, shape_from_height, shape_from_keypoints


def _rig():
    from torchtrack.cameras import Cameras
    import math
    Ks, Rs, ts = [], [], []
    for k in range(4):
        a = 2 * math.pi * k / 4
        centre = torch.tensor([3000 * math.cos(a), 3000 * math.sin(a), 1200.0], dtype=torch.float64)
        look = torch.tensor([0.0, 0.0, 900.0], dtype=torch.float64) - centre
        z = look / look.norm()
        x = torch.cross(z, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), dim=0)
        x = x / x.norm()
        y = torch.cross(z, x, dim=0)
        R = torch.stack([x, y, z])
        Rs.append(R)
        ts.append(-R @ centre)
        Ks.append(torch.tensor([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]], dtype=torch.float64))
    return Cameras(torch.stack(Ks), torch.zeros(4, 5, dtype=torch.float64), torch.stack(Rs), torch.stack(ts),
                   torch.tensor([[160, 120]] * 4))


def _foreground_of(cameras, boxes):
    """[V, 1, H, W] foreground of upright boxes (centre xy, half-width) from z 0 to 1700."""
    H, W = 120, 160
    fg = torch.zeros(4, 1, H, W)
    for (cx, cy), r in boxes:
        g = torch.stack(torch.meshgrid(torch.linspace(cx - r, cx + r, 12), torch.linspace(cy - r, cy + r, 12),
                                       torch.linspace(0, 1700, 40), indexing="ij"), -1).reshape(1, -1, 3).double()
        uv = cameras.project(g).uv.round().long()
        for v in range(4):
            u, w = uv[v, 0, :, 0].clamp(0, W - 1), uv[v, 0, :, 1].clamp(0, H - 1)
            fg[v, 0, w, u] = 1.0
    from torchtrack.observe.background import dilate
    return dilate(fg, 5)                                             # solid silhouettes


def test_scene_centre_of_a_ring_rig():
    c = scene_centre(_rig())
    assert float(c[:2].norm()) < 1.0 and abs(float(c[2]) - 900.0) < 1e-6


def test_locate_near_keeps_the_nearest_person():
    cams = _rig()
    fg = _foreground_of(cams, [((0.0, 0.0), 200.0), ((0.0, 1000.0), 200.0)])
    near = locate_person(fg, cams, near=torch.tensor([0.0, 0.0, 900.0], dtype=torch.float64), half_extent_mm=1500)
    assert near.found and float(near.centre[:2].norm()) < 150
    other = locate_person(fg, cams, near=torch.tensor([0.0, 1100.0, 900.0], dtype=torch.float64), half_extent_mm=1500)
    assert other.found and abs(float(other.centre[1]) - 1000) < 350
    second = locate_person(fg, cams, near=torch.tensor([0.0, 0.0, 900.0], dtype=torch.float64), half_extent_mm=1500,
                           rank=1)
    assert second.found and abs(float(second.centre[1]) - 1000) < 150
    none = locate_person(fg, cams, near=torch.tensor([0.0, 0.0, 900.0], dtype=torch.float64), half_extent_mm=1500,
                         rank=9)
    assert not none.found                                          # fewer people (and hull phantoms) than that


def test_edge_gate_removes_edges_away_from_the_foreground():
    images = torch.zeros(1, 3, 40, 40)
    images[:, :, 5:10, 5:10] = 1.0                                   # clutter far from the person
    images[:, :, 25:35, 25:35] = 1.0                                 # the person
    masks = torch.zeros(1, 1, 40, 40)
    masks[:, :, 25:35, 25:35] = 1.0
    frame = Frame(images, masks, 0)
    plain = observe(frame)
    gated = observe(frame, edge_gate=3)
    assert float(plain.edges[0, 0, 3:12, 3:12].max()) > 0.5
    assert float(gated.edges[0, 0, 3:12, 3:12].max()) == 0.0
    assert torch.equal(gated.edges[0, 0, 24:36, 24:36], plain.edges[0, 0, 24:36, 24:36])


def test_pose_and_shape_from_the_model_s_own_joints():
    shape = BodyShape.default(1800.0)
    model = BodyModel(shape)
    pose = canonical_pose(shape, translation=torch.tensor([100.0, -50.0, 950.0], dtype=torch.float64))
    joints = model(pose[None]).joints[0]
    fitted = shape_from_keypoints(joints[None].repeat(3, 1, 1))
    assert torch.allclose(fitted.lengths, shape.lengths, atol=1e-6)
    found = pose_from_keypoints(shape, joints)
    assert float((model(found[None]).joints[0] - joints).norm(dim=-1).max()) < 1.0
    with pytest.raises(ValueError, match="stature"):
        shape_from_keypoints(joints[None] * 0.001)
    assert abs(float(shape_from_height(5000.0).lengths.sum()) - float(BodyShape.default(2300.0).lengths.sum())) < 1e-9


def test_keypoints_of_the_real_reference():
    trc = shared_path("multiview", "pose2sim_multi", "reference", "man_0-100.trc")
    joints = keypoint_joints(trc, [0, 50, 99])
    assert joints.shape == (3, 15, 3) and bool(torch.isfinite(joints).all())
    shape = shape_from_keypoints(keypoint_joints(trc, list(range(100))))
    from torchtrack.body.fit import estimate_stature
    assert 1500 < estimate_stature(shape.lengths) < 2000
    with pytest.raises(ValueError, match="none of the tracked frames"):
        keypoint_joints(trc, [500, 501])


def test_hull_stature_is_the_tallest_hull_over_the_first_second():
    """Up to 8 frames spread over the first second; the tallest hull plus one voxel; frames
    where nobody is found are left out, and none found gives None. After the first hull found,
    each frame's is the one nearest that person (as in tracking), not the wide first search's."""
    from types import SimpleNamespace

    from torchtrack.track.api import hull_stature
    heights = {1: 1500.0, 4: 1620.0, 8: 1580.0}
    asked, near = [], []

    class FakeTracker:
        def observation(self, sequence, t):
            asked.append(t)
            return t

        def locate(self, t, near_person=None):
            near.append(near_person)
            h = heights.get(t)
            return SimpleNamespace(found=h is not None, top=(h or 0.0), bottom=0.0, centre=f"centre {t}")

    seq = type("Seq", (), {"fps": 10.0, "__len__": lambda self: 100})()
    stature, seen = hull_stature(FakeTracker(), seq)
    assert asked == [0, 1, 3, 4, 5, 6, 8, 9] and seen == 2 + 1 and stature == 1620.0 + 50.0
    assert near == [None, None] + ["centre 1"] * 6
    heights.clear()
    assert hull_stature(FakeTracker(), seq) == (None, 0)


def test_a_fresh_search_starts_from_the_detections():
    """With 2D keypoints in the observation, a lost track's fresh search (and an automatic
    start) fits the pose to their triangulation: here exact detections of a walking pose, on
    an empty foreground that the silhouette search could not place anyone in."""
    from torchtrack.body import BodyModel, BodyShape, canonical_pose
    from torchtrack.observe.observation import Observation
    from torchtrack.track import Tracker, make_optimiser
    from tests.made_runs import ring_cameras

    cameras = ring_cameras(4, size=(320, 240))
    model = BodyModel(BodyShape.default()).double()
    pose = canonical_pose(model.shape, heading=0.7, translation=torch.tensor([100.0, -50.0, 950.0]),
                          dtype=torch.float64)
    pose[[10, 13]] = torch.tensor([0.4, -0.3], dtype=torch.float64)   # some joints bent
    joints = model(pose[None]).joints[0]
    uv = cameras.project(joints[None]).uv[:, 0]
    keypoints = torch.cat([uv, torch.full_like(uv[..., :1], 0.9)], -1)
    keypoints[:, 2, 2] = 0.0                                           # no head top, as BlazePose
    observation = Observation(edges=torch.zeros(4, 1, 240, 320, dtype=torch.float64),
                              foreground=torch.zeros(4, 1, 240, 320, dtype=torch.float64),
                              image_size=(240, 320), foreground_source="background", keypoints=keypoints)
    tracker = Tracker(model, cameras, make_optimiser("hpso", particles=10, inertia_c=5, passes=1))
    found, evaluations = tracker.search_afresh(observation, torch.Generator().manual_seed(0))
    assert found is not None and evaluations > 0
    error = (model(found[None]).joints[0] - joints).norm(dim=-1)
    assert float(error.mean()) < 25.0, error
    without = Observation(edges=observation.edges, foreground=observation.foreground, image_size=(240, 320))
    assert tracker.search_afresh(without, torch.Generator().manual_seed(0)) == (None, 0)   # nobody seen
