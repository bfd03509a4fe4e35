"""joint_error and JointError against a plain numpy reference."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from torchtrack.eval import JointError, joint_error


def reference_errors(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Loop version: per frame, mean over joints of the 3D distance."""
    out = np.zeros(len(pred))
    for t in range(len(pred)):
        total = 0.0
        for j in range(15):
            total += float(np.sqrt(((pred[t, j] - gt[t, j]) ** 2).sum()))
        out[t] = total / 15
    return out


def random_pair(T: int, seed: int = 0, dtype=torch.float64, device="cpu"):
    g = torch.Generator().manual_seed(seed)
    gt = torch.randn(T, 15, 3, generator=g, dtype=torch.float64) * 400
    pred = gt + torch.randn(T, 15, 3, generator=g, dtype=torch.float64) * 50
    return pred.to(device, dtype), gt.to(device, dtype)


def test_matches_numpy(device, dtype):
    pred, gt = random_pair(7, dtype=dtype, device=device)
    errors = joint_error(pred, gt)
    assert errors.shape == (7,) and errors.dtype == dtype and errors.device == device
    expected = reference_errors(pred.double().cpu().numpy(), gt.double().cpu().numpy())
    tol = 1e-10 if dtype == torch.float64 else 1e-3
    np.testing.assert_allclose(errors.double().cpu().numpy(), expected, rtol=0, atol=tol)


def test_single_frame_and_known_value():
    gt = torch.zeros(15, 3, dtype=torch.float64)
    pred = gt.clone()
    pred[:, 0] = 30.0  # every joint 30 mm off
    pred[0] = torch.tensor([3.0, 4.0, 0.0])  # one joint 5 mm off
    assert torch.allclose(joint_error(pred, gt), torch.tensor([(14 * 30 + 5) / 15],
                                                               dtype=torch.float64))
    assert joint_error(gt, gt).item() == 0


def test_bad_input():
    with pytest.raises(ValueError, match=r"expected pred \[T, 15, 3\] or \[15, 3\], got \[4, 14, 3\]"):
        joint_error(torch.zeros(4, 14, 3), torch.zeros(4, 14, 3))
    with pytest.raises(ValueError, match=r"pred \[4, 15, 3\] and gt \[3, 15, 3\] differ"):
        joint_error(torch.zeros(4, 15, 3), torch.zeros(3, 15, 3))
    with pytest.raises(ValueError, match=r"float32 on cpu but gt is torch.float64"):
        joint_error(torch.zeros(15, 3), torch.zeros(15, 3, dtype=torch.float64))
    with pytest.raises(TypeError, match="floating"):
        joint_error(torch.zeros(15, 3, dtype=torch.long), torch.zeros(15, 3, dtype=torch.long))


def test_gradcheck():
    pred, gt = random_pair(3)
    pred.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda p: joint_error(p, gt), (pred,))


def test_accumulator_matches_numpy():
    pred, gt = random_pair(12, seed=3)
    metric = JointError()
    with pytest.raises(ValueError, match="no frames"):
        metric.compute()
    metric.update(pred[:5], gt[:5])
    for t in range(5, 12):
        metric.update(pred[t], gt[t])  # one [15, 3] frame at a time
    assert len(metric) == 12
    result = metric.compute()
    expected = reference_errors(pred.numpy(), gt.numpy())
    np.testing.assert_allclose(result.per_frame.numpy(), expected, atol=1e-10, rtol=0)
    assert abs(result.mean.item() - expected.mean()) < 1e-10
    assert abs(result.std.item() - expected.std()) < 1e-10  # population std, as numpy's default
    assert "mm over 12 frames" in str(result)
    metric.reset()
    assert len(metric) == 0
    metric.update(pred[0], gt[0])
    assert metric.compute().std.item() == 0
