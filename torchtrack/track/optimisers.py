"""The tracker's optimisers by name: :mod:`torchtrack.optim`'s searches with the body's defaults.

``make_optimiser("hpso")`` is what ``python -m torchtrack.run --algo hpso`` tracks with: the
body's hierarchy (:data:`~torchtrack.body.HPSO_GROUPS`, :data:`~torchtrack.body.HPSO_PARALLEL_STAGES`
in parallel mode) and the schedule :data:`~torchtrack.optim.hpso.HPSO_TRACKING` unless ``passes``
or ``inertia_c`` is given (``make_optimiser("hpso", **HPSO_PAPER)``: the paper's single pass of
60 iterations). Every search gets the body's spread where ``config`` gives none
(:func:`body_spread`: 0.1 rad per angle, 100 mm per translation): PSO and HPSO as their
``spread``, the filters as their ``noise_std``.
"""
from __future__ import annotations

from typing import Any

import torch

from torchtrack.body.dofs import HPSO_GROUPS, HPSO_PARALLEL_STAGES
from torchtrack.optim import make_optimiser as make_search
from torchtrack.optim.base import Optimiser
from torchtrack.optim.hpso import HPSO, HPSO_PAPER, HPSO_TRACKING

from .costs import pose_spread_of

__all__ = ["HPSO_PAPER", "HPSO_TRACKING", "body_hpso", "body_spread", "make_optimiser", "optimiser_defaults"]


def optimiser_defaults(name: str, config: dict | None = None) -> dict:
    """The YAML-level settings ``name`` runs with: ``config`` plus, for ``hpso``,
    :data:`HPSO_TRACKING`'s schedule where ``config`` sets neither ``passes`` nor ``inertia_c``."""
    config = dict(config or {})
    if str(name).lower() == "hpso" and not {"passes", "inertia_c"} & set(config):
        config = {**HPSO_TRACKING, **config}
    return config


def make_optimiser(name: str, **config: Any) -> Optimiser:
    """The optimiser ``name`` (``pso``, ``hpso``, ``pf``, ``apf``) for the 31-DOF body, with
    ``config`` over the tracker's defaults (see the module docstring); raises as
    :func:`torchtrack.optim.make_optimiser`."""
    key = str(name).lower()
    config = optimiser_defaults(key, config)
    if key == "hpso":
        config = _body_hierarchy(config)
    std_field = {"pso": "spread", "hpso": "spread", "pf": "noise_std", "apf": "noise_std"}.get(key)
    if std_field is not None and config.get(std_field) is None:
        config[std_field] = body_spread()
    return make_search(key, **config)


def body_hpso(**config: Any) -> HPSO:
    """An :class:`~torchtrack.optim.HPSO` over the body's hierarchy with ``config`` (HPSO's own
    defaults otherwise: the paper's single pass of 60 iterations)."""
    config = _body_hierarchy(config)
    if config.get("spread") is None:
        config["spread"] = body_spread()
    return HPSO(**config)


def body_spread(angle_rad: float = 0.1, mm: float = 100.0) -> tuple[float, ...]:
    """The 31-DOF body's search std: ``angle_rad`` on every angle, ``mm`` on the root translation
    (the defaults: 0.1 rad and 100 mm, a covariance of 0.01 in rad and m; the tracker's
    ``spread_angle_rad`` and ``spread_mm``)."""
    return tuple(pose_spread_of(angle_rad, mm, torch.empty(0, dtype=torch.float64)).tolist())


def _body_hierarchy(config: dict) -> dict:
    """``config`` with the body's groups, and its parallel stages where those groups run in
    parallel mode without stages of their own."""
    config = {"groups": HPSO_GROUPS, **config}
    if config.get("mode") == "parallel" and config.get("stages") is None and tuple(config["groups"]) == HPSO_GROUPS:
        config["stages"] = HPSO_PARALLEL_STAGES
    return config
