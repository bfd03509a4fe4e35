"""Each later frame's estimate refined after its search: the gradient polish and the one-arm restarts.

The swarms and filters search over one DOF group at a time and stop short of the bottom of a
basin; an arm can slide into another basin over a few frames. :func:`polish` descends the
estimate on the smooth likelihood (:class:`~torchtrack.optim.Descent`) and :func:`restart_arms`
also tries each arm from every arm preset. Either keeps a result only where the exact cost is
lower. The settings are :class:`~torchtrack.track.TrackerConfig`'s ``descent_steps``,
``descent_lr``, ``descent_patience``, ``arm_restarts`` and ``arm_restart_steps``; the tracker calls
both from :meth:`~torchtrack.track.Tracker.track_frame`.
"""
from __future__ import annotations

import torch

from torchtrack.body.pose import LEFT_ARM_DOFS, RIGHT_ARM_DOFS, with_arms
from torchtrack.optim import Bounds, Descent

__all__ = ["polish", "restart_arms"]


def polish(config, cost, smooth, pose: torch.Tensor, bounds: Bounds, against=None) -> torch.Tensor:
    """[31] ``pose`` after ``config.descent_steps`` gradient steps on ``smooth`` ([N, 31] -> [N],
    differentiable) within ``bounds``, where that lowers the exact ``cost`` below ``pose``'s (or
    below ``against``'s, [31], which is returned otherwise)."""
    found, _ = Descent(steps=int(config.descent_steps), lr=float(config.descent_lr),
                       patience=int(config.descent_patience)).run(smooth, pose[None], bounds)
    keep = pose if against is None else against
    costs = cost(torch.stack([keep, found[0]]))
    return found[0] if bool(costs[1] < costs[0]) else keep


def restart_arms(config, cost, smooth, pose: torch.Tensor, bounds: Bounds) -> torch.Tensor:
    """[31] ``pose``, or the cheapest of its one-arm restarts where that lowers the exact ``cost``.

    Each arm in turn is set to each of ``config.arm_restarts`` (:data:`~torchtrack.body.pose.ARM_PRESETS`,
    the rest of ``pose`` kept); all hypotheses descend ``config.arm_restart_steps`` steps at once
    within ``bounds`` (the anatomical limits: the arm may be far from where the search left it),
    and the cheapest by the exact cost is polished (:func:`polish`)."""
    starts = []
    for preset in config.arm_restarts:
        moved = with_arms(pose[None], preset)[0]
        for arm in (LEFT_ARM_DOFS, RIGHT_ARM_DOFS):
            start = pose.clone()
            start[list(arm)] = moved[list(arm)]
            starts.append(start)
    found, _ = Descent(steps=int(config.arm_restart_steps), lr=float(config.descent_lr)).run(
        smooth, bounds.clamp(torch.stack(starts)), bounds)
    best = found[int(cost(found).argmin())]
    return polish(config, cost, smooth, best, bounds, against=pose)
