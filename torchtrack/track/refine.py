"""Each later frame's estimate refined after its search: the gradient polish and the limb restarts.

The swarms and filters search over one DOF group at a time and stop short of the bottom of a
basin; a limb can slide into another basin over a few frames, or start in one from a poor first
frame. :func:`polish` descends the estimate on the smooth likelihood
(:class:`~torchtrack.optim.Descent`); :func:`restart_arms` also tries each arm from every arm
preset, and :func:`restart_limbs` each limb whose detected joints lie far from the estimate's
re-placed on them. Each keeps a result only where the exact cost is lower. The settings are
:class:`~torchtrack.track.TrackerConfig`'s ``descent_steps``, ``descent_lr``,
``descent_patience``, ``arm_restarts``, ``arm_restart_steps`` and ``limb_restart_mm``; the
tracker calls them from :meth:`~torchtrack.track.Tracker.track_frame`.
"""
from __future__ import annotations

import torch

from torchtrack.body import JOINT_NAMES
from torchtrack.body.pose import LEFT_ARM_DOFS, LEFT_LEG_DOFS, RIGHT_ARM_DOFS, RIGHT_LEG_DOFS, with_arms
from torchtrack.optim import Bounds, Descent

from .costs import CountingCost, MotionPrior

__all__ = ["DETECTED_VIEWS", "LIMBS", "detected_limb_starts", "polish", "restart_arms", "restart_limbs"]

#: How many views must agree on a detected joint before :func:`restart_limbs` moves a limb to it:
#: two views can agree on a wrong place (another person, a left/right swap); three rarely do.
DETECTED_VIEWS = 3

#: Each limb's DOFs and the joints (:data:`~torchtrack.body.JOINT_NAMES` indices) they place.
LIMBS: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = tuple(
    (dofs, tuple(JOINT_NAMES.index(n) for n in names)) for dofs, names in (
        (LEFT_ARM_DOFS, ("l_elbow", "l_wrist")), (RIGHT_ARM_DOFS, ("r_elbow", "r_wrist")),
        (LEFT_LEG_DOFS, ("l_knee", "l_ankle")), (RIGHT_LEG_DOFS, ("r_knee", "r_ankle"))))


def polish(config, cost, smooth, pose: torch.Tensor, bounds: Bounds, against=None) -> torch.Tensor:
    """[31] ``pose`` after ``config.descent_steps`` gradient steps on ``smooth`` ([N, 31] -> [N],
    differentiable) within ``bounds``, where that lowers the exact ``cost`` below ``pose``'s (or
    below ``against``'s, [31], which is returned otherwise)."""
    found, _ = Descent(steps=int(config.descent_steps), lr=float(config.descent_lr),
                       patience=int(config.descent_patience)).run(smooth, pose[None], bounds)
    keep = pose if against is None else against
    costs = cost(torch.stack([keep, found[0]]))
    return found[0] if bool(costs[1] < costs[0]) else keep


def _arm_starts(config, pose: torch.Tensor) -> list[torch.Tensor]:
    """[31] poses: ``pose`` with one arm set to one of ``config.arm_restarts``, each in turn."""
    starts = []
    for preset in config.arm_restarts:
        moved = with_arms(pose[None], preset)[0]
        for arm in (LEFT_ARM_DOFS, RIGHT_ARM_DOFS):
            start = pose.clone()
            start[list(arm)] = moved[list(arm)]
            starts.append(start)
    return starts


def detected_limb_starts(model, pose: torch.Tensor, detected: torch.Tensor, gap_mm: float) -> list[torch.Tensor]:
    """[31] poses: for each of :data:`LIMBS` with a detected joint more than ``gap_mm`` from
    ``pose``'s, ``pose`` with that limb's DOFs fitted (:func:`~torchtrack.body.fit.fit_pose`) to
    ``pose``'s joints with that limb's detected ones put in; where there are several such limbs,
    also one with all of them re-placed.

    Args:
        model: the :class:`~torchtrack.body.BodyModel`.
        pose: [31] the estimate.
        detected: [15, 3] world mm, the frame's triangulated detections, NaN where unseen.
        gap_mm: how far a detected joint must lie from the estimate's.
    """
    from torchtrack.body.fit import fit_pose

    joints = model(pose[None]).joints[0].detach()
    detected = detected.to(joints)
    far = []                                   # (dofs, the limb's detected joints)
    for dofs, idx in LIMBS:
        seen = [j for j in idx if bool(torch.isfinite(detected[j]).all())]
        if seen and float((detected[seen] - joints[seen]).norm(dim=-1).max()) > gap_mm:
            far.append((list(dofs), seen))
    groups = [[limb] for limb in far] + ([far] if len(far) > 1 else [])    # each limb, and all of them
    targets = joints.expand(len(groups), -1, -1).clone()
    for k, group in enumerate(groups):
        for _, seen in group:
            targets[k, seen] = detected[seen]
    if not groups:
        return []
    fitted = fit_pose(model.shape, targets.double().cpu(), iterations=10).to(pose)
    starts = []
    for k, group in enumerate(groups):
        start = pose.detach().clone()
        for dofs, _ in group:
            start[dofs] = fitted[k, dofs]
        starts.append(start)
    return starts


def _best_of(config, cost, smooth, pose: torch.Tensor, starts: list[torch.Tensor], bounds: Bounds) -> torch.Tensor:
    """The cheapest of ``starts`` after ``config.arm_restart_steps`` steps on ``smooth`` at once
    within ``bounds``, polished; ``pose`` unless that lowers the exact ``cost``."""
    found, _ = Descent(steps=int(config.arm_restart_steps), lr=float(config.descent_lr)).run(
        smooth, bounds.clamp(torch.stack(starts)), bounds)
    best = found[int(cost(found).argmin())]
    return polish(config, cost, smooth, best, bounds, against=pose)


def restart_arms(config, cost, smooth, pose: torch.Tensor, bounds: Bounds) -> torch.Tensor:
    """[31] ``pose``, or the cheapest of its one-arm restarts where that lowers the exact ``cost``.

    Each arm in turn is set to each of ``config.arm_restarts`` (:data:`~torchtrack.body.pose.ARM_PRESETS`,
    the rest of ``pose`` kept); all hypotheses descend ``config.arm_restart_steps`` steps at once
    within ``bounds`` (the anatomical limits: the arm may be far from where the search left it),
    and the cheapest by the exact cost is polished (:func:`polish`)."""
    starts = _arm_starts(config, pose)
    return _best_of(config, cost, smooth, pose, starts, bounds) if starts else pose


def _likelihood_of(cost):
    """``cost`` without its :class:`~torchtrack.track.costs.CountingCost` and
    :class:`~torchtrack.track.costs.MotionPrior` wrappers."""
    while isinstance(cost, (CountingCost, MotionPrior)):
        cost = cost.cost
    return cost


def restart_limbs(tracker, observation, cost, smooth, pose: torch.Tensor) -> torch.Tensor:
    """[31] a later frame's ``pose`` with each limb whose detected joint lies more than
    ``config.limb_restart_mm`` from ``pose``'s tried re-placed on its detections
    (:func:`detected_limb_starts`), all descended together within the anatomical limits;
    unchanged unless the exact likelihood falls. The detections are ``observation.keypoints``
    triangulated where :data:`DETECTED_VIEWS` views agree (fewer where there are fewer views).

    A limb the search lost (a wrong start, a leg folded up behind the thigh) is out of reach of
    a local search, and the robust keypoint term gives no gradient that far from its detection.
    These hypotheses are judged by the likelihood alone: a motion prior (``config.motion_prior``)
    on ``cost`` and ``smooth`` would charge a limb re-placed by a metre for the distance, and
    keep it lost. Their evaluations are added to ``cost``'s and ``smooth``'s counts
    (:class:`~torchtrack.track.costs.CountingCost`)."""
    config = tracker.config
    if not float(config.limb_restart_mm) > 0 or getattr(observation, "keypoints", None) is None:
        return pose
    detected = tracker.detected_joints(observation, complete=False, min_views=DETECTED_VIEWS)
    starts = [] if detected is None else detected_limb_starts(tracker.model, pose, detected, float(config.limb_restart_mm))
    if not starts:
        return pose
    exact, gentle = CountingCost(_likelihood_of(cost)), CountingCost(_likelihood_of(smooth))
    pose = _best_of(config, exact, gentle, pose, starts, tracker.bounds)
    for outer, inner in ((cost, exact), (smooth, gentle)):
        if isinstance(outer, CountingCost):
            outer.evaluations += inner.evaluations
    return pose
