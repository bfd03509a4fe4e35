"""Descent: projected Adam on each hypothesis at once, the best iterate, the bounds."""
from __future__ import annotations

import pytest
import torch

from torchtrack.optim import Bounds, Descent, pose_scale

from ._toy import CountingCost, sphere_problem


def test_reaches_the_minimum_of_the_sphere(dtype):
    mean, bounds, cost, scale = sphere_problem(torch.device("cpu"), dtype)
    starts = mean + scale * torch.randn(3, 31, generator=torch.Generator().manual_seed(0), dtype=dtype)
    counting = CountingCost(cost, bounds=bounds)
    x, c = Descent(steps=300, lr=0.05).run(counting, starts, bounds, scale=scale)
    assert x.dtype == dtype and x.shape == (3, 31) and c.shape == (3,)
    assert counting.calls == Descent(steps=300).budget == 301
    assert counting.out_of_bounds == 0
    assert float(c.max()) < 1e-3 * float(cost(starts).min())
    torch.testing.assert_close(c, cost(x))                      # the costs are those of the rows returned


def test_rows_descend_independently(dtype):
    mean, bounds, cost, scale = sphere_problem(torch.device("cpu"), dtype)
    starts = mean + scale * torch.randn(4, 31, generator=torch.Generator().manual_seed(1), dtype=dtype)
    d = Descent(steps=20, lr=0.05)
    together, _ = d.run(cost, starts, bounds, scale=scale)
    alone, _ = d.run(cost, starts[2:3], bounds, scale=scale)
    torch.testing.assert_close(together[2:3], alone)


def test_stays_in_bounds_and_stops_at_the_limit():
    bounds = Bounds(torch.full((2,), -1.0, dtype=torch.float64), torch.full((2,), 1.0, dtype=torch.float64))
    cost = lambda x: (x - torch.tensor([3.0, 0.5], dtype=x.dtype)).square().sum(-1)   # optimum outside in x0
    x, _ = Descent(steps=300, lr=0.05).run(cost, torch.zeros(2, 2, dtype=torch.float64), bounds)
    torch.testing.assert_close(x, torch.tensor([[1.0, 0.5], [1.0, 0.5]], dtype=torch.float64), atol=1e-3, rtol=0)


def test_returns_the_best_iterate_never_worse_than_the_start():
    bounds = Bounds(torch.full((1,), -10.0), torch.full((1,), 10.0))
    cost = lambda x: (x[:, 0] * 3.0).cos() + 0.01 * x[:, 0] ** 2      # bumpy: big steps overshoot
    start = torch.tensor([[0.9], [2.0], [-1.5]])
    _, c = Descent(steps=50, lr=2.0).run(cost, start, bounds, scale=torch.ones(1))
    assert bool((c <= cost(start) + 1e-6).all())


def test_non_finite_gradients_count_as_zero():
    bounds = Bounds(torch.full((2,), -1.0), torch.full((2,), 1.0))
    cost = lambda x: x[:, 0] ** 2 + torch.sqrt(x[:, 1].abs() * 0)     # d/dx1 is NaN at every point
    x, c = Descent(steps=100, lr=0.05).run(cost, torch.tensor([[0.5, 0.3]]), bounds)
    assert bool(torch.isfinite(x).all()) and float(x[0, 1]) == pytest.approx(0.3)
    assert float(c[0]) < 1e-4


def test_pose_scale_and_validation():
    s = pose_scale(torch.zeros(5, 31, dtype=torch.float64))
    assert s.dtype == torch.float64 and s[3:6].tolist() == [100.0] * 3 and float(s[6:].sum()) == 25
    with pytest.raises(ValueError, match="steps >= 1"):
        Descent(steps=0)
    with pytest.raises(ValueError, match="final_lr"):
        Descent(final_lr=0.0)
    bounds = Bounds(torch.full((31,), -1.0), torch.full((31,), 1.0))
    with pytest.raises(ValueError, match=r"hypotheses \[K, D\]"):
        Descent().run(lambda x: x.sum(-1), torch.zeros(31), bounds)


def test_patience_stops_once_no_row_improves():
    """With ``patience``, the descent stops once every row's best cost stalled (a row at the
    sphere's minimum from the start), and keeps going while any row still improves."""
    mean, bounds, cost, scale = sphere_problem(torch.device("cpu"), torch.float64)
    optimum, _ = Descent(steps=400, lr=0.05).run(cost, mean[None], bounds, scale=scale)
    stalled = CountingCost(cost, bounds=bounds)
    _, c = Descent(steps=300, lr=0.05, patience=10, tolerance=1e-6).run(stalled, optimum, bounds, scale=scale)
    assert stalled.calls == 11 and float(c[0]) == pytest.approx(float(cost(optimum)[0]), abs=1e-6)
    moving = CountingCost(cost, bounds=bounds)
    x, c = Descent(steps=300, lr=0.05, patience=10, tolerance=1e-6).run(
        moving, torch.cat([optimum, mean[None]]), bounds, scale=scale)
    assert 11 < moving.calls <= 301
    assert float(c[1]) < 1e-3 * float(cost(mean[None])[0])
    with pytest.raises(ValueError, match="patience"):
        Descent(patience=-1)
