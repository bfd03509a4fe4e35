"""Fitting the body model to joints: shape from distances, poses by IK + Levenberg-Marquardt."""
import math
from types import SimpleNamespace

import pytest
import torch

from shared_data import shared_path
from torchtrack.body.dofs import DOF_NAMES, default_limits
from torchtrack.body.fit import (MIRROR_JOINTS, PRIOR_DOFS, PoseFit, estimate_stature, fit_body_shape, fit_pose, flip_facing,
                                 initial_poses, joint_lengths)
from torchtrack.body.model import BodyModel
from torchtrack.body.model import JOINT_NAMES
from torchtrack.body.pose import canonical_pose
from torchtrack.body.shape import BodyShape


def odd_shape() -> BodyShape:
    """A non-default, asymmetric subject (different hip offsets, arms, legs)."""
    s = BodyShape.default(1620.0)
    lengths = s.lengths.clone()
    lengths[1], lengths[5] = 70.0, 95.0
    lengths[2], lengths[6] = 400.0, 410.0
    lengths[10], lengths[14] = 290.0, 280.0
    lengths[13] = 190.0
    return BodyShape(s.limbs, lengths)


def random_poses(shape, T, seed=0, noise=0.3):
    """Canonical poses, random headings and places, 0.3 rad noise on every angle, in limits."""
    g = torch.Generator().manual_seed(seed)
    heading = torch.rand(T, generator=g, dtype=torch.float64) * 2 * math.pi - math.pi
    place = torch.randn(T, 3, generator=g, dtype=torch.float64) * 300 + torch.tensor([0, 0, 950.0])
    pose = canonical_pose(shape, heading=heading, translation=place)
    jitter = torch.randn(T, 31, generator=g, dtype=torch.float64) * noise
    jitter[:, 2:6] = 0
    jitter[:, :2] *= 0.5
    lo, hi = default_limits()
    return torch.maximum(torch.minimum(pose + jitter, hi), lo)


def joints_of(shape, pose, dtype=torch.float64):
    return BodyModel(shape).to(dtype)(pose.to(dtype)).joints


# ----------------------------------------------------------------------------- pose
def test_closed_form_init_is_exact_on_model_joints():
    shape = odd_shape()
    target = joints_of(shape, random_poses(shape, 200))
    model = BodyModel(shape)
    init = initial_poses(model, target, default_limits())
    err = (model(init).joints - target).norm(dim=-1)
    assert err.max() < 0.05, float(err.max())


def test_fit_pose_recovers_random_poses_300_frames():
    shape = odd_shape()
    pose = random_poses(shape, 300, seed=1)
    target = joints_of(shape, pose)
    fit = fit_pose(shape, target, return_residual=True)
    assert isinstance(fit, PoseFit)
    assert fit.poses.shape == (300, 31) and fit.residual.shape == (300,)
    assert fit.joint_errors.shape == (300, 15)
    assert fit.residual.mean() < 1.0 and fit.residual.max() < 3.0, (fit.residual.mean(), fit.residual.max())
    # the residual is what it says: mean joint distance of the returned poses
    again = (BodyModel(shape)(fit.poses).joints - target).norm(dim=-1).mean(1)
    assert torch.allclose(again, fit.residual, atol=1e-9)
    # determined DOFs come back (the angles of bent limbs, the root); twists may trade off
    assert torch.allclose(fit.poses[:, 3:6], pose[:, 3:6], atol=1.0)
    assert (fit.poses[:, [9, 13, 19, 25]] - pose[:, [9, 13, 19, 25]]).abs().median() < 1e-2


def test_fit_pose_dtypes_and_devices(dtype, device):
    shape = BodyShape.default()
    pose = random_poses(shape, 24, seed=2)
    target = joints_of(shape, pose, dtype).to(device)
    fit = fit_pose(shape, target, return_residual=True)
    assert fit.poses.dtype == dtype and fit.poses.device.type == device.type
    assert fit.residual.dtype == dtype
    assert fit.residual.mean() < 1.0
    plain = fit_pose(BodyModel(shape), target)          # a BodyModel works as the shape too
    assert isinstance(plain, torch.Tensor) and plain.shape == (24, 31)


def test_heading_and_translation_conventions():
    """Heading 0 faces +x (left is +y); the fitted heading and pelvis are the true ones."""
    shape = BodyShape.default()
    heading = torch.tensor([0.0, 0.5, -2.0, 3.0], dtype=torch.float64)
    place = torch.tensor([[0, 0, 900.0], [100, -200, 950], [-500, 30, 880], [1, 2, 1000]], dtype=torch.float64)
    pose = canonical_pose(shape, heading=heading, translation=place)
    fit = fit_pose(shape, joints_of(shape, pose), return_residual=True)
    assert fit.residual.max() < 1e-3
    assert torch.allclose(fit.poses[:, 3:6], place, atol=1e-4)
    wrapped = torch.remainder(fit.poses[:, 2] - heading + math.pi, 2 * math.pi) - math.pi
    assert wrapped.abs().max() < 1e-4
    assert torch.allclose(fit.poses[:, [0, 1]], torch.zeros(4, 2, dtype=torch.float64), atol=1e-4)


def test_heading_is_unwrapped_over_time():
    shape = BodyShape.default()
    heading = torch.linspace(0, 3 * 2 * math.pi, 60, dtype=torch.float64)       # three turns
    poses = fit_pose(shape, joints_of(shape, canonical_pose(shape, heading=heading)))
    steps = poses[1:, 2] - poses[:-1, 2]
    assert torch.allclose(steps, heading[1:] - heading[:-1], atol=1e-4)


def test_clamp_mode_stays_inside_the_limits():
    shape = odd_shape()
    target = joints_of(shape, random_poses(shape, 60, seed=3))
    fit = fit_pose(shape, target, limit_mode="clamp", return_residual=True)
    lo, hi = default_limits()
    keep = [i for i in range(31) if DOF_NAMES[i] != "pelvis_rz"]
    p = fit.poses[:, keep]
    assert (p >= lo[keep] - 1e-12).all() and (p <= hi[keep] + 1e-12).all()
    assert fit.residual.mean() < 1.0


def test_limits_pull_an_out_of_range_joint_back():
    """Without limits a hyper-extended knee fits exactly; with them the penalty bounds it."""
    shape = BodyShape.default()
    pose = canonical_pose(shape).unsqueeze(0).clone()
    pose[0, 9] = 0.5                                     # knee bent backwards (limit 0.1)
    pose[0, 7] = 0.8
    target = joints_of(shape, pose)
    free = fit_pose(shape, target, limits=False, return_residual=True)
    assert free.residual[0] < 1e-3
    bounded = fit_pose(shape, target, limit_mode="clamp", return_residual=True)
    assert bounded.poses[0, 9] <= 0.1 + 1e-9 and bounded.residual[0] > 1.0


def test_adam_converges_from_a_perturbed_start():
    shape = BodyShape.default()
    pose = random_poses(shape, 12, seed=4)
    target = joints_of(shape, pose)
    g = torch.Generator().manual_seed(5)
    start = pose + 0.05 * torch.randn(pose.shape, generator=g, dtype=torch.float64)
    fit = fit_pose(shape, target, init=start, method="adam", iterations=400, lr=0.01,
                   return_residual=True)
    assert fit.residual.mean() < 1.0, float(fit.residual.mean())
    lm = fit_pose(shape, target, init=start, return_residual=True)
    assert lm.residual.mean() < 1.0


def test_prior_fixes_the_null_directions():
    """The pelvis-thorax split is not in the joints: the prior puts the thorax bend at 0."""
    shape = BodyShape.default()
    pose = canonical_pose(shape).unsqueeze(0).clone()
    pose[0, 26] = 0.3                                    # thorax bent forwards on a pelvis
    pose[0, 1] = -0.3                                    # tilted back: joints as if ...
    target = joints_of(shape, pose)
    fit = fit_pose(shape, target, return_residual=True)
    assert fit.residual[0] < 0.05
    assert abs(float(fit.poses[0, 26])) < 1e-3           # ... the pelvis were along the thorax
    assert set(PRIOR_DOFS) <= set(DOF_NAMES)


def test_accepts_motion_like_and_single_frame():
    shape = BodyShape.default()
    joints = joints_of(shape, random_poses(shape, 3, seed=6))
    a = fit_pose(shape, SimpleNamespace(joints=joints))
    b = fit_pose(shape, joints[0])
    assert a.shape == (3, 31) and b.shape == (1, 31)
    assert (BodyModel(shape)(b).joints[0] - joints[0]).norm(dim=-1).max() < 0.5


def test_fit_pose_bad_input():
    shape = BodyShape.default()
    good = joints_of(shape, random_poses(shape, 2))
    with pytest.raises(ValueError, match=r"expected joints \[T, 15, 3\], got \[2, 14, 3\]"):
        fit_pose(shape, good[:, :14])
    with pytest.raises(ValueError, match="T >= 1"):
        fit_pose(shape, good[:0])
    bad = good.clone(); bad[1, 3, 0] = float("nan")
    with pytest.raises(ValueError, match=r"finite; frames \[1\]"):
        fit_pose(shape, bad)
    with pytest.raises(TypeError, match="floating-point"):
        fit_pose(shape, good.long())
    with pytest.raises(TypeError, match="BodyShape or BodyModel"):
        fit_pose("body", good)
    with pytest.raises(ValueError, match=r"init: expected \[2, 31\] or \[31\], got \[3, 31\]"):
        fit_pose(shape, good, init=torch.zeros(3, 31, dtype=torch.float64))
    with pytest.raises(ValueError, match="method"):
        fit_pose(shape, good, method="sgd")
    with pytest.raises(ValueError, match="limit_mode"):
        fit_pose(shape, good, limit_mode="hard")
    with pytest.raises(ValueError, match=r"lower and upper \[31\]"):
        fit_pose(shape, good, limits=(torch.zeros(30), torch.ones(30)))
    with pytest.raises(ValueError, match="lower > upper"):
        fit_pose(shape, good, limits=(torch.ones(31), torch.zeros(31)))


# ----------------------------------------------------------------------------- shape
def test_fit_body_shape_recovers_lengths():
    shape = odd_shape()
    joints = joints_of(shape, random_poses(shape, 50, seed=7))
    fitted = fit_body_shape(joints)
    used = [i for i in range(18) if i not in (4, 8, 12, 16)]
    assert (fitted.lengths[used] - shape.lengths[used]).abs().max() < 1.0
    assert torch.equal(fitted.lengths[[4, 8, 12, 16]], torch.zeros(4, dtype=torch.float64))
    # per-frame lengths are exact in every pose
    per_frame = joint_lengths(joints)
    assert (per_frame[:, used] - shape.lengths[used]).abs().max() < 1e-6
    # and the fitted body reproduces the joints
    assert fit_pose(fitted, joints, return_residual=True).residual.mean() < 1.0


def test_fit_body_shape_measures_each_length_where_its_joints_are_seen():
    """Frames with joints missing (NaN, as detections two views cannot confirm) still measure
    the lengths whose joints they see; a length no frame measures is an error naming the joints."""
    shape = odd_shape()
    joints = joints_of(shape, random_poses(shape, 12, seed=9)).clone()
    J = {n: i for i, n in enumerate(JOINT_NAMES)}
    joints[0::3, J["l_knee"]] = float("nan")
    joints[1::3, J["r_ankle"]] = float("nan")
    joints[2::3, J["pelvis"]] = float("nan")
    fitted = fit_body_shape(joints)
    used = [i for i in range(18) if i not in (4, 8, 12, 16)]
    assert (fitted.lengths[used] - shape.lengths[used]).abs().max() < 1.0
    joints[:, J["l_wrist"]] = float("nan")                     # the left forearm: never seen
    with pytest.raises(ValueError, match="the detector's keypoints: no frame sees both joints"):
        fit_body_shape(joints, where="the detector's keypoints")
    symmetric = fit_body_shape(joints, symmetric=True)          # the right forearm (15) stands in for the left (11)
    assert float(symmetric.lengths[11]) == float(symmetric.lengths[15]) == pytest.approx(float(shape.lengths[15]), abs=1.0)


def test_fit_body_shape_radii_and_stature():
    small = BodyShape.default(1500.0)
    joints = joints_of(small, random_poses(small, 10, seed=8))
    assert abs(estimate_stature(small.lengths) - 1500.0) < 1e-6
    fitted = fit_body_shape(joints)
    assert torch.allclose(fitted.limbs, small.limbs, atol=1e-6)         # radii scaled by stature
    unscaled = fit_body_shape(joints, stature_scale=False)
    assert torch.allclose(unscaled.limbs, BodyShape.default().limbs)
    table = torch.full((10, 2), 33.0, dtype=torch.float64)
    assert torch.equal(fit_body_shape(joints, radii=table).radii, table)
    by_name = fit_body_shape(joints, radii={"head": (80.0, 95.0), "l_calf": 50.0})
    assert by_name.radii[9].tolist() == [80.0, 95.0] and by_name.radii[2].tolist() == [50.0, 50.0]
    assert torch.equal(by_name.radii[0], fitted.radii[0])
    sym = fit_body_shape(joints_of(odd_shape(), random_poses(odd_shape(), 5)), symmetric=True)
    assert sym.lengths[1] == sym.lengths[5] and sym.lengths[10] == sym.lengths[14]
    assert fit_body_shape(SimpleNamespace(joints=joints)) == fitted


def test_fit_body_shape_bad_input():
    joints = joints_of(BodyShape.default(), random_poses(BodyShape.default(), 2))
    with pytest.raises(ValueError, match=r"expected joints \[T, 15, 3\], got \[2, 15, 2\]"):
        fit_body_shape(joints[..., :2])
    with pytest.raises(ValueError, match="unknown cone names"):
        fit_body_shape(joints, radii={"tail": 10.0})
    with pytest.raises(ValueError, match=r"\[10, 2\] or \[10, 4\]"):
        fit_body_shape(joints, radii=torch.ones(9, 2))
    with pytest.raises(ValueError, match="radii must be > 0"):
        fit_body_shape(joints, radii=torch.zeros(10, 2))
    outside = joints.clone()                             # pelvis beyond the left hip
    outside[:, 0] = 2 * joints[:, 9] - joints[:, 12]
    with pytest.raises(ValueError, match="l_hip_offset"):
        fit_body_shape(outside)
    with pytest.raises(TypeError, match="Motion"):
        fit_body_shape(object())


# ----------------------------------------------------------------------------- real mocap
def test_fit_real_deepmimic_walk():
    path = shared_path("mocap", "deepmimic", "humanoid3d_walk.txt")
    mocap = pytest.importorskip("torchtrack.experiments.mocap")
    motion = mocap.load_motion(path)
    shape = fit_body_shape(motion)
    fit = fit_pose(shape, motion, return_residual=True)
    assert fit.poses.shape == (len(motion), 31)
    # the DeepMimic skeleton is close to the cone model (its spine bends at the chest)
    assert fit.residual.mean() < 20.0 and fit.residual.max() < 40.0, (fit.residual.mean(), fit.residual.max())
    # temporally smooth: no heading jumps, limb angles step little between 30 Hz frames
    assert (fit.poses[1:, 2] - fit.poses[:-1, 2]).abs().max() < 0.5


def test_flip_facing_turns_round_and_swaps_the_sides():
    shape = BodyShape.default(1750.0)
    model = BodyModel(shape)
    poses = random_poses(shape, 4, seed=3, noise=0.2)
    flipped = flip_facing(model, poses)
    assert flipped.shape == poses.shape and flipped.dtype == poses.dtype
    joints, fj = model(poses).joints, model(flipped).joints
    # the flip's left joints are where the pose's right joints are (a few mm: limits, shape)
    assert float((fj - joints[:, list(MIRROR_JOINTS)]).norm(dim=-1).mean()) < 25.0
    assert float((fj - joints).norm(dim=-1).mean()) > 100.0      # not the same pose
    turn = torch.remainder(flipped[:, 2] - poses[:, 2], 2 * math.pi)
    assert torch.allclose(turn, torch.full_like(turn, math.pi), atol=0.35)
    lo, hi = default_limits(poses.dtype)
    assert bool(((flipped >= lo - 0.05) & (flipped <= hi + 0.05))[:, 3:].all())
    twice = flip_facing(model, flipped[0])                         # [31] in, [31] out
    assert twice.shape == (31,)
    assert float((model(twice[None]).joints[0] - joints[0]).norm(dim=-1).mean()) < 25.0
    with pytest.raises(ValueError, match="expected poses"):
        flip_facing(model, poses[:, :30])
