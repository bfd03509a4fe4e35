"""Non-finite numbers in the search on the real likelihood: a NaN or inf particle costs +inf
and never wins; a non-finite start is an error; the tracker keeps a finite pose."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack import BackgroundModel, BodyModel, PoseCost, load_sequence, observe
from torchtrack.optim import PF, Bounds
from torchtrack.track.optimisers import body_hpso, make_optimiser
from torchtrack.body import default_limits


@pytest.fixture(scope="module")
def problem(tiny_seq):
    seq = load_sequence(tiny_seq)
    model = BodyModel(seq.body_shape)
    background = BackgroundModel().fit(f.images for f in seq.background)
    cost = PoseCost(model, seq.cameras, observe(seq[0], background), bidirectional_weight=3.0)
    return seq, cost


@pytest.mark.parametrize("backend", ["auto", "torch"])
def test_non_finite_particles_cost_inf(problem, backend):
    seq, cost = problem
    if backend != "auto":
        cost = PoseCost(cost.model, seq.cameras, observe_like(cost), backend=backend, bidirectional_weight=3.0)
    pose = seq.initial_pose.float()
    particles = pose.repeat(4, 1)
    particles[1, 7] = math.nan
    particles[2, 20] = math.inf
    particles[3, 3] = -math.inf
    terms = cost.terms(particles)
    assert math.isfinite(float(terms.total[0]))
    assert torch.isinf(terms.total[1:]).all() and (terms.total[1:] > 0).all()
    assert not bool(terms.valid[1:].any())
    assert float(terms.total[0]) == float(cost(pose[None])[0])      # the finite row is unchanged


def observe_like(cost):
    from types import SimpleNamespace
    return SimpleNamespace(edges=cost.edges[:, None], foreground=cost.foreground[:, None])


@pytest.mark.parametrize("make", [lambda: body_hpso(particles=4, inertia_c=3),     # the body's spreads
                                  lambda: make_optimiser("pso", particles=8, inertia_c=5),
                                  lambda: make_optimiser("pf", particles=30),
                                  lambda: make_optimiser("apf", particles=20, layers=2)],
                         ids=["hpso", "pso", "pf", "apf"])
def test_searches_never_pick_a_nan_particle(problem, make):
    seq, cost = problem
    start = seq.initial_pose                                    # float64, as the model
    lo, hi = default_limits(torch.float64)

    def poisoned(x):                      # every fourth particle has a NaN angle (as a bad motion model gives)
        x = x.clone()
        x[::4, 9] = math.nan
        return cost(x)

    est, _ = make().run(poisoned, start, Bounds(lo, hi), torch.Generator().manual_seed(0))
    assert bool(torch.isfinite(est).all())
    assert math.isfinite(float(cost(est[None])[0]))


def test_tracking_from_a_nan_start_is_an_error(problem, tiny_seq):
    from torchtrack.track import Tracker
    seq, cost = problem
    start = seq.initial_pose.clone()
    start[12] = math.nan
    tracker = Tracker(cost.model, seq.cameras, PF(particles=10), initial_pose=None)
    with pytest.raises(ValueError, match=r"finite mean.*\[12\]"):
        tracker.track(seq, [0, 1], start_state=(start, None))
