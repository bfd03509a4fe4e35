"""Backward re-tracking: the frames before a late correction, tracked again from it.

Every later frame is searched near the frame before it, so a limb the start or the search put in
the wrong basin stays there until a one-arm restart (:func:`~torchtrack.track.refine.restart_arms`)
or a re-search (:mod:`~torchtrack.track.recovery`) moves it out. Where that moves some joint by
more than ``moved_mm``, the frames before were likely wrong too: :func:`backtrack` tracks them
again, backwards, each from the frame after it (its search and polish, without the restarts
and the failed-search check: one continuous track from the corrected pose), until the two
tracks meet (every joint within ``merge_mm``) or ``frames`` frames back, and keeps the backward
track where its summed cost over those frames is lower. Costs compared are the likelihood's
exact ones (:attr:`~torchtrack.track.FrameResult.cost`). A start that was given, not searched
(``init="given"`` or ``keypoints:``, no evaluations), is never replaced: a backward track that
reaches it without meeting it is not kept.

The settings are :class:`BacktrackSettings` (``TrackerConfig.backtrack``); the tracker calls
:func:`backtrack` from :meth:`~torchtrack.track.Tracker.track`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

from torchtrack.eval.metrics import joint_error

__all__ = ["BacktrackSettings", "backtrack", "joint_gap_mm"]


@dataclass(frozen=True)
class BacktrackSettings:
    """When the frames before a frame are tracked again backwards, and how far.

    Attributes:
        enabled: re-track backwards where a frame's correction moved a joint far (off: the
            frames are final once tracked).
        moved_mm: the frame's one-arm restart or re-search moved some joint by more than this
            from the polished search result (a limb changed basin; 100 mm is about four times
            the benchmark's mean joint error).
        frames: frames re-tracked at most (their observations are kept in memory where the
            tracker has no observation store: 20 x 10 MB at 4 x 640x480).
        merge_mm: the backward track stops at the first frame where every joint lies within
            this of the forward estimate (the two tracks met: the frames before are not redone).
    """

    enabled: bool = True
    moved_mm: float = 100.0
    frames: int = 20
    merge_mm: float = 50.0

    def __post_init__(self):
        if not (self.moved_mm > 0 and self.merge_mm > 0) or int(self.frames) < 1:
            raise ValueError(f"BacktrackSettings: expected moved_mm > 0, merge_mm > 0 and frames >= 1, got "
                             f"{self.moved_mm}, {self.merge_mm}, {self.frames}")


def joint_gap_mm(a: torch.Tensor, b: torch.Tensor) -> float:
    """The largest distance (mm) between the joints [15, 3] of two estimates."""
    return float((a.detach().double().cpu() - b.detach().double().cpu()).norm(dim=-1).max())


def backtrack(tracker, sequence, done: list, result, observation_of) -> list:
    """The frames of ``done`` tracked again backwards from ``result``, where that costs less.

    Args:
        tracker: the :class:`~torchtrack.track.Tracker`.
        sequence: the tracked sequence (for the frames' times).
        done: the :class:`~torchtrack.track.FrameResult` of the frames tracked before ``result``,
            in tracking order.
        result: the frame whose correction moved a joint by more than ``moved_mm``.
        observation_of: ``observation_of(index)``, a frame's observation.
    Returns:
        the revised frames (``revised=True``), latest first; empty where the forward track stays.
    """
    settings = tracker.config.backtrack
    following = [result.pose]                     # the backward track's poses, latest last
    forward, backward = [], []
    for r in reversed(done[-int(settings.frames):]):
        if r.lost or not math.isfinite(r.cost):
            break
        before = following[-2] if len(following) >= 2 else None
        b, _ = tracker.track_frame(None, following[-1], None, r.index, sequence,
                                   observation=observation_of(r.index), before_pose=before, backward=True)
        if joint_gap_mm(b.joints, r.joints) < float(settings.merge_mm):
            break                                 # the tracks met: this frame and those before stay
        if r.evaluations == 0 and not r.lost:     # a given start (init given, keypoints:) not met
            return []
        forward.append(r)
        backward.append(b)
        following.append(b.pose)
    if not backward or sum(b.cost for b in backward) >= sum(r.cost for r in forward):
        return []
    gt = getattr(sequence, "ground_truth", None)
    return [replace(b, seconds=r.seconds + b.seconds, observe_seconds=r.observe_seconds, revised=True,
                    error_mm=None if gt is None else float(joint_error(b.joints.cpu().double(),
                                                                       gt[b.index].double())[0]))
            for r, b in zip(forward, backward)]
