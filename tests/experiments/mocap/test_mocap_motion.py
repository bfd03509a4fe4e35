"""The Motion type: validation, slicing, resampling, placement."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.experiments.mocap.motion import (EVAL_JOINTS, Motion, facing_direction,
                                          place_on_floor_centred)


def linear_motion(t_count: int = 61, fps: float = 60.0) -> Motion:
    """Every point moves linearly: position = base + velocity * frame index."""
    g = torch.Generator().manual_seed(0)
    base = torch.randn(15, 3, generator=g, dtype=torch.float64) * 100
    vel = torch.randn(15, 3, generator=g, dtype=torch.float64)
    idx = torch.arange(t_count, dtype=torch.float64).view(-1, 1, 1)
    joints = base + vel * idx
    skeleton = joints[:, :4] + 5.0
    return Motion(joints, skeleton, ("a", "b", "c", "d"), (-1, 0, 1, 2), fps, "lin")


def test_validation():
    m = linear_motion()
    with pytest.raises(ValueError, match=r"joints \[T, 15, 3\]"):
        Motion(m.joints[:, :14], m.skeleton, m.names, m.parents, 60.0)
    with pytest.raises(ValueError, match="names"):
        Motion(m.joints, m.skeleton, m.names[:3], m.parents, 60.0)
    with pytest.raises(ValueError, match="frames"):
        Motion(m.joints, m.skeleton[:5], m.names, m.parents, 60.0)
    with pytest.raises(ValueError, match="fps"):
        Motion(m.joints, m.skeleton, m.names, m.parents, 0.0)
    with pytest.raises(ValueError, match="parents"):
        Motion(m.joints, m.skeleton, m.names, (-1, 0, 1, 9), 60.0)
    with pytest.raises(Exception):
        m.fps = 30.0  # frozen


def test_len_slicing():
    m = linear_motion()
    assert len(m) == 61 and math.isclose(m.duration, 1.0)
    s = m[10:20]
    assert len(s) == 10 and s.fps == 60.0
    torch.testing.assert_close(s.joints, m.joints[10:20])
    s2 = m.slice(0, 40, 2)
    assert len(s2) == 20 and s2.fps == 30.0
    torch.testing.assert_close(s2.skeleton, m.skeleton[0:40:2])
    with pytest.raises(TypeError):
        m[3]
    assert m.joint("l_knee").shape == (61, 3)
    torch.testing.assert_close(m.joint("l_knee"), m.joints[:, EVAL_JOINTS.index("l_knee")])
    with pytest.raises(KeyError):
        m.joint("knee")


def test_resample_exact_60_to_30():
    m = linear_motion()
    r = m.resample(30.0)
    assert r.fps == 30.0 and len(r) == 31
    assert torch.equal(r.joints, m.joints[::2]) and torch.equal(r.skeleton, m.skeleton[::2])
    assert torch.equal(m.resample(60.0).joints, m.joints)


def test_resample_interpolates():
    m = linear_motion()
    r = m.resample(25.0)  # 60 / 25 = 2.4: linear interpolation, exact for linear motion
    assert r.fps == 25.0 and len(r) == 26  # t = 0, 0.04, ..., 1.0
    src = torch.arange(26, dtype=torch.float64) * 2.4
    g = torch.Generator().manual_seed(0)
    base = torch.randn(15, 3, generator=g, dtype=torch.float64) * 100
    vel = torch.randn(15, 3, generator=g, dtype=torch.float64)
    torch.testing.assert_close(r.joints, base + vel * src.view(-1, 1, 1))
    up = m.resample(120.0)
    assert len(up) == 121
    torch.testing.assert_close(up.joints[1], 0.5 * (m.joints[0] + m.joints[1]))
    with pytest.raises(ValueError):
        m.resample(-1.0)


def test_translate_rotate_place():
    m = linear_motion()
    t = m.translated([1.0, 2.0, 3.0])
    torch.testing.assert_close(t.joints, m.joints + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    r = m.rotated_z(math.pi / 2)
    torch.testing.assert_close(r.joints[..., 0], -m.joints[..., 1])
    torch.testing.assert_close(r.joints[..., 1], m.joints[..., 0])
    p = place_on_floor_centred(m, floor_offset_mm=12.0)
    assert math.isclose(p.floor_height(), 12.0, abs_tol=1e-9)
    pel = p.joint("pelvis")[:, :2]
    torch.testing.assert_close(0.5 * (pel.min(0).values + pel.max(0).values),
                               torch.zeros(2, dtype=torch.float64))
    with pytest.raises(ValueError, match="offset"):
        m.translated([1.0, 2.0])


def test_facing_direction():
    joints = torch.zeros(1, 15, 3, dtype=torch.float64)
    i = EVAL_JOINTS.index
    joints[0, i("l_hip"), 1], joints[0, i("r_hip"), 1] = 100.0, -100.0
    joints[0, i("l_shoulder"), 1], joints[0, i("r_shoulder"), 1] = 180.0, -180.0
    # left = +y, up = +z: facing +x
    torch.testing.assert_close(facing_direction(joints)[0], torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64))
