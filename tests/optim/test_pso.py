"""PSO: the inertia schedule, the pure operators, the subset search."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.optim import PSO, Bounds, global_best, inertia_weights, update_personal_best
from torchtrack.optim import update_position, update_velocity
from torchtrack.optim.pso import swarm_iteration

from ._toy import SPREAD, CountingCost, sphere_problem


def _brute_force_count(a, c, w_min):
    """Steps c by ln(10 A) / C, iterating while w = A / e^c >= w_min (exact rationals aside)."""
    count, cc = 0, 0.0
    while True:
        cc += math.log(10 * a) / c
        if a / math.exp(cc) < w_min * (1 - 1e-12):
            return count
        count += 1


def test_sixty_iterations_for_the_paper_schedule():
    w = inertia_weights(2.0, 60.0, 0.1)
    assert len(w) == 60
    assert PSO().iterations == 60
    assert PSO().budget == 600
    assert w[0] == pytest.approx(2.0 / 20.0 ** (1 / 60))
    assert w[-1] == pytest.approx(0.1, rel=1e-12)
    assert all(a > b for a, b in zip(w, w[1:]))
    assert 2.0 * math.exp(-61 * math.log(20.0) / 60) < 0.1  # a 61st would be below w_min


@pytest.mark.parametrize("a,c,w_min", [(2.0, 10.0, 0.1), (2.0, 30.0, 0.1), (1.0, 45.0, 0.1),
                                       (2.0, 60.0, 0.2), (3.0, 25.0, 0.05)])
def test_iteration_count_matches_the_stepping_rule(a, c, w_min):
    w = inertia_weights(a, c, w_min)
    assert len(w) == _brute_force_count(a, c, w_min)
    assert min(w) >= w_min * (1 - 1e-12)
    step = math.log(10 * a) / c
    assert w == pytest.approx([a * math.exp(-k * step) for k in range(1, len(w) + 1)])


def test_bad_schedule_raises():
    with pytest.raises(ValueError, match="w_min"):
        PSO(inertia_a=0.1, w_min=0.1)
    with pytest.raises(ValueError, match="particles"):
        PSO(particles=0)
    with pytest.raises(ValueError, match="dims"):
        PSO(dims=(1, 1))


def test_update_velocity_formula_and_clamp():
    g = torch.Generator().manual_seed(0)
    x, v, pb, phi1, phi2 = torch.randn(5, 4, 3, generator=g, dtype=torch.float64)
    best = torch.randn(3, generator=g, dtype=torch.float64)
    v_max = torch.tensor([10.0, 10.0, 0.5], dtype=torch.float64)
    out = update_velocity(v, x, pb, best, 0.7, phi1, phi2, v_max)
    expected = 0.7 * v + phi1 * (pb - x) + phi2 * (best - x)
    assert torch.allclose(out[..., :2], expected[..., :2])
    assert torch.allclose(out[..., 2], expected[..., 2].clamp(-0.5, 0.5))
    assert bool((expected[..., 2].abs() > 0.5).any())  # the clamp was exercised


def test_update_position_clamps():
    bounds = Bounds(torch.zeros(2), torch.ones(2))
    v = torch.tensor([[1.0, 0.1], [-2.0, 0.0], [0.2, -0.2]])
    out = update_position(torch.full((3, 2), 0.5), v, bounds)
    assert torch.equal(out, torch.tensor([[1.0, 0.6], [0.0, 0.5], [0.7, 0.3]]))


def test_personal_and_global_best():
    x = torch.tensor([[[1.0], [2.0], [3.0]], [[4.0], [5.0], [6.0]]])  # [S=2, N=3, D=1]
    pb = torch.zeros(2, 3, 1)
    pc = torch.tensor([[1.0, 1.0, 1.0], [0.5, 9.0, 9.0]])
    values = torch.tensor([[0.5, 1.0, 2.0], [0.7, 3.0, 0.6]])
    pb2, pc2 = update_personal_best(x, values, pb, pc)
    assert torch.equal(pc2, torch.tensor([[0.5, 1.0, 1.0], [0.5, 3.0, 0.6]]))  # ties keep the old
    assert torch.equal(pb2[..., 0], torch.tensor([[1.0, 0.0, 0.0], [0.0, 5.0, 6.0]]))
    best, cost = global_best(pb2, pc2)
    assert torch.equal(cost, torch.tensor([0.5, 0.5]))
    assert torch.equal(best, torch.tensor([[1.0], [0.0]]))


def test_swarm_iteration_holds_unmasked_dofs_bitwise():
    g = torch.Generator().manual_seed(0)
    bounds = Bounds(-torch.ones(6, dtype=torch.float64), torch.ones(6, dtype=torch.float64))
    x = torch.rand(2, 4, 6, generator=g, dtype=torch.float64) - 0.5
    mask = torch.zeros(2, 1, 6, dtype=torch.bool)
    mask[0, 0, :2] = True
    mask[1, 0, 4:] = True
    base = x[:1, :1].expand_as(x)
    x = torch.where(mask, x, base)  # unmasked DOFs share one base pose
    v, pb = torch.zeros_like(x), x
    pc = torch.full((2, 4), math.inf, dtype=torch.float64)
    counting = CountingCost(lambda p: p.square().sum(-1))
    for w in inertia_weights(2.0, 5.0, 0.1):
        x, v, pb, pc, best, best_cost = swarm_iteration(counting, x, v, pb, pc, w, 2.0, 2.0, bounds,
                                                        bounds.width, mask, g)
    assert counting.calls == 5 and counting.row_counts == [8] * 5  # one call for both swarms
    assert torch.equal(torch.where(mask, base, x), base)
    assert bool((torch.where(mask, x, base) != base).any())


def test_subset_pso_moves_only_its_dims(dtype):
    mean, bounds, cost, _ = sphere_problem(torch.device("cpu"), dtype)
    opt = PSO(particles=8, inertia_c=10, dims=(3, 4, 5, 26), spread=SPREAD)
    counting = CountingCost(cost, keep=True)
    est, state = opt.run(counting, mean, bounds, torch.Generator().manual_seed(0))
    others = [i for i in range(31) if i not in opt.dims]
    rows = torch.cat(counting.batches)
    assert torch.equal(rows[:, others], mean[others].expand(rows.shape[0], -1))
    assert torch.equal(est[others], mean[others])
    assert bool((rows[:, list(opt.dims)] != mean[list(opt.dims)]).all())
    with pytest.raises(ValueError, match="dims < D"):
        PSO(dims=(31,), spread=SPREAD).init(mean, bounds, torch.Generator())


def test_best_cost_never_increases():
    mean, bounds, cost, _ = sphere_problem(torch.device("cpu"), torch.float64)
    opt = PSO(particles=10, inertia_c=20, spread=SPREAD)
    g = torch.Generator().manual_seed(0)
    state = opt.init(mean, bounds, g)
    costs = []
    while not opt.done(state):
        state = opt.step(state, cost, g)
        costs.append(float(state.best_cost))
        assert float(cost(state.best[None])[0]) == pytest.approx(costs[-1])
    assert all(b <= a for a, b in zip(costs, costs[1:]))
    assert costs[-1] < costs[0]
