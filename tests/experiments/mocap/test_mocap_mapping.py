"""Name mapping to the 15 evaluation joints, per naming convention."""
from __future__ import annotations

import pytest
import torch

from torchtrack.experiments.mocap.mapping import map_to_eval_joints, match_joints, split_side
from torchtrack.experiments.mocap.motion import EVAL_JOINTS


def chain_parents(names):
    """Parents for a flat list: every joint a child of the first (enough for name matching)."""
    return [-1] + [0] * (len(names) - 1)


def matched(names, **kw):
    m = match_joints(names, chain_parents(names), **kw)
    return {j: (None if s is None else names[s]) for j, s in zip(EVAL_JOINTS, m.sources)}, m


CONVENTIONS = {
    "cmu_cgspeed": (
        ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint",
         "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1",
         "Neck", "Neck1", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
         "RightShoulder", "RightArm", "RightForeArm", "RightHand"],
        dict(pelvis="Hips", l_shoulder="LeftArm", l_elbow="LeftForeArm", l_wrist="LeftHand",
             r_shoulder="RightArm", l_hip="LeftUpLeg", l_knee="LeftLeg", l_ankle="LeftFoot",
             r_ankle="RightFoot"),
    ),
    "cmu_3dsmax": (
        ["Hips", "LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "RHipJoint",
         "RightHip", "RightKnee", "RightAnkle", "RightToe", "lowerback", "Chest", "Chest2",
         "lowerneck", "Neck", "Head", "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist",
         "lhand", "RightCollar", "RightShoulder", "RightElbow", "RightWrist", "rhand"],
        dict(pelvis="Hips", l_shoulder="LeftShoulder", l_elbow="LeftElbow", l_wrist="LeftWrist",
             r_wrist="RightWrist", l_hip="LeftHip", r_knee="RightKnee", l_ankle="LeftAnkle"),
    ),
    "mixamo": (
        ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2",
         "mixamorig:Neck", "mixamorig:Head", "mixamorig:HeadTop_End", "mixamorig:LeftShoulder",
         "mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftHand",
         "mixamorig:RightShoulder", "mixamorig:RightArm", "mixamorig:RightForeArm",
         "mixamorig:RightHand", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot",
         "mixamorig:RightUpLeg", "mixamorig:RightLeg", "mixamorig:RightFoot"],
        dict(pelvis="mixamorig:Hips", head_top="mixamorig:HeadTop_End",
             l_shoulder="mixamorig:LeftArm", r_elbow="mixamorig:RightForeArm",
             l_knee="mixamorig:LeftLeg", r_ankle="mixamorig:RightFoot"),
    ),
    "suffix_underscore": (
        ["Pelvis", "Spine", "Neck", "Head", "Clavicle_L", "UpperArm_L", "LowerArm_L", "Hand_L",
         "Clavicle_R", "UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_L", "LowerLeg_L", "Foot_L",
         "UpperLeg_R", "LowerLeg_R", "Foot_R"],
        dict(pelvis="Pelvis", l_shoulder="UpperArm_L", l_elbow="LowerArm_L", l_wrist="Hand_L",
             r_hip="UpperLeg_R", r_knee="LowerLeg_R", r_ankle="Foot_R"),
    ),
    "suffix_dot_lower": (
        ["hips", "spine", "neck", "head", "shoulder.L", "upper_arm.L", "forearm.L", "hand.L",
         "shoulder.R", "upper_arm.R", "forearm.R", "hand.R", "thigh_l", "shin_l", "foot_l",
         "thigh_r", "shin_r", "foot_r"],
        dict(pelvis="hips", l_shoulder="upper_arm.L", r_elbow="forearm.R", l_hip="thigh_l",
             l_knee="shin_l", r_ankle="foot_r"),
    ),
    "prefix_left_underscore": (
        ["Root", "Spine", "Neck", "Head", "Left_Shoulder", "Left_Elbow", "Left_Wrist",
         "Right_Shoulder", "Right_Elbow", "Right_Wrist", "Left_Hip", "Left_Knee", "Left_Ankle",
         "Right_Hip", "Right_Knee", "Right_Ankle"],
        dict(pelvis="Root", l_shoulder="Left_Shoulder", r_wrist="Right_Wrist", l_ankle="Left_Ankle"),
    ),
    "prefix_L_underscore": (
        ["pelvis", "neck", "head", "L_UpperArm", "L_Forearm", "L_Hand", "R_UpperArm", "R_Forearm",
         "R_Hand", "L_Thigh", "L_Calf", "L_Foot", "R_Thigh", "R_Calf", "R_Foot", "L_Clavicle"],
        dict(l_shoulder="L_UpperArm", l_elbow="L_Forearm", r_knee="R_Calf", l_ankle="L_Foot"),
    ),
    "daz_l_prefix": (
        ["hip", "abdomen", "chest", "neck", "head", "lCollar", "lShldr", "lForeArm", "lHand",
         "rCollar", "rShldr", "rForeArm", "rHand", "lThigh", "lShin", "lFoot", "rThigh", "rShin",
         "rFoot"],
        dict(pelvis="hip", l_shoulder="lShldr", l_elbow="lForeArm", l_wrist="lHand",
             r_hip="rThigh", r_knee="rShin", r_ankle="rFoot"),
    ),
    "bip01": (
        ["Bip01", "Bip01 Pelvis", "Bip01 Spine", "Bip01 Neck", "Bip01 Head", "Bip01 HeadNub",
         "Bip01 L Clavicle", "Bip01 L UpperArm", "Bip01 L Forearm", "Bip01 L Hand",
         "Bip01 R Clavicle", "Bip01 R UpperArm", "Bip01 R Forearm", "Bip01 R Hand",
         "Bip01 L Thigh", "Bip01 L Calf", "Bip01 L Foot", "Bip01 R Thigh", "Bip01 R Calf",
         "Bip01 R Foot"],
        dict(pelvis="Bip01 Pelvis", head_top="Bip01 HeadNub", l_shoulder="Bip01 L UpperArm",
             r_knee="Bip01 R Calf"),
    ),
    "deepmimic": (
        ["root", "chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder",
         "right_elbow", "right_wrist", "left_hip", "left_knee", "left_ankle", "left_shoulder",
         "left_elbow", "left_wrist", "head_top"],
        dict(pelvis="root", head_top="head_top", l_shoulder="left_shoulder", r_elbow="right_elbow",
             l_wrist="left_wrist", r_hip="right_hip", l_ankle="left_ankle"),
    ),
    "amp": (
        ["pelvis", "torso", "head", "right_upper_arm", "right_lower_arm", "right_hand",
         "left_upper_arm", "left_lower_arm", "left_hand", "right_thigh", "right_shin",
         "right_foot", "left_thigh", "left_shin", "left_foot"],
        dict(pelvis="pelvis", l_shoulder="left_upper_arm", l_elbow="left_lower_arm",
             l_wrist="left_hand", r_hip="right_thigh", r_knee="right_shin", r_ankle="right_foot"),
    ),
    "asf_lower": (
        ["root", "lowerback", "thorax", "lowerneck", "upperneck", "head", "lclavicle", "lhumerus",
         "lradius", "lwrist", "rclavicle", "rhumerus", "rradius", "rwrist", "lfemur", "ltibia",
         "lfoot", "rfemur", "rtibia", "rfoot"],
        dict(pelvis="root", l_shoulder="lhumerus", l_elbow="lradius", l_wrist="lwrist",
             r_hip="rfemur", r_knee="rtibia", r_ankle="rfoot"),
    ),
}


@pytest.mark.parametrize("convention", sorted(CONVENTIONS))
def test_conventions(convention):
    names, expected = CONVENTIONS[convention]
    got, match = matched(names)
    for joint, name in expected.items():
        assert got[joint] == name, f"{convention}: {joint} -> {got[joint]}, expected {name}"
    sided = [j for j in EVAL_JOINTS if j not in ("pelvis", "thorax", "head_top")]
    assert all(got[j] is not None for j in sided + ["pelvis"]), got
    # left and right never swapped: every left joint's name says left
    for j in sided:
        assert split_side(got[j])[0] == j[0], (j, got[j])


def test_case_insensitive_and_reordered():
    names = ["HIPS", "leftarm", "LEFTFOREARM", "lefthand", "RIGHTARM", "rightforearm",
             "RIGHTHAND", "leftupleg", "LEFTLEG", "leftfoot", "RightUpLeg", "RightLeg",
             "RightFoot", "head"]
    got, _ = matched(names)
    assert got["l_elbow"] == "LEFTFOREARM" and got["r_ankle"] == "RightFoot"
    assert got["pelvis"] == "HIPS"


def test_pelvis_falls_back_to_common_ancestor():
    names = ["World", "Body", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot"]
    parents = [-1, 0, 1, 2, 3, 1, 5, 6]
    m = match_joints(names, parents)
    assert names[m.source("pelvis")] == "Body"


def test_joint_map_override_and_bad_override():
    names, _ = CONVENTIONS["cmu_cgspeed"]
    got, _ = matched(names, joint_map={"l_elbow": "LeftHand", "thorax": "Neck"})
    assert got["l_elbow"] == "LeftHand" and got["thorax"] == "Neck"
    with pytest.raises(ValueError, match="not a joint"):
        matched(names, joint_map={"l_elbow": "Nope"})
    with pytest.raises(ValueError, match="not an evaluation joint"):
        matched(names, joint_map={"elbow": "LeftHand"})


def test_missing_joints_error_lists_them():
    names = ["Hips", "Spine", "Head", "LeftArm", "LeftForeArm", "LeftHand", "LeftUpLeg", "LeftLeg",
             "LeftFoot"]
    pos = torch.zeros(1, len(names), 3)
    with pytest.raises(ValueError) as err:
        map_to_eval_joints(names, chain_parents(names), pos)
    msg = str(err.value)
    for j in ("r_shoulder", "r_elbow", "r_wrist", "r_hip", "r_knee", "r_ankle"):
        assert j in msg
    assert "l_elbow" not in msg.split("available")[0]
    assert "LeftForeArm" in msg  # the available names are listed


def test_bad_positions_shape():
    names, _ = CONVENTIONS["amp"]
    with pytest.raises(ValueError, match=r"\[T, 15, 3\]"):
        map_to_eval_joints(names, chain_parents(names), torch.zeros(2, 14, 3))
