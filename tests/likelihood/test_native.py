"""Likelihood backends: the C++ kernel against the torch path, fallbacks, compiled mode."""
import os
import time
import warnings

import numpy as np
import pytest
import torch

from torchtrack.body import BodyModel
from torchtrack.likelihood import PoseCost, native

from test_likelihood import check_golden_terms, scene  # noqa: F401  (fixture)

needs_cpp = pytest.mark.skipif(not native.available(), reason="no working C++ compiler")


def _poses(lk, dtype, cams, n=24):
    g = torch.Generator().manual_seed(5)
    true = torch.tensor(lk["poses"][60], dtype=torch.float64)
    std = torch.full((31,), 0.3, dtype=torch.float64)
    std[3:6] = 150.0
    poses = true + std * torch.randn(n, 31, dtype=torch.float64, generator=g)
    poses[0, 3] += 1e5                                   # off every image
    poses[1, 3:6] = cams.centres[0] + torch.tensor([0.0, 0.0, -300.0], dtype=torch.float64)  # degenerate
    return torch.cat([poses, torch.tensor(lk["poses"], dtype=torch.float64)]).to(dtype)


@needs_cpp
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-13), (torch.float32, 1e-6)])
def test_cpp_matches_torch_path(scene, dtype, tol):
    lk, obs, cams, shape = scene
    model = BodyModel(shape).to(dtype=dtype)
    poses = _poses(lk, dtype, cams)
    a = PoseCost(model, cams, obs, backend="cpp").terms(poses)
    b = PoseCost(model, cams, obs, backend="torch").terms(poses)
    assert torch.equal(a.edge_count, b.edge_count) and torch.equal(a.silhouette_count, b.silhouette_count)
    assert int(a.edge_count[0]) == 0 and int(a.edge_count[-1]) > 100
    for x, y in ((a.edge, b.edge), (a.silhouette, b.silhouette), (a.total, b.total)):
        assert float((x - y).abs().max()) <= tol      # float64: summation order only
    assert torch.equal(a.valid, b.valid)


@needs_cpp
def test_cpp_uses_threads(scene):
    lk, obs, cams, shape = scene
    cost = PoseCost(BodyModel(shape), cams, obs, backend="cpp")
    poses = _poses(lk, torch.float64, cams)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = cost(poses)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one, cost(poses))


def test_backend_validation_and_fallback(scene, monkeypatch):
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    with pytest.raises(ValueError, match="backend must be one of"):
        PoseCost(model, cams, obs, backend="cuda")
    monkeypatch.setattr(native, "_lib", None)
    monkeypatch.setattr(native, "_failed", None)
    monkeypatch.setattr(native, "_build", lambda: (_ for _ in ()).throw(RuntimeError("no g++")))
    with pytest.warns(RuntimeWarning, match="C.. kernel unavailable"):
        cost = PoseCost(model, cams, obs)                     # auto -> torch, with a warning
    assert cost.backend == "torch"
    assert float(cost.terms(torch.tensor(lk["poses"][60:61])).edge[0]) == pytest.approx(
        float(lk["edge_mean"][60]), abs=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(RuntimeError, match="backend='cpp' needs"):
            PoseCost(model, cams, obs, backend="cpp")


def test_torch_backend_on_device(scene, device):
    lk, obs, cams, shape = scene
    cost = PoseCost(BodyModel(shape).to(device=device), cams, obs)
    assert cost.backend == ("cpp" if device.type == "cpu" and native.available() else "torch")
    terms = cost.terms(torch.tensor(lk["poses"][55:], device=device))
    assert np.abs(terms.edge.cpu().numpy() - lk["edge_mean"][55:]).max() < 1e-6


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("TORCHTRACK_SLOW") != "1",
                    reason="compiles graphs (~20-40 s on 2 cores): set TORCHTRACK_SLOW=1")
@pytest.mark.parametrize("backend", ["auto", "torch"])
def test_compiled_end_to_end_golden(scene, backend):
    """compile=True (compiled geometry graph; with the torch backend also the dense sums)
    keeps the framework's values (float32, the tracker's dtype; ~20-40 s of compiling each)."""
    lk, obs, cams, shape = scene
    dtype = torch.float32
    cost = PoseCost(BodyModel(shape).to(dtype=dtype), cams, obs, compile=True, backend=backend)
    t0 = time.perf_counter()
    terms = cost.terms(torch.tensor(lk["poses"], dtype=dtype))
    assert time.perf_counter() - t0 < 120
    assert cost._geometry is not cost._geometry_tensors           # compiled, no eager fallback
    check_golden_terms(terms, lk, dtype)
    assert int(torch.argmin(terms.total)) == 60


@needs_cpp
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_cpp_counts_on_random_trapezoids(dtype):
    """Random trapezoids (in, across and far outside a small image, some non-finite): the
    kernel's guard, segment counts, sample counts and sums equal the torch path's."""
    from torchtrack.likelihood import fused
    from torchtrack.likelihood.trapezoids import guard_trapezoids

    g = torch.Generator().manual_seed(1)
    H, W = 60, 80
    traps = (torch.rand(300, 2, 3, 4, 2, generator=g, dtype=torch.float64) * torch.tensor([W, H]) * 1.6
             - 20).to(dtype)
    traps[:20] = traps[:20] * 50                                  # far sides: large counts, guard
    traps[20, 0, 0, 1, 0] = float("nan")
    traps[21:40] = traps[21:40].round() + 0.5 * torch.randint(0, 2, (19, 2, 3, 4, 2), generator=g)
    E = torch.rand(2, H, W, generator=g, dtype=torch.float64).to(dtype)
    F = torch.rand(2, H, W, generator=g, dtype=torch.float64).to(dtype)
    out = native.native_terms(traps, E, F)
    guarded = guard_trapezoids(traps, H, W)
    edge = fused.edge_sums(guarded, fused.error_maps(E))
    sil = fused.silhouette_sums(guarded, fused.error_maps(F))
    assert torch.equal(out[:, 3], edge[:, 1]) and torch.equal(out[:, 5], sil[:, 1])
    assert int(out[:20, 3].max()) == 0 and int(out[:, 3].max()) > 100  # guarded: nothing
    tol = 1e-12 if dtype == torch.float64 else 1e-6
    assert torch.allclose(out[:, 2], edge[:, 0], rtol=tol, atol=tol)
    assert torch.allclose(out[:, 4], sil[:, 0], rtol=tol, atol=tol)
    mean = torch.where(edge[:, 1] > 0, edge[:, 0] / edge[:, 1].clamp(min=1), torch.ones_like(edge[:, 0]))
    assert torch.allclose(out[:, 0], mean, rtol=tol, atol=tol)


def test_native_bad_input():
    if not native.available():
        pytest.skip("no working C++ compiler")
    with pytest.raises(ValueError, match=r"traps \[N, V, L, 4, 2\]"):
        native.native_terms(torch.zeros(3, 4, 10, 4), torch.zeros(4, 5, 5), torch.zeros(4, 5, 5))
    with pytest.raises(ValueError, match="maps"):
        native.native_terms(torch.zeros(3, 4, 10, 4, 2), torch.zeros(3, 5, 5), torch.zeros(3, 5, 5))


def test_failing_compile_falls_back_to_eager(scene):
    lk, obs, cams, shape = scene
    cost = PoseCost(BodyModel(shape), cams, obs)
    eager = cost.terms(torch.tensor(lk["poses"][58:]))

    def broken(x):
        raise RuntimeError("inductor: no compiler")

    cost._geometry = broken                                       # what compile=True installs
    with pytest.warns(RuntimeWarning, match="torch.compile failed"):
        terms = cost.terms(torch.tensor(lk["poses"][58:]))
    assert torch.equal(terms.total, eager.total)
    assert cost._geometry == cost._geometry_tensors
