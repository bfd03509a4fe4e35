"""The benchmark layer: the synthetic benchmark and the paper's experiments.

Nothing in the library below imports this package; only the command-line faces
(``python -m torchtrack.run`` for its demo, ``python -m torchtrack.synth``) and the tests do.

- :mod:`torchtrack.experiments.mocap`: the `Motion` type, mocap readers and built-in motions.
- :mod:`torchtrack.experiments.synthetic`: mocap drawn by calibrated cameras into a sequence
  folder with exact 3D ground truth (``python -m torchtrack.synth``).
- The paper's experiments in one command, ``python -m torchtrack.experiments paper [--quick]``:
  Tables 3-5 and Figure 3 of John, Ivekovic & Trucco (2009) measured on the synthetic benchmark
  (or given sequences), plus the recovery and automatic-initialisation experiments the paper
  only describes. Every single run is its own cached run folder; see
  :mod:`torchtrack.experiments.paper`.

The experiment names below load on first use, so ``torchtrack.experiments.mocap`` and
``torchtrack.experiments.synthetic`` import without the sweep's machinery.
"""
from __future__ import annotations

import importlib

__all__ = ["run_paper", "PaperConfig", "QUICK", "RunSpec", "budget", "plan_runs"]

_HOMES = {"run_paper": ".paper", "PaperConfig": ".specs", "QUICK": ".specs", "RunSpec": ".specs",
          "budget": ".specs", "plan_runs": ".specs"}


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(importlib.import_module(_HOMES[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
