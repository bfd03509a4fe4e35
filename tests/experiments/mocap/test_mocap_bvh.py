"""BVH parsing, forward kinematics, units and axes."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.experiments.mocap.bvh import (UNITS_M, bvh_positions, bvh_to_motion, detect_units,
                                       parse_bvh, read_bvh, stature_estimate)
from torchtrack.experiments.mocap.mapping import map_to_eval_joints

SMALL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Arm
  {
    OFFSET 3 0 0
    CHANNELS 3 Yrotation Xrotation Zrotation
    JOINT Hand
    {
      OFFSET 7 7 7
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
1 2 3 0 0 0  0 0 0  0 0 0  0 0 0 0 0 0
0 0 0 90 90 0  90 90 0  90 90 0  0 2 0 0 0 0
"""


def test_parse_small():
    d = parse_bvh(SMALL)
    assert d.names == ("Hips", "Chest", "Chest_end", "Arm", "Hand")
    assert d.parents == (-1, 0, 1, 0, 3)
    assert d.channels[2] == ()
    assert d.values.shape == (2, 18)
    assert d.fps == 30.0
    assert torch.equal(d.offsets[4], torch.tensor([7.0, 7.0, 7.0], dtype=torch.float64))


def test_forward_kinematics_hand_checked():
    p = bvh_positions(parse_bvh(SMALL))
    # frame 0: only the root moves; Hand's position channels (0) replace its OFFSET (7 7 7)
    exp0 = torch.tensor([[1, 2, 3], [1, 12, 3], [1, 17, 3], [4, 2, 3], [4, 2, 3]], dtype=torch.float64)
    # frame 1, by hand: root R = Rz(90) Rx(90) (ZXY); Chest Rx(90) Ry(90) (XYZ); Arm Ry(90) Rx(90)
    # (YXZ); Hand translated by (0, 2, 0) in Arm's frame
    exp1 = torch.tensor([[0, 0, 0], [0, 0, 10], [5, 0, 10], [0, 3, 0], [0, 5, 0]], dtype=torch.float64)
    torch.testing.assert_close(p[0], exp0, atol=1e-9, rtol=0)
    torch.testing.assert_close(p[1], exp1, atol=1e-9, rtol=0)


def test_channel_order_matters():
    swapped = SMALL.replace("CHANNELS 3 Yrotation Xrotation Zrotation",
                            "CHANNELS 3 Xrotation Yrotation Zrotation")
    p = bvh_positions(parse_bvh(swapped))
    # Rx(90) Ry(90) (0, 2, 0) = (0, 0, 2), then the root turns it into (2, 0, 0)
    torch.testing.assert_close(p[1, 4], torch.tensor([2.0, 3.0, 0.0], dtype=torch.float64),
                               atol=1e-9, rtol=0)


def test_parse_errors():
    with pytest.raises(ValueError, match="MOTION"):
        parse_bvh(SMALL.split("MOTION")[0])
    with pytest.raises(ValueError, match="channels"):
        parse_bvh(SMALL.replace("CHANNELS 3 Xrotation", "CHANNELS 3 Wrotation"))
    with pytest.raises(ValueError, match="braces"):
        parse_bvh(SMALL.replace("}\nMOTION", "MOTION", 1))


def test_truncated_frames_warn():
    text = SMALL.replace("Frames: 2", "Frames: 3")
    with pytest.warns(UserWarning, match="complete"):
        d = parse_bvh(text)
    assert d.values.shape[0] == 2


# A humanoid in cgspeed names, Y up, facing +z, in centimetres: (name, parent, offset)
HUMANOID_CM = [
    ("Hips", None, (0, 0, 0)),
    ("LHipJoint", "Hips", (0, 0, 0)), ("LeftUpLeg", "LHipJoint", (9, -5, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -43, 0)), ("LeftFoot", "LeftLeg", (0, -42, 0)),
    ("LeftToeBase", "LeftFoot", (0, -6, 14)),
    ("RHipJoint", "Hips", (0, 0, 0)), ("RightUpLeg", "RHipJoint", (-9, -5, 0)),
    ("RightLeg", "RightUpLeg", (0, -43, 0)), ("RightFoot", "RightLeg", (0, -42, 0)),
    ("RightToeBase", "RightFoot", (0, -6, 14)),
    ("LowerBack", "Hips", (0, 0, 0)), ("Spine", "LowerBack", (0, 18, 0)),
    ("Spine1", "Spine", (0, 18, 0)), ("Neck", "Spine1", (0, 0, 0)),
    ("Neck1", "Neck", (0, 15, 1)), ("Head", "Neck1", (0, 11, 0)),
    ("LeftShoulder", "Spine1", (0, 0, 0)), ("LeftArm", "LeftShoulder", (18, 14, 0)),
    ("LeftForeArm", "LeftArm", (30, 0, 0)), ("LeftHand", "LeftForeArm", (25, 0, 0)),
    ("RightShoulder", "Spine1", (0, 0, 0)), ("RightArm", "RightShoulder", (-18, 14, 0)),
    ("RightForeArm", "RightArm", (-30, 0, 0)), ("RightHand", "RightForeArm", (-25, 0, 0)),
]
_HEAD_END_CM = (0, 19, 0)


def humanoid_bvh(scale: float = 1.0, frames: int = 3) -> str:
    """The humanoid above as BVH text, lengths times `scale`, root at (0, 96, 0) * scale."""
    children = {}
    for name, parent, _ in HUMANOID_CM:
        children.setdefault(parent, []).append(name)
    offsets = {n: o for n, _, o in HUMANOID_CM}
    lines = ["HIERARCHY"]

    def emit(name: str, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(pad + "{")
        o = [v * scale for v in offsets[name]]
        lines.append(f"{pad}  OFFSET {o[0]} {o[1]} {o[2]}")
        lines.append(f"{pad}  CHANNELS " + ("6 Xposition Yposition Zposition " if depth == 0 else "3 ")
                     + "Zrotation Xrotation Yrotation")
        for c in children.get(name, []):
            emit(c, depth + 1)
        if name == "Head":
            e = [v * scale for v in _HEAD_END_CM]
            lines.extend([pad + "  End Site", pad + "  {", f"{pad}    OFFSET {e[0]} {e[1]} {e[2]}",
                          pad + "  }"])
        lines.append(pad + "}")

    emit("Hips", 0)
    n_channels = 6 + 3 * (len(HUMANOID_CM) - 1)
    lines.extend(["MOTION", f"Frames: {frames}", "Frame Time: 0.0166667"])
    for t in range(frames):
        row = [0.0] * n_channels
        row[0], row[1], row[2] = 10.0 * t * scale, 96.0 * scale, 0.0
        lines.append(" ".join(str(v) for v in row))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("unit", ["cm", "m", "mm", "inch", "cmu"])
def test_unit_detection_and_axes(unit):
    scale = 0.01 / UNITS_M[unit]  # file units per cm
    m = bvh_to_motion(parse_bvh(humanoid_bvh(scale)))
    ref = bvh_to_motion(parse_bvh(humanoid_bvh(1.0)), units="cm")
    torch.testing.assert_close(m.joints, ref.joints, atol=1e-6, rtol=1e-9)
    assert m.fps == 60.0
    # Y up -> Z up by (x, y, z) -> (x, -z, y): pelvis at 96 cm height; the left hip (+x in the
    # file) stays at +x; the toes (file +z, the facing direction) point to -y
    pelvis = m.joint("pelvis")[0]
    torch.testing.assert_close(pelvis, torch.tensor([0.0, 0.0, 960.0], dtype=torch.float64), atol=1e-6, rtol=0)
    torch.testing.assert_close(m.joint("l_hip")[0], torch.tensor([90.0, 0.0, 910.0], dtype=torch.float64),
                               atol=1e-6, rtol=0)
    toe = m.point("LeftToeBase")[0] - m.joint("l_ankle")[0]
    assert toe[1] < -100 and abs(float(toe[0])) < 1e-6
    # root moves 10 cm a frame along file +x = world +x
    torch.testing.assert_close(m.joint("pelvis")[2, 0], torch.tensor(200.0, dtype=torch.float64))


def test_units_and_scale_overrides_and_up_axis():
    d = parse_bvh(humanoid_bvh(1.0))
    a = bvh_to_motion(d, units="cm")
    b = bvh_to_motion(d, scale=0.01)
    torch.testing.assert_close(a.skeleton, b.skeleton)
    c = bvh_to_motion(d, scale=0.01, up_axis="z")  # axes kept: the file's y stays y
    torch.testing.assert_close(c.joint("pelvis")[0], torch.tensor([0.0, 960.0, 0.0], dtype=torch.float64),
                               atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="units"):
        bvh_to_motion(d, units="furlong")
    with pytest.raises(ValueError, match="up_axis"):
        bvh_to_motion(d, up_axis="x")
    with pytest.raises(ValueError, match="scale"):
        bvh_to_motion(d, scale=-1.0)


def test_stature_and_thorax_of_synthetic_humanoid():
    m = bvh_to_motion(parse_bvh(humanoid_bvh(1.0)), units="cm")
    # thorax = Neck1 (at shoulder height), not Neck (at the spine top); head top = Head End Site
    torch.testing.assert_close(m.joint("thorax"), m.point("Neck1"))
    torch.testing.assert_close(m.joint("head_top"), m.point("Head_end"))
    d = parse_bvh(humanoid_bvh(1.0))
    p = bvh_positions(d)
    s = stature_estimate(map_to_eval_joints(d.names, d.parents, p), p, up=1)
    # trunk 18+18+15+11+19 (+1 forward) + hip drop 5 + legs 43+42 + ankle height 6 = 177 cm
    assert abs(s - 177.0) < 0.1
    assert detect_units(s) == ("cm", 0.01)


def test_detect_units_warns_when_implausible():
    with pytest.warns(UserWarning, match="stature"):
        unit, _ = detect_units(1.0)  # 1 m, 1 cm, ...: nearest to 1.4-2.1 m is metres
    assert unit == "m"
    with pytest.raises(ValueError):
        detect_units(0.0)


def test_end_site_missing_extrapolates_head_top():
    text = humanoid_bvh(1.0).replace("End Site", "XX").split("\n")
    # drop the head's End Site block (4 lines)
    i = next(k for k, l in enumerate(text) if l.strip() == "XX")
    del text[i:i + 4]
    m = bvh_to_motion(parse_bvh("\n".join(text)), units="cm")
    head, thorax = m.point("Head"), m.point("Neck1")
    torch.testing.assert_close(m.joint("head_top"), head + (head - thorax))
    m2 = bvh_to_motion(parse_bvh("\n".join(text)), units="cm", head_top_factor=1.5)
    torch.testing.assert_close(m2.joint("head_top"), head + 1.5 * (head - thorax))


def test_read_bvh_file(tmp_path):
    p = tmp_path / "walker.bvh"
    p.write_text(humanoid_bvh(1.0))
    m = read_bvh(p, joint_map={"thorax": "Neck"})
    assert m.name == "walker" and len(m) == 3 and m.joints.dtype == torch.float64
    torch.testing.assert_close(m.joint("thorax"), m.point("Neck"))
    assert math.isclose(m.stature(), 1770.0, abs_tol=1e-6)  # head top 1.77 m above the toes
