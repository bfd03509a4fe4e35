"""Readers on the shared third-party motions: 15 joints, plausible bones, left is left."""
from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from shared_data import SHARED_DATA, shared_path
from torchtrack.experiments.mocap import load_motion, read_amp, read_bvh, read_deepmimic
from torchtrack.experiments.mocap.amp import _Opaque, load_npy_object
from torchtrack.experiments.mocap.bvh import bvh_positions, detect_units, parse_bvh, stature_estimate
from torchtrack.experiments.mocap.mapping import map_to_eval_joints
from torchtrack.experiments.mocap.motion import EVAL_JOINTS, facing_direction

BONES_MM = {  # (a, b): plausible adult range of |a - b| (median over frames)
    ("l_shoulder", "l_elbow"): (200, 400), ("r_shoulder", "r_elbow"): (200, 400),
    ("l_elbow", "l_wrist"): (180, 350), ("r_elbow", "r_wrist"): (180, 350),
    ("l_hip", "l_knee"): (300, 550), ("r_hip", "r_knee"): (300, 550),
    ("l_knee", "l_ankle"): (300, 550), ("r_knee", "r_ankle"): (300, 550),
    ("l_hip", "r_hip"): (120, 300), ("l_shoulder", "r_shoulder"): (250, 480),
    # the CMU skeleton's Hips sit 93 mm above its hip joints: pelvis-thorax is 315 mm there
    ("pelvis", "thorax"): (280, 650), ("thorax", "head_top"): (150, 350),
}

_DM_DIR = SHARED_DATA / "mocap" / "deepmimic"
DEEPMIMIC = sorted(p.name for p in _DM_DIR.glob("humanoid3d_*.txt")) or ["humanoid3d_walk.txt"]
AMP = ["amp_humanoid_dance.npy", "amp_humanoid_hop.npy", "amp_humanoid_run.npy", "amp_humanoid_walk.npy"]
BVH = ["131_01.bvh", "131_02.bvh", "131_03.bvh"]
WALKS = {"humanoid3d_walk.txt", "humanoid3d_run.txt", "humanoid3d_jog.txt", "humanoid3d_zombie_walk.txt",
         "humanoid3d_stealthy_walk.txt", "amp_humanoid_walk.npy", "amp_humanoid_run.npy",
         "131_01.bvh", "131_02.bvh", "humanoid3d_long_walk3.txt"}


def check_motion(m, file):
    assert m.joints.shape == (len(m), 15, 3) and m.joints.dtype == torch.float64
    assert torch.isfinite(m.joints).all() and torch.isfinite(m.skeleton).all()
    i = EVAL_JOINTS.index
    for (a, b), (lo, hi) in BONES_MM.items():
        length = float((m.joints[:, i(a)] - m.joints[:, i(b)]).norm(dim=-1).median())
        assert lo <= length <= hi, f"{file}: |{a} - {b}| = {length:.0f} mm not in [{lo}, {hi}]"
    f = facing_direction(m.joints)  # from left - right: checked against toes and walking
    # in upright frames (trunk within 30 degrees of vertical) the knees bend forward along f
    # and the toes point along f (on average: a running foot points down and back at times)
    trunk = m.joint("thorax") - m.joint("pelvis")
    upright = trunk[:, 2] > 0.866 * trunk.norm(dim=-1)
    toes = [k for k, n in enumerate(m.names) if "toe" in n.lower() and "end" not in n.lower()]
    if upright.float().mean() > 0.2:
        for side in "lr":
            knee = m.joint(f"{side}_knee") - 0.5 * (m.joint(f"{side}_hip") + m.joint(f"{side}_ankle"))
            fwd = (knee * f).sum(-1)[upright].median()
            assert fwd > 0, f"{file}: the {side} knee bends backwards ({fwd:.0f} mm): left/right swapped?"
        for side, toe in zip("lr", sorted(toes, key=lambda k: m.names[k].lower()[0] != "l")):
            assert m.names[toe].lower().startswith(("l", "left")) == (side == "l")
            d = m.skeleton[:, toe] - m.joints[:, i(f"{side}_ankle")]
            fwd = (d * f).sum(-1)[upright].mean()
            assert fwd > 0, f"{file}: the {side} toe points backwards ({fwd:.0f} mm): left/right swapped?"
    if file in WALKS:
        # per step, over the frames where the pelvis moves at more than half its top speed
        # (start-walk-stop clips stand and sway at either end; 131_01 turns its trunk in style)
        step = m.joint("pelvis")[1:] - m.joint("pelvis")[:-1]
        speed = step[:, :2].norm(dim=-1)
        moving = speed > 0.5 * speed.max()
        along = float((step * f[1:]).sum(-1)[moving].sum() / speed[moving].sum())
        assert along > 0.6, f"{file}: the pelvis does not move forward along f ({along:.2f})"


@pytest.mark.parametrize("file", DEEPMIMIC)
def test_deepmimic(file):
    m = read_deepmimic(shared_path("mocap", "deepmimic", file))
    check_motion(m, file)
    assert m.fps in (16.0, 24.0, 30.0, 60.0, 120.0)


def test_deepmimic_long_one():
    m = read_deepmimic(shared_path("mocap", "deepmimic", "long", "humanoid3d_long_walk3.txt"))
    assert m.fps == 120.0 and len(m) == 2130
    check_motion(m, "humanoid3d_long_walk3.txt")


def test_deepmimic_walk_values():
    m = read_deepmimic(shared_path("mocap", "deepmimic", "humanoid3d_walk.txt"))
    # frame 0 root position (0, 0.847532, 0) m Y up -> (0, 0, 847.532) mm Z up
    torch.testing.assert_close(m.joint("pelvis")[0], torch.tensor([0.0, 0.0, 847.532], dtype=torch.float64))
    # the skeleton file's lengths, kept by the forward kinematics
    i = EVAL_JOINTS.index
    thigh = (m.joints[:, i("l_hip")] - m.joints[:, i("l_knee")]).norm(dim=-1)
    torch.testing.assert_close(thigh, torch.full_like(thigh, 421.546))
    assert m.names[:3] == ("root", "chest", "neck")
    torch.testing.assert_close(m.joint("thorax"), m.point("neck"))
    assert 1500 < m.stature() < 1700


@pytest.mark.parametrize("file", AMP)
def test_amp(file):
    m = read_amp(shared_path("mocap", "cmu_amp", file))
    check_motion(m, file)
    assert m.fps == 60.0
    torch.testing.assert_close(m.joint("thorax"), m.point("head"))


def test_amp_walk_values():
    path = shared_path("mocap", "cmu_amp", "amp_humanoid_walk.npy")
    m = read_amp(path)
    raw = np.load(path, allow_pickle=True).item()
    root = torch.from_numpy(raw["root_translation"]["arr"].astype(np.float64)) * 1000
    torch.testing.assert_close(m.joint("pelvis"), root)
    assert len(m) == 154


@pytest.mark.parametrize("file", BVH)
def test_cmu_bvh(file):
    m = read_bvh(shared_path("mocap", "cmu_bvh", file))
    check_motion(m, file)
    assert m.fps == 120.0
    assert m.joint("thorax").equal(m.point("Neck"))  # the 3ds Max release's Neck: neck base
    assert m.joint("head_top").equal(m.point("Head_end"))


@pytest.mark.parametrize("file", BVH)
def test_cmu_units_detected(file):
    d = parse_bvh(shared_path("mocap", "cmu_bvh", file).read_text())
    p = bvh_positions(d)
    s = stature_estimate(map_to_eval_joints(d.names, d.parents, p), p, up=1)
    unit, scale = detect_units(s)
    assert unit == "cmu"
    assert 1.4 <= s * scale <= 1.9, s * scale


def test_load_motion_dispatch():
    m = load_motion(shared_path("mocap", "cmu_amp", "amp_humanoid_run.npy"))
    assert m.name == "amp_humanoid_run"
    w = load_motion("builtin:walk", frames=30)
    assert len(w) == 30 and w.name == "builtin:walk"
    with pytest.raises(ValueError, match="builtin"):
        load_motion("motion.fbx")
    with pytest.raises(FileNotFoundError):
        load_motion("/nonexistent/walk.bvh")


class _Foreign:
    def __init__(self):
        self.payload = {"arr": np.arange(3)}


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned > /dev/null",))


def test_restricted_unpickler(tmp_path):
    obj = np.empty((), dtype=object)
    obj[()] = {"foreign": _Foreign(), "evil": _Evil(), "x": np.ones(2)}
    path = tmp_path / "odd.npy"
    np.save(path, obj, allow_pickle=True)
    out = load_npy_object(path)
    assert isinstance(out, dict) and np.array_equal(out["x"], np.ones(2))
    assert isinstance(out["foreign"], _Opaque)
    assert np.array_equal(out["foreign"].state["payload"]["arr"], np.arange(3))
    assert isinstance(out["evil"], _Opaque)  # os.system was never called, only recorded
    assert out["evil"].args == ("echo pwned > /dev/null",)
