"""Likelihood backends: the C++ kernel against the torch path, fallbacks, compiled mode."""
import os
import time
import warnings

import numpy as np
import pytest
import torch

from torchtrack.body import BodyModel, default_limits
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
    assert torch.equal(_one_thread(cost, poses), cost(poses))


def _one_thread(cost, poses):
    """``cost(poses)`` computed on one thread."""
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        return cost(poses)
    finally:
        torch.set_num_threads(threads)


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
        with pytest.raises(RuntimeError, match="backend='native' needs"):
            PoseCost(model, cams, obs, backend="native")
        with pytest.raises(RuntimeError, match="C.. likelihood kernel unavailable"):
            native.native_cost(None, torch.zeros(1, 31))


def test_torch_backend_on_device(scene, device):
    lk, obs, cams, shape = scene
    cost = PoseCost(BodyModel(shape).to(device=device), cams, obs)
    assert cost.backend == ("native" if device.type == "cpu" and native.available() else "torch")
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
    cost = PoseCost(BodyModel(shape), cams, obs, backend="cpp" if native.available() else "torch")
    eager = cost.terms(torch.tensor(lk["poses"][58:]))

    def broken(x):
        raise RuntimeError("inductor: no compiler")

    cost._geometry = broken                                       # what compile=True installs
    with pytest.warns(RuntimeWarning, match="torch.compile failed"):
        terms = cost.terms(torch.tensor(lk["poses"][58:]))
    assert torch.equal(terms.total, eager.total)
    assert cost._geometry == cost._geometry_tensors


# ------------------------------------------------------------ the whole cost in one call
def _native_poses(lk, cams, n=60, seed=11):
    """[M, 31] float64 poses: angles uniform within the body's limits (many self-intersecting)
    with the root scattered around the scene, poses near the true one (clamped to the limits),
    the body behind / across / inside each camera, one far off every image, the golden poses."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = default_limits()
    true = torch.tensor(lk["poses"][60], dtype=torch.float64)
    wide = lo + (hi - lo) * torch.rand(n, 31, generator=g, dtype=torch.float64)
    wide[:, 3:6] = true[3:6] + 600.0 * torch.randn(n, 3, generator=g, dtype=torch.float64)  # partly off-image
    std = torch.full((31,), 0.2, dtype=torch.float64)
    std[3:6] = 100.0
    near = torch.maximum(torch.minimum(true + std * torch.randn(n, 31, generator=g, dtype=torch.float64), hi), lo)
    special = []
    for v in range(cams.num_views):
        axis = cams.R[v, 2]                                       # optical axis in the world
        for depth in (-1500.0, -300.0, 0.0, 50.0, 200.0):        # behind, across, inside camera v
            q = true.clone()
            q[3:6] = cams.centres[v] + depth * axis
            special.append(q)
    far = true.clone()
    far[3] += 1e5
    special.append(far)
    return torch.cat([wide, near, torch.stack(special), torch.tensor(lk["poses"], dtype=torch.float64)])


def _check_native(a, b, tol, total_tol=None):
    """Native terms ``a`` against reference terms ``b``: identical counts and validity, means
    and two-way term within ``tol``, totals within ``total_tol`` (default ``tol``)."""
    assert torch.equal(a.edge_count, b.edge_count)
    assert torch.equal(a.silhouette_count, b.silhouette_count)
    assert torch.equal(a.valid, b.valid)
    assert (a.bidirectional is None) == (b.bidirectional is None) and (a.limit is None) == (b.limit is None)
    pairs = [(a.edge, b.edge, tol), (a.silhouette, b.silhouette, tol),
             (a.total, b.total, tol if total_tol is None else total_tol)]
    if a.bidirectional is not None:
        pairs.append((a.bidirectional, b.bidirectional, tol))
    for x, y, t in pairs:
        assert x.dtype == a.edge.dtype and x.shape == a.edge.shape
        assert float((x.double() - y.double()).abs().max()) <= t


@needs_cpp
@pytest.mark.parametrize("bidirectional_weight, reject_invalid", [(3.0, True), (0.0, True), (3.0, False), (0.0, False)])
def test_native_matches_torch_and_cpp_float64(scene, bidirectional_weight, reject_invalid):
    """float64: the native kernel equals the torch path (and the cpp path: torch geometry and
    two-way term, C++ sums) to rounding: counts and validity identical, means, two-way term and
    totals within 1e-12 (measured: 2e-15). The torch backend's dense sums take ~10 s on these
    poses (some trapezoids are huge), so it is compared in one case, the cpp path in all."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    poses = _native_poses(lk, cams)
    opts = dict(bidirectional_weight=bidirectional_weight, reject_invalid=reject_invalid)
    cost = PoseCost(model, cams, obs, backend="native", **opts)
    a = cost.terms(poses)
    assert cost.backend == "native" and a.edge.dtype == torch.float64
    _check_native(a, PoseCost(model, cams, obs, backend="cpp", **opts).terms(poses), 1e-12)
    if bidirectional_weight and reject_invalid:
        _check_native(a, PoseCost(model, cams, obs, backend="torch", **opts).terms(poses), 1e-12)
    # the poses cover what they are meant to: rejected ones, off-image and degenerate views
    if reject_invalid:
        assert 20 < int((~a.valid).sum()) < len(poses) - 20
    else:
        assert bool(a.valid.all())
    assert int(a.edge_count.min()) == 0 and int(a.edge_count.max()) > 500
    if bidirectional_weight:
        assert 0.0 < float(a.bidirectional.min()) and float(a.bidirectional.max()) <= 1.0


@needs_cpp
@pytest.mark.parametrize("bidirectional_weight", [3.0, 0.0])
def test_native_float32_equals_float64_torch_path(scene, bidirectional_weight):
    """float32 model: the native kernel computes its geometry in float64 from float64
    constants, so on the same (float32) particles its counts and validity are the float64
    torch path's exactly; the means and the two-way term differ only by the float32 maps and
    the float32 result: each ``(1 - E)^2`` rounded in float32 (<= ~1.2e-7 relative) plus the
    result's rounding (<= 6e-8) bound that by ~2e-7, tested at 5e-7 (measured: 3.5e-8); the
    totals carry the penalty 10 (float32 ulp ~1e-6). The float32 torch path itself is far off
    (its float32 geometry moves samples across pixel borders: 5e-4 on these poses). The
    reference is the float64 torch geometry with the C++ sums (backend 'cpp', equal to the
    torch backend: see above), for speed."""
    lk, obs, cams, shape = scene
    poses = _native_poses(lk, cams).float()
    opts = dict(bidirectional_weight=bidirectional_weight)
    a = PoseCost(BodyModel(shape).float(), cams, obs, backend="native", **opts).terms(poses)
    assert a.edge.dtype == torch.float32 and a.edge_count.dtype == torch.int64
    b = PoseCost(BodyModel(shape), cams, obs, backend="cpp", **opts).terms(poses.double())
    _check_native(a, b, 5e-7, total_tol=4e-6)


@needs_cpp
def test_native_golden_with_optional_terms(scene):
    """The framework's values with the native default, the optional terms on; the two-way
    and limit terms as the torch path's."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    opts = dict(bidirectional_weight=2.0, limit_weight=1.0)
    cost = PoseCost(model, cams, obs, **opts)
    assert cost.backend == "native"
    poses = torch.tensor(lk["poses"])
    terms = cost.terms(poses)
    check_golden_terms(terms, lk, torch.float64)
    ref = PoseCost(model, cams, obs, backend="torch", **opts).terms(poses)
    assert terms.limit is not None and torch.equal(terms.limit, ref.limit)
    _check_native(terms, ref, 1e-12)


@needs_cpp
def test_native_auto_selection_and_validation(scene):
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    assert PoseCost(model, cams, obs).backend == "native"
    assert PoseCost(model.float(), cams, obs).backend == "native"
    assert PoseCost(model, cams, obs, lookup="bilinear").backend == "cpp"
    assert PoseCost(model, cams, obs, compile=True).backend == "cpp"       # compiles lazily
    with pytest.raises(ValueError, match="backend='native' computes"):
        PoseCost(model, cams, obs, backend="native", lookup="bilinear")
    with pytest.raises(ValueError, match="backend='native' computes"):
        PoseCost(model, cams, obs, backend="native", compile=True)


@needs_cpp
def test_native_gradients_take_the_cpp_path(scene):
    """Particles that require grad go through the torch geometry (as backend='cpp'): the
    two-way and limit terms keep their gradients, the values are the native ones."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    cost = PoseCost(model, cams, obs, bidirectional_weight=3.0, limit_weight=1.0)
    assert cost.backend == "native"
    poses = torch.tensor(lk["poses"][55:])
    poses[:, 9] = 0.5                                             # beyond the knee limit
    fast = cost.terms(poses)
    x = poses.clone().requires_grad_(True)
    slow = cost.terms(x)
    assert slow.total.requires_grad
    _check_native(fast, slow.__class__(*(t.detach() if t is not None else None for t in (
        slow.edge, slow.silhouette, slow.valid, slow.edge_count, slow.silhouette_count,
        slow.bidirectional, slow.limit, slow.total))), 1e-12)
    grad, = torch.autograd.grad(slow.total.sum(), x)
    assert torch.isfinite(grad).all() and float(grad[:, 9].abs().min()) > 0
    with torch.no_grad():                                         # no grad mode: native again
        assert not cost.terms(x).total.requires_grad


@needs_cpp
def test_native_uses_threads_and_single_poses(scene):
    lk, obs, cams, shape = scene
    cost = PoseCost(BodyModel(shape), cams, obs, bidirectional_weight=3.0)
    poses = _native_poses(lk, cams, n=40)
    one = _one_thread(cost, poses)
    assert torch.equal(one, cost(poses))
    assert torch.equal(cost(poses[7]), one[7:8])                  # a single pose [31] -> [1]
    assert cost(poses[:0]).shape == (0,)


@needs_cpp
def test_native_weight_set_after_construction(scene):
    """A two-way weight set after construction packs the foreground points on first use."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    poses = torch.tensor(lk["poses"])
    cost = PoseCost(model, cams, obs)
    assert cost(poses).shape == (61,) and not cost._native_pack.has_points
    cost.bidirectional_weight = 3.0
    ref = PoseCost(model, cams, obs, bidirectional_weight=3.0, backend="torch").terms(poses)
    _check_native(cost.terms(poses), ref, 1e-12)
    cost.reject_invalid = False                                   # read at every call
    assert bool(cost.terms(poses).valid.all())


@needs_cpp
def test_native_edited_model_uses_its_buffers(scene):
    """A model whose buffers no longer match its shape: the native kernel packs the model's
    own buffers (as the torch path uses them), not the shape's."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    model.radii.mul_(1.3)                                         # fatter cones
    poses = _native_poses(lk, cams, n=20)
    a = PoseCost(model, cams, obs, backend="native", bidirectional_weight=3.0).terms(poses)
    b = PoseCost(model, cams, obs, backend="cpp", bidirectional_weight=3.0).terms(poses)
    # the torch geometry's pair and outline constants come from the edited radii too
    _check_native(a, b, 1e-12)
    c = PoseCost(BodyModel(shape), cams, obs, backend="native").terms(poses)
    assert not torch.equal(a.silhouette_count, c.silhouette_count)


def test_native_cost_bad_input(scene):
    if not native.available():
        pytest.skip("no working C++ compiler")
    lk, obs, cams, shape = scene
    cost = PoseCost(BodyModel(shape), cams, obs, backend="native")
    pack = cost._native_pack
    assert pack.header()["NF"] == 13 and pack.header()["NC"] == 10 and pack.header()["V"] == 4
    with pytest.raises(ValueError, match="expected torch.float64 CPU particles"):
        native.native_cost(pack, torch.zeros(2, 31, dtype=torch.float32))
    with pytest.raises(ValueError, match=r"particles \[N, 31\]"):
        native.native_cost(pack, torch.zeros(2, 30, dtype=torch.float64))
    with pytest.raises(ValueError, match="needs a pack with foreground points"):
        native.native_cost(pack, torch.zeros(2, 31, dtype=torch.float64), bidirectional=True)
