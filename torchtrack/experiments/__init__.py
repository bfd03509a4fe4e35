"""The paper's experiments in one command: ``python -m torchtrack.experiments paper [--quick]``.

Tables 3-5 and Figure 3 of John, Ivekovic & Trucco (2009) measured on the synthetic benchmark
(or given sequences), plus the recovery and automatic-initialisation experiments the paper only
describes. Every single run is its own cached run folder; see :mod:`torchtrack.experiments.paper`.
"""
from .paper import run_paper
from .specs import QUICK, PaperConfig, RunSpec, budget, plan_runs

__all__ = ["run_paper", "PaperConfig", "QUICK", "RunSpec", "budget", "plan_runs"]
