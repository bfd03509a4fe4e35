"""Optimiser tests run single-threaded: their tensors are tiny ([10, 31] swarms), where
intra-op thread fork/join only adds latency (badly so on a shared, loaded machine)."""
from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
