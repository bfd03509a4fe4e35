"""Annealed particle filter: the survival-rate bisection and the shrinking noise."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.optim import APF, Bounds, annealing_beta, survival_rate

from ._toy import SPREAD, CountingCost, sphere_problem


def test_survival_rate_limits():
    assert float(survival_rate(torch.ones(10))) == pytest.approx(1.0)
    assert float(survival_rate(torch.tensor([0.0, 3.0, 0.0, 0.0]))) == pytest.approx(0.25)
    assert float(survival_rate(torch.tensor([1.0, 1.0, 0.0, 0.0]))) == pytest.approx(0.5)


@pytest.mark.parametrize("kind", ["uniform", "normal", "heavy", "tiny_range"])
def test_bisection_hits_the_survival_rate(kind, dtype):
    g = torch.Generator().manual_seed(0)
    shape = (4, 1000)
    if kind == "uniform":
        values = torch.rand(shape, generator=g, dtype=torch.float64) * 10
    elif kind == "normal":
        values = 1.3 + 0.01 * torch.randn(shape, generator=g, dtype=torch.float64)
    elif kind == "heavy":
        values = torch.rand(shape, generator=g, dtype=torch.float64).pow(-2)
    else:
        values = 0.5 + 1e-4 * torch.rand(shape, generator=g, dtype=torch.float64)
    values = values.to(dtype)
    for target in (0.5, 0.2):
        beta, weights = annealing_beta(values, target)
        assert beta.shape == (4,) and weights.shape == shape
        assert bool((beta > 0).all())
        rate = survival_rate(weights)
        tol = 2e-3 if dtype == torch.float32 else 1e-6
        assert torch.allclose(rate, torch.full_like(rate, target), atol=tol), rate
        ref = torch.softmax(-beta[:, None].double() * values.double(), dim=-1)
        assert torch.allclose(weights.double(), ref, atol=1e-4 if dtype == torch.float32 else 1e-9)


def test_bisection_degenerate_costs():
    beta, weights = annealing_beta(torch.full((8,), 3.0), 0.5)
    assert float(beta) == 0.0
    assert torch.allclose(weights, torch.full((8,), 1 / 8))
    # 6 of 8 tied at the minimum: survival cannot fall below 6/8, beta saturates.
    beta, weights = annealing_beta(torch.tensor([0.0] * 6 + [1.0, 2.0]), 0.5)
    assert float(survival_rate(weights)) == pytest.approx(0.75, abs=1e-6)
    assert torch.isfinite(beta)


def test_each_layer_survives_at_half(dtype):
    mean, bounds, cost, _ = sphere_problem(torch.device("cpu"), dtype)
    apf = APF(particles=500, layers=5, noise_std=SPREAD)
    g = torch.Generator().manual_seed(0)
    state = apf.init(mean, bounds, g)
    layers = 0
    while not apf.done(state):
        state = apf.step(state, cost, g)
        layers += 1
        assert float(survival_rate(state.weights)) == pytest.approx(0.5, abs=2e-3)
        assert float(state.beta) > 0
    assert layers == 5 and state.evaluations == apf.budget == 2500


def test_noise_shrinks_every_layer_and_never_returns_to_full():
    # Constant cost: uniform weights, so the cloud's variance after layer m is
    # sum_{j <= m} (sigma shrink^j)^2 (a random walk of shrinking steps).
    n, sigma = 40000, 1.0
    d = 2
    bounds = Bounds(torch.full((d,), -1e6, dtype=torch.float64), torch.full((d,), 1e6, dtype=torch.float64))
    apf = APF(particles=n, layers=5, noise_std=sigma, resampling="multinomial")
    g = torch.Generator().manual_seed(0)
    state = apf.init(torch.zeros(d, dtype=torch.float64), bounds, g)
    counting = CountingCost(lambda x: torch.zeros(x.shape[0], dtype=x.dtype))
    variances = []
    while not apf.done(state):
        state = apf.step(state, counting, g)
        variances.append(float(state.particles.var(0).mean()))
    expected = [sum(0.5**j for j in range(m + 1)) for m in range(5)]
    assert variances == pytest.approx(expected, rel=0.05)
    assert torch.allclose(apf.layer_noise(torch.ones(2), 4), torch.full((2,), 0.25))
    assert apf.layer_noise(torch.ones(1), 4) < apf.layer_noise(torch.ones(1), 0)
    assert counting.rows == 5 * n


def test_previous_cloud_is_carried():
    mean, bounds, cost, _ = sphere_problem(torch.device("cpu"), torch.float64)
    apf = APF(particles=100, layers=2, noise_std=SPREAD)
    g = torch.Generator().manual_seed(0)
    _, last = apf.run(cost, mean, bounds, g)
    state = apf.init(mean, bounds, g, previous=last)
    assert torch.equal(state.particles, last.particles) and torch.equal(state.weights, last.weights)
    assert state.layer == 0 and state.evaluations == 0 and state.beta is None


def test_config_validation():
    with pytest.raises(ValueError, match="survival"):
        APF(survival=1.0)
    with pytest.raises(ValueError, match="shrink"):
        APF(shrink=0.0)
    with pytest.raises(ValueError, match="layers"):
        APF(layers=0)
    assert APF().budget == 7200 and APF(particles=600).budget == 3000
    assert APF().shrink == pytest.approx(math.sqrt(0.5))
