"""Sampling-importance-resampling particle filter with a zero-velocity motion model.

One frame (= one ``step``): resample N particles from the previous weighted set, diffuse each
with Gaussian noise ``noise_std`` (the motion model; clamped into the bounds), evaluate them
(N rows, one cost call), weight ``w ∝ exp(-beta * cost)``.

Weighting: ``beta`` is a fixed inverse temperature. The framework's likelihood is
``exp(-cost)`` (beta = 1), under which the cost differences between nearby poses (~0.01-0.2
for the edge + silhouette means in [0, 2]) leave the weights nearly uniform; the default
beta = 20 weights a 0.05 cost difference by e^-1. Raise it for a greedier filter.

Frame to frame: ``init(mean, bounds, g, previous=state)`` carries the previous weighted cloud
(``mean`` is then only validated); without ``previous`` the cloud is N copies of ``mean``
(clamped), or a Gaussian of std ``spread`` around it when given (a wide first-frame prior).
Either way the first evaluated particles are ``mean + noise_std * N(0, 1)`` at least.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from torchtrack.optim.base import (
    CostFn,
    RunLoop,
    as_std_field,
    check_choice,
    check_inputs,
    check_positive_int,
    check_previous,
    evaluate,
    resolve_std,
)
from torchtrack.optim.bounds import Bounds
from torchtrack.optim.particles import (
    ESTIMATES,
    RESAMPLING,
    boltzmann_weights,
    diffuse,
    point_estimate,
    resample,
)


@dataclass(frozen=True)
class PFState:
    """A weighted particle set.

    Attributes:
        particles: [N', D] inside the bounds (N' may differ from ``particles`` at init when
            carried from a filter of another size; steps resample to N).
        weights: [N'] normalised.
        costs: [N'] the particles' costs, None before they are evaluated.
        noise_std: [D] the motion model's std.
        bounds: the search limits (on the particles' device/dtype).
        steps: frames (steps) done since init (0 or 1).
        evaluations: cost rows spent since init.
    """

    particles: Tensor
    weights: Tensor
    costs: Tensor | None
    noise_std: Tensor
    bounds: Bounds
    steps: int
    evaluations: int


def init_cloud(mean: Tensor, bounds: Bounds, generator: torch.Generator, spread: Tensor | None,
               previous: Any, num: int) -> tuple[Tensor, Tensor]:
    """The weighted set a filter starts a frame from (see the module docstring).

    Returns:
        ``(particles [N', D], weights [N'])``.
    """
    if previous is not None:
        particles = previous.particles.to(device=mean.device, dtype=mean.dtype)
        return bounds.clamp(particles), previous.weights.to(device=mean.device, dtype=mean.dtype)
    base = bounds.clamp(mean)
    if spread is None:
        particles = base.expand(num, mean.shape[0]).clone()
    else:
        std = resolve_std(spread, mean, "spread")
        particles = diffuse(base.expand(num, mean.shape[0]), std, bounds, generator)
    weights = torch.full((num,), 1.0 / num, dtype=mean.dtype, device=mean.device)
    return particles, weights


@dataclass(frozen=True)
class PF(RunLoop):
    """SIR particle filter.

    One ``step`` = one frame: resample, diffuse, evaluate N particles, weight.
    ``budget = particles``; ``estimate`` = the weighted mean (or the best particle).

    Attributes:
        particles: N (7200: Setup A; 3000: Setup B).
        noise_std: the motion model's std, a float or D floats (the training motion's largest
            inter-frame difference), required by ``init`` (:func:`torchtrack.track.make_optimiser`
            sets the body's 0.1 rad / 100 mm).
        beta: inverse temperature of ``w ∝ exp(-beta * cost)`` (20).
        resampling: ``"systematic"`` or ``"multinomial"``.
        estimate_kind: ``"mean"`` (weighted mean) or ``"best"`` (lowest-cost particle).
    """

    particles: int = 7200
    noise_std: float | tuple[float, ...] | None = None
    beta: float = 20.0
    resampling: str = "systematic"
    estimate_kind: str = "mean"

    def __post_init__(self) -> None:
        check_positive_int("particles", self.particles)
        object.__setattr__(self, "noise_std", as_std_field(self.noise_std))
        if not self.beta >= 0:
            raise ValueError(f"expected beta >= 0, got {self.beta}")
        check_choice("resampling", self.resampling, RESAMPLING)
        check_choice("estimate_kind", self.estimate_kind, ESTIMATES)

    @property
    def budget(self) -> int:
        """Cost evaluations per frame: ``particles``."""
        return self.particles

    def init(self, mean: Tensor, bounds: Bounds, generator: torch.Generator,
             spread: Tensor | None = None, previous: PFState | None = None) -> PFState:
        """The start of a frame.

        Args:
            mean: [D] the previous best pose (the cloud's centre without ``previous``).
            bounds: D-dimensional limits (moved onto the mean's device/dtype).
            generator: on the mean's device.
            spread: [D] std of an initial Gaussian cloud, used only without ``previous``;
                None: N copies of the clamped mean.
            previous: the previous frame's :class:`PFState` (its weighted cloud is carried).
        """
        bounds = check_inputs(mean, bounds, generator)
        check_previous(previous, PFState, mean.shape[0])
        particles, weights = init_cloud(mean, bounds, generator, spread, previous, self.particles)
        return PFState(
            particles=particles, weights=weights, costs=None,
            noise_std=resolve_std(self.noise_std, mean, "noise_std"), bounds=bounds,
            steps=0, evaluations=0,
        )

    def step(self, state: PFState, cost: CostFn, generator: torch.Generator) -> PFState:
        """One frame: resample, diffuse, evaluate (``particles`` rows), weight."""
        if self.done(state):
            raise RuntimeError("the particle filter has done its frame; init the next one")
        idx = resample(state.weights, generator, self.resampling, self.particles)
        particles = diffuse(state.particles[idx], state.noise_std, state.bounds, generator)
        values = evaluate(cost, particles)
        return PFState(
            particles=particles, weights=boltzmann_weights(values, self.beta), costs=values,
            noise_std=state.noise_std, bounds=state.bounds, steps=state.steps + 1,
            evaluations=state.evaluations + self.particles,
        )

    def done(self, state: PFState) -> bool:
        return state.steps >= 1

    def estimate(self, state: PFState) -> Tensor:
        """[D] the weighted mean (or the best particle, see ``estimate_kind``)."""
        return point_estimate(state.particles, state.weights, state.costs, self.estimate_kind,
                              state.bounds)
