"""Differentiable refinement: soft silhouettes pull a perturbed pose back onto the target.

Perturbation (chosen to be visible in silhouettes, so the problem is well posed): the root
translation by (30, -30, 28.3) mm (|t| = 50 mm) and 0.2 rad on five limb angles that swing
whole limbs: left hip x (6), left knee (9), right hip x (10), left and right shoulder x
(16, 22, the arms' abduction). Twist DOFs (rotation about a limb's own axis) are left out:
round cones do not show them.
"""
import torch

from torchtrack.body import BodyModel, BodyShape, canonical_pose
from torchtrack.cameras import load_cameras
from torchtrack.likelihood.render import render_silhouettes
from torchtrack.likelihood.silhouette_metrics import downsample_mask

TRANS = [3, 4, 5]
ANGLES = [6, 9, 10, 16, 22]


def test_refinement_recovers_the_pose(golden):
    dt = torch.float32
    cams = load_cameras(golden / "cal").to(dtype=dt)
    model = BodyModel(BodyShape.default()).to(dt)
    target = canonical_pose(BodyShape.default(), heading=0.3, translation=[0.0, 0.0, 1000.0],
                            dtype=dt)[None]
    target[0, 9] = 0.3                                               # left knee bent
    with torch.no_grad():
        hard = render_silhouettes(model(target), cams, tau=0)        # [1, 4, 480, 640]
        mask = downsample_mask(hard[0][:, None], (120, 160))[:, 0]   # area-pooled target
    start = target.clone()
    start[0, TRANS] += torch.tensor([30.0, -30.0, 28.28], dtype=dt)
    start[0, ANGLES] += torch.tensor([0.2, -0.2, -0.2, 0.2, -0.2], dtype=dt)
    dofs = TRANS + ANGLES
    scale = torch.tensor([10.0] * 3 + [0.05] * 5, dtype=dt)          # mm, rad per unit
    x = torch.zeros(len(dofs), dtype=dt, requires_grad=True)
    opt = torch.optim.Adam([x], lr=0.2)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=0.985)

    def pose(x):
        p = start.clone()
        p[0, dofs] = start[0, dofs] + x * scale
        return p

    def joint_error(p):
        return (model(p).joints - model(target).joints).norm(dim=-1).mean().item()

    assert joint_error(start) > 60.0
    losses = []
    for step in range(100):
        opt.zero_grad()
        tau = 2.0 if step < 50 else 1.0                              # coarse to fine, pixels
        sil = render_silhouettes(model(pose(x)), cams, size=(120, 160), tau=tau, support=5.0)
        loss = ((sil[0] - mask) ** 2).mean()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
    assert joint_error(pose(x.detach())) < 10.0
