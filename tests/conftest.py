"""Shared fixtures: devices, dtypes and the third-party data folder.

`device` runs a test on the CPU always and on CUDA where present; where CUDA is absent the
CUDA case is *skipped* (reported as such), never silently passed on the CPU.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from shared_data import ROOT, SHARED_DATA, shared_path  # noqa: F401  (re-exported)


def _cuda_param():
    return pytest.param(
        "cuda",
        marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available"),
    )


@pytest.fixture(params=["cpu", _cuda_param()])
def device(request) -> torch.device:
    """Each device the test should run on (cpu; cuda where present, else skipped)."""
    return torch.device(request.param)


@pytest.fixture(params=[torch.float32, torch.float64], ids=["float32", "float64"])
def dtype(request) -> torch.dtype:
    """Both floating dtypes the library supports."""
    return request.param




@pytest.fixture
def golden() -> Path:
    """The framework's test vectors (../shared/data/golden)."""
    return shared_path("golden")
