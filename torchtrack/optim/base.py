"""What every optimiser shares: the interface, input checks, std fields, the run loop.

Every optimiser is a frozen config dataclass whose methods are pure state transitions:

* ``init(mean [D], bounds, generator, spread=None, previous=None) -> State``
* ``step(state, cost, generator) -> State`` (one iteration / hierarchy step / frame / layer)
* ``done(state) -> bool`` and ``estimate(state) -> [D]``
* ``budget``: the cost evaluations (rows passed to ``cost``) one frame spends;
  ``state.evaluations`` counts them and equals ``budget`` once ``done(state)``.
* ``run(cost, mean, bounds, generator, ...) -> (estimate [D], final state)``: the loop.

``cost`` is a callable ``[N, D] -> [N]``, lower is better; it is passed to ``step`` and never
stored. A non-finite cost (NaN, +-inf) or a particle with a non-finite DOF counts as +inf: it
never wins (:func:`evaluate`); a non-finite start (``mean``) is an error (:func:`check_inputs`). Randomness comes only from the explicit ``torch.Generator``, which must live on the
pose's device (``torch.Generator(device=mean.device)``): the same seed gives bitwise the same
result. States are frozen dataclasses of tensors; every state has ``particles`` [N, D] (the
particle set it holds now, always inside the bounds) and ``evaluations`` (an int).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import torch
from torch import Tensor

from torchtrack.optim.bounds import Bounds

#: ``cost(particles [N, D]) -> [N]``, lower is better.
CostFn = Callable[[Tensor], Tensor]

def resolve_std(value: Tensor | Sequence[float] | float | None, like: Tensor, name: str) -> Tensor:
    """A std given as a scalar or [D] -> [D] on ``like``'s device/dtype.

    The search knows no scale of its own (which DOFs are angles, which are millimetres is the
    caller's knowledge): None is an error naming ``name``; :func:`torchtrack.track.make_optimiser`
    gives the body's spread.

    Args:
        value: a float, a sequence of D floats or a tensor [D].
        like: [D] the pose whose device, dtype and D the result takes.
        name: the argument's name, for error messages.
    """
    d = like.shape[-1]
    if value is None:
        raise ValueError(f"expected {name} [{d}] or a scalar, got None: the search has no default scale "
                         f"(torchtrack.track.make_optimiser gives the body's)")
    std = torch.as_tensor(value, dtype=like.dtype, device=like.device)
    if std.ndim == 0:
        std = std.expand(d).clone()
    if std.shape != (d,):
        raise ValueError(f"expected {name} [{d}] or a scalar, got {list(std.shape)}")
    if not bool(torch.isfinite(std).all()) or bool((std < 0).any()):
        raise ValueError(f"expected {name} finite and >= 0, got {std.tolist()}")
    return std


def check_inputs(mean: Tensor, bounds: Bounds, generator: torch.Generator) -> Bounds:
    """Validates ``init``'s common arguments; returns the bounds on the mean's device/dtype.

    Args:
        mean: [D] floating pose.
        bounds: D-dimensional :class:`Bounds`.
        generator: a ``torch.Generator`` on the mean's device.
    """
    if not isinstance(mean, Tensor) or mean.ndim != 1 or not mean.is_floating_point():
        got = list(mean.shape) if isinstance(mean, Tensor) else type(mean).__name__
        raise ValueError(f"expected mean: floating Tensor [D], got {got}")
    if not isinstance(bounds, Bounds):
        raise TypeError(f"expected bounds: Bounds, got {type(bounds).__name__}")
    if bounds.dim != mean.shape[0]:
        raise ValueError(f"expected bounds of D = {mean.shape[0]} (the mean's), got D = {bounds.dim}")
    check_finite_start(mean)
    check_generator(generator, mean.device)
    return bounds.like(mean)


def check_finite_start(mean: Tensor, name: str = "mean") -> None:
    """Raises unless every DOF of ``mean`` [..., D] (a search's start) is finite."""
    bad = ~torch.isfinite(mean)
    if bool(bad.any()):
        idx = sorted(set(bad.reshape(-1, mean.shape[-1]).any(0).nonzero().flatten().tolist()))
        raise ValueError(f"expected a finite {name} (the pose to search around), got NaN or inf at "
                         f"DOF indices {idx}")


def check_generator(generator: torch.Generator, device: torch.device) -> None:
    """Raises unless ``generator`` is a ``torch.Generator`` on ``device``'s type."""
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"expected generator: torch.Generator, got {type(generator).__name__}")
    if generator.device.type != device.type:
        raise ValueError(
            f"expected a generator on the particles' device ({device.type}), got one on "
            f"{generator.device.type}: use torch.Generator(device=mean.device)"
        )


def check_previous(previous: Any, state_type: type, num_dofs: int) -> None:
    """Raises unless ``previous`` is None or a ``state_type`` of D = ``num_dofs``."""
    if previous is None:
        return
    if not isinstance(previous, state_type):
        raise TypeError(f"expected previous: {state_type.__name__} or None, got {type(previous).__name__}")
    if previous.particles.shape[-1] != num_dofs:
        raise ValueError(
            f"expected previous particles [N, {num_dofs}], got {list(previous.particles.shape)}"
        )


def evaluate(cost: CostFn, particles: Tensor) -> Tensor:
    """``cost(particles [N, D]) -> [N]`` with the result's shape checked; a non-finite value
    (NaN, +-inf) and the value of a particle with a non-finite DOF become +inf (never the best)."""
    values = cost(particles)
    if not isinstance(values, Tensor) or values.shape != particles.shape[:1]:
        got = list(values.shape) if isinstance(values, Tensor) else type(values).__name__
        raise ValueError(
            f"expected cost values [{particles.shape[0]}] for particles {list(particles.shape)}, got {got}"
        )
    inf = math.inf
    if _guards_particles(cost):        # gives +inf to rows with a non-finite DOF itself
        return values.nan_to_num(nan=inf, neginf=inf)
    # values + 0 * (row sums): NaN where a DOF is NaN or inf; then NaN and -inf -> +inf (3 cheap
    # operations: this runs hundreds of times a frame on batches of 10)
    return torch.add(values, particles.sum(dim=-1), alpha=0).nan_to_num_(nan=inf, neginf=inf)


def _guards_particles(cost) -> bool:
    """Whether ``cost`` (or the cost it wraps, as ``.cost``) declares ``guards_non_finite``: it
    costs a particle with a non-finite DOF +inf itself (as :class:`~torchtrack.likelihood.PoseCost`)."""
    return bool(getattr(cost, "guards_non_finite", False)
                or getattr(getattr(cost, "cost", None), "guards_non_finite", False))


def check_positive_int(name: str, value: Any, minimum: int = 1) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"expected {name}: int >= {minimum}, got {value!r}")


def check_choice(name: str, value: Any, choices: Sequence[str]) -> None:
    if value not in choices:
        raise ValueError(f"expected {name} one of {list(choices)}, got {value!r}")


def as_std_field(value: Any) -> float | tuple[float, ...] | None:
    """Normalises a config std field (None, a float or D floats) to a hashable value."""
    if value is None:
        return None
    if isinstance(value, Tensor):
        value = value.tolist()
    if isinstance(value, (int, float)):
        if not value >= 0:
            raise ValueError(f"expected a std >= 0, got {value!r}")
        return float(value)
    out = tuple(float(v) for v in value)
    if any(not v >= 0 for v in out):
        raise ValueError(f"expected every std >= 0, got {out}")
    return out


@runtime_checkable
class Optimiser(Protocol):
    """The interface every optimiser of :mod:`torchtrack.optim` implements."""

    @property
    def budget(self) -> int: ...

    def init(self, mean: Tensor, bounds: Bounds, generator: torch.Generator,
             spread: Tensor | None = None, previous: Any = None) -> Any: ...

    def step(self, state: Any, cost: CostFn, generator: torch.Generator) -> Any: ...

    def done(self, state: Any) -> bool: ...

    def estimate(self, state: Any) -> Tensor: ...

    def run(self, cost: CostFn, mean: Tensor, bounds: Bounds, generator: torch.Generator,
            spread: Tensor | None = None, previous: Any = None) -> tuple[Tensor, Any]: ...


class RunLoop:
    """Mixin giving an optimiser config its ``run`` loop (init, step until done, estimate)."""

    def run(self, cost: CostFn, mean: Tensor, bounds: Bounds, generator: torch.Generator,
            spread: Tensor | None = None, previous: Any = None) -> tuple[Tensor, Any]:
        """One frame's search.

        Args:
            cost: ``[N, D] -> [N]``, lower is better.
            mean: [D] the pose to search around (the previous frame's best).
            bounds: the D-dimensional search limits.
            generator: the randomness, on the mean's device.
            spread: [D] std of the initial Gaussian (see ``init``), or None.
            previous: the previous frame's final state (particle filters carry their cloud).

        Returns:
            ``(estimate [D], final state)``.
        """
        state = self.init(mean, bounds, generator, spread=spread, previous=previous)
        while not self.done(state):
            state = self.step(state, cost, generator)
        return self.estimate(state), state
