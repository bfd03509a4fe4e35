"""The likelihood's 2D keypoint term (torchtrack.likelihood.keypoints, PoseCost)."""
import dataclasses

import pytest
import torch

from torchtrack.body import BodyModel, BodyShape, canonical_pose
from torchtrack.likelihood import FRAMEWORK_LIKELIHOOD, PoseCost
from torchtrack.likelihood.keypoints import keypoint_cost
from torchtrack.observe.observation import Observation
from tests.made_runs import ring_cameras


def _setup(size=(320, 240)):
    cameras = ring_cameras(3, size=size)
    model = BodyModel(BodyShape.default()).double()
    pose = canonical_pose(model.shape, translation=torch.tensor([0.0, 0.0, 950.0]), dtype=torch.float64)
    joints = model(pose[None]).joints[0]
    uv = cameras.project(joints[None]).uv[:, 0]
    keypoints = torch.cat([uv, torch.ones_like(uv[..., :1])], -1)          # [V, 15, 3]
    return cameras, model, pose, joints, keypoints


def test_zero_at_the_detections_and_bounded_far_off():
    cameras, model, pose, joints, keypoints = _setup()
    moved = joints + torch.tensor([40.0, 0.0, 0.0], dtype=torch.float64)
    far = joints + torch.tensor([5000.0, 0.0, 0.0], dtype=torch.float64)
    cost = keypoint_cost(torch.stack([joints, moved, far]), cameras, keypoints, 50.0)
    assert float(cost[0]) < 1e-12
    assert 0.2 < float(cost[1]) < 0.6              # 40 mm against a 50 mm scale: 0.39 per joint
    assert float(cost[1]) < float(cost[2]) <= 1.0


def test_millimetres_do_not_depend_on_the_image_scale():
    small = _setup((320, 240))
    big = _setup((640, 480))
    moved = small[3] + torch.tensor([0.0, 30.0, 0.0], dtype=torch.float64)
    a = keypoint_cost(moved[None], small[0], small[4], 50.0)
    # the same cameras with twice the focal length see twice the pixels, the same millimetres
    cams2 = dataclasses.replace(big[0], K=big[0].K * torch.tensor([[2.0], [2.0], [1.0]], dtype=torch.float64))
    uv2 = cams2.project(big[3][None]).uv[:, 0]
    kp2 = torch.cat([uv2, torch.ones_like(uv2[..., :1])], -1)
    b = keypoint_cost(moved[None], cams2, kp2, 50.0)
    assert float(a) == pytest.approx(float(b), rel=1e-6)


def test_confidence_zero_is_no_detection():
    cameras, model, pose, joints, keypoints = _setup()
    kp = keypoints.clone()
    kp[:, 4, :2] += 100.0
    kp_off = kp.clone()
    kp_off[:, 4, 2] = 0.0
    assert float(keypoint_cost(joints[None], cameras, kp, 50.0)) > 0.01
    assert float(keypoint_cost(joints[None], cameras, kp_off, 50.0)) < 1e-12


def _observation(cameras, keypoints=None):
    W, H = (int(v) for v in cameras.image_size[0])
    V = cameras.num_views
    return Observation(edges=torch.zeros(V, 1, H, W, dtype=torch.float64),
                       foreground=torch.zeros(V, 1, H, W, dtype=torch.float64), image_size=(H, W),
                       keypoints=keypoints)


@pytest.mark.parametrize("backend", ["torch", "auto"])
def test_pose_cost_adds_the_weighted_term(backend):
    cameras, model, pose, joints, keypoints = _setup()
    poses = torch.stack([pose, pose + torch.cat([torch.zeros(3), torch.tensor([60.0, 0, 0]),
                                                  torch.zeros(25)]).double()])
    plain = PoseCost(model, cameras, _observation(cameras), backend=backend)
    with_kp = PoseCost(model, cameras, _observation(cameras, keypoints), keypoint_weight=2.0, backend=backend)
    terms = with_kp.terms(poses)
    assert float(terms.keypoint[0]) < 1e-9 and float(terms.keypoint[1]) > 0.3
    assert torch.allclose(terms.total, plain.terms(poses).total + 2.0 * terms.keypoint)
    assert torch.allclose(with_kp(poses), terms.total)
    # the framework's likelihood has no such term, whatever the observation holds
    framework = PoseCost(model, cameras, _observation(cameras, keypoints), settings=FRAMEWORK_LIKELIHOOD,
                         backend=backend)
    assert framework.terms(poses).keypoint is None


def test_the_term_has_a_gradient():
    cameras, model, pose, joints, keypoints = _setup()
    cost = PoseCost(model, cameras, _observation(cameras, keypoints), lookup="bilinear")
    x = (pose + 0.05).clone()[None].requires_grad_(True)
    cost(x).sum().backward()
    assert torch.isfinite(x.grad).all() and float(x.grad.abs().sum()) > 0


@pytest.mark.parametrize("field, value", [("keypoint_weight", -1.0), ("keypoint_weight", float("nan")),
                                          ("keypoint_scale_mm", 0.0)])
def test_settings_reject_bad_keypoint_options(field, value):
    from torchtrack.likelihood import LikelihoodSettings
    with pytest.raises(ValueError, match=field):
        LikelihoodSettings(**{field: value})
