"""Shared fixtures: devices, dtypes and the third-party data folder.

`device` runs a test on the CPU always and on CUDA where present; where CUDA is absent the
CUDA case is *skipped* (reported as such), never silently passed on the CPU.
"""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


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


def shared_path(*parts: str) -> Path:
    """Path into ../shared/data; skips the calling test with a clear reason where absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"third-party data not found at {path} (a fresh clone has no ../shared)")
    return path


@pytest.fixture
def golden() -> Path:
    """The framework's test vectors (../shared/data/golden)."""
    return shared_path("golden")
