"""Particle swarm optimisation with a decaying inertia weight (Shi & Eberhart 1998).

The update, per particle and dimension::

    v <- w v + phi1 (p_i - x) + phi2 (p_g - x),   phi_k = c_k U(0, 1)
    v <- clamp(v, -width, width)                   (each DOF's range)
    x <- clamp(x + v, lower, upper)

with the inertia ``w_k = A exp(-k ln(10 A) / C)`` for iterations k = 1, 2, ...: ``c`` is
stepped by ``ln(10 A) / C`` before each iteration and the search ends once ``w < w_min``
(0.1), so it runs while ``w >= 0.1``: exactly C iterations when ``w_min = 1 / 10`` (the last
one with w = 0.1), i.e. 60 for the paper's A = 2, C = 60. Velocities start at zero.

The operators below are pure functions over ``[..., N, D]`` (any leading swarm dims), apart
from the loop; :class:`PSO` is the thin config + state-transition wrapper, and
:mod:`torchtrack.optim.hpso` runs the same operators over stacked swarms.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import torch
from torch import Tensor

from torchtrack.optim.base import (
    CostFn,
    RunLoop,
    as_std_field,
    check_inputs,
    check_positive_int,
    check_previous,
    evaluate,
    resolve_std,
)
from torchtrack.optim.bounds import Bounds

# ----------------------------------------------------------------------------- operators


@lru_cache(maxsize=64)
def inertia_weights(a: float = 2.0, c: float = 60.0, w_min: float = 0.1) -> tuple[float, ...]:
    """The inertia schedule ``w_k = A exp(-k ln(10 A) / C)``, k = 1..K, K the last k with w >= w_min.

    K is computed in closed form, ``floor(C ln(A / w_min) / ln(10 A))``, with a 1e-9 tolerance so
    that rounding can neither add nor drop the iteration where ``w`` meets ``w_min`` exactly
    (60 for A = 2, C = 60, w_min = 0.1).

    Returns:
        K floats, strictly decreasing from ``A (10 A)^(-1/C)`` down to >= w_min.
    """
    if not (a > w_min > 0 and c > 0 and 10 * a > 1):
        raise ValueError(f"expected A > w_min > 0, A > 0.1 and C > 0, got A={a}, w_min={w_min}, C={c}")
    step = math.log(10.0 * a) / c
    count = math.floor(math.log(a / w_min) / step + 1e-9)
    if count < 1:
        raise ValueError(f"the schedule A={a}, C={c}, w_min={w_min} gives no iteration")
    return tuple(a * math.exp(-k * step) for k in range(1, count + 1))


def update_personal_best(
    positions: Tensor, values: Tensor, personal_best: Tensor, personal_cost: Tensor
) -> tuple[Tensor, Tensor]:
    """Keeps each particle's best visited position (ties keep the old one).

    Args:
        positions: [..., N, D] the positions just evaluated.
        values: [..., N] their cost.
        personal_best: [..., N, D]; personal_cost: [..., N] (inf before any evaluation).

    Returns:
        ``(personal_best [..., N, D], personal_cost [..., N])``.
    """
    better = values < personal_cost
    return (
        torch.where(better.unsqueeze(-1), positions, personal_best),
        torch.where(better, values, personal_cost),
    )


def global_best(personal_best: Tensor, personal_cost: Tensor) -> tuple[Tensor, Tensor]:
    """The swarm's best personal best (the first one on ties).

    Args:
        personal_best: [..., N, D]; personal_cost: [..., N].

    Returns:
        ``(best [..., D], best_cost [...])``.
    """
    best_cost, idx = personal_cost.min(dim=-1)
    idx = idx[..., None, None].expand(*idx.shape, 1, personal_best.shape[-1])
    return personal_best.gather(-2, idx).squeeze(-2), best_cost


def sample_coefficients(
    shape: torch.Size, c1: float, c2: float, generator: torch.Generator, like: Tensor
) -> tuple[Tensor, Tensor]:
    """``phi1 = c1 U(0, 1)``, ``phi2 = c2 U(0, 1)``, independent per particle and dimension.

    Returns:
        two tensors of ``shape`` ([..., N, D]) on ``like``'s device/dtype.
    """
    r = torch.rand((2, *shape), generator=generator, dtype=like.dtype, device=like.device)
    if c1 == c2:  # one op instead of two: this runs 720 times a frame
        r = r.mul_(c1)
        return r[0], r[1]
    return r[0].mul_(c1), r[1].mul_(c2)


def update_velocity(
    velocities: Tensor,
    positions: Tensor,
    personal_best: Tensor,
    best: Tensor,
    inertia: float,
    phi1: Tensor,
    phi2: Tensor,
    v_max: Tensor,
) -> Tensor:
    """``clamp(w v + phi1 (p_i - x) + phi2 (p_g - x), -v_max, v_max)``.

    Args:
        velocities, positions, personal_best, phi1, phi2: [..., N, D].
        best: [..., D] the swarm's global best.
        inertia: w.
        v_max: [D] the velocity limit per DOF (its range).

    Returns:
        [..., N, D] the new velocities.
    """
    v = velocities * inertia
    v.addcmul_(phi1, personal_best - positions)
    v.addcmul_(phi2, best.unsqueeze(-2) - positions)
    return torch.clamp(v, -v_max, v_max)


def update_position(positions: Tensor, velocities: Tensor, bounds: Bounds) -> Tensor:
    """``clamp(x + v, lower, upper)``: [..., N, D] -> [..., N, D]."""
    return bounds.clamp(positions + velocities)


def sample_swarm(
    base: Tensor, spread: Tensor, mask: Tensor | None, num: int, bounds: Bounds,
    generator: torch.Generator,
) -> Tensor:
    """Initial positions: ``clamp(base + spread * N(0, 1))`` on the masked DOFs, ``base`` elsewhere.

    Args:
        base: [..., D] the pose each swarm is centred on (inside the bounds).
        spread: [D] std per DOF.
        mask: [..., D] bool, the DOFs each swarm searches, or None for all.
        num: N particles per swarm.

    Returns:
        [..., N, D]; unmasked DOFs are bitwise ``base``.
    """
    shape = (*base.shape[:-1], num, base.shape[-1])
    base = base.unsqueeze(-2)
    noise = torch.randn(shape, generator=generator, dtype=base.dtype, device=base.device)
    x = bounds.clamp(noise.mul_(spread).add_(base))
    if mask is None:
        return x
    return torch.where(mask.unsqueeze(-2), x, base.expand(shape))


def swarm_iteration(
    cost: CostFn,
    positions: Tensor,
    velocities: Tensor,
    personal_best: Tensor,
    personal_cost: Tensor,
    inertia: float,
    c1: float,
    c2: float,
    bounds: Bounds,
    v_max: Tensor,
    mask: Tensor | None,
    generator: torch.Generator,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    """One PSO iteration of S stacked swarms with ONE cost call over all S * N particles.

    Evaluate the positions, update personal and global bests, move. DOFs outside a swarm's
    ``mask`` keep their value bitwise (their velocity stays 0 and positions are not written).

    Args:
        cost: ``[S * N, D] -> [S * N]``.
        positions, velocities, personal_best: [S, N, D]; personal_cost: [S, N].
        mask: [S, 1, D] bool or None (all DOFs searched).

    Returns:
        ``(positions, velocities, personal_best, personal_cost, best [S, D], best_cost [S])``,
        the positions being the next ones to evaluate.
    """
    s, n, d = positions.shape
    values = evaluate(cost, positions.reshape(s * n, d)).reshape(s, n)
    personal_best, personal_cost = update_personal_best(positions, values, personal_best, personal_cost)
    best, best_cost = global_best(personal_best, personal_cost)
    phi1, phi2 = sample_coefficients(positions.shape, c1, c2, generator, positions)
    velocities = update_velocity(velocities, positions, personal_best, best, inertia, phi1, phi2, v_max)
    moved = update_position(positions, velocities, bounds)
    if mask is not None:
        moved = torch.where(mask, moved, positions)
    return moved, velocities, personal_best, personal_cost, best, best_cost


# ----------------------------------------------------------------------------- optimiser


@dataclass(frozen=True)
class PSOState:
    """A swarm between iterations.

    Attributes:
        positions: [N, D] the positions the next step evaluates (inside the bounds).
        velocities: [N, D].
        personal_best: [N, D]; personal_cost: [N] (inf before the first step).
        best: [D] the global best (the clamped mean before the first step).
        best_cost: [] its cost (inf before the first step).
        bounds: the search limits (on the particles' device/dtype).
        mask: [D] bool, the DOFs searched; None for all. Others are held at the mean.
        iteration: iterations done.
        evaluations: cost rows spent.
    """

    positions: Tensor
    velocities: Tensor
    personal_best: Tensor
    personal_cost: Tensor
    best: Tensor
    best_cost: Tensor
    bounds: Bounds
    mask: Tensor | None
    iteration: int
    evaluations: int

    @property
    def particles(self) -> Tensor:
        """[N, D] the current positions."""
        return self.positions


@dataclass(frozen=True)
class PSO(RunLoop):
    """Inertia-weight PSO over all DOFs or a subset ``dims`` (others held at the mean).

    One ``step`` = one iteration: evaluate the N positions (one cost call), update the bests,
    move. ``budget = particles * iterations``; ``estimate`` = the global best.
    ``init``'s ``previous`` is accepted for a uniform frame-to-frame interface and ignored:
    a swarm is re-sampled around ``mean`` every frame.

    Attributes:
        particles: N, swarm size (10 in the paper).
        c1: cognitive coefficient (2).
        c2: social coefficient (2).
        inertia_a: A of ``w = A / e^c`` (2).
        inertia_c: C, ``c`` is stepped by ``ln(10 A) / C`` per iteration (60).
        w_min: the search ends once ``w < w_min`` (0.1).
        dims: framework indices of the DOFs searched, or None for all.
        spread: the initial swarm's std around ``mean`` where ``init`` is given none, a float or
            D floats; None: ``init`` needs its ``spread`` (:func:`torchtrack.track.make_optimiser`
            sets the body's 0.1 rad / 100 mm).
    """

    particles: int = 10
    c1: float = 2.0
    c2: float = 2.0
    inertia_a: float = 2.0
    inertia_c: float = 60.0
    w_min: float = 0.1
    dims: tuple[int, ...] | None = None
    spread: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_positive_int("particles", self.particles)
        object.__setattr__(self, "spread", as_std_field(self.spread))
        if not (self.c1 >= 0 and self.c2 >= 0):
            raise ValueError(f"expected c1, c2 >= 0, got {self.c1}, {self.c2}")
        inertia_weights(float(self.inertia_a), float(self.inertia_c), float(self.w_min))
        if self.dims is not None:
            dims = tuple(int(i) for i in self.dims)
            if not dims or len(set(dims)) != len(dims) or min(dims) < 0:
                raise ValueError(f"expected dims: distinct indices >= 0, got {self.dims!r}")
            object.__setattr__(self, "dims", dims)

    @property
    def schedule(self) -> tuple[float, ...]:
        """The inertia weight of each iteration (see :func:`inertia_weights`)."""
        return inertia_weights(float(self.inertia_a), float(self.inertia_c), float(self.w_min))

    @property
    def iterations(self) -> int:
        """K, iterations per frame (60 for the defaults)."""
        return len(self.schedule)

    @property
    def budget(self) -> int:
        """Cost evaluations per frame: ``particles * iterations``."""
        return self.particles * self.iterations

    def init(self, mean: Tensor, bounds: Bounds, generator: torch.Generator,
             spread: Tensor | None = None, previous: Any = None) -> PSOState:
        """A fresh swarm around ``mean``.

        Args:
            mean: [D] the pose searched around; it is clamped into the bounds and DOFs outside
                ``dims`` are held at it.
            bounds: D-dimensional limits (moved onto the mean's device/dtype).
            generator: on the mean's device.
            spread: [D] (or a scalar) std of the initial Gaussian; None: the config's ``spread``.
            previous: ignored (see the class docstring); None or a :class:`PSOState`.
        """
        bounds = check_inputs(mean, bounds, generator)
        d = mean.shape[0]
        check_previous(previous, PSOState, d)
        std = resolve_std(self.spread if spread is None else spread, mean, "spread")
        base = bounds.clamp(mean)
        mask = None
        if self.dims is not None:
            if max(self.dims) >= d:
                raise ValueError(f"expected dims < D = {d}, got {self.dims}")
            mask = torch.zeros(d, dtype=torch.bool, device=mean.device)
            mask[list(self.dims)] = True
        positions = sample_swarm(base, std, mask, self.particles, bounds, generator)
        inf = torch.full((self.particles,), math.inf, dtype=mean.dtype, device=mean.device)
        return PSOState(
            positions=positions,
            velocities=torch.zeros_like(positions),
            personal_best=positions,
            personal_cost=inf,
            best=base,
            best_cost=inf[0],
            bounds=bounds,
            mask=mask,
            iteration=0,
            evaluations=0,
        )

    def step(self, state: PSOState, cost: CostFn, generator: torch.Generator) -> PSOState:
        """One iteration (``particles`` evaluations in one cost call)."""
        if self.done(state):
            raise RuntimeError(f"the swarm has done its {self.iterations} iterations")
        mask = None if state.mask is None else state.mask.view(1, 1, -1)
        x, v, pb, pc, best, best_cost = swarm_iteration(
            cost, state.positions[None], state.velocities[None], state.personal_best[None],
            state.personal_cost[None], self.schedule[state.iteration], self.c1, self.c2,
            state.bounds, state.bounds.width, mask, generator,
        )
        return PSOState(
            positions=x[0], velocities=v[0], personal_best=pb[0], personal_cost=pc[0],
            best=best[0], best_cost=best_cost[0], bounds=state.bounds, mask=state.mask,
            iteration=state.iteration + 1, evaluations=state.evaluations + self.particles,
        )

    def done(self, state: PSOState) -> bool:
        return state.iteration >= self.iterations

    def estimate(self, state: PSOState) -> Tensor:
        """[D] the global best."""
        return state.best
