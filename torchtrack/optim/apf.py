"""Annealed particle filter (Deutscher & Reid 2005).

A frame runs M layers (M = 5). Layer m (= one ``step``, m = 0..M-1): resample N particles
from the current weighted set, diffuse with Gaussian noise of std ``noise_std * shrink^m``
(clamped into the bounds), evaluate them (N rows, one cost call), weight them
``w ∝ exp(-beta_m * cost)`` with ``beta_m`` found by bisection so that the survival rate
``(sum w)^2 / (N sum w^2)`` equals ``survival`` (0.5). The noise shrinks by ``sqrt(0.5)``
per layer (the covariance halves) and does NOT return to full noise at the last layer as
PARSEC bodytrack's does; layer 0's full noise is the motion model between frames.

Frame to frame: ``init(mean, bounds, g, previous=state)`` carries the last layer's weighted
cloud; without ``previous`` it starts from N copies of ``mean`` (or a Gaussian of std
``spread`` around it), exactly as :class:`torchtrack.optim.pf.PF`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torchtrack.optim.base import (CostFn, RunLoop, as_std_field, check_choice, check_inputs, check_positive_int,
                                   check_previous, evaluate, resolve_std)
from torchtrack.optim.bounds import Bounds
from torchtrack.optim.particles import (
    ESTIMATES,
    RESAMPLING,
    diffuse,
    point_estimate,
    resample,
    survival_rate,
)
from torchtrack.optim.pf import init_cloud

#: Bisection range of ``beta * (max cost - min cost)`` and its step count (a fixed count keeps
#: the search free of host synchronisation; the log-range shrinks to 32 / 2^40 ~ 3e-11).
_LOG_SCALED_BETA_RANGE = (math.log(1e-2), math.log(1e12))
_BISECTION_STEPS = 40


def annealing_beta(values: Tensor, survival: float = 0.5) -> tuple[Tensor, Tensor]:
    """The inverse temperature whose weights ``exp(-beta * cost)`` survive at rate ``survival``.

    Bisection in ``log(beta * spread)`` with ``spread = max - min`` of the costs (the survival
    rate falls monotonically from 1 at beta = 0 to (number of minima) / N as beta -> inf;
    where the target lies below that limit, the largest beta of the range is returned). All
    costs equal: beta = 0, uniform weights.

    Args:
        values: [..., N] costs; a non-finite one gets weight 0 (all non-finite: uniform
            weights, beta = 0).
        survival: the target rate in (0, 1).

    Returns:
        ``(beta [...], weights [..., N] normalised)``.
    """
    finite = torch.isfinite(values)
    low = torch.where(finite, values, math.inf).min(dim=-1, keepdim=True).values
    high = torch.where(finite, values, -math.inf).max(dim=-1, keepdim=True).values
    any_finite = finite.any(dim=-1, keepdim=True)
    low = torch.where(any_finite, low, torch.zeros_like(low))
    spread = torch.where(any_finite, high - low, torch.zeros_like(low))
    # [..., N] in [0, 1]; a non-finite cost is 2 here and gets weight 0 below
    scaled = torch.where(finite, (values - low) / spread.clamp_min(torch.finfo(values.dtype).tiny),
                         torch.full_like(values, 2.0))
    zero = torch.zeros_like(values)
    lo = torch.full_like(spread, _LOG_SCALED_BETA_RANGE[0])
    hi = torch.full_like(spread, _LOG_SCALED_BETA_RANGE[1])
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        rate = survival_rate(torch.where(finite, torch.exp(-mid.exp() * scaled), zero))
        too_flat = (rate > survival).unsqueeze(-1)  # beta too small
        lo = torch.where(too_flat, mid, lo)
        hi = torch.where(too_flat, hi, mid)
    scaled_beta = torch.where(spread > 0, (0.5 * (lo + hi)).exp(), torch.zeros_like(spread))
    weights = torch.where(finite, torch.exp(-scaled_beta * scaled), zero)
    weights = torch.where(any_finite, weights, torch.ones_like(weights))   # nothing finite: uniform
    weights = weights / weights.sum(dim=-1, keepdim=True)
    beta = scaled_beta / spread.clamp_min(torch.finfo(values.dtype).tiny)
    return beta.squeeze(-1), weights


@dataclass(frozen=True)
class APFState:
    """A weighted particle set between annealing layers.

    Attributes:
        particles: [N', D] inside the bounds (N' may differ from N at init only).
        weights: [N'] normalised.
        costs: [N'] the particles' costs, None before they are evaluated.
        beta: [] the last layer's inverse temperature, None before the first layer.
        noise_std: [D] layer 0's diffusion std.
        bounds: the search limits (on the particles' device/dtype).
        layer: layers done this frame.
        evaluations: cost rows spent this frame.
    """

    particles: Tensor
    weights: Tensor
    costs: Tensor | None
    beta: Tensor | None
    noise_std: Tensor
    bounds: Bounds
    layer: int
    evaluations: int


@dataclass(frozen=True)
class APF(RunLoop):
    """Annealed particle filter.

    One ``step`` = one layer; ``done`` after ``layers``. ``budget = particles * layers``;
    ``estimate`` = the last layer's weighted mean (or its best particle).

    Attributes:
        particles: N per layer (1440: Setup A; 600: Setup B).
        layers: M (5).
        survival: the target survival rate of each layer's weights (0.5).
        noise_std: layer 0's diffusion std, a float or D floats (required by ``init``;
            :func:`torchtrack.track.make_optimiser` sets the body's 0.1 rad / 100 mm).
        shrink: the std's factor per layer (sqrt(0.5): the covariance halves).
        resampling: ``"systematic"`` or ``"multinomial"``.
        estimate_kind: ``"mean"`` (weighted mean) or ``"best"`` (lowest-cost particle).
    """

    particles: int = 1440
    layers: int = 5
    survival: float = 0.5
    noise_std: float | tuple[float, ...] | None = None
    shrink: float = math.sqrt(0.5)
    resampling: str = "systematic"
    estimate_kind: str = "mean"

    def __post_init__(self) -> None:
        check_positive_int("particles", self.particles)
        check_positive_int("layers", self.layers)
        if not 0 < self.survival < 1:
            raise ValueError(f"expected 0 < survival < 1, got {self.survival}")
        if not 0 < self.shrink <= 1:
            raise ValueError(f"expected 0 < shrink <= 1, got {self.shrink}")
        object.__setattr__(self, "noise_std", as_std_field(self.noise_std))
        check_choice("resampling", self.resampling, RESAMPLING)
        check_choice("estimate_kind", self.estimate_kind, ESTIMATES)

    @property
    def budget(self) -> int:
        """Cost evaluations per frame: ``particles * layers``."""
        return self.particles * self.layers

    def layer_noise(self, noise_std: Tensor, layer: int) -> Tensor:
        """[D] -> [D] the diffusion std of layer ``layer`` (0-based): ``noise_std * shrink^layer``."""
        return noise_std * self.shrink**layer

    def init(self, mean: Tensor, bounds: Bounds, generator: torch.Generator,
             spread: Tensor | None = None, previous: APFState | None = None) -> APFState:
        """The start of a frame.

        Args:
            mean: [D] the previous best pose (the cloud's centre without ``previous``).
            bounds: D-dimensional limits (moved onto the mean's device/dtype).
            generator: on the mean's device.
            spread: [D] std of an initial Gaussian cloud, used only without ``previous``;
                None: N copies of the clamped mean.
            previous: the previous frame's :class:`APFState` (its last weighted cloud).
        """
        bounds = check_inputs(mean, bounds, generator)
        check_previous(previous, APFState, mean.shape[0])
        particles, weights = init_cloud(mean, bounds, generator, spread, previous, self.particles)
        return APFState(
            particles=particles, weights=weights, costs=None, beta=None,
            noise_std=resolve_std(self.noise_std, mean, "noise_std"), bounds=bounds,
            layer=0, evaluations=0,
        )

    def step(self, state: APFState, cost: CostFn, generator: torch.Generator) -> APFState:
        """One layer: resample, diffuse (shrunk noise), evaluate (``particles`` rows), anneal."""
        if self.done(state):
            raise RuntimeError(f"the annealing has done its {self.layers} layers; init the next frame")
        idx = resample(state.weights, generator, self.resampling, self.particles)
        noise = self.layer_noise(state.noise_std, state.layer)
        particles = diffuse(state.particles[idx], noise, state.bounds, generator)
        values = evaluate(cost, particles)
        beta, weights = annealing_beta(values, self.survival)
        return APFState(
            particles=particles, weights=weights, costs=values, beta=beta,
            noise_std=state.noise_std, bounds=state.bounds, layer=state.layer + 1,
            evaluations=state.evaluations + self.particles,
        )

    def done(self, state: APFState) -> bool:
        return state.layer >= self.layers

    def estimate(self, state: APFState) -> Tensor:
        """[D] the weighted mean (or the best particle, see ``estimate_kind``)."""
        return point_estimate(state.particles, state.weights, state.costs, self.estimate_kind,
                              state.bounds)
