"""Search algorithms: PSO, hierarchical PSO, particle filter, annealed particle filter, and a
gradient polish (:class:`Descent`) for differentiable costs.

Each optimiser is a frozen config with pure state transitions (``init``, ``step``, ``done``,
``estimate``, ``run``; see :mod:`torchtrack.optim.base`); the cost ``[N, D] -> [N]`` (lower is
better) and a ``torch.Generator`` are passed in. Pick one by name with :func:`make_optimiser`.

The library knows nothing of the body: dimensions come from the data, and HPSO's hierarchy
(``groups``) and the spreads are the caller's (:func:`torchtrack.track.make_optimiser` supplies
the 31-DOF body's). Tracking loop (PF/APF carry their particle cloud through ``previous``;
PSO/HPSO re-sample their swarms around ``mean`` and ignore it):

>>> import torch
>>> from torchtrack.optim import Bounds, make_optimiser
>>> groups = [("first", range(0, 3)), ("rest", range(3, 6))]      # a 6-D problem in two steps
>>> opt = make_optimiser("hpso", particles=4, inertia_c=5, groups=groups)
>>> bounds = Bounds(torch.full((6,), -3.0), torch.full((6,), 3.0))
>>> cost = lambda x: x.square().sum(-1)          # [N, 6] -> [N], lower is better
>>> g = torch.Generator().manual_seed(0)
>>> pose, state = torch.full((6,), 0.5), None
>>> for frame in range(2):
...     pose, state = opt.run(cost, pose, bounds, g, spread=0.1, previous=state)
>>> pose.shape, state.evaluations == opt.budget == 2 * 5 * 4
(torch.Size([6]), True)
"""
from torchtrack.optim.apf import APF, APFState, annealing_beta
from torchtrack.optim.base import CostFn, Optimiser
from torchtrack.optim.bounds import Bounds
from torchtrack.optim.descent import Descent, pose_scale
from torchtrack.optim.hpso import HPSO, HPSO_PAPER, HPSO_TRACKING, HPSOState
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
    "APF", "APFState", "Bounds", "CostFn", "Descent", "HPSO", "HPSO_PAPER", "HPSO_TRACKING", "HPSOState", "OPTIMISERS",
    "Optimiser", "PF", "PFState", "PSO", "PSOState", "annealing_beta", "boltzmann_weights",
    "diffuse", "global_best", "inertia_weights", "make_optimiser",
    "multinomial_resample", "optimiser_fields", "pose_scale", "resample", "survival_rate",
    "systematic_resample", "update_personal_best", "update_position", "update_velocity",
]
