"""The DeepMimic / AMP "humanoid3d" character shared by both readers (facts of its files).

Local frames of the character: x forward, y up, z to the subject's right in DeepMimic
(Y up world); the AMP (Isaac Gym) copy is the same body in x forward, y left, z up.
"""
from __future__ import annotations

# name, joint type, parent, attach offset (m) in the parent's DeepMimic frame
DEEPMIMIC_JOINTS: tuple[tuple[str, str, int, tuple[float, float, float]], ...] = (
    ("root", "none", -1, (0.0, 0.0, 0.0)),
    ("chest", "spherical", 0, (0.0, 0.236151, 0.0)),
    ("neck", "spherical", 1, (0.0, 0.223894, 0.0)),
    ("right_hip", "spherical", 0, (0.0, 0.0, 0.084887)),
    ("right_knee", "revolute", 3, (0.0, -0.421546, 0.0)),
    ("right_ankle", "spherical", 4, (0.0, -0.40987, 0.0)),
    ("right_shoulder", "spherical", 1, (-0.02405, 0.2435, 0.18311)),
    ("right_elbow", "revolute", 6, (0.0, -0.274788, 0.0)),
    ("right_wrist", "fixed", 7, (0.0, -0.258947, 0.0)),
    ("left_hip", "spherical", 0, (0.0, 0.0, -0.084887)),
    ("left_knee", "revolute", 9, (0.0, -0.421546, 0.0)),
    ("left_ankle", "spherical", 10, (0.0, -0.40987, 0.0)),
    ("left_shoulder", "spherical", 1, (-0.02405, 0.2435, -0.18311)),
    ("left_elbow", "revolute", 12, (0.0, -0.274788, 0.0)),
    ("left_wrist", "fixed", 13, (0.0, -0.258947, 0.0)),
)

# The head sphere of skeleton_humanoid3d.txt: centre 0.175 m above the neck joint,
# diameter 0.205 m, so its top is 0.2775 m above the neck joint.
HEAD_TOP_ABOVE_NECK_M = 0.175 + 0.205 / 2
# The foot box on the ankle: centre (0.045, -0.0225, 0), size 0.177 x 0.055 x 0.09 m
# (forward, up, lateral); toe and heel are the front and back of its sole.
FOOT_BOX_CENTRE_M = (0.045, -0.0225, 0.0)
FOOT_BOX_SIZE_M = (0.177, 0.055, 0.09)
