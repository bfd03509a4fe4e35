"""Failed-search detection and re-search (torchtrack.track.recovery)."""
from types import SimpleNamespace

import pytest
import torch

from torchtrack.body import BodyModel, canonical_pose
from torchtrack.experiments.synthetic import default_rig
from torchtrack.track import Tracker, TrackerConfig
from torchtrack.track.recovery import RecoverySettings


class _ToOptimum:
    """A stand-in optimiser: from a start near ``optimum`` it finds it, from far it stays put."""

    def __init__(self, optimum, reach):
        self.optimum, self.reach, self.runs = optimum, reach, 0

    def run(self, cost, start, bounds, generator, spread=None, previous=None):
        self.runs += 1
        near = float((start - self.optimum)[6:].abs().max()) < self.reach
        return (self.optimum.clone() if near else start.clone()), None


def _setup(settings=RecoverySettings(enabled=True)):
    model = BodyModel().double()
    rest = canonical_pose(dtype=torch.float64)
    optimum = rest.clone()
    optimum[16] += 0.3                                     # left shoulder moved on
    opt = _ToOptimum(optimum, reach=0.2)
    tracker = Tracker(model, default_rig(2, (64, 48)), opt, config=TrackerConfig(recovery=settings))
    cost = lambda p: 1.0 + (p - optimum)[:, 6:].abs().sum(1)   # noqa: E731
    return tracker, cost, rest, optimum, opt


def _history(tracker, poses, cost):
    for t, p in enumerate(poses):
        tracker.recovery.accept(t, t / 30.0, p, tracker.model(p[None]).joints[0], float(cost(p[None])[0]), False)


def test_prediction_re_search_recovers_a_failed_frame():
    tracker, cost, rest, optimum, opt = _setup()
    a, b = rest.clone(), rest.clone()
    b[16] += 0.15                                          # moving toward the optimum
    _history(tracker, [a, b, b], cost)
    stuck = rest.clone()
    stuck[16] -= 0.5                                       # the first search went astray
    rec = tracker.recovery
    assert rec.failed(float(cost(stuck[None])[0]), tracker.model(stuck[None]).joints[0], 3 / 30.0)
    pose, _, researches, suspect = rec.search(tracker, cost, stuck, None, b, None, torch.Generator(), 3, 3 / 30.0)
    assert torch.equal(pose, optimum) and researches == 1 and not suspect
    assert rec.summary() == {"checked": 1, "triggered": 1, "recovered": 1, "restarted": 0}


def test_good_frame_is_not_searched_again():
    tracker, cost, rest, optimum, opt = _setup()
    _history(tracker, [optimum, optimum, optimum], cost)
    pose, _, researches, suspect = tracker.recovery.search(tracker, cost, optimum, None, optimum, None,
                                                           torch.Generator(), 3, 0.1)
    assert researches == 0 and not suspect and opt.runs == 0


def test_unrecoverable_frame_is_marked_suspect():
    tracker, cost, rest, optimum, opt = _setup(RecoverySettings(enabled=True, attempts=2))
    far = rest.clone()
    far[16] -= 1.0
    for t in range(2):                                     # neighbours far better than anything reachable
        tracker.recovery.accept(t, t / 30.0, rest, tracker.model(rest[None]).joints[0], 0.5, False)
    opt.reach = 0.01                                       # nothing reaches the optimum
    _, _, researches, suspect = tracker.recovery.search(tracker, cost, far, None, far, None,
                                                        torch.Generator(), 2, 2 / 30.0)
    assert researches == 2 and suspect


def test_joint_speed_beyond_human_limits_fails():
    tracker, cost, rest, optimum, opt = _setup()
    _history(tracker, [optimum, optimum], cost)
    moved = optimum.clone()
    moved[3] += 400.0                                      # the whole body 400 mm in 1/30 s: 12 m/s
    joints = tracker.model(moved[None]).joints[0]
    rec = tracker.recovery
    assert rec.speed(joints, 2 / 30.0) == pytest.approx(12000.0, rel=1e-6)
    assert rec.failed(1.0, joints, 2 / 30.0)
    assert not rec.failed(1.0, tracker.model(optimum[None]).joints[0], 2 / 30.0)


def test_the_second_frame_is_checked_against_the_first():
    tracker, _, _, optimum, _ = _setup()
    rec = tracker.recovery
    joints = tracker.model(optimum[None]).joints[0]
    assert not rec.failed(5.0, joints, 0.0)                 # nothing to compare the first frame with
    rec.accept(0, 0.0, optimum, joints, 1.0, False)
    assert rec.failed(1.3, joints, 1 / 30.0)                # 1.3 x the first frame's cost
    assert not rec.failed(1.1, joints, 1 / 30.0)


def test_settings_are_checked():
    with pytest.raises(ValueError, match="cost_ratio"):
        RecoverySettings(cost_ratio=0.9)
    with pytest.raises(ValueError, match="accept_ratio"):
        RecoverySettings(cost_ratio=1.2, accept_ratio=1.3)


def test_a_lost_track_is_searched_afresh_after_restart_after_costly_frames():
    """Three frames in a row that stay costly after their re-searches: the third is searched afresh
    (``Tracker.search_afresh``), kept where it costs less, and starts the check's history again;
    with ``restart_after=0`` it is not."""
    from torchtrack.track.costs import CountingCost
    for after in (3, 0):
        tracker, cost, rest, optimum, opt = _setup(RecoverySettings(enabled=True, restart_after=after))
        asked = []
        tracker.search_afresh = lambda observation, generator: (asked.append(observation) or (optimum.clone(), 123))
        tracker.cost = lambda observation: cost
        rec = tracker.recovery
        _history(tracker, [optimum, optimum, optimum], cost)
        stuck = rest.clone()
        stuck[16] -= 0.5                                   # costly: 1.8 against the history's 1.0
        tracker.optimiser = SimpleNamespace(run=lambda *args, **kwargs: (stuck.clone(), None))   # re-searches fail
        found = []
        for t in (3, 4, 5):
            counting, starts = CountingCost(cost), rec.restarted
            pose, state, researches, suspect = rec.search(tracker, counting, stuck, None, stuck, None,
                                                          torch.Generator(), t, t / 30.0, observation=f"frame {t}")
            fresh = rec.restarted > starts
            found.append((pose, suspect, fresh, counting.evaluations))
            rec.accept(t, t / 30.0, pose, tracker.model(pose[None]).joints[0], float(cost(pose[None])[0]), suspect,
                       fresh=fresh)
        if after:
            assert asked == ["frame 5"] and rec.restarted == 1
            assert [f[1] for f in found] == [True, True, False] and torch.equal(found[2][0], optimum)
            assert found[2][3] >= 123                      # the fresh search's evaluations are counted
            assert len(rec.history) == 1 and rec.losing == 0
        else:
            assert asked == [] and rec.restarted == 0 and all(f[1] for f in found) and rec.losing == 3
    with pytest.raises(ValueError, match="restart_after"):
        RecoverySettings(restart_after=-1)
