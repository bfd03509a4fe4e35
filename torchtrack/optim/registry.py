"""Optimisers by name: ``make_optimiser("hpso", particles=10, mode="parallel")``."""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from torchtrack.optim.apf import APF
from torchtrack.optim.base import Optimiser
from torchtrack.optim.hpso import HPSO
from torchtrack.optim.pf import PF
from torchtrack.optim.pso import PSO

#: name -> optimiser config class (read-only).
OPTIMISERS: Mapping[str, type] = MappingProxyType({"pso": PSO, "hpso": HPSO, "pf": PF, "apf": APF})


def optimiser_fields(name: str) -> tuple[str, ...]:
    """The config fields the optimiser ``name`` accepts."""
    return tuple(f.name for f in dataclasses.fields(_lookup(name)))


def make_optimiser(name: str, **config: Any) -> Optimiser:
    """The optimiser ``name`` (``pso``, ``hpso``, ``pf``, ``apf``; case-insensitive) with ``config``.

    Raises:
        KeyError: unknown name (the message lists the valid ones).
        TypeError: unknown config keys (the message lists the valid fields).
    """
    cls = _lookup(name)
    valid = optimiser_fields(name)
    unknown = sorted(set(config) - set(valid))
    if unknown:
        raise TypeError(f"unknown {name} config field(s) {unknown}; valid fields: {list(valid)}")
    return cls(**config)


def _lookup(name: str) -> type:
    key = name.lower() if isinstance(name, str) else name
    if key not in OPTIMISERS:
        raise KeyError(f"unknown optimiser {name!r}; valid names: {sorted(OPTIMISERS)}")
    return OPTIMISERS[key]
