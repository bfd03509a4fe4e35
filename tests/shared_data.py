"""Paths of the third-party data in ../shared/data, for tests (skip where absent)."""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def shared_path(*parts: str) -> Path:
    """Path into ../shared/data; skips the calling test with a clear reason where absent."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"third-party data not found at {path} (a fresh clone has no ../shared)")
    return path
