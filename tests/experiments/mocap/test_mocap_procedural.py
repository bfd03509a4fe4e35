"""Built-in procedural motions."""
from __future__ import annotations

import pytest
import torch

from torchtrack.experiments.mocap.mapping import map_to_eval_joints
from torchtrack.experiments.mocap.motion import EVAL_JOINTS, facing_direction
from torchtrack.experiments.mocap.procedural import BUILTIN_MOTIONS, builtin_motion

i = EVAL_JOINTS.index


@pytest.mark.parametrize("kind", BUILTIN_MOTIONS)
def test_shapes_and_proportions(kind):
    m = builtin_motion(kind, frames=120, fps=60)
    assert m.joints.shape == (120, 15, 3) and m.skeleton.shape == (120, len(m.names), 3)
    assert 20 <= len(m.names) <= 30 and m.fps == 60.0
    assert 1700 < m.stature() < 1800
    feet = [m.names.index(n) for n in ("l_toe", "l_heel", "r_toe", "r_heel")]
    lowest = m.skeleton[:, feet, 2].min(dim=1).values
    assert lowest.min() > -10.0 and lowest.max() < 25.0  # a foot on the floor in every frame
    # smooth: accelerations of every point below 80 m/s^2, of the pelvis below 12 m/s^2
    acc = (m.skeleton[2:] - 2 * m.skeleton[1:-1] + m.skeleton[:-2]) * m.fps ** 2 / 1000
    assert acc.norm(dim=-1).max() < 80
    assert acc[:, m.names.index("pelvis")].norm(dim=-1).max() < 12
    # the generic name mapping agrees (thorax = neck, head top = head_top)
    torch.testing.assert_close(map_to_eval_joints(m.names, m.parents, m.skeleton), m.joints)
    torch.testing.assert_close(m.joint("thorax"), m.point("neck"))


def test_walk_moves_forward_without_sliding():
    m = builtin_motion("walk", frames=240, fps=60)
    pelvis = m.joint("pelvis")
    speed = float((pelvis[-1, 0] - pelvis[0, 0]) / m.duration)
    assert 1000 < speed < 1600
    f = facing_direction(m.joints)
    assert float(f[:, 0].min()) > 0.95
    bob = pelvis[:, 2].max() - pelvis[:, 2].min()
    assert 15 < bob < 80
    # the supporting (lowest) foot point barely slides
    feet = [m.names.index(n) for n in ("l_toe", "l_heel", "r_toe", "r_heel")]
    z = m.skeleton[:, feet, 2]
    low = z.argmin(dim=1)
    xy = m.skeleton[:, feet, :2]
    vel = (xy[1:] - xy[:-1]).norm(dim=-1) * m.fps  # [T-1, 4] mm/s
    support_speed = vel.gather(1, low[1:, None]).squeeze(1)
    assert float(support_speed.median()) < 0.2 * speed
    # hip swing: the knees alternate in front
    knee_dx = m.joint("l_knee")[:, 0] - m.joint("r_knee")[:, 0]
    assert knee_dx.max() > 150 and knee_dx.min() < -150


def test_wave_raises_right_hand():
    m = builtin_motion("wave", frames=180, fps=60)
    assert float(m.joint("r_wrist")[-60:, 2].min()) > float(m.joint("r_shoulder")[-60:, 2].max())
    assert float(m.joint("l_wrist")[:, 2].max()) < 1000
    side = m.joint("r_wrist")[-90:, 1]
    assert side.max() - side.min() > 60  # waving side to side
    assert (m.joint("pelvis")[:, :2].norm(dim=-1)).max() < 20


def test_bad_input():
    with pytest.raises(ValueError, match="walk"):
        builtin_motion("dance")
    with pytest.raises(ValueError):
        builtin_motion("walk", frames=0)
    with pytest.raises(TypeError, match="unknown"):
        builtin_motion("walk", stride=1.0)
