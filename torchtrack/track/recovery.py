"""Failed-search detection and re-search: no transient jumps.

A frame's best cost far above its neighbours', or a joint that moved faster than a person can
move it, is a failed search, not the answer. :class:`Recovery` checks every tracked frame's
estimate against the last accepted frames and, where it fails, searches again: from the motion
prediction (the previous pose plus its last change), then from the previous pose with a wider
spread and window. The lowest-cost estimate of all searches is kept; a frame whose estimate
still fails is marked ``suspect`` (:class:`~torchtrack.track.tracker.FrameResult`).

It is called from :meth:`Tracker.track_frame` where ``TrackerConfig.recovery.enabled``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from torchtrack.optim import Bounds

__all__ = ["RecoverySettings", "Recovery", "frame_seconds"]


@dataclass(frozen=True)
class RecoverySettings:
    """When a frame's search counts as failed, and how it is searched again.

    Attributes:
        enabled: check every tracked frame (the default; off: the paper's tracker, as the
            paper sweep runs it).
        cost_ratio: a frame fails where its best cost exceeds this times the median of the last
            ``history`` accepted frames' costs (transient jumps cost 1.4-1.6x their
            neighbours on a rendered CMU walk; a good frame varies by 5-10%).
        history: accepted frames the median is taken over (the check starts on the frame after
            the first: the first frame's own cost is the second's reference).
        max_joint_speed_mm_s: a frame fails where a joint moved faster than this since the
            previous frame (8 m/s: beyond a walking or running person's wrists and feet; a
            boxer's punch peaks higher, so the cost ratio is the main test). 0: no speed test.
        attempts: re-searches at most (the prediction first, then wider ones).
        widen: the spread and the window of the wider re-searches, times this.
        accept_ratio: a re-search stops early once the best cost is within this times the
            median (below ``cost_ratio``: the frame is then no longer suspect).
        restart_after: where this many frames in a row cost more than ``cost_ratio`` times the
            median even after their re-searches (the track is lost, not one search failed), the
            last of them is searched afresh by the automatic start (``init="auto"``'s search,
            whatever the run's ``init``; about 20 s at 640x480 on one thread), which replaces
            the estimate where the likelihood prefers it; the check's history starts again
            there. 0: never.
    """

    enabled: bool = True
    cost_ratio: float = 1.2
    history: int = 5
    max_joint_speed_mm_s: float = 8000.0
    attempts: int = 2
    widen: float = 2.0
    accept_ratio: float = 1.1
    restart_after: int = 3

    def __post_init__(self):
        if not self.cost_ratio > 1.0:
            raise ValueError(f"RecoverySettings: expected cost_ratio > 1, got {self.cost_ratio}")
        if int(self.history) < 2:
            raise ValueError(f"RecoverySettings: expected history >= 2, got {self.history}")
        if int(self.restart_after) < 0:
            raise ValueError(f"RecoverySettings: expected restart_after >= 0, got {self.restart_after}")
        if int(self.attempts) < 0 or self.max_joint_speed_mm_s < 0 or not self.widen >= 1.0:
            raise ValueError("RecoverySettings: expected attempts >= 0, max_joint_speed_mm_s >= 0 and "
                             f"widen >= 1, got {self.attempts}, {self.max_joint_speed_mm_s}, {self.widen}")
        if not 1.0 <= self.accept_ratio <= self.cost_ratio:
            raise ValueError(f"RecoverySettings: expected 1 <= accept_ratio <= cost_ratio, got {self.accept_ratio}")


def frame_seconds(sequence, t: int) -> float:
    """Frame ``t``'s time in the recording (s): its frame number over the rate (t / 30 where unknown)."""
    fps = getattr(sequence, "fps", None)
    numbers = getattr(sequence, "frame_numbers", None)
    if not fps or numbers is None:
        return float(t) / 30.0
    return float(numbers[t]) / float(fps)


@dataclass
class _Accepted:
    t: int
    seconds: float           # the frame's time in the recording (s), for speeds
    pose: torch.Tensor       # [31]
    joints: torch.Tensor     # [15, 3]
    cost: float


class Recovery:
    """The failed-search check and re-search of one tracking run (it keeps the run's history).

    Args:
        settings: :class:`RecoverySettings`.
    Attributes:
        checked, triggered, recovered: frames checked, frames that failed the check, and of
            those the frames whose re-search passed it (for reports); restarted: frames searched
            afresh where the track was lost (``restart_after``) whose new start was kept.
        losing: the last accepted frames in a row that cost more than ``cost_ratio`` times
            the median before them (kept by :meth:`accept`, so a resumed run that replays its
            written frames counts alike).
    """

    def __init__(self, settings: RecoverySettings):
        self.settings = settings
        self.history: list[_Accepted] = []
        self.losing = 0
        self.checked = self.triggered = self.recovered = self.restarted = 0

    def reset(self) -> None:
        self.history.clear()
        self.losing = 0

    # ------------------------------------------------------------------ the test
    def _reference_cost(self) -> float | None:
        if not self.history:
            return None
        costs = torch.tensor([h.cost for h in self.history[-int(self.settings.history):]])
        return float(costs.median())

    def speed(self, joints: torch.Tensor, seconds: float) -> float:
        """Largest joint speed (mm/s) from the last accepted frame to ``joints`` [15, 3] at ``seconds``."""
        if not self.history:
            return 0.0
        last = self.history[-1]
        dt = seconds - last.seconds
        if not dt > 0:
            return 0.0
        return float((joints.double() - last.joints.double()).norm(dim=-1).max()) / dt

    def failed(self, cost: float, joints: torch.Tensor, seconds: float, ratio: float | None = None) -> bool:
        """Whether an estimate (its cost, joints [15, 3], time) fails the check."""
        ref = self._reference_cost()
        if ref is None:
            return False
        ratio = self.settings.cost_ratio if ratio is None else ratio
        too_costly = cost > ratio * ref
        limit = self.settings.max_joint_speed_mm_s
        too_fast = limit > 0 and self.speed(joints, seconds) > limit
        return bool(too_costly or too_fast)

    # ------------------------------------------------------------------ the re-search
    def prediction(self, t: int) -> torch.Tensor | None:
        """[31] frame ``t``'s pose predicted at constant velocity from the last two accepted
        frames (None: fewer than two)."""
        if len(self.history) < 2:
            return None
        a, b = self.history[-2], self.history[-1]
        return b.pose + (b.pose - a.pose) * (float(t - b.t) / float(max(b.t - a.t, 1)))

    def search(self, tracker, cost, pose, state, previous_pose, previous_state, generator, t: int,
               seconds: float, observation=None):
        """Check the estimate ``pose`` [31] of frame ``t`` and search again where it fails.

        Args:
            tracker: the :class:`~torchtrack.track.Tracker` (its model, optimiser, windows).
            cost: the frame's (counting) cost; pose, state: the optimiser's result.
            previous_pose, previous_state: what the search started from.
            generator: the frame's generator; seconds: the frame's time in the recording.
            observation: the frame's observation, for the fresh start of a lost track (None:
                none is tried).
        Returns:
            ``(pose, state, researches, suspect)``.
        """
        from .costs import pose_spread_of as _spread

        st = self.settings
        self.checked += 1
        best_cost = float(cost(pose[None])[0])
        joints = tracker.model(pose[None]).joints[0]
        if not self.failed(best_cost, joints, seconds):
            return pose, state, 0, False
        self.triggered += 1
        starts = []
        predicted = self.prediction(t)
        if predicted is not None:
            starts.append((tracker.bounds.clamp(predicted), 1.0))
        starts += [(previous_pose, st.widen)] * max(int(st.attempts), 0)
        researches = 0
        for start, widen in starts[: int(st.attempts)]:
            researches += 1
            window = tracker.track_window * widen
            lo = torch.maximum(tracker.bounds.lower, start - window)
            hi = torch.minimum(tracker.bounds.upper, start + window)
            bounds = Bounds(torch.minimum(lo, hi), torch.maximum(lo, hi))
            spread = _spread(tracker.config.spread_angle_rad, tracker.config.spread_mm, start) * widen
            found, found_state = tracker.optimiser.run(cost, start, bounds, generator, spread=spread,
                                                       previous=previous_state)
            c = float(cost(found[None])[0])
            if c < best_cost:
                pose, state, best_cost = found, found_state, c
                joints = tracker.model(pose[None]).joints[0]
            if not self.failed(best_cost, joints, seconds, ratio=st.accept_ratio):
                break
        suspect = self.failed(best_cost, joints, seconds)
        if not suspect:
            self.recovered += 1
        elif self._losing(best_cost) and observation is not None:
            return self._restart(tracker, cost, pose, state, researches, observation, generator, t)
        return pose, state, researches, suspect

    def _costly(self, cost: float) -> bool:
        """Whether ``cost`` exceeds ``cost_ratio`` times the accepted frames' median."""
        ref = self._reference_cost()
        return ref is not None and math.isfinite(cost) and cost > self.settings.cost_ratio * ref

    def _losing(self, cost: float) -> bool:
        """Whether a frame of ``cost`` would be the ``restart_after``-th costly frame in a row."""
        after = int(self.settings.restart_after)
        return after > 0 and self._costly(cost) and self.losing + 1 >= after

    def _restart(self, tracker, cost, pose, state, researches, observation, generator, t: int):
        """The lost track's frame searched afresh (:meth:`~torchtrack.track.init.Initialiser.search_afresh`);
        the new start replaces ``pose`` where the likelihood prefers it, and the history starts again."""
        tracker._say(f"frame {t}: the track is lost ({self.losing + 1} costly frames in a row); searching afresh")
        found, evaluations = tracker.search_afresh(observation, generator)
        cost.evaluations += evaluations
        if found is not None:
            likelihood = tracker.cost(observation)
            if float(likelihood(found[None])[0]) < float(likelihood(pose[None])[0]):
                self.restarted += 1     # the frame's accept(fresh=True) starts the history again
                return found, None, researches + 1, False
        return pose, state, researches, True

    def accept(self, t: int, seconds: float, pose: torch.Tensor, joints: torch.Tensor, cost: float,
               suspect: bool, fresh: bool = False) -> None:
        """Record frame ``t``'s reported estimate (a suspect one is not a reference; a ``fresh``
        one, a lost track's new start, is the first of a new history)."""
        if fresh or (self.history and t <= self.history[-1].t):
            self.reset()                 # a new start, or a new run through the sequence
        self.losing = self.losing + 1 if self._costly(cost) else 0
        if suspect or not math.isfinite(cost):
            return
        self.history.append(_Accepted(t, seconds, pose.detach(), joints.detach(), cost))
        del self.history[: -max(int(self.settings.history), 2)]

    def summary(self) -> dict:
        return {"checked": self.checked, "triggered": self.triggered, "recovered": self.recovered,
                "restarted": self.restarted}
