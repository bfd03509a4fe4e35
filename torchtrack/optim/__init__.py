"""Search algorithms: PSO, hierarchical PSO, particle filter, annealed particle filter, and a
gradient polish (:class:`Descent`) for differentiable costs.

Each optimiser is a frozen config with pure state transitions (``init``, ``step``, ``done``,
``estimate``, ``run``; see :mod:`torchtrack.optim.base`); the cost ``[N, D] -> [N]`` (lower is
better) and a ``torch.Generator`` are passed in. Pick one by name with :func:`make_optimiser`.

Tracking loop (PF/APF carry their particle cloud through ``previous``; PSO/HPSO re-sample
their swarms around ``mean`` and ignore it):

>>> import torch
>>> from torchtrack.optim import Bounds, make_optimiser
>>> opt = make_optimiser("hpso", particles=4, inertia_c=5)
>>> bounds = Bounds(torch.full((31,), -3.0), torch.full((31,), 3.0))
>>> cost = lambda x: x.square().sum(-1)          # [N, 31] -> [N], lower is better
>>> g = torch.Generator().manual_seed(0)
>>> pose, state = torch.full((31,), 0.5), None
>>> for frame in range(2):
...     pose, state = opt.run(cost, pose, bounds, g, previous=state)
>>> pose.shape, state.evaluations == opt.budget == 12 * 5 * 4
(torch.Size([31]), True)
"""
from torchtrack.optim.apf import APF, APFState, annealing_beta
from torchtrack.optim.base import CostFn, Optimiser, default_spread
from torchtrack.optim.bounds import Bounds
from torchtrack.optim.descent import Descent, pose_scale
from torchtrack.optim.hpso import HPSO, HPSO_TRACKING, PARALLEL_STAGES, HPSOState
from torchtrack.optim.particles import (
    boltzmann_weights,
    diffuse,
    multinomial_resample,
    resample,
    survival_rate,
    systematic_resample,
)
from torchtrack.optim.pf import PF, PFState
from torchtrack.optim.pso import (
    PSO,
    PSOState,
    global_best,
    inertia_weights,
    update_personal_best,
    update_position,
    update_velocity,
)
from torchtrack.optim.registry import OPTIMISERS, make_optimiser, optimiser_fields

__all__ = [
    "APF", "APFState", "Bounds", "CostFn", "Descent", "HPSO", "HPSO_TRACKING", "HPSOState", "OPTIMISERS", "Optimiser",
    "PARALLEL_STAGES", "PF", "PFState", "PSO", "PSOState", "annealing_beta", "boltzmann_weights",
    "default_spread", "diffuse", "global_best", "inertia_weights", "make_optimiser",
    "multinomial_resample", "optimiser_fields", "pose_scale", "resample", "survival_rate",
    "systematic_resample", "update_personal_best", "update_position", "update_velocity",
]
