"""Particle filter and its operators: resampling unbiasedness, weights, diffusion, propagation."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.optim import PF, Bounds, boltzmann_weights, multinomial_resample, systematic_resample
from torchtrack.optim.particles import diffuse, resample

from ._toy import SPREAD, sphere_problem

W = torch.tensor([0.1, 0.2, 0.05, 0.4, 0.25, 0.0], dtype=torch.float64)


def _counts(idx, n):
    """[R, M] indices -> [R, n] counts."""
    return torch.zeros(idx.shape[0], n, dtype=torch.float64).scatter_add_(
        1, idx, torch.ones_like(idx, dtype=torch.float64))


def test_systematic_is_unbiased_with_floor_ceil_counts(device, dtype):
    w = W.to(device=device, dtype=dtype)
    g = torch.Generator(device=device).manual_seed(0)
    reps, m = 20000, 6
    idx = systematic_resample(w.expand(reps, -1), g, m)
    assert idx.shape == (reps, m) and idx.dtype == torch.long
    counts = _counts(idx.cpu(), 6)
    expected = m * W
    assert torch.allclose(counts.mean(0), expected, atol=0.02)
    assert bool((counts >= expected.floor()).all() & (counts <= expected.ceil()).all())
    assert bool((counts[:, 5] == 0).all())  # zero weight: never drawn


def test_multinomial_is_unbiased(device):
    g = torch.Generator(device=device).manual_seed(0)
    idx = multinomial_resample(W.to(device).expand(20000, -1), g, 6)
    counts = _counts(idx.cpu(), 6)
    assert torch.allclose(counts.mean(0), 6 * W, atol=0.03)
    assert bool((counts[:, 5] == 0).all())


def test_resample_other_sizes_and_bad_method():
    g = torch.Generator().manual_seed(0)
    assert resample(W, g, "systematic", 50).shape == (50,)
    assert resample(W, g, "multinomial", 3).shape == (3,)
    with pytest.raises(ValueError, match="resampling"):
        resample(W, g, "stratified")


def test_boltzmann_weights_are_stable():
    cost = torch.tensor([1000.0, 1001.0, 1003.0], dtype=torch.float64)
    w = boltzmann_weights(cost, 2.0)
    ref = torch.exp(-2.0 * (cost - 1000.0))
    assert torch.allclose(w, ref / ref.sum())
    assert float(w.sum()) == pytest.approx(1.0)


def test_diffusion_std_and_clamp():
    g = torch.Generator().manual_seed(0)
    std = torch.tensor([0.1, 2.0, 0.0], dtype=torch.float64)
    bounds = Bounds(torch.tensor([-10.0, -10.0, -10.0], dtype=torch.float64),
                    torch.tensor([10.0, 1.0, 10.0], dtype=torch.float64))
    out = diffuse(torch.zeros(20000, 3, dtype=torch.float64), std, bounds, g)
    assert float(out[:, 0].std()) == pytest.approx(0.1, rel=0.03)
    assert float(out[:, 1].max()) == 1.0  # clamped
    assert bool((out[:, 2] == 0).all())


def test_step_weights_and_estimates(dtype):
    mean, bounds, cost, scale = sphere_problem(torch.device("cpu"), dtype)
    pf = PF(particles=300, beta=0.7, noise_std=SPREAD)
    g = torch.Generator().manual_seed(0)
    state = pf.step(pf.init(mean, bounds, g), cost, g)
    assert state.particles.shape == (300, 31) and state.costs.shape == (300,)
    ref = torch.exp(-0.7 * (state.costs - state.costs.min()))
    torch.testing.assert_close(state.weights, ref / ref.sum())
    torch.testing.assert_close(pf.estimate(state), state.weights @ state.particles)
    best = PF(particles=300, estimate_kind="best").estimate(state)
    assert torch.equal(best, state.particles[state.costs.argmin()])
    spread = state.particles.std(0) / scale  # first evaluated cloud: mean + noise_std N(0, 1)
    assert float(spread.mean()) == pytest.approx(1.0, rel=0.15)


def test_init_point_mass_gaussian_and_previous(dtype):
    mean, bounds, cost, scale = sphere_problem(torch.device("cpu"), dtype)
    pf = PF(particles=200, noise_std=SPREAD)
    g = torch.Generator().manual_seed(0)
    fresh = pf.init(mean, bounds, g)
    assert torch.equal(fresh.particles, mean.expand(200, -1))
    assert torch.allclose(fresh.weights, torch.full((200,), 1 / 200, dtype=dtype))
    wide = pf.init(mean, bounds, g, spread=2 * scale)
    assert float((wide.particles.std(0) / scale).mean()) == pytest.approx(2.0, rel=0.2)
    done = pf.step(fresh, cost, g)
    carried = PF(particles=50, noise_std=SPREAD).init(mean * 0 + 1e9, bounds, g, previous=done)  # mean unused
    assert torch.equal(carried.particles, done.particles)
    assert torch.equal(carried.weights, done.weights)
    assert carried.evaluations == 0 and carried.steps == 0
    nxt = PF(particles=50, noise_std=SPREAD).step(carried, cost, g)  # resampled from 200 down to 50
    assert nxt.particles.shape == (50, 31)


def test_config_validation():
    with pytest.raises(ValueError, match="resampling"):
        PF(resampling="residual")
    with pytest.raises(ValueError, match="std >= 0"):
        PF(noise_std=-1.0)
    with pytest.raises(ValueError, match="beta"):
        PF(beta=-1.0)
    with pytest.raises(ValueError, match="noise_std"):
        PF(noise_std=(0.1,) * 5).init(torch.zeros(31), sphere_problem(
            torch.device("cpu"), torch.float32)[1], torch.Generator())
    with pytest.raises(ValueError, match="noise_std .* got None"):   # no default scale in the search
        PF().init(torch.zeros(3), Bounds(-torch.ones(3), torch.ones(3)), torch.Generator())
    assert PF(noise_std=[0.1] * 31).noise_std == (0.1,) * 31
    assert PF(noise_std=torch.ones(2)).noise_std == (1.0, 1.0)
    assert math.isclose(PF(noise_std=3).noise_std, 3.0)
