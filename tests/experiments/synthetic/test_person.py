import pytest
import torch

from torchtrack.body import BodyShape
from torchtrack.body.fit import fit_body_shape
from torchtrack.experiments.mocap import load_motion
from torchtrack.experiments.synthetic import (body_primitives, cone_radii, floor_height, place_motion,
                                       subject_scale)
from torchtrack.experiments.synthetic.person import CAPSULE_NAMES, ELLIPSOID_NAMES


@pytest.fixture(scope="module")
def motion():
    return load_motion("builtin:walk", frames=30)


def test_primitives_shapes(motion):
    body = body_primitives(motion)
    T, C, E = len(motion), len(CAPSULE_NAMES), len(ELLIPSOID_NAMES)
    assert body.capsule_a.shape == (T, C, 3) and body.capsule_radius.shape == (C,)
    assert body.ellipsoid_frame.shape == (T, E, 3, 3) and body.ellipsoid_radii.shape == (E, 3)
    R = body.ellipsoid_frame
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3, dtype=R.dtype).expand_as(R), atol=1e-9)
    assert body.frame(3).capsule_a.shape == (1, C, 3)
    assert body.bounds().shape == (T, 2, 3)


def test_radii_follow_the_subject_scale(motion):
    big = motion.translated([0.0, 0.0, 0.0])
    big = type(motion)(motion.joints * 1.2, motion.skeleton * 1.2, motion.names, motion.parents, motion.fps)
    a, b = body_primitives(motion), body_primitives(big)
    assert subject_scale(big.joints) == pytest.approx(1.2 * subject_scale(motion.joints))
    assert torch.allclose(b.capsule_radius, 1.2 * a.capsule_radius)
    assert torch.allclose(b.ellipsoid_radii, 1.2 * a.ellipsoid_radii, rtol=1e-6)


def test_not_the_cone_model(motion):
    body = body_primitives(motion)
    r = dict(zip(ELLIPSOID_NAMES, body.ellipsoid_radii))
    assert float(r["waist"][1]) < 0.9 * float(r["chest"][1])  # a waist thinner than the chest
    assert float(r["waist"][1]) < 0.9 * float(r["pelvis"][1])
    names = set(CAPSULE_NAMES)
    assert {"l_hand", "r_hand", "l_foot", "r_foot", "neck"} <= names  # parts the cones lack
    # constant-radius limbs, unlike the tracker's tapered cones
    shape = fit_body_shape(motion, radii=cone_radii(body))
    assert isinstance(shape, BodyShape)
    assert torch.allclose(shape.limbs[1, 0], shape.limbs[1, 1])


def test_placement_centred_on_the_floor(motion):
    moved = motion.translated([1234.0, -567.0, 89.0])
    placed = place_motion(moved)
    assert floor_height(placed) == pytest.approx(0.0, abs=1e-6)
    pelvis = placed.joint("pelvis")[:, :2]
    mid = 0.5 * (pelvis.min(0).values + pelvis.max(0).values)
    assert torch.allclose(mid, torch.zeros(2, dtype=mid.dtype), atol=1e-6)
    body = body_primitives(placed)
    assert float(body.bounds()[:, 0, 2].min()) == pytest.approx(0.0, abs=10.0)  # shoes on the floor


def test_bad_input(motion):
    with pytest.raises(ValueError, match="at least one frame"):
        body_primitives(motion[0:0])
    with pytest.raises(ValueError, match="scale"):
        body_primitives(motion, scale=-1.0)
    with pytest.raises(IndexError):
        body_primitives(motion).frame(99)
