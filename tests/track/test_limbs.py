"""A limb's detections: checked against the body's bone lengths, filled in for a start, and
re-placing a limb the search lost (:mod:`torchtrack.track.init`, :mod:`torchtrack.track.refine`)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
import torch

from torchtrack.body import JOINT_NAMES, BodyModel, BodyShape, canonical_pose, default_limits
from torchtrack.optim import Bounds
from torchtrack.track import TrackerConfig
from torchtrack.track.costs import CountingCost, MotionPrior
from torchtrack.track.init import hanging_limbs, plausible_limbs
from torchtrack.track.refine import detected_limb_starts, restart_limbs

J = {n: i for i, n in enumerate(JOINT_NAMES)}


@pytest.fixture(scope="module")
def model():
    return BodyModel(BodyShape.default())


def _joints(model, pose):
    return model(pose[None]).joints[0]


def _bent_right_leg(model):
    """[31] the canonical pose with the right hip flexed and the knee bent (a step up)."""
    pose = canonical_pose(model.shape, dtype=torch.float64)
    pose[11], pose[13] = 0.6, -1.2
    return pose


def test_a_bone_no_body_has_drops_its_joint_and_the_limb_below(model):
    body = _joints(model, canonical_pose(model.shape, dtype=torch.float64))
    assert torch.equal(plausible_limbs(body, body), body)
    wrong = body.clone()
    wrong[J["l_elbow"]] += torch.tensor([0.0, 900.0, 0.0], dtype=body.dtype)    # another person's elbow
    out = plausible_limbs(wrong, body)
    assert bool(torch.isnan(out[[J["l_elbow"], J["l_wrist"]]]).all())
    keep = [j for j in range(15) if j not in (J["l_elbow"], J["l_wrist"])]
    assert torch.equal(out[keep], body[keep])
    wide = body.clone()
    wide[J["l_shoulder"]] += torch.tensor([0.0, 800.0, 0.0], dtype=body.dtype)  # shoulders 1.1 m apart
    out = plausible_limbs(wide, body)
    arms = [J[f"{s}_{n}"] for s in "lr" for n in ("shoulder", "elbow", "wrist")]
    assert bool(torch.isnan(out[arms]).all()) and bool(torch.isfinite(out[J["l_knee"]]).all())
    unseen = body.clone()
    unseen[J["r_hip"]] = float("nan")
    out = plausible_limbs(unseen, body)
    assert bool(torch.isnan(out[[J["r_hip"], J["r_knee"], J["r_ankle"]]]).all())
    assert bool(torch.isfinite(out[J["l_ankle"]]).all())


def test_missing_limb_joints_are_mirrored_or_hung_for_a_start(model):
    body = _joints(model, canonical_pose(model.shape, dtype=torch.float64))   # standing, arms at the sides
    gaps = body.clone()
    gaps[[J["l_shoulder"], J["l_elbow"], J["l_wrist"], J["r_knee"], J["r_ankle"]]] = float("nan")
    filled = hanging_limbs(gaps, body)
    seen = [j for j in range(15) if j not in (J["l_shoulder"], J["l_elbow"], J["l_wrist"], J["r_knee"], J["r_ankle"])]
    assert torch.equal(filled[seen], body[seen])
    # the symmetric body: the mirrored shoulder, the hung arm and leg are where the standing body has them
    err = (filled - body).norm(dim=-1)
    assert float(err[J["l_shoulder"]]) < 15.0
    down = body[J["pelvis"]] - body[J["thorax"]]
    down = down / down.norm()
    hung = filled[J["r_ankle"]] - filled[J["r_knee"]]
    assert float(torch.dot(hung / hung.norm(), down)) > 0.999
    assert math.isclose(float(hung.norm()), float((body[J["r_ankle"]] - body[J["r_knee"]]).norm()), rel_tol=1e-6)
    both = body.clone()
    both[[J["l_hip"], J["r_hip"]]] = float("nan")
    assert hanging_limbs(both, body) is None


def test_a_far_limb_is_put_on_its_detections(model):
    start = canonical_pose(model.shape, dtype=torch.float64)
    truth = _joints(model, _bent_right_leg(model))
    detected = truth.clone()
    detected[J["l_wrist"]] = float("nan")              # an unseen joint starts nothing
    starts = detected_limb_starts(model, start, detected, 200.0)
    assert len(starts) == 1
    moved = _joints(model, starts[0])
    assert float((moved[[J["r_knee"], J["r_ankle"]]] - truth[[J["r_knee"], J["r_ankle"]]]).norm(dim=-1).max()) < 15.0
    still = [j for j in range(15) if j not in (J["r_knee"], J["r_ankle"])]
    assert float((moved[still] - _joints(model, start)[still]).norm(dim=-1).max()) < 1e-6
    assert detected_limb_starts(model, start, _joints(model, start), 200.0) == []


class _JointCost:
    """A robust joint cost, as the keypoint term: mean over joints of min(distance, 150 mm) / 150
    from ``target`` [15, 3]; saturated (no gradient) for a joint more than 150 mm off."""

    def __init__(self, model, target):
        self.model, self.target = model, target

    def __call__(self, poses):
        d = (self.model(poses).joints - self.target).norm(dim=-1)
        return (d.clamp(max=150.0) / 150.0).mean(-1)


@pytest.mark.parametrize("prior", [0.0, 0.3])
def test_restart_limbs_brings_back_a_leg_the_search_lost(model, prior):
    """The right leg folded up behind the thigh (the ankle ~0.6 m off) costs as much nearby as
    where it is, so no local search brings it back; its detections do, with or without the motion
    prior that charges the move (recordings run with ``motion_prior`` 0.3)."""
    truth = _bent_right_leg(model)
    target = _joints(model, truth)
    lost = truth.clone()
    lost[11], lost[13] = 0.2, -2.6
    config = TrackerConfig(arm_restarts=(), motion_prior=prior, descent_steps=50, limb_restart_mm=200.0)
    lo, hi = default_limits(torch.float64)
    tracker = SimpleNamespace(config=config, model=model, bounds=Bounds(lo, hi),
                              detected_joints=lambda observation, **how: target.clone())
    cost = _JointCost(model, target)
    wrap = (lambda c: CountingCost(MotionPrior(c, lost, torch.full((31,), 0.1, dtype=torch.float64), prior))
            if prior else CountingCost(c))
    exact, smooth = wrap(cost), wrap(cost)
    observation = SimpleNamespace(keypoints=torch.zeros(4, 15, 3))
    before = float((_joints(model, lost)[J["r_ankle"]] - target[J["r_ankle"]]).norm())
    found = restart_limbs(tracker, observation, exact, smooth, lost)
    after = float((_joints(model, found)[J["r_ankle"]] - target[J["r_ankle"]]).norm())
    assert before > 400.0 and after < 30.0
    assert exact.evaluations > 0 and smooth.evaluations > 0                 # counted in the frame's evaluations
    off = SimpleNamespace(**{**vars(tracker), "config": TrackerConfig(arm_restarts=(), limb_restart_mm=0.0)})
    assert restart_limbs(off, observation, exact, smooth, lost) is lost
    with pytest.raises(ValueError, match="limb_restart_mm"):
        TrackerConfig(limb_restart_mm=float("nan"))
