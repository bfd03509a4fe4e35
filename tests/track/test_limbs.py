"""A start's detections: checked against the body's proportions, and the joints they lack filled
in (:mod:`torchtrack.track.init`)."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.body import JOINT_NAMES, BodyModel, BodyShape, canonical_pose
from torchtrack.track.init import hanging_limbs, plausible_limbs

J = {n: i for i, n in enumerate(JOINT_NAMES)}


@pytest.fixture(scope="module")
def model():
    return BodyModel(BodyShape.default())


def _joints(model, pose):
    return model(pose[None]).joints[0]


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
