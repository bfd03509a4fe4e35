"""Gradient descent on a differentiable cost: a local polish for a few hypotheses.

The swarms and filters of this package only read cost values. Where the cost is smooth (the
likelihood with ``lookup="bilinear"``, see :class:`~torchtrack.likelihood.PoseCost`), a few
hundred steps of projected Adam from a hypothesis reach the bottom of its basin, including the
coupled directions (pelvis height against knee bend, say) that a search over one DOF group at
a time crosses only slowly.

>>> import torch
>>> from torchtrack.optim import Bounds, Descent
>>> cost = lambda x: (x - 0.3).square().sum(-1)               # [K, D] -> [K], differentiable
>>> bounds = Bounds(torch.full((2,), -1.0), torch.full((2,), 1.0))
>>> x, c = Descent(steps=300, lr=0.05).run(cost, torch.zeros(4, 2), bounds)
>>> bool((x - 0.3).abs().max() < 1e-3), c.shape
(True, torch.Size([4]))
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torchtrack.optim.base import CostFn
from torchtrack.optim.bounds import Bounds


def pose_scale(like: Tensor) -> Tensor:
    """[31] step units of a framework-order pose: 1 rad for angles, 100 mm for the translation."""
    scale = torch.ones(like.shape[-1], dtype=like.dtype, device=like.device)
    scale[3:6] = 100.0
    return scale


@dataclass(frozen=True)
class Descent:
    """Projected Adam on each of K hypotheses at once (deterministic: no generator).

    The cost of K hypotheses is one call ``cost(x [K, D]) -> [K]``; each row's gradient only
    depends on that row (costs are per hypothesis), so the rows descend independently. Steps
    are taken in scaled units ``x / scale`` (default :func:`pose_scale` for D = 31, else 1),
    the learning rate decays along a half cosine from ``lr`` to ``lr * final_lr``, positions
    are clamped into the bounds after every step, and non-finite gradients count as 0. The
    best iterate of each row (by the cost it was given) is returned.

    Args:
        steps: gradient steps (cost calls with a backward pass).
        lr: first step size in scaled units (0.01: 0.01 rad and 1 mm for a pose).
        final_lr: last step size as a share of ``lr``.
        betas: Adam's moment decays.
        patience, tolerance: stop early once no row's best cost fell by more than ``tolerance``
            over the last ``patience`` steps (0: always all ``steps``). The schedule stays that
            of ``steps``; the steps not taken are the small late ones.
    """

    steps: int = 200
    lr: float = 0.01
    final_lr: float = 0.1
    betas: tuple[float, float] = (0.9, 0.999)
    patience: int = 0
    tolerance: float = 1e-4

    def __post_init__(self):
        if int(self.patience) < 0 or not self.tolerance >= 0:
            raise ValueError(f"Descent: expected patience >= 0 and tolerance >= 0, got "
                             f"patience={self.patience}, tolerance={self.tolerance}")
        if int(self.steps) < 1 or not self.lr > 0 or not 0 < self.final_lr <= 1:
            raise ValueError(f"Descent: expected steps >= 1, lr > 0 and 0 < final_lr <= 1, got "
                             f"steps={self.steps}, lr={self.lr}, final_lr={self.final_lr}")

    @property
    def budget(self) -> int:
        """Cost evaluations (each with a gradient) per hypothesis."""
        return int(self.steps) + 1

    def run(self, cost: CostFn, x: Tensor, bounds: Bounds, scale: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Descend from ``x`` [K, D]; returns (best [K, D], their costs [K]), detached."""
        if x.dim() != 2:
            raise ValueError(f"Descent.run: expected hypotheses [K, D], got {list(x.shape)}")
        bounds = bounds.like(x)
        if scale is None:
            scale = pose_scale(x) if x.shape[1] == 31 else torch.ones_like(x[0])
        lo, hi = bounds.lower / scale, bounds.upper / scale
        z = (bounds.clamp(x.detach()) / scale).clone()
        m, v = torch.zeros_like(z), torch.zeros_like(z)
        b1, b2 = self.betas
        best, best_cost = z.clone(), torch.full_like(z[:, 0], math.inf)
        steps, patience = int(self.steps), int(self.patience)
        trail = []                                   # the best costs of the last `patience` steps
        for k in range(steps + 1):
            zk = z.detach().requires_grad_(True)
            with torch.enable_grad():
                c = cost(zk * scale)
                grad, = torch.autograd.grad(c.sum(), zk)
            c = c.detach()
            c = torch.where(torch.isfinite(c), c, torch.full_like(c, math.inf))   # never the best
            better = c < best_cost
            best = torch.where(better[:, None], z, best)
            best_cost = torch.where(better, c, best_cost)
            if k == steps:
                break
            if patience:
                trail.append(best_cost.clone())
                if len(trail) > patience:
                    if not bool(((trail.pop(0) - best_cost) > self.tolerance).any()):
                        break
            grad = torch.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)
            m.mul_(b1).add_(grad, alpha=1 - b1)
            v.mul_(b2).addcmul_(grad, grad, value=1 - b2)
            rate = self.lr * (self.final_lr + (1 - self.final_lr) * 0.5 * (1 + math.cos(math.pi * k / steps)))
            step = rate * (m / (1 - b1 ** (k + 1))) / ((v / (1 - b2 ** (k + 1))).sqrt() + 1e-8)
            z = torch.minimum(torch.maximum(z - step, lo), hi)
        return best * scale, best_cost
