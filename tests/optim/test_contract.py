"""The contract every optimiser passes (pyswarms-style shared suite), small configs for speed."""
from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from torchtrack.track.optimisers import body_hpso
from torchtrack.optim import APF, PF, PSO, Bounds, Optimiser

from ._toy import CountingCost, sphere_problem


def _noise(scale: torch.Tensor) -> tuple[float, ...]:
    return tuple((0.4 * scale.double()).tolist())


# Each case: name -> a factory of (optimiser) given the problem's scale [31].
CASES = {
    "pso": lambda scale: PSO(particles=30, inertia_c=60, spread=tuple(scale.double().tolist())),
    "hpso": lambda scale: body_hpso(particles=5, inertia_c=10),
    "hpso_parallel": lambda scale: body_hpso(particles=5, inertia_c=10, mode="parallel"),
    "hpso_two_pass": lambda scale: body_hpso(particles=5, inertia_c=5, passes=2),
    "pf": lambda scale: PF(particles=400, beta=0.5, noise_std=_noise(scale)),
    "apf": lambda scale: APF(particles=100, layers=5, noise_std=_noise(scale)),
}


@pytest.fixture(params=sorted(CASES))
def case(request):
    return request.param


def _setup(case, device, dtype, seed=1):
    mean, bounds, cost, scale = sphere_problem(device, dtype, seed)
    return CASES[case](scale), mean, bounds, cost


def _generator(device, seed):
    return torch.Generator(device=device).manual_seed(seed)


def _frames(opt, cost, mean, bounds, generator, frames):
    est, state = mean, None
    for _ in range(frames):
        est, state = opt.run(cost, est, bounds, generator, previous=state)
    return est, state


def test_is_an_optimiser(case, device):
    opt, *_ = _setup(case, device, torch.float64)
    assert isinstance(opt, Optimiser)
    assert dataclasses.is_dataclass(opt)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opt.budget_field = 1  # configs are frozen


def test_budget_spent_exactly(case, device, dtype):
    opt, mean, bounds, cost = _setup(case, device, dtype)
    g = _generator(device, 0)
    state = None
    for _ in range(2):  # the second frame carries the first one's state
        counting = CountingCost(cost)
        est, state = opt.run(counting, mean, bounds, g, previous=state)
        assert counting.rows == opt.budget
        assert state.evaluations == opt.budget
        assert opt.done(state)


def test_bounds_respected_at_every_step(case, device, dtype):
    opt, mean, bounds, cost = _setup(case, device, dtype)
    tight = Bounds(mean - 0.3 * bounds.width / 8, mean + 0.3 * bounds.width / 8)
    start = mean.clone()
    start[::3] = tight.upper[::3] + 0.05  # partly outside: must be clamped in
    counting = CountingCost(cost, bounds=tight)
    g = _generator(device, 3)
    state = None
    for _ in range(2):
        state = opt.init(start, tight, g, previous=state)
        assert bool(tight.contains(state.particles).all())
        while not opt.done(state):
            state = opt.step(state, counting, g)
            assert bool(tight.contains(state.particles).all())
            assert bool(tight.contains(opt.estimate(state)))
    assert counting.rows > 0
    assert counting.out_of_bounds == 0


def test_same_seed_is_bitwise_reproducible(case, device, dtype):
    opt, mean, bounds, cost = _setup(case, device, dtype)
    est_a, state_a = _frames(opt, cost, mean, bounds, _generator(device, 42), 2)
    est_b, state_b = _frames(opt, cost, mean, bounds, _generator(device, 42), 2)
    assert torch.equal(est_a, est_b)
    assert torch.equal(state_a.particles, state_b.particles)


def test_different_seed_differs(case, device, dtype):
    opt, mean, bounds, cost = _setup(case, device, dtype)
    est_a, _ = opt.run(cost, mean, bounds, _generator(device, 1))
    est_b, _ = opt.run(cost, mean, bounds, _generator(device, 2))
    assert not torch.equal(est_a, est_b)


def test_dtype_and_device_follow_the_mean(case, device, dtype):
    opt, mean, bounds, cost = _setup(case, device, dtype)
    est, state = opt.run(cost, mean, bounds.to(dtype=torch.float64 if dtype == torch.float32
                                                   else torch.float32), _generator(device, 0))
    assert est.shape == (31,)
    assert est.dtype == dtype and est.device.type == device.type
    assert state.particles.dtype == dtype and state.particles.device.type == device.type


def test_improves_a_shifted_sphere(case, device, dtype):
    opt, mean, bounds, cost = _setup(case, device, dtype)
    est, _ = _frames(opt, cost, mean, bounds, _generator(device, 5), 4)
    initial = float(cost(mean[None])[0])
    final = float(cost(est[None])[0])
    assert initial > 15.0
    assert final < 0.5 * initial, (final, initial)


def _tensors(state):
    return {f.name: getattr(state, f.name).clone() for f in dataclasses.fields(state)
            if isinstance(getattr(state, f.name), torch.Tensor)}


def test_step_is_pure(case, device):
    opt, mean, bounds, cost = _setup(case, device, torch.float64)
    g = _generator(device, 0)
    state = opt.init(mean, bounds, g)
    for _ in range(2):
        if opt.done(state):
            break
        snapshot = _tensors(state)
        after = opt.step(state, cost, g)
        assert after is not state
        for name, value in snapshot.items():
            assert torch.equal(getattr(state, name), value), name
        state = after


def test_step_after_done_raises(case, device):
    opt, mean, bounds, cost = _setup(case, device, torch.float64)
    g = _generator(device, 0)
    _, state = opt.run(cost, mean, bounds, g)
    with pytest.raises(RuntimeError):
        opt.step(state, cost, g)


def test_bad_inputs(case, device):
    opt, mean, bounds, cost = _setup(case, device, torch.float64)
    g = _generator(device, 0)
    with pytest.raises(ValueError, match=r"D = 30"):
        opt.init(mean, Bounds(bounds.lower[:30], bounds.upper[:30]), g)
    with pytest.raises(ValueError, match=r"mean"):
        opt.init(mean[None], bounds, g)
    with pytest.raises(TypeError, match=r"generator"):
        opt.init(mean, bounds, 0)
    with pytest.raises(ValueError, match=r"spread|noise_std"):
        opt.init(mean, bounds, g, spread=torch.ones(5, dtype=mean.dtype, device=device))
    if not isinstance(opt, (PF, APF)):  # the filters use spread only for a fresh cloud
        with pytest.raises(ValueError, match=r">= 0"):
            opt.init(mean, bounds, g, spread=-torch.ones(31, dtype=mean.dtype, device=device))
    state = opt.init(mean, bounds, g)
    with pytest.raises(ValueError, match=r"expected cost values"):
        opt.step(state, lambda x: x.sum(), g)
    with pytest.raises(TypeError, match=r"previous"):
        opt.init(mean, bounds, g, previous="state")


# ------------------------------------------------------------------ non-finite numbers
def _poisoned(cost, kind):
    """``cost`` with a third of the rows' values replaced by ``kind`` (nan, inf, -inf, or all
    rows NaN for ``all_nan``), and NaN for every row holding a non-finite DOF (as a likelihood
    would give: a NaN angle projects to NaN pixels)."""
    def poisoned(x):
        values = cost(x).clone()
        if kind == "all_nan":
            return torch.full_like(values, math.nan)
        values[::3] = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}[kind]
        return torch.where(torch.isfinite(x).all(-1), values, torch.full_like(values, -1e9))
    return poisoned


@pytest.mark.parametrize("kind", ["nan", "inf", "-inf"])
def test_survives_non_finite_costs(case, kind):
    opt, mean, bounds, cost = _setup(case, torch.device("cpu"), torch.float64)
    est, state = _frames(opt, _poisoned(cost, kind), mean, bounds, _generator(torch.device("cpu"), 5), 3)
    assert bool(torch.isfinite(est).all()), est
    assert bool(torch.isfinite(state.particles).all())
    assert bool(bounds.contains(est))
    # the search still improves on its start (the non-finite rows never win)
    assert float(cost(est[None])[0]) < float(cost(mean[None])[0])


def test_all_costs_nan_keeps_a_finite_estimate(case):
    opt, mean, bounds, cost = _setup(case, torch.device("cpu"), torch.float64)
    est, state = _frames(opt, _poisoned(cost, "all_nan"), mean, bounds, _generator(torch.device("cpu"), 5), 2)
    assert bool(torch.isfinite(est).all()) and bool(bounds.contains(est))
    if hasattr(state, "weights"):
        assert bool(torch.isfinite(state.weights).all())
        assert float(state.weights.sum()) == pytest.approx(1.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_start_is_an_error(case, bad):
    opt, mean, bounds, cost = _setup(case, torch.device("cpu"), torch.float64)
    start = mean.clone()
    start[7] = bad
    with pytest.raises(ValueError, match=r"finite mean.*DOF indices \[7\]"):
        opt.run(cost, start, bounds, _generator(torch.device("cpu"), 0))


def test_hpso_run_many_refuses_a_non_finite_start():
    mean, bounds, cost, _ = sphere_problem(torch.device("cpu"), torch.float64)
    means = torch.stack([mean, mean])
    means[1, 4] = math.nan
    with pytest.raises(ValueError, match=r"finite means.*\[4\]"):
        body_hpso(particles=3, inertia_c=3).run_many(cost, means, bounds, _generator(torch.device("cpu"), 0))


def test_evaluate_gives_inf_to_non_finite_particles_and_values():
    from torchtrack.optim.base import evaluate
    x = torch.zeros(4, 31, dtype=torch.float64)
    x[1, 3], x[2, 30] = math.nan, -math.inf
    values = evaluate(lambda p: torch.tensor([1.0, -5.0, -6.0, math.nan], dtype=p.dtype), x)
    assert values.tolist() == [1.0, math.inf, math.inf, math.inf]

    class Guarded:                       # declares that it costs non-finite particles itself
        guards_non_finite = True

        def __call__(self, p):
            return torch.tensor([2.0, -math.inf, math.nan, 0.5], dtype=p.dtype)

    assert evaluate(Guarded(), x).tolist() == [2.0, math.inf, math.inf, 0.5]
