"""Hierarchical PSO (John, Ivekovic & Trucco 2009): one PSO per DOF group, in order.

Sequential mode (the paper): 12 hierarchy steps over the body's ``HPSO_GROUPS`` (passed as ``groups``); in step s a swarm of
10 particles searches group s's DOFs with every other DOF held at the current best pose, and
its global best replaces those DOFs. 12 x 60 x 10 = 7200 evaluations a frame.

Parallel mode (torchtrack's extension, same evaluation count): the stages are position,
orientation, torso one after another, then the 5 groups of the upper limbs and head as 5
swarms at once, then the 4 groups of the legs at once. The swarms of a stage all start from
the same current best, each varying only its own group, and are evaluated together in ONE
cost call of [S * N, D] rows per iteration; at the stage's end each group's DOFs are taken
from its own swarm's best (the merged pose itself is not evaluated, so ``best_cost`` is NaN
after a parallel stage). This trades the arm/leg chain's conditioning (the lower arm searched
given the already optimised upper arm) for S-times fewer, larger cost calls.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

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
    check_finite_start,
    evaluate,
    resolve_std,
)
from torchtrack.optim.bounds import Bounds
from torchtrack.optim.pso import inertia_weights, sample_swarm, swarm_iteration

#: The schedule torchtrack tracks with (the registry default of ``make_optimiser("hpso")`` in
#: :mod:`torchtrack.track`, unless ``passes`` or ``inertia_c`` is given): the paper's hierarchy
#: run three times a frame with 20 iterations a step, the paper's evaluations, with the
#: position and orientation searched again after the limbs (a single pass lets the pelvis trail
#: on fast motion).
HPSO_TRACKING = MappingProxyType({"passes": 3, "inertia_c": 20.0})

#: The paper's schedule: one pass of 60 iterations a step (``HPSO``'s own defaults).
HPSO_PAPER = MappingProxyType({"passes": 1, "inertia_c": 60.0})


class Group(NamedTuple):
    """One hierarchy step: a name and the indices (into the D-dimensional pose) it searches."""

    name: str
    indices: tuple[int, ...]


@dataclass(frozen=True)
class HPSOState:
    """The search between hierarchy stages.

    Attributes:
        best: [D] the current best pose (the clamped mean before the first stage).
        best_cost: [] the cost of ``best``: inf before the first stage, NaN after a parallel
            stage (the merged pose is not evaluated).
        spread: [D] std of each swarm's initial Gaussian around ``best``.
        bounds: the search limits (on the pose's device/dtype).
        particles: [S * N, D] the last stage's final swarm positions (``best[None]`` at init).
        stage: stages done.
        evaluations: cost rows spent this frame.
    """

    best: Tensor
    best_cost: Tensor
    spread: Tensor
    bounds: Bounds
    particles: Tensor
    stage: int
    evaluations: int


def _as_group(group: Any) -> Any:
    """An object with ``name`` and ``indices`` (such as the body's ``DofGroup``) as it is; a
    ``{"name", "indices"}`` mapping or a ``(name, indices)`` pair as a :class:`Group`."""
    if hasattr(group, "name") and hasattr(group, "indices") and not isinstance(group, tuple):
        return group
    if isinstance(group, dict):
        return Group(str(group["name"]), tuple(int(i) for i in group["indices"]))
    name, indices = group
    return Group(str(name), tuple(int(i) for i in indices))


@dataclass(frozen=True)
class HPSO(RunLoop):
    """Hierarchical PSO over DOF groups.

    One ``step`` = one hierarchy stage (``iterations`` PSO iterations of its swarm(s); one cost
    call per iteration): 12 steps a frame in sequential mode, 5 in parallel mode.
    ``budget = particles * iterations * len(groups) * passes``; ``estimate`` = the current best pose.
    ``init``'s ``previous`` is accepted for a uniform frame-to-frame interface and ignored:
    the swarms are re-sampled around ``mean`` every frame.

    Attributes:
        particles: N per swarm (10).
        c1, c2: PSO coefficients (2, 2).
        inertia_a, inertia_c, w_min: the inertia schedule, see
            :func:`torchtrack.optim.pso.inertia_weights` (2, 60, 0.1: 60 iterations).
        groups: the hierarchy in search order (required): objects with ``name`` and
            ``indices`` (the body's ``HPSO_GROUPS``), ``(name, indices)`` pairs or mappings.
        mode: ``"sequential"`` (the paper) or ``"parallel"``.
        stages: parallel mode only (required there): tuples of indices into ``groups``, each a
            stage whose groups are searched together; every group exactly once, disjoint DOFs
            within a stage (the body's ``HPSO_PARALLEL_STAGES`` for its groups).
        passes: the whole hierarchy run this many times a frame (our extension; 1: the paper).
            With ``inertia_c`` divided by as much, the budget stays the paper's, and the position
            and orientation are searched again after the limbs.
        spread: the swarms' std around the current best where ``init`` is given none, a float or
            D floats; None: ``init`` needs its ``spread`` (:func:`torchtrack.track.make_optimiser`
            sets the body's 0.1 rad / 100 mm).
    """

    particles: int = 10
    c1: float = 2.0
    c2: float = 2.0
    inertia_a: float = 2.0
    inertia_c: float = 60.0
    w_min: float = 0.1
    groups: tuple[Any, ...] = ()
    mode: str = "sequential"
    stages: tuple[tuple[int, ...], ...] | None = None
    passes: int = 1
    spread: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_positive_int("particles", self.particles)
        check_positive_int("passes", self.passes)
        object.__setattr__(self, "spread", as_std_field(self.spread))
        if not (self.c1 >= 0 and self.c2 >= 0):
            raise ValueError(f"expected c1, c2 >= 0, got {self.c1}, {self.c2}")
        inertia_weights(float(self.inertia_a), float(self.inertia_c), float(self.w_min))
        check_choice("mode", self.mode, ("sequential", "parallel"))
        groups = tuple(_as_group(g) for g in self.groups)
        if not groups:
            raise ValueError("expected groups: the hierarchy's DOF groups (e.g. torchtrack.body.HPSO_GROUPS), got none")
        if any(not g.indices or min(g.indices) < 0 for g in groups):
            raise ValueError(f"expected non-empty groups of indices >= 0, got {groups}")
        object.__setattr__(self, "groups", groups)
        if self.stages is not None:
            if self.mode != "parallel":
                raise ValueError("stages are only used with mode='parallel'")
            stages = tuple(tuple(int(i) for i in s) for s in self.stages)
            object.__setattr__(self, "stages", stages)
        elif self.mode == "parallel":
            raise ValueError("mode='parallel' needs explicit stages (tuples of indices into groups)")
        flat = sorted(i for s in self.pass_schedule for i in s)
        if flat != list(range(len(groups))):
            raise ValueError(
                f"expected stages to use every group index 0..{len(groups) - 1} once, got {self.pass_schedule}"
            )
        for s in self.pass_schedule:
            dofs = [d for i in s for d in groups[i].indices]
            if len(dofs) != len(set(dofs)):
                raise ValueError(f"expected the groups of stage {s} to have disjoint DOFs")

    @property
    def pass_schedule(self) -> tuple[tuple[int, ...], ...]:
        """The stages of one pass: one group each (sequential) or the parallel stages."""
        if self.mode == "sequential":
            return tuple((i,) for i in range(len(self.groups)))
        return self.stages

    @property
    def schedule(self) -> tuple[tuple[int, ...], ...]:
        """The stages actually run a frame: ``pass_schedule`` repeated ``passes`` times."""
        return self.pass_schedule * int(self.passes)

    @property
    def iterations(self) -> int:
        """PSO iterations per swarm (60 for the defaults)."""
        return len(inertia_weights(float(self.inertia_a), float(self.inertia_c), float(self.w_min)))

    @property
    def budget(self) -> int:
        """Cost evaluations per frame: ``particles * iterations * len(groups) * passes`` (7200)."""
        return self.particles * self.iterations * len(self.groups) * int(self.passes)

    def init(self, mean: Tensor, bounds: Bounds, generator: torch.Generator,
             spread: Tensor | None = None, previous: Any = None) -> HPSOState:
        """The start of a frame: best = ``mean`` clamped into the bounds; nothing sampled yet.

        Args:
            mean: [D] the previous frame's best pose.
            bounds: D-dimensional limits (moved onto the mean's device/dtype).
            generator: on the mean's device (unused here; each stage samples its swarms).
            spread: [D] (or a scalar) std of each swarm's initial Gaussian around the current
                best; None: the config's ``spread``.
            previous: ignored (see the class docstring); None or an :class:`HPSOState`.
        """
        bounds = check_inputs(mean, bounds, generator)
        d = mean.shape[0]
        check_previous(previous, HPSOState, d)
        top = max(max(g.indices) for g in self.groups)
        if top >= d:
            raise ValueError(f"expected group indices < D = {d}, got {top}")
        best = bounds.clamp(mean)
        return HPSOState(
            best=best,
            best_cost=torch.full((), math.inf, dtype=mean.dtype, device=mean.device),
            spread=resolve_std(self.spread if spread is None else spread, mean, "spread"),
            bounds=bounds,
            particles=best[None],
            stage=0,
            evaluations=0,
        )

    def _stage(self, stage: tuple[int, ...], best: Tensor, spread: Tensor, bounds: Bounds, cost: CostFn,
               generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor]:
        """One hierarchy stage for H poses at once: H x S swarms, one cost call per iteration.

        Args:
            stage: indices into ``groups`` (S of them) searched together.
            best: [H, D] the current best of each hypothesis.
        Returns:
            ``(new_best [H, D], swarm_cost [H, S], positions [H * S, N, D])``.
        """
        h, d = best.shape
        s, n = len(stage), self.particles
        owner = torch.full((d,), -1, dtype=torch.long)
        for k, g in enumerate(stage):
            owner[list(self.groups[g].indices)] = k
        owner = owner.to(best.device)
        mask = owner[None] == torch.arange(s, device=best.device)[:, None]  # [S, D]
        mask = mask.repeat(h, 1)                                             # [H * S, D]
        base = best[:, None, :].expand(h, s, d).reshape(h * s, d)
        x = sample_swarm(base, spread, mask, n, bounds, generator)  # [H * S, N, D]
        v = torch.zeros_like(x)
        pb = x
        pc = torch.full((h * s, n), math.inf, dtype=best.dtype, device=best.device)
        mask3 = mask[:, None, :]
        v_max = bounds.width
        c1, c2 = self.c1, self.c2
        for w in inertia_weights(float(self.inertia_a), float(self.inertia_c), float(self.w_min)):
            x, v, pb, pc, swarm_best, swarm_cost = swarm_iteration(
                cost, x, v, pb, pc, w, c1, c2, bounds, v_max, mask3, generator
            )
        owned = owner >= 0
        swarm_best = swarm_best.reshape(h, s, d)
        merged = swarm_best.gather(1, owner.clamp(min=0)[None, None].expand(h, 1, d)).squeeze(1)
        new_best = torch.where(owned, merged, best)
        return new_best, swarm_cost.reshape(h, s), x

    def step(self, state: HPSOState, cost: CostFn, generator: torch.Generator) -> HPSOState:
        """One hierarchy stage: its S swarms run all iterations, one cost call of S * N rows each."""
        if self.done(state):
            raise RuntimeError(f"the hierarchy has done its {len(self.schedule)} stages")
        stage = self.schedule[state.stage]
        best, d, s = state.best, state.best.shape[0], len(stage)
        new_best, swarm_cost, x = self._stage(stage, best[None], state.spread, state.bounds, cost, generator)
        best_cost = swarm_cost[0, 0] if s == 1 else torch.full_like(swarm_cost[0, 0], math.nan)
        return HPSOState(
            best=new_best[0],
            best_cost=best_cost,
            spread=state.spread,
            bounds=state.bounds,
            particles=x.reshape(-1, d),
            stage=state.stage + 1,
            evaluations=state.evaluations + s * self.particles * self.iterations,
        )

    def run_many(self, cost: CostFn, means: Tensor, bounds: Bounds, generator: torch.Generator,
                 spread: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """H independent searches at once (multi-start): every stage runs the H hypotheses'
        swarms together, so each PSO iteration is ONE cost call of H * S * N rows instead of H
        small ones. Each hypothesis gets this optimiser's full budget.

        Args:
            cost: ``[M, D] -> [M]``.
            means: [H, D] the poses to search around (one search each).
            bounds: D-dimensional limits shared by all hypotheses.
            generator: on the means' device.
            spread: [D] std of each swarm's initial Gaussian (see ``init``), or None.
        Returns:
            ``(best [H, D], cost [H])``: each search's estimate and its cost (one extra cost
            call of H rows).
        """
        if means.dim() != 2 or means.shape[0] < 1:
            raise ValueError(f"expected means [H, D] with H >= 1, got {tuple(means.shape)}")
        check_finite_start(means, "means")
        state = self.init(means[0], bounds, generator, spread=spread)
        best = state.bounds.clamp(means)
        for stage in self.schedule:
            best, _, _ = self._stage(stage, best, state.spread, state.bounds, cost, generator)
        return best, evaluate(cost, best)

    def done(self, state: HPSOState) -> bool:
        return state.stage >= len(self.schedule)

    def estimate(self, state: HPSOState) -> Tensor:
        """[D] the current best pose."""
        return state.best
