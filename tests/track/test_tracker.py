"""Tracker on the golden Brown-layout frame: given / canonical / auto starts, lost frames, seeds.

The first frame's search (``init="canonical"`` and ``"auto"``) always runs the paper's HPSO
(``HPSO()``: 7200 evaluations in 720 cost calls, tens of seconds at 640x480 on two CPU cores), so
those tests swap in a 3-particle, 2-iteration HPSO through ``torchtrack.track.tracker.HPSO``.
"""
from __future__ import annotations

import json
import math
from dataclasses import replace
from types import SimpleNamespace

import pytest
import torch

from torchtrack.track.init import InitSearches
from shared_data import shared_path
from torchtrack.body import BodyModel, canonical_pose, default_std
from torchtrack.data import SequenceWriter, load_sequence
from torchtrack.optim import HPSO, make_optimiser
from torchtrack.track.optimisers import body_hpso
from torchtrack.track.locate import PersonLocation
from torchtrack.track.tracker import FrameResult, Tracker, TrackerConfig

GOLDEN_EDGE = 0.410337566          # golden/README.md: likelihood.npz, pose 60 (the true pose)
GOLDEN_SILHOUETTE = 0.001953125
TOLERANCE = {torch.float64: (1e-6, 1e-9), torch.float32: (5e-4, 2e-3)}   # (edge, silhouette)


def tiny_hpso(**overrides) -> HPSO:
    """3 particles x 2 iterations x 12 groups = 72 evaluations."""
    return body_hpso(**{"particles": 3, "inertia_c": 2.0, **overrides})


@pytest.fixture(scope="module")
def brown():
    return load_sequence(shared_path("golden", "brown_layout"))


@pytest.fixture(scope="module")
def blank_middle(brown, tmp_path_factory):
    """The golden frame three times in our own layout, the middle frame's masks all empty."""
    frame = brown[0]
    out = tmp_path_factory.mktemp("blank_middle") / "seq"
    with SequenceWriter(out, brown.cameras, fps=60.0) as writer:
        for masks in (frame.masks, torch.zeros_like(frame.masks), frame.masks):
            writer.write_frame(frame.images, masks)
        writer.close(body_shape=brown.body_shape, initial_pose=brown.initial_pose)
    return load_sequence(out)


@pytest.fixture(scope="module")
def brown_observation(brown):
    """The golden frame's observation (float32, CPU), computed once for the search tests."""
    return make_tracker(brown, None).observe(brown[0])


def reuse_observation(tracker: Tracker, observation) -> Tracker:
    """Skip the (deterministic, 0.8 s) observation of the golden frame in search-only tests."""
    tracker.observe = lambda frame: observation
    return tracker


@pytest.fixture
def small_init():
    """The first-frame searches with a tiny HPSO instead of the paper's 7200 evaluations
    (``make_tracker(..., init_searches=small_init.searches)``; ``small_init.budget`` its evaluations)."""
    return SimpleNamespace(searches=InitSearches(hpso=lambda **_: tiny_hpso()), budget=tiny_hpso().budget)


def make_tracker(seq, optimiser, dtype=torch.float32, device="cpu", init_searches=InitSearches(), **config) -> Tracker:
    model = BodyModel(seq.body_shape).to(device=device, dtype=dtype)
    return Tracker(model, seq.cameras, optimiser, config=TrackerConfig(**config), init_searches=init_searches)


def pf(particles: int = 16):
    return make_optimiser("pf", particles=particles, noise_std=tuple(default_std().tolist()))


def check_result(r: FrameResult, dtype=torch.float32):
    assert r.pose.shape == (31,) and r.joints.shape == (15, 3)
    assert r.pose.dtype == dtype and r.joints.dtype == dtype
    assert bool(torch.isfinite(r.pose).all()) and bool(torch.isfinite(r.joints).all())
    assert math.isfinite(r.cost) and math.isfinite(r.overlap) and r.seconds > 0
    # the tracker's default cost adds the two-way silhouette term (>= 0) to the framework's terms
    assert r.cost >= r.edge + r.silhouette - 1e-5
    assert r.overlap == pytest.approx(2 - (r.edge + r.silhouette), abs=1e-5)


# ------------------------------------------------------------------ first frame
def test_given_init_returns_the_golden_cost(brown, device, dtype):
    tracker = make_tracker(brown, pf(), dtype=dtype, device=device, init="given")
    (r,) = tracker.track(brown)
    check_result(r, dtype)
    assert r.pose.device.type == device.type
    assert not r.lost and r.evaluations == 0 and r.index == 0 and r.error_mm is None
    assert torch.equal(r.pose.cpu(), brown.initial_pose.to(dtype))
    edge_tol, sil_tol = TOLERANCE[dtype]
    assert r.edge == pytest.approx(GOLDEN_EDGE, abs=edge_tol)
    assert r.silhouette == pytest.approx(GOLDEN_SILHOUETTE, abs=sil_tol)
    assert r.overlap == pytest.approx(2 - GOLDEN_EDGE - GOLDEN_SILHOUETTE, abs=edge_tol + sil_tol)
    assert r.cost > GOLDEN_EDGE + GOLDEN_SILHOUETTE   # plus the two-way term (on by default)


def test_given_init_without_initial_pose_is_an_error(brown):
    tracker = make_tracker(brown, pf(), init="given")
    location = tracker.locate(SimpleNamespace(foreground=brown[0].masks))
    with pytest.raises(ValueError, match="initial pose"):
        tracker.initialise(None, location, tracker.generator(0), SimpleNamespace(initial_pose=None))
    with pytest.raises(ValueError, match="initial pose"):
        tracker.initialise(None, location, tracker.generator(0), None)


def test_bad_init_mode():
    with pytest.raises(ValueError, match=r"init must be one of \['auto', 'canonical', 'given'\]"):
        TrackerConfig(init="oracle")


def _inside_window(tracker, r, location, window):
    assert (tracker.bounds.lower <= r.pose + 1e-6).all() and (r.pose <= tracker.bounds.upper + 1e-6).all()
    start = tracker.start_pose(location)
    assert float((r.pose[3:6] - start[3:6]).abs().max()) <= window + 1e-3


def test_canonical_init_runs(brown, brown_observation, small_init):
    tracker = reuse_observation(make_tracker(brown, pf(), init="canonical", seed=1,
                                             init_searches=small_init.searches), brown_observation)
    (r,) = tracker.track(brown)
    check_result(r)
    assert not r.lost and r.evaluations == small_init.budget
    location = tracker.locate(SimpleNamespace(foreground=brown[0].masks))
    _inside_window(tracker, r, location, tracker.config.translation_window_mm)


def test_auto_init_runs_with_hpso_refinement(brown, brown_observation, small_init):
    """Two heading hypotheses, the best one kept, its flip added, one refinement, arm presets
    (``auto_descent_steps=0``: the HPSO passes only)."""
    tracker = make_tracker(brown, pf(), init="auto", auto_headings=2, auto_keep=1, auto_refinements=1,
                           auto_descent_steps=0, auto_restarts=1, seed=2, init_searches=small_init.searches)
    n = small_init.budget
    reuse_observation(tracker, brown_observation)
    (r,) = tracker.track(brown)
    check_result(r)
    assert not r.lost
    # 2 headings x (straight legs + 3 leg presets) searches + their 8 final costs, the flip's
    # cost, 2 refinements (+2), the two best with each of the 4 arm presets (8 searches, +8),
    # every left arm with every right arm per candidate (5 x 5 x 2 costs), a last pass (+2)
    assert r.evaluations == (8 * n + 8) + 1 + (2 * n + 2) + (8 * n + 8) + 50 + (2 * n + 2)
    location = tracker.locate(SimpleNamespace(foreground=brown[0].masks))
    _inside_window(tracker, r, location, tracker.config.translation_window_mm)


def test_auto_init_bends_the_starts_where_the_hull_is_low(brown, brown_observation, small_init):
    """A hull lower than 3/4 of the standing body (a bow, a crouch, a lean): every start of the
    sweep is also bent forward by each of ``auto_bends``; a standing hull gets upright starts only."""
    from dataclasses import replace

    tracker = make_tracker(brown, pf(), init="auto", auto_headings=2, auto_keep=1, auto_refinements=1,
                           auto_descent_steps=0, auto_restarts=1, seed=2, init_searches=small_init.searches)
    n = small_init.budget
    location = tracker.locate(SimpleNamespace(foreground=brown[0].masks))
    assert tracker.standing(location)
    low = replace(location, top=location.bottom + 0.6 * (location.top - location.bottom))
    assert not tracker.standing(low)
    said = []
    tracker._say = said.append
    pose, evaluations = tracker.initialise(brown_observation, low, tracker.generator(0))
    assert any("24 starting poses" in line and "3 bends" in line for line in said), said
    # as in the standing case, with 3 x 8 sweep searches instead of 8
    assert evaluations == (24 * n + 24) + 1 + (2 * n + 2) + (8 * n + 8) + 50 + (2 * n + 2)
    assert torch.isfinite(pose).all()
    with pytest.raises(ValueError, match="auto_bends"):
        TrackerConfig(auto_bends=(0.5, float("nan")))


def test_auto_init_runs_with_descent(brown, brown_observation, small_init):
    """The default path: the kept hypothesis and its flip descended, arm presets, and the two
    finalists and their flips descended again; every gradient step counts as an evaluation."""
    steps = 3
    tracker = make_tracker(brown, pf(), init="auto", auto_headings=2, auto_keep=1, auto_descent_steps=steps, seed=2,
                           auto_restarts=1, init_searches=small_init.searches)
    n = small_init.budget
    reuse_observation(tracker, brown_observation)
    (r,) = tracker.track(brown)
    check_result(r)
    # the sweep (8 searches + 8 costs), the flip's cost, 2 descents (steps + 1 smooth costs
    # each, + 2 exact), the arm presets (8 searches + 8), 5 x 5 x 2 mixed arms, 2 flips' costs,
    # the 4 with their clavicles at rest (+4), 8 descents (+ 8 exact)
    assert r.evaluations == (8 * n + 8) + 1 + (2 * (steps + 1) + 2) + (8 * n + 8) \
        + 50 + 2 + 4 + (8 * (steps + 1) + 8)
    location = tracker.locate(SimpleNamespace(foreground=brown[0].masks))
    _inside_window(tracker, r, location, tracker.config.translation_window_mm)
    with pytest.raises(ValueError, match="auto_descent_steps"):
        TrackerConfig(auto_descent_steps=-1)
    # the search's progress: four stages, evaluations growing, the best cost never worse at the end
    trace = tracker.init_trace
    assert [row["stage"] for row in trace] == ["heading and leg sweep", "kept hypotheses and their flips, refined",
                                              "arm starts", "finalists refined"]
    assert all(a["evaluations"] <= b["evaluations"] for a, b in zip(trace, trace[1:]))
    assert trace[-1]["best_cost"] <= trace[0]["best_cost"] + 1e-6


def test_auto_init_restarts_keep_the_cheapest_run(brown, brown_observation, small_init):
    """``auto_restarts=2``: the stages run twice (the second with its headings turned by half
    their spacing), twice the evaluations of one run, and the pose returned is the cheaper
    run's, as the trace records each run's pose and cost."""
    def run(restarts):
        tracker = make_tracker(brown, pf(), init="auto", auto_headings=2, auto_keep=1, auto_descent_steps=2, seed=5,
                               auto_restarts=restarts, init_searches=small_init.searches)
        reuse_observation(tracker, brown_observation)
        (r,) = tracker.track(brown)
        return tracker, r

    one, r1 = run(1)
    two, r2 = run(2)
    runs = [row for row in two.init_trace if "pose" in row]
    assert [row["stage"] for row in runs] == ["search 1 of 2", "search 2 of 2"]
    assert not any("pose" in row for row in one.init_trace)
    assert r2.evaluations == 2 * r1.evaluations
    # the first run is the single run (same draws); the result is the cheaper of the two
    assert torch.allclose(torch.tensor(runs[0]["pose"]), r1.pose.float(), atol=1e-5)
    cheapest = min(runs, key=lambda row: row["best_cost"])
    assert torch.allclose(r2.pose.float(), torch.tensor(cheapest["pose"]), atol=1e-5)
    headings = [row["pose"][2] for row in runs]
    assert headings[0] != headings[1]
    with pytest.raises(ValueError, match="auto_restarts"):
        TrackerConfig(auto_restarts=0)


def test_search_afresh_is_the_automatic_start_whatever_the_init(brown, brown_observation, small_init):
    """``Tracker.search_afresh`` (a lost track's new start) runs ``init="auto"``'s search on the
    frame also for a run started from the given pose: the same pose and evaluations."""
    settings = dict(auto_headings=2, auto_keep=1, auto_descent_steps=2, seed=5, auto_restarts=1,
                    init_searches=small_init.searches)
    auto = reuse_observation(make_tracker(brown, pf(), init="auto", **settings), brown_observation)
    (first,) = auto.track(brown)
    given = make_tracker(brown, pf(), init="given", **settings)
    pose, evaluations = given.search_afresh(brown_observation, given.generator(0))
    assert torch.allclose(pose, first.pose, atol=1e-5) and evaluations == first.evaluations > 0


def test_search_progress_figure(tmp_path):
    import json

    from torchtrack.vis.plots import save_search_progress
    trace = [{"stage": "a", "best_cost": 1.2, "hypotheses": 8, "evaluations": 100},
             {"stage": "b", "best_cost": 0.9, "hypotheses": 2, "evaluations": 400}]
    path = save_search_progress(trace, tmp_path)
    assert path.stat().st_size > 1000 and json.loads((tmp_path / "init.json").read_text()) == trace
    # with restarts: each run's stages, closed by its result (a row with its pose)
    runs = [trace[0], trace[1], {"stage": "search 1 of 2", "best_cost": 0.9, "hypotheses": 1, "evaluations": 400,
                                 "pose": [0.0] * 31},
            {"stage": "a", "best_cost": 1.1, "hypotheses": 8, "evaluations": 500},
            {"stage": "search 2 of 2", "best_cost": 0.8, "hypotheses": 1, "evaluations": 800, "pose": [0.0] * 31}]
    path = save_search_progress(runs, tmp_path / "restarts")
    assert path.stat().st_size > 1000 and json.loads((tmp_path / "restarts" / "init.json").read_text()) == runs


def test_descent_tells_front_from_back_on_the_golden_frame(brown, brown_observation):
    """What the final choice of ``auto`` rests on: descended on the smooth likelihood, a 100 mm
    perturbation of the reference pose returns to it, and the reference's front/back flip ends
    at a higher exact cost than the reference."""
    from torchtrack.body.fit import flip_facing
    from torchtrack.optim import Descent

    tracker = make_tracker(brown, pf())
    cfg = tracker.config
    exact = tracker.cost(brown_observation, bidirectional_weight=cfg.auto_bidirectional_weight)
    smooth = tracker.cost(brown_observation, bidirectional_weight=cfg.auto_bidirectional_weight, lookup="bilinear")
    ref = brown.initial_pose.float()
    g = torch.Generator().manual_seed(0)
    perturbed = ref + 0.1 * torch.randn(31, generator=g)
    perturbed[3:6] = ref[3:6] + 30.0 * torch.randn(3, generator=g)
    start = torch.stack([perturbed, flip_facing(tracker.model, ref[None])[0]])
    error = lambda p: (tracker.model(p).joints - tracker.model(ref[None]).joints).norm(dim=-1).mean(-1)
    assert float(error(start[:1])) > 100
    found, _ = Descent(steps=150).run(smooth, tracker.bounds.clamp(start), tracker.bounds)
    assert float(error(found[:1])) < 10
    costs = exact(found)
    assert float(costs[0]) < float(costs[1]) - 0.005


def test_facing_is_the_heading_direction(brown):
    tracker = make_tracker(brown, pf())
    headings = torch.tensor([0.0, math.pi / 2, math.pi, -2.0])
    poses = canonical_pose(tracker.model.shape, heading=headings)
    expected = torch.stack([headings.cos(), headings.sin()], dim=1)
    torch.testing.assert_close(tracker.facing(poses), expected, atol=1e-5, rtol=0)


class _Walk:
    """A stand-in sequence: frame i is its index; the person is located at ``centres[i]``."""

    def __init__(self, centres, fps=60.0):
        self.centres, self.fps = centres, fps

    def frame_after(self, t, seconds):      # as Sequence.frame_after on a whole recording
        ahead = min(max(round(seconds * self.fps), 1), len(self.centres) - 1 - t)
        return (t + ahead, ahead / self.fps) if ahead >= 1 else None


def _motion(tracker, centres, t=0, asked=None, **fps):
    walk = _Walk([torch.tensor(c, dtype=torch.float32) for c in centres], **fps)
    tracker.observe = lambda frame: frame

    def locate(i, near_person=None):
        if asked is not None:
            asked.append(near_person)
        return PersonLocation(True, walk.centres[i], 0.0, 1700.0, 100, 4)
    tracker.locate = locate
    return tracker.motion_direction(walk, t, tracker.locate(t))


def test_motion_direction(brown):
    tracker = make_tracker(brown, pf())
    here, far = [0.0, 0.0, 900.0], [-180.0, 240.0, 900.0]      # 300 mm in 0.5 s: 0.6 m/s
    asked = []
    torch.testing.assert_close(_motion(tracker, [here] * 30 + [far], asked=asked), torch.tensor([-0.6, 0.8]))
    # the later frame's person is looked for near the first frame's, not wherever another is
    assert asked[0] is None and torch.equal(asked[1], torch.tensor(here))
    slow = [-120.0, 160.0, 900.0]                               # 0.4 m/s: no cue
    assert _motion(tracker, [here] * 30 + [slow]) is None
    assert _motion(tracker, [here] * 3 + [far]) is None        # 3 frames: under 0.1 s ahead
    torch.testing.assert_close(_motion(tracker, [here] * 15 + [far] * 9, fps=30.0), torch.tensor([-0.6, 0.8]))
    assert _motion(tracker, [here] * 30 + [far], t=30) is None  # the last frame: nothing ahead
    off = make_tracker(brown, pf(), auto_motion_seconds=0.0)
    assert _motion(off, [here] * 30 + [far]) is None
    with pytest.raises(ValueError, match="auto_motion_seconds"):
        TrackerConfig(auto_motion_speed=-1.0)


def test_auto_init_faces_the_motion(brown, brown_observation, small_init):
    """Without the cue the search faces some way; told the person moves the opposite way, it
    must return a hypothesis facing within 120 degrees of that motion."""
    def search(motion):
        tracker = make_tracker(brown, pf(), init="auto", auto_headings=2, auto_keep=2, auto_refinements=1,
                               auto_descent_steps=2, seed=3, init_searches=small_init.searches)
        location = tracker.locate(brown_observation)
        bounds = tracker._window_bounds(tracker.start_pose(location)[3:6])
        pose, evaluations = tracker._auto(brown_observation, location, bounds, tracker.generator(0), motion=motion)
        return tracker.facing(pose[None])[0], evaluations

    facing, evaluations = search(None)
    turned, fewer = search(-facing)
    assert float(turned @ -facing) > -0.5
    assert fewer < evaluations          # the kept hypotheses' flips facing against it are not refined


# ------------------------------------------------------------------ later frames
def test_lost_frame_keeps_the_pose_and_tracking_continues(blank_middle):
    opt = tiny_hpso()
    tracker = make_tracker(blank_middle, opt, init="given", descent_steps=0)   # the polish: its own test
    results = tracker.track(blank_middle)
    assert [r.index for r in results] == [0, 1, 2]
    first, lost, after = results
    assert not first.lost and lost.lost and not after.lost
    assert lost.evaluations == 0
    assert torch.equal(lost.pose, first.pose)                 # previous pose kept
    assert torch.equal(lost.joints, first.joints)
    check_result(after)
    # searched again from the kept pose: the budget, + 1 for the failed-search check, the same
    # again for each re-search
    assert after.evaluations == (opt.budget + 1) * (1 + after.researches)
    assert after.edge + after.silhouette < 1.0               # every other golden pose costs > 1


def test_never_seen_frame_reports_nan_then_initialises(blank_middle):
    tracker = make_tracker(blank_middle, pf(), init="given")
    lost, found = tracker.track(blank_middle, [1, 2])
    assert lost.lost and math.isnan(lost.cost) and bool(torch.isnan(lost.pose).all())
    assert lost.joints.shape == (15, 3)
    assert not found.lost and found.evaluations == 0         # the first frame seen initialises
    assert found.edge == pytest.approx(GOLDEN_EDGE, abs=5e-4)


def test_same_seed_same_poses(blank_middle, brown_observation):
    """Frame 2 (the golden frame again) from the true pose: the search alone, three times."""
    start = blank_middle.initial_pose.float()

    def run(seed):
        tracker = make_tracker(blank_middle, tiny_hpso(), init="given", seed=seed)
        reuse_observation(tracker, brown_observation)
        result, _ = tracker.track_frame(blank_middle[2], start, None, 2, blank_middle)
        return result

    a, b, c = run(0), run(0), run(1)
    assert torch.equal(a.pose, b.pose) and a.cost == b.cost
    assert not torch.equal(a.pose, c.pose)


def test_generator_depends_on_seed_and_frame(brown):
    tracker = make_tracker(brown, pf(), seed=4)
    draw = lambda g: torch.rand(4, generator=g)
    assert torch.equal(draw(tracker.generator(3)), draw(tracker.generator(3)))
    assert not torch.equal(draw(tracker.generator(3)), draw(tracker.generator(4)))
    other = make_tracker(brown, pf(), seed=5)
    assert not torch.equal(draw(tracker.generator(3)), draw(other.generator(3)))


def test_later_frames_search_within_motion_std_windows(brown, blank_middle, brown_observation):
    std = default_std(torch.float32) * 0.5
    seen = []

    class Spy:
        def run(self, cost, mean, bounds, generator, spread=None, previous=None):
            seen.append((mean, bounds))
            return mean, None

    tracker = make_tracker(brown, Spy(), init="given", track_window_std=4.0, track_window_mm=50.0,
                           track_window_rad=0.15)
    tracker.__init__(tracker.model, brown.cameras, Spy(), config=tracker.config, motion_std=std)
    reuse_observation(tracker, brown_observation)
    tracker.track(blank_middle, [0, 2])
    (mean, bounds), = seen
    cap = torch.full((31,), 0.15)
    cap[3:6] = 50.0
    half = torch.minimum(4.0 * std, cap)
    lo, hi = tracker.bounds.lower, tracker.bounds.upper
    assert torch.allclose(bounds.lower, torch.maximum(lo, mean - half))
    assert torch.allclose(bounds.upper, torch.minimum(hi, mean + half))
    assert float(bounds.upper[3] - bounds.lower[3]) == pytest.approx(100.0)          # capped in mm
    assert float(bounds.upper[14] - bounds.lower[14]) == pytest.approx(8 * float(std[14]), rel=1e-5)
    with pytest.raises(ValueError, match="motion_std"):
        Tracker(tracker.model, brown.cameras, Spy(), motion_std=torch.zeros(31))


def test_the_polish_brings_an_estimate_left_off_its_basin_back(brown, blank_middle, brown_observation):
    """A search that ends with the root 60 mm and an arm 0.2 rad off: the gradient polish
    (``descent_steps``) takes the frame back towards the truth, within the frame's window, and
    counts its evaluations; with 0 steps the estimate is reported as the search left it."""
    from torchtrack.track.recovery import RecoverySettings
    offset = torch.zeros(31)
    offset[3], offset[16] = 60.0, 0.2

    class Off:
        def run(self, cost, mean, bounds, generator, spread=None, previous=None):
            return bounds.clamp(mean + offset), None

    truth, found = brown.initial_pose.to(torch.float32), {}
    for steps, patience in ((0, 0), (100, 0), (200, 25)):     # (200, 25): the defaults
        tracker = make_tracker(brown, Off(), init="given", descent_steps=steps, descent_patience=patience,
                               arm_restarts=(), recovery=RecoverySettings(enabled=False))
        reuse_observation(tracker, brown_observation)
        first, second = tracker.track(blank_middle, [0, 2])
        found[steps] = second
        bounds = tracker.tracking_bounds(first.pose)
        assert bool((second.pose >= bounds.lower - 1e-4).all() and (second.pose <= bounds.upper + 1e-4).all())
    error = {k: float((r.joints - tracker.model(truth[None]).joints[0]).norm(dim=-1).mean()) for k, r in found.items()}
    assert error[0] > 40.0 and error[100] < 0.5 * error[0] and error[200] < 0.5 * error[0]
    assert found[100].cost < found[0].cost and found[200].cost < found[0].cost
    assert found[100].evaluations == found[0].evaluations + 101 + 2     # the steps, their start, 2 exact costs
    assert found[0].evaluations + 26 + 2 <= found[200].evaluations <= found[0].evaluations + 201 + 2
    with pytest.raises(ValueError, match="descent_steps"):
        TrackerConfig(descent_steps=-1)


def test_arm_restarts_bring_back_an_arm_left_in_another_basin(brown, blank_middle, brown_observation):
    """A search that leaves the golden frame's left arm raised above the head (1.06 m off at the wrist)
    is not brought back by the polish alone, and is by the one-arm restarts (``arm_restarts``)."""
    from torchtrack.body.pose import LEFT_ARM_DOFS, with_arms
    from torchtrack.track.recovery import RecoverySettings
    truth = brown.initial_pose.to(torch.float32)
    arm = list(LEFT_ARM_DOFS)

    class ArmOut:
        def run(self, cost, mean, bounds, generator, spread=None, previous=None):
            out = truth.clone()
            out[arm] = with_arms(truth[None], "up")[0][arm]
            return out, None

    error = {}
    for restarts in ((), ("down", "bent", "side")):
        tracker = make_tracker(brown, ArmOut(), init="given", arm_restarts=restarts,   # a window that holds it
                               track_window_std=100.0, track_window_rad=3.0, recovery=RecoverySettings(enabled=False))
        reuse_observation(tracker, brown_observation)
        first, second = tracker.track(blank_middle, [0, 2])
        wrist = (second.joints - tracker.model(truth[None]).joints[0]).norm(dim=-1)[5]   # l_wrist
        error[bool(restarts)] = float(wrist)
    assert error[False] > 150.0 and error[True] < 40.0
    with pytest.raises(ValueError, match="arm_restarts"):
        TrackerConfig(arm_restarts=("wave",))


@pytest.fixture(scope="module")
def golden_thrice(brown, tmp_path_factory):
    """The golden frame three times in our own layout (a person who holds still)."""
    frame = brown[0]
    out = tmp_path_factory.mktemp("golden_thrice") / "seq"
    with SequenceWriter(out, brown.cameras, fps=60.0) as writer:
        for _ in range(3):
            writer.write_frame(frame.images, frame.masks)
        writer.close(body_shape=brown.body_shape, initial_pose=brown.initial_pose)
    return load_sequence(out)



class _Stay:
    """A search that stays where it starts (it never leaves the previous frame's basin)."""

    def run(self, cost, mean, bounds, generator, spread=None, previous=None):
        return mean.clone(), None


def _arm_up_tracker(brown, brown_observation, searched_start: bool, **settings) -> Tracker:
    """A tracker whose first frame has the left arm above the head: a start that was searched
    (``searched_start``: 1 evaluation, as an automatic start that went wrong) or given."""
    from torchtrack.body.pose import LEFT_ARM_DOFS, with_arms
    from torchtrack.track.recovery import RecoverySettings
    truth = brown.initial_pose.to(torch.float32)
    start = truth.clone()
    start[list(LEFT_ARM_DOFS)] = with_arms(truth[None], "up")[0][list(LEFT_ARM_DOFS)]

    class SearchedStart(Tracker):
        def initialise(self, observation, location, generator, sequence=None, t=0):
            return start.clone(), 1

    config = TrackerConfig(init="given", arm_restarts=("down", "bent", "side"),
                           recovery=RecoverySettings(enabled=False), **settings)
    model = BodyModel(brown.body_shape).to(dtype=torch.float32)
    kind = SearchedStart if searched_start else Tracker
    return reuse_observation(kind(model, brown.cameras, _Stay(), config=config, initial_pose=start), brown_observation)


def test_backtrack_revises_the_frames_before_a_restart_that_moved_an_arm(brown, golden_thrice, brown_observation,
                                                                        tmp_path):
    """A first frame with the left arm above the head, and a search that stays where it starts:
    frame 1's one-arm restart brings the arm back (``moved_mm``), and the backward re-track
    replaces frame 0 (``revised``), in the results and in the run folder; with
    ``backtrack.enabled`` off frame 0 keeps the wrong arm; a given start is never replaced, and a
    re-track that would cost more replaces nothing."""
    from torchtrack.track.backtrack import BacktrackSettings, backtrack
    from torchtrack.track.results import RunWriter
    truth = brown.initial_pose.to(torch.float32)
    found = {}
    for name, searched, enabled in (("off", True, False), ("on", True, True), ("given", False, True)):
        tracker = _arm_up_tracker(brown, brown_observation, searched, backtrack=BacktrackSettings(enabled=enabled))
        writer = RunWriter(tmp_path / name, {"run": name})
        results = tracker.track(golden_thrice, [0, 1, 2], writer=writer)
        writer.close()
        wrist = [float((r.joints - tracker.model(truth[None]).joints[0]).norm(dim=-1)[5]) for r in results]
        found[name] = (results, wrist, (tmp_path / name / "frames.jsonl").read_text())
        assert results[1].moved_mm > 100.0 and wrist[1] < 40.0      # the restart brought the arm back
    (off, wrist_off, _), (on, wrist_on, text) = found["off"], found["on"]
    assert wrist_off[0] > 150.0 and not off[0].revised
    assert wrist_on[0] < 40.0 and on[0].revised and on[0].cost < off[0].cost
    assert not on[1].revised and not on[2].revised
    written = [json.loads(line) for line in text.splitlines()]
    assert [w["index"] for w in written] == [0, 1, 2] and written[0]["revised"] and not written[1]["revised"]
    assert written[0]["pose"] == pytest.approx(on[0].pose.double().tolist(), abs=1e-6)
    given, wrist_given, _ = found["given"]
    assert wrist_given[0] > 150.0 and not any(r.revised for r in given)

    # the forward frame 0 with a cost below any re-track's: nothing is replaced
    cheap = replace(off[0], cost=-1.0)
    assert backtrack(tracker, golden_thrice, [cheap], off[1], lambda i: brown_observation) == []
    with pytest.raises(ValueError, match="moved_mm"):
        BacktrackSettings(moved_mm=0.0)


def test_backtrack_after_a_resume_revises_the_frames_written_before_it(brown, golden_thrice, brown_observation,
                                                                     tmp_path):
    """A run stopped after frame 0 and resumed revises frame 0 as the uninterrupted run does."""
    from torchtrack.track.results import RunWriter
    whole = RunWriter(tmp_path / "whole", {"run": 1})
    _arm_up_tracker(brown, brown_observation, True).track(golden_thrice, [0, 1, 2], writer=whole)
    whole.close()
    first = RunWriter(tmp_path / "parts", {"run": 1})
    _arm_up_tracker(brown, brown_observation, True).track(golden_thrice, [0], writer=first)
    first.close()
    again = RunWriter(tmp_path / "parts", {"run": 1}, resume=True)
    _arm_up_tracker(brown, brown_observation, True).track(golden_thrice, [1, 2], writer=again,
                                                          start_state=again.start_state())
    again.close()
    read = [[json.loads(line) for line in (tmp_path / name / "frames.jsonl").read_text().splitlines()]
            for name in ("whole", "parts")]
    assert [w["revised"] for w in read[0]] == [True, False, False]
    for a, b in zip(*read):
        assert a["index"] == b["index"] and a["revised"] == b["revised"]
        assert a["pose"] == pytest.approx(b["pose"], abs=1e-6) and a["cost"] == pytest.approx(b["cost"], abs=1e-6)
