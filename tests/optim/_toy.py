"""Shared helpers of the optimiser tests: a counting cost wrapper and a shifted sphere."""
from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from torchtrack.optim import Bounds
from torchtrack.track.optimisers import body_spread

#: The body's spread (0.1 rad / 100 mm): the scale of :func:`sphere_problem`.
SPREAD = body_spread()


@dataclass
class CountingCost:
    """Wraps a cost, counting calls and rows and checking every row against ``bounds``."""

    cost: object
    bounds: Bounds | None = None
    calls: int = 0
    rows: int = 0
    row_counts: list = field(default_factory=list)
    batches: list = field(default_factory=list)
    out_of_bounds: int = 0
    keep: bool = False

    def __call__(self, x: Tensor) -> Tensor:
        assert x.ndim == 2
        self.calls += 1
        self.rows += x.shape[0]
        self.row_counts.append(x.shape[0])
        if self.keep:
            self.batches.append(x.clone())
        if self.bounds is not None:
            self.out_of_bounds += int((~self.bounds.contains(x)).sum())
        return self.cost(x)


def sphere_problem(device, dtype, seed: int = 1):
    """A shifted, scaled sphere in 31-D: ``(mean, bounds, cost, scale)``.

    The optimum lies about one default spread per DOF away from ``mean``; costs are in units of
    the default spread (0.1 rad / 100 mm), so every DOF counts alike.
    """
    scale = torch.tensor(SPREAD, dtype=dtype, device=device)
    mean = torch.zeros(31, dtype=dtype, device=device)
    mean[3:6] = torch.tensor([100.0, -50.0, 900.0], dtype=dtype, device=device)
    bounds = Bounds(mean - 4 * scale, mean + 4 * scale)
    z = torch.randn(31, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    target = mean + scale * z.clamp(-3, 3).to(device=device, dtype=dtype)

    def cost(x: Tensor) -> Tensor:
        return ((x - target) / scale).square().sum(-1)

    return mean, bounds, cost, scale
