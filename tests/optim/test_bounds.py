"""Bounds: validation, clamp, width, device/dtype moves."""
from __future__ import annotations

import math

import pytest
import torch

from torchtrack.optim import Bounds


def test_clamp_width_contains(device, dtype):
    b = Bounds(torch.tensor([0.0, -1.0], device=device, dtype=dtype),
               torch.tensor([1.0, 3.0], device=device, dtype=dtype))
    assert b.dim == 2 and b.dtype == dtype
    assert torch.equal(b.width, torch.tensor([1.0, 4.0], device=device, dtype=dtype))
    x = torch.tensor([[2.0, -5.0], [0.5, 0.5]], device=device, dtype=dtype)
    assert torch.equal(b.clamp(x), torch.tensor([[1.0, -1.0], [0.5, 0.5]], device=device, dtype=dtype))
    assert b.contains(x).tolist() == [False, True]
    assert b.contains(b.clamp(x)).all()


def test_infinite_limits_are_allowed():
    b = Bounds(torch.tensor([-math.inf, 0.0]), torch.tensor([math.inf, 0.0]))
    assert math.isinf(float(b.width[0])) and float(b.width[1]) == 0.0
    assert torch.equal(b.clamp(torch.tensor([1e30, 5.0])), torch.tensor([1e30, 0.0]))


def test_to_and_like():
    b = Bounds(torch.zeros(3), torch.ones(3))
    assert b.like(torch.zeros(3)) is b
    d = b.like(torch.zeros(3, dtype=torch.float64))
    assert d.dtype == torch.float64 and torch.equal(d.upper, torch.ones(3, dtype=torch.float64))
    assert b.to(dtype=torch.float32) is b


@pytest.mark.parametrize("lower,upper,match", [
    (torch.zeros(3), torch.ones(4), "one shape"),
    (torch.zeros(2, 3), torch.ones(2, 3), "one shape"),
    (torch.zeros(3, dtype=torch.long), torch.ones(3, dtype=torch.long), "floating"),
    (torch.zeros(3), torch.ones(3, dtype=torch.float64), "floating"),
    (torch.tensor([0.0, math.nan]), torch.ones(2), "NaN"),
    (torch.tensor([0.0, 2.0, 3.0]), torch.ones(3), r"indices \[1, 2\]"),
])
def test_bad_bounds(lower, upper, match):
    with pytest.raises(ValueError, match=match):
        Bounds(lower, upper)
    with pytest.raises(TypeError):
        Bounds([0.0], [1.0])
