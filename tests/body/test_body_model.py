"""Body model: golden vectors of the framework, hand-derived values, pk chain, gradients."""
import math

import numpy as np
import pytest
import torch

from torchtrack.body import (BodyModel, BodyShape, DOF_NAMES, HPSO_GROUPS, JOINT_NAMES,
                             PAPER_DOF_NAMES, canonical_pose, default_limits, from_paper_order,
                             to_paper_order, valid_pose)

TOL = {torch.float64: (1e-9, 1e-9, 1e-9), torch.float32: (1e-2, 1e-5, 1e-2)}


@pytest.fixture
def golden_body(golden):
    data = np.load(golden / "body.npz")
    return data, BodyShape.from_file(golden / "body_shape.txt")


# ------------------------------------------------------------------ shape
def test_shape_file_roundtrip_exact(golden_body, tmp_path):
    data, shape = golden_body
    assert np.array_equal(shape.limbs.numpy(), data["limbs"])
    assert np.array_equal(shape.lengths.numpy(), data["lengths"])
    shape.to_file(tmp_path / "s.txt")
    assert BodyShape.from_file(tmp_path / "s.txt") == shape
    assert (tmp_path / "s.txt").read_bytes().count(b"\r\n") == 58


def test_shape_errors_name_the_field(tmp_path):
    s = BodyShape.default()
    with pytest.raises(ValueError, match=r"limbs: expected \[10, 4\], got \[9, 4\]"):
        BodyShape(s.limbs[:9], s.lengths)
    with pytest.raises(ValueError, match="lengths"):
        BodyShape(s.limbs, s.lengths[:17])
    bad = s.limbs.clone(); bad[6, 0] = -1
    with pytest.raises(ValueError, match="l_lower_arm"):
        BodyShape(bad, s.lengths)
    bad = s.lengths.clone(); bad[2] = 0
    with pytest.raises(ValueError, match="l_thigh"):
        BodyShape(s.limbs, bad)
    (tmp_path / "short.txt").write_text("1 2 3")
    with pytest.raises(ValueError, match="expected 58 numbers"):
        BodyShape.from_file(tmp_path / "short.txt")
    with pytest.raises(FileNotFoundError, match="nope.txt"):
        BodyShape.from_file(tmp_path / "nope.txt")


def test_default_shape_is_a_typical_adult():
    s = BodyShape.default()
    j = BodyModel(s)(canonical_pose(s)).joints[0]
    stature = float(j[2, 2]) + 0.0  # head top above the floor (ankles 80 mm up)
    assert 1650 < stature < 1850
    assert 0.9 < float(s.lengths[2] / s.lengths[3]) < 1.1


# ------------------------------------------------------------------ DOFs
def test_dof_tables():
    assert len(DOF_NAMES) == 31 and len(set(DOF_NAMES)) == 31
    pose = torch.arange(31.0)
    paper = to_paper_order(pose)
    assert [DOF_NAMES[int(i)] for i in paper] == list(PAPER_DOF_NAMES)
    assert torch.equal(from_paper_order(paper), pose)
    assert [g.indices for g in HPSO_GROUPS] == [
        (3, 4, 5), (0, 1, 2), (26, 27), (14, 15, 16, 17), (18, 19), (20, 21, 22, 23), (24, 25),
        (28, 29, 30), (6, 7), (8, 9), (10, 11), (12, 13)]
    lo, hi = default_limits()
    assert (lo < hi).all()
    c = canonical_pose()
    assert ((c >= lo) & (c <= hi)).all(), "the canonical pose must lie inside the limits"


# ------------------------------------------------------------- golden values
@pytest.mark.parametrize("fk", ["lean", "chain"])
def test_golden_cone_frames_and_joints(golden_body, fk, dtype):
    data, shape = golden_body
    model = BodyModel(shape, fk=fk).to(dtype=dtype)
    state = model(torch.tensor(data["poses"], dtype=dtype))
    t_tol, r_tol, j_tol = TOL[dtype]
    frames = state.cone_frames.double().numpy()
    assert state.cone_frames.shape == (60, 10, 4, 4) and state.joints.shape == (60, 15, 3)
    assert np.abs(frames[..., :3, 3] - data["cone_frames"][..., :3, 3]).max() < t_tol
    assert np.abs(frames[..., :3, :3] - data["cone_frames"][..., :3, :3]).max() < r_tol
    assert np.abs(state.joints.double().numpy() - data["joints"]).max() < j_tol
    assert np.allclose(state.radii.double().numpy(), data["cone_radii"])
    assert np.allclose(state.lengths.double().numpy(), data["cone_lengths"])
    assert state.joints.dtype == dtype


def test_golden_validity(golden_body, dtype):
    data, shape = golden_body
    state = BodyModel(shape).to(dtype=dtype)(torch.tensor(data["poses"], dtype=dtype))
    assert np.array_equal(valid_pose(state).numpy(), data["valid"])


def test_hand_derived_zero_pose():
    """Pose 0 by hand from ComputeGeometry: pelvis at the origin, legs down (YRot180),
    thorax L0 above, clavicles along +-y, upper arms along -x (backwards)."""
    shape = BodyShape.default()
    L = shape.lengths.tolist()
    j = BodyModel(shape)(torch.zeros(1, 31, dtype=torch.float64)).joints[0].numpy()
    name = {n: i for i, n in enumerate(JOINT_NAMES)}
    expect = {
        "pelvis": (0, 0, 0), "thorax": (0, 0, L[0]), "head_top": (0, 0, L[0] + L[17]),
        "l_hip": (0, L[1], 0), "l_knee": (0, L[1], -L[2]), "l_ankle": (0, L[1], -L[2] - L[3]),
        "r_hip": (0, -L[5], 0), "r_knee": (0, -L[5], -L[6]), "r_ankle": (0, -L[5], -L[6] - L[7]),
        "l_shoulder": (0, L[9], L[0]), "l_elbow": (-L[10], L[9], L[0]),
        "l_wrist": (-L[10] - L[11], L[9], L[0]),
        "r_shoulder": (0, -L[13], L[0]), "r_elbow": (-L[14], -L[13], L[0]),
        "r_wrist": (-L[14] - L[15], -L[13], L[0]),
    }
    for k, v in expect.items():
        assert np.allclose(j[name[k]], v, atol=1e-9), k


def test_hand_derived_single_rotations():
    """Root yaw rotates everything about z; a knee angle rotates the shin about the thigh's y."""
    shape = BodyShape.default()
    model = BodyModel(shape)
    p = torch.zeros(2, 31, dtype=torch.float64)
    p[1, 2] = math.pi / 2
    j = model(p).joints
    rz = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=torch.float64)
    assert torch.allclose(j[1], j[0] @ rz.T, atol=1e-9)
    p = torch.zeros(1, 31, dtype=torch.float64)
    p[0, 9] = 0.5  # knee: ankle moves by Ry(-0.5)^-1 inside the YRot180 thigh frame
    j = model(p).joints[0]
    L2, L3 = float(shape.lengths[2]), float(shape.lengths[3])
    expect = torch.tensor([L3 * math.sin(0.5), float(shape.lengths[1]), -L2 - L3 * math.cos(0.5)],
                          dtype=torch.float64)
    assert torch.allclose(j[11], expect, atol=1e-9)


# ---------------------------------------------------------------- behaviour
def test_lean_and_chain_agree():
    model_lean, model_chain = BodyModel(fk="lean"), BodyModel(fk="chain")
    pose = canonical_pose() + 0.5 * torch.randn(64, 31, dtype=torch.float64,
                                                generator=torch.Generator().manual_seed(0))
    a, b = model_lean(pose), model_chain(pose)
    assert torch.allclose(a.cone_frames, b.cone_frames, atol=1e-9)
    assert torch.allclose(a.joints, b.joints, atol=1e-9)


def test_bad_pose_shape():
    model = BodyModel()
    with pytest.raises(ValueError, match=r"expected pose \[N, 31\], got \[200, 30\]"):
        model(torch.zeros(200, 30))
    with pytest.raises(TypeError, match="floating-point"):
        model(torch.zeros(2, 31, dtype=torch.long))
    with pytest.raises(ValueError, match="fk must be"):
        BodyModel(fk="fast")


def test_single_pose_is_batched():
    state = BodyModel()(canonical_pose())
    assert state.joints.shape == (1, 15, 3)


def test_to_device_dtype(device, dtype):
    model = BodyModel().to(device=device, dtype=dtype)
    pose = canonical_pose(dtype=dtype, device=device).expand(3, 31)
    state = model(pose)
    assert state.cone_frames.device.type == device.type and state.cone_frames.dtype == dtype
    chain_state = BodyModel(fk="chain").to(device=device, dtype=dtype)(pose)
    assert torch.allclose(chain_state.joints, state.joints, atol=1e-2)


@pytest.mark.parametrize("fk", ["lean", "chain"])
def test_gradcheck(fk):
    model = BodyModel(fk=fk)
    pose = (canonical_pose() + 0.1 * torch.randn(2, 31, dtype=torch.float64,
                                                 generator=torch.Generator().manual_seed(1)))
    pose[:, 3:6] /= 1000.0  # keep the translation in a numerically friendly range
    pose.requires_grad_(True)

    def f(p):
        q = torch.cat([p[:, :3], p[:, 3:6] * 1000.0, p[:, 6:]], 1)
        s = model(q)
        return s.joints, s.cone_frames
    assert torch.autograd.gradcheck(f, (pose,), eps=1e-6, atol=1e-5)


def test_canonical_pose_is_upright_and_valid():
    shape = BodyShape.default()
    model = BodyModel(shape)
    for heading in (0.0, 1.0, -2.5):
        pose = canonical_pose(shape, heading=heading, translation=(300.0, -200.0, 1000.0))
        assert torch.allclose(pose[3:6], torch.tensor([300.0, -200.0, 1000.0], dtype=torch.float64))
        j = model(pose).joints[0]
        z = {n: float(j[i, 2]) for i, n in enumerate(JOINT_NAMES)}
        assert z["head_top"] > z["thorax"] > z["pelvis"] > z["l_knee"] > z["l_ankle"]
        assert z["pelvis"] > z["r_knee"] > z["r_ankle"]
        for side in "lr":
            assert z[f"{side}_shoulder"] > z[f"{side}_elbow"] > z[f"{side}_wrist"]
            # the arm hangs: wrist nearly below the shoulder
            horiz = torch.linalg.norm(j[JOINT_NAMES.index(f"{side}_wrist"), :2]
                                      - j[JOINT_NAMES.index(f"{side}_shoulder"), :2])
            assert horiz < 200
        # facing: left joints on the body's left = heading direction rotated +90 degrees
        left = torch.tensor([-math.sin(heading), math.cos(heading)], dtype=torch.float64)
        assert float((j[JOINT_NAMES.index("l_hip"), :2] - j[0, :2]) @ left) > 0
        assert bool(valid_pose(model(pose)))
    default = model(canonical_pose(shape)).joints[0]
    assert abs(float(default[JOINT_NAMES.index("l_ankle"), 2]) - 80.0) < 1e-6


def test_canonical_pose_batched():
    pose = canonical_pose(heading=torch.tensor([0.0, 1.0, 2.0]))
    assert pose.shape == (3, 31)
    assert torch.equal(pose[:, 2], torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64))


def test_canonical_cones_do_not_intersect():
    """No two non-adjacent cones of the standing pose overlap (sphere chains, all pairs)."""
    from torchtrack.body.geometry import sphere_chain
    state = BodyModel()(canonical_pose())
    off, rad, ok = sphere_chain(state.radii, state.lengths)
    origin, axis = state.cone_frames[0, :, :3, 3], state.cone_frames[0, :, :3, 2]
    centres = origin[:, None] + off[..., None] * axis[:, None]
    adjacent = {(0, 1), (0, 3), (1, 2), (3, 4), (0, 5), (0, 7), (5, 6), (7, 8), (0, 9),
                (5, 9), (7, 9), (1, 3)}  # joints share ends; the hips touch at the pelvis
    for a in range(10):
        for b in range(a + 1, 10):
            if (a, b) in adjacent:
                continue
            d = torch.cdist(centres[a][ok[a]], centres[b][ok[b]])
            assert (d > rad[a][ok[a]][:, None] + rad[b][ok[b]][None, :]).all(), (a, b)


def test_urdf_is_text_with_all_dofs():
    from torchtrack.body import urdf_from_shape
    text = urdf_from_shape(BodyShape.default())
    for name in DOF_NAMES:
        assert f'joint name="{name}"' in text


def test_arm_presets_place_the_hands_where_named():
    from torchtrack.body.pose import ARM_PRESETS, with_arms
    from torchtrack.body import default_limits
    model = BodyModel().double()
    base = canonical_pose(heading=0.0)          # faces +x, left is +y, up is +z
    poses = torch.stack([with_arms(base, name) for name in ARM_PRESETS])
    lo, hi = default_limits()
    assert bool(((poses >= lo) & (poses <= hi)).all())
    J = model(poses).joints
    sh = {"l": J[:, JOINT_NAMES.index("l_shoulder")], "r": J[:, JOINT_NAMES.index("r_shoulder")]}
    wr = {"l": J[:, JOINT_NAMES.index("l_wrist")], "r": J[:, JOINT_NAMES.index("r_wrist")]}
    row = {name: i for i, name in enumerate(ARM_PRESETS)}
    for side, outward in (("l", 1.0), ("r", -1.0)):
        d = wr[side] - sh[side]                                 # [P, 3] wrist from shoulder
        assert float(d[row["down"], 2]) < -400                  # hanging
        assert float(d[row["bent"], 0]) > 200                   # forearm forward
        assert float(d[row["guard"], 0]) > 200 and float(d[row["guard"], 2]) > -150   # hand at the chest
        assert float(d[row["side"], 1]) * outward > 400         # out sideways
        assert float(d[row["up"], 2]) > 400                     # above the head
    assert torch.equal(with_arms(poses, "down"), with_arms(base, "down").expand_as(poses))
    with pytest.raises(ValueError, match="unknown arm preset"):
        with_arms(base, "wave")


def test_tracker_config_rejects_unknown_arm_presets():
    from torchtrack.track import TrackerConfig
    with pytest.raises(ValueError, match="auto_arms"):
        TrackerConfig(auto_arms=("up", "wave"))


def test_leg_presets_bend_the_legs_and_keep_the_feet_on_the_floor():
    from torchtrack.body.pose import LEG_PRESETS, with_legs
    shape = BodyShape.default(1700.0)
    model = BodyModel(shape).double()
    base = canonical_pose(shape, heading=0.0)
    la, ra = JOINT_NAMES.index("l_ankle"), JOINT_NAMES.index("r_ankle")
    floor = float(model(base[None]).joints[0, [la, ra], 2].min())
    for name in LEG_PRESETS:
        pose = with_legs(base, name, shape)
        J = model(pose[None]).joints[0]
        assert float(J[[la, ra], 2].min()) == pytest.approx(floor, abs=1.0), name   # lower foot kept
        assert float(pose[5]) < float(base[5]) - 20.0, name                          # pelvis lowered
    left = model(with_legs(base, "stride_left", shape)[None]).joints[0]
    right = model(with_legs(base, "stride_right", shape)[None]).joints[0]
    assert float(left[la, 0] - left[ra, 0]) > 200.0        # facing +x: the left foot in front
    assert float(right[ra, 0] - right[la, 0]) > 200.0
    with pytest.raises(ValueError, match="unknown leg preset"):
        with_legs(base, "split", shape)


def test_bend_leans_the_torso_towards_the_facing_and_keeps_the_legs():
    from torchtrack.body.pose import with_bend, with_legs
    shape = BodyShape.default(1700.0)
    model = BodyModel(shape).double()
    heading = 0.9
    forward = torch.tensor([math.cos(heading), math.sin(heading)], dtype=torch.float64)
    for base in (canonical_pose(shape, heading=heading), with_legs(canonical_pose(shape, heading=heading), "crouch", shape)):
        J0 = model(base[None]).joints[0]
        for angle in (0.7, 1.3):
            J = model(with_bend(base, angle)[None]).joints[0]
            legs = [JOINT_NAMES.index(n) for n in ("l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle", "pelvis")]
            assert torch.allclose(J[legs], J0[legs], atol=1e-6)          # the legs keep their place
            head = JOINT_NAMES.index("head_top")
            lean = (J[head] - J[JOINT_NAMES.index("pelvis")])
            up0 = (J0[head] - J0[JOINT_NAMES.index("pelvis")])
            tilt = torch.arccos(torch.dot(lean, up0) / (lean.norm() * up0.norm()))
            assert float(tilt) == pytest.approx(angle, abs=1e-6)          # the torso tilts by the angle
            assert float(lean[:2] @ forward) > 0.9 * float(lean[:2].norm())   # towards the facing
