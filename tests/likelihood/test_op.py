"""The likelihood operator torch.ops.torchtrack.pose_cost against the torch path (the
reference), its boundary checks, and the fallback where it cannot be built."""
import os
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from torchtrack.body import BodyModel, default_limits
from torchtrack import native
from torchtrack.likelihood import PoseCost, fused, op
from torchtrack.likelihood.trapezoids import guard_trapezoids

from shared_data import shared_path
from test_likelihood import check_golden_terms, load_scene, scene  # noqa: F401  (fixture)

ROOT = Path(__file__).resolve().parents[2]
needs_op = pytest.mark.skipif(not op.available(), reason="the C++ operator could not be built")


def _poses(lk, cams, n=60, seed=11):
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


def _torch_terms(cost, poses, chunk=8):
    """The torch path's terms of ``poses`` in chunks (its dense slot grids are sized by the
    largest count of a batch: a few huge trapezoids make one big batch slow), concatenated."""
    parts = [cost.terms(p) for p in poses.split(chunk)]
    cat = lambda name: (None if getattr(parts[0], name) is None  # noqa: E731
                        else torch.cat([getattr(t, name) for t in parts]))
    return type(parts[0])(*(cat(n) for n in ("edge", "silhouette", "valid", "edge_count",
                                             "silhouette_count", "bidirectional", "limit", "total")))


def _check(a, b, tol, total_tol=None):
    """Terms ``a`` against reference terms ``b``: identical counts and validity, means and
    two-way term within ``tol``, totals within ``total_tol`` (default ``tol``)."""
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


@pytest.fixture(scope="module")
def reference():
    """(poses [M, 31] float64, the float64 torch path's terms with the two-way term, weight 3)."""
    lk, obs, cams, shape = load_scene(shared_path("golden"))
    poses = _poses(lk, cams)
    ref = PoseCost.framework(BodyModel(shape), cams, obs, backend="torch", bidirectional_weight=3.0)
    return poses, _torch_terms(ref, poses)


@needs_op
@pytest.mark.parametrize("bidirectional_weight, reject_invalid", [(3.0, True), (0.0, True), (3.0, False), (0.0, False)])
def test_op_matches_torch_path_float64(scene, reference, bidirectional_weight, reject_invalid):
    """float64: the operator equals the torch path to rounding (counts and validity identical,
    means, two-way term and totals within 1e-12; measured 2e-15)."""
    lk, obs, cams, shape = scene
    poses, ref = reference
    cost = PoseCost.framework(BodyModel(shape), cams, obs, backend="native", bidirectional_weight=bidirectional_weight,
                    reject_invalid=reject_invalid)
    a = cost.terms(poses)
    assert cost.backend == "native" and a.edge.dtype == torch.float64
    total = ref.edge + ref.silhouette                      # the torch path's sum, in its order
    if reject_invalid:
        total = total + 10.0 * (~ref.valid).double()
    if bidirectional_weight:
        total = total + bidirectional_weight * ref.bidirectional
    b = type(ref)(ref.edge, ref.silhouette, ref.valid if reject_invalid else torch.ones_like(ref.valid),
                  ref.edge_count, ref.silhouette_count, ref.bidirectional if bidirectional_weight else None,
                  None, total)
    _check(a, b, 1e-12)
    assert torch.equal(cost(poses), a.total)                # forward: the operator's total column
    # the poses cover what they are meant to: rejected ones, off-image and degenerate views
    if reject_invalid:
        assert 20 < int((~a.valid).sum()) < len(poses) - 20
    assert int(a.edge_count.min()) == 0 and int(a.edge_count.max()) > 500
    if bidirectional_weight:
        assert 0.0 < float(a.bidirectional.min()) and float(a.bidirectional.max()) <= 1.0


@needs_op
@pytest.mark.parametrize("bidirectional_weight", [3.0, 0.0])
def test_op_float32_equals_float64_torch_path(scene, reference, bidirectional_weight):
    """float32 model: the operator computes its geometry in float64 from float64 constants, so
    on the same (float32) particles its counts and validity are the float64 torch path's
    exactly; the means and the two-way term differ only by the float32 maps and the float32
    result: each ``(1 - E)^2`` rounded in float32 (<= ~1.2e-7 relative) plus the result's
    rounding (<= 6e-8) bound that by ~2e-7, tested at 5e-7 (measured: 3.5e-8); the totals
    carry the penalty 10 (float32 ulp ~1e-6). The float32 torch path itself is far off (its
    float32 geometry moves samples across pixel borders: 5e-4 on these poses)."""
    lk, obs, cams, shape = scene
    poses = reference[0].float()
    opts = dict(bidirectional_weight=bidirectional_weight)
    cost = PoseCost.framework(BodyModel(shape).float(), cams, obs, backend="native", **opts)
    a = cost.terms(poses)
    assert a.edge.dtype == torch.float32 and a.edge_count.dtype == torch.int64
    b = _torch_terms(PoseCost.framework(BodyModel(shape), cams, obs, backend="torch", **opts), poses.double())
    _check(a, b, 5e-7, total_tol=4e-6)
    # the total column is the float32 torch arithmetic on the float32 terms, to the bit
    total = a.edge + a.silhouette + 10.0 * (~a.valid).float()
    if bidirectional_weight:
        total = total + bidirectional_weight * a.bidirectional
    assert torch.equal(a.total, total) and torch.equal(cost(poses), total)


@needs_op
def test_op_golden_with_optional_terms(scene, dtype):
    """The framework's values with the CPU default (the operator), the optional terms on; the
    two-way and limit terms as the torch path's."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape).to(dtype=dtype)
    opts = dict(bidirectional_weight=2.0, limit_weight=1.0)
    cost = PoseCost.framework(model, cams, obs, **opts)
    assert cost.backend == "native"
    poses = torch.tensor(lk["poses"], dtype=dtype)
    terms = cost.terms(poses)
    check_golden_terms(terms, lk, dtype)
    ref = PoseCost.framework(BodyModel(shape), cams, obs, backend="torch", **opts).terms(poses.double())
    assert terms.limit is not None
    assert float((terms.limit.double() - ref.limit).abs().max()) <= (0 if dtype == torch.float64 else 1e-6)
    _check(terms, ref, 1e-12 if dtype == torch.float64 else 5e-7, total_tol=None if dtype == torch.float64 else 4e-6)
    assert torch.equal(cost(poses), terms.total)


@needs_op
@pytest.mark.parametrize("maps_dtype", [torch.float64, torch.float32])
def test_trapezoid_sums_on_random_trapezoids(maps_dtype):
    """Random trapezoids (in, across and far outside a small image, on half-pixel positions,
    some non-finite): the operator's guard, segment counts, sample counts and sums equal the
    torch path's."""
    g = torch.Generator().manual_seed(1)
    H, W = 60, 80
    traps = torch.rand(300, 2, 3, 4, 2, generator=g, dtype=torch.float64) * torch.tensor([W, H]) * 1.6 - 20
    traps[:20] = traps[:20] * 50                                  # far sides: large counts, guard
    traps[20, 0, 0, 1, 0] = float("nan")
    traps[21:40] = traps[21:40].round() + 0.5 * torch.randint(0, 2, (19, 2, 3, 4, 2), generator=g)
    traps[40:60] = traps[40:60].round() - 0.5                     # samples on pixel borders
    E = torch.rand(2, H, W, generator=g, dtype=torch.float64).to(maps_dtype)
    F = torch.rand(2, H, W, generator=g, dtype=torch.float64).to(maps_dtype)
    out = op.trapezoid_sums(traps, E, F)
    guarded = guard_trapezoids(traps, H, W)
    edge = fused.edge_sums(guarded, fused.error_maps(E.double()))
    sil = fused.silhouette_sums(guarded, fused.error_maps(F.double()))
    assert out.dtype == torch.float64 and out.shape == (300, 6)
    assert torch.equal(out[:, 3], edge[:, 1]) and torch.equal(out[:, 5], sil[:, 1])
    assert int(out[:20, 3].max()) == 0 and int(out[:, 3].max()) > 100  # guarded: nothing
    assert torch.allclose(out[:, 2], edge[:, 0], rtol=1e-13, atol=1e-12)
    assert torch.allclose(out[:, 4], sil[:, 0], rtol=1e-13, atol=1e-12)
    mean = torch.where(edge[:, 1] > 0, edge[:, 0] / edge[:, 1].clamp(min=1), torch.ones_like(edge[:, 0]))
    assert torch.allclose(out[:, 0], mean, rtol=1e-13, atol=1e-13)


@needs_op
def test_trapezoid_sums_with_large_counts():
    """Sides and grids beyond the kernel's fraction table (k / n for n > 256) and more than 8
    rows: with a wide guard margin, trapezoids of ~5000 px around a small image."""
    g = torch.Generator().manual_seed(2)
    H, W = 60, 80
    r = lambda lo, hi: lo + (hi - lo) * torch.rand(3, 1, 2, generator=g, dtype=torch.float64)  # noqa: E731
    # long sides p0 -> p1 (across the image) and p3 -> p2, 100-2500 px apart (rows > 256)
    y0 = r(5, 55)
    y3 = y0 + r(100, 2500)
    traps = torch.stack([torch.stack([r(-3500, -1000), y0], -1), torch.stack([r(1000, 3500), y0 + r(-20, 20)], -1),
                         torch.stack([r(1000, 3500), y3], -1), torch.stack([r(-3500, -1000), y3 + r(-20, 20)], -1)], -2)
    E = torch.rand(1, H, W, generator=g, dtype=torch.float64)
    F = torch.rand(1, H, W, generator=g, dtype=torch.float64)
    out = op.trapezoid_sums(traps, E, F, margin=4000.0)
    guarded = guard_trapezoids(traps, H, W, margin=4000.0)
    edge = fused.edge_sums(guarded, fused.error_maps(E))
    sil = fused.silhouette_sums(guarded, fused.error_maps(F))
    n = fused.edge_counts(guarded)
    rows, cols = fused.silhouette_counts(guarded)
    assert float(n.max()) > 256 and float(rows.max()) > 256 and float(cols.max()) > 8
    assert torch.equal(out[:, 3], edge[:, 1]) and torch.equal(out[:, 5], sil[:, 1])
    assert int(out[:, 3].min()) > 0 and int(out[:, 5].min()) > 0
    assert torch.allclose(out[:, 2], edge[:, 0], rtol=1e-13) and torch.allclose(out[:, 4], sil[:, 0], rtol=1e-13)


@needs_op
def test_simd_and_scalar_sums_are_identical(scene, reference):
    """The AVX-512 sums and the scalar sums add the same samples in the same order: the same
    bits (where the CPU has AVX-512; else both runs are the scalar code)."""
    lk, obs, cams, shape = scene
    poses = reference[0]
    cost = PoseCost.framework(BodyModel(shape).float(), cams, obs, bidirectional_weight=3.0)
    before = op.simd()
    try:
        assert op.simd("scalar") == "scalar"
        scalar = cost.terms(poses.float())
        wide = op.simd("auto")
        vector = cost.terms(poses.float())
    finally:
        op.simd(before)
    assert wide in ("avx512", "scalar")
    for name in ("edge", "silhouette", "edge_count", "silhouette_count", "bidirectional", "total"):
        assert torch.equal(getattr(scalar, name), getattr(vector, name)), name
    g = torch.Generator().manual_seed(4)                         # large counts, > 8 rows
    traps = torch.rand(6, 2, 3, 4, 2, generator=g, dtype=torch.float64) * 3000 - 1500
    E, F = torch.rand(2, 2, 60, 80, generator=g, dtype=torch.float64).float()
    try:
        op.simd("scalar")
        a = op.trapezoid_sums(traps, E, F, margin=3000.0)
        op.simd("auto")
        b = op.trapezoid_sums(traps, E, F, margin=3000.0)
    finally:
        op.simd(before)
    assert torch.equal(a, b) and int(a[:, 5].min()) > 0
    with pytest.raises(RuntimeError, match="expected '', 'auto', 'scalar' or 'avx512'"):
        op.simd("sse9")


@needs_op
def test_op_threads_and_single_poses(scene, reference):
    lk, obs, cams, shape = scene
    cost = PoseCost.framework(BodyModel(shape), cams, obs, bidirectional_weight=3.0)
    poses = reference[0][:80]
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = cost(poses)
        torch.set_num_threads(2)
        two = cost(poses)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(one, two)
    assert torch.equal(cost(poses[7]), one[7:8])                  # a single pose [31] -> [1]
    assert cost(poses[:0]).shape == (0,)
    assert torch.equal(cost(poses.T.contiguous().T), one)         # non-contiguous particles


@needs_op
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_forward_fast_path_equals_terms(scene, reference, dtype):
    """PoseCost(x) (one call of pose_cost_total) equals terms(x).total to the bit, its total is
    the torch arithmetic on the terms (weights that float32 cannot hold too), and the slow
    paths (the limit term, converted particles) agree."""
    lk, obs, cams, shape = scene
    x = reference[0][:50].to(dtype)
    cost = PoseCost.framework(BodyModel(shape).to(dtype=dtype), cams, obs, bidirectional_weight=0.3, invalid_penalty=7.3)
    terms = cost.terms(x)
    fast = cost(x)
    assert fast.dtype == dtype and torch.equal(fast, terms.total)
    total = terms.edge + terms.silhouette + 7.3 * (~terms.valid).to(dtype) + 0.3 * terms.bidirectional
    assert torch.equal(fast, total)
    pack = cost._native_pack
    full = op.pose_cost(pack, x, bidirectional=True, invalid_penalty=7.3, bidirectional_weight=0.3)
    assert torch.equal(op.pose_cost(pack, x, bidirectional=True, invalid_penalty=7.3, bidirectional_weight=0.3,
                                    total_only=True), full[:, 8])
    other = torch.float64 if dtype == torch.float32 else torch.float32
    assert torch.equal(cost(x.to(other)), cost(x.to(other).to(dtype)))      # converted first
    cost.limit_weight = 1.0                                      # the limit term: through terms
    assert torch.equal(cost(x), cost.terms(x).total) and cost.terms(x).limit is not None


@needs_op
def test_op_weight_set_after_construction(scene):
    """A two-way weight set after construction packs the foreground points on first use; the
    switches and weights are read at every call."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    poses = torch.tensor(lk["poses"])
    cost = PoseCost.framework(model, cams, obs)
    assert cost(poses).shape == (61,) and not cost._native_pack.has_points
    cost.bidirectional_weight = 3.0
    ref = PoseCost.framework(model, cams, obs, bidirectional_weight=3.0, backend="torch").terms(poses)
    _check(cost.terms(poses), ref, 1e-12)
    cost.reject_invalid = False
    assert bool(cost.terms(poses).valid.all())
    cost.invalid_penalty, cost.reject_invalid = 100.0, True
    assert float(cost(poses).max()) > 100


@needs_op
def test_op_edited_model_uses_its_buffers(scene, reference):
    """A model whose buffers no longer match its shape: the operator packs the model's own
    buffers (as the torch path uses them), not the shape's."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    model.radii.mul_(1.3)                                         # fatter cones
    poses = reference[0][::5]
    a = PoseCost.framework(model, cams, obs, backend="native", bidirectional_weight=3.0).terms(poses)
    b = _torch_terms(PoseCost.framework(model, cams, obs, backend="torch", bidirectional_weight=3.0), poses)
    _check(a, b, 1e-12)
    c = PoseCost.framework(BodyModel(shape), cams, obs, backend="native").terms(poses)
    assert not torch.equal(a.silhouette_count, c.silhouette_count)


@needs_op
def test_op_gradients_take_the_torch_path(scene):
    """Particles that require grad go through the torch path: the two-way and limit terms keep
    their gradients, the values are the operator's."""
    lk, obs, cams, shape = scene
    cost = PoseCost.framework(BodyModel(shape), cams, obs, bidirectional_weight=3.0, limit_weight=1.0)
    assert cost.backend == "native"
    poses = torch.tensor(lk["poses"][55:])
    poses[:, 9] = 0.5                                             # beyond the knee limit
    fast = cost.terms(poses)
    x = poses.clone().requires_grad_(True)
    slow = cost.terms(x)
    assert slow.total.requires_grad
    _check(fast, type(slow)(*(t.detach() if t is not None else None for t in (
        slow.edge, slow.silhouette, slow.valid, slow.edge_count, slow.silhouette_count,
        slow.bidirectional, slow.limit, slow.total))), 1e-12)
    grad, = torch.autograd.grad(cost(x).sum(), x)
    assert torch.isfinite(grad).all() and float(grad[:, 9].abs().min()) > 0
    with torch.no_grad():                                         # no grad mode: the operator
        assert not cost.terms(x).total.requires_grad


@needs_op
def test_op_checks_its_inputs(scene):
    """The operator's boundary: shapes, dtypes, devices and the pack's layout are checked in
    C++, with messages that say what was expected."""
    lk, obs, cams, shape = scene
    pack = PoseCost.framework(BodyModel(shape), cams, obs, backend="native")._native_pack
    assert pack.header()["NF"] == 13 and pack.header()["NC"] == 10 and pack.header()["V"] == 4
    x = torch.zeros(2, 31, dtype=torch.float64)
    args = lambda **kw: {**dict(particles=x, ints=pack.ints, reals=pack.reals,  # noqa: E731
                                edge_map=pack.edge_err, sil_map=pack.sil_err), **kw}
    call = lambda **kw: torch.ops.torchtrack.pose_cost(**args(**kw), flags=1,  # noqa: E731
                                                       invalid_penalty=10.0, bidirectional_weight=0.0)
    assert call().shape == (2, 9)
    cases = [
        (dict(particles=torch.zeros(2, 30, dtype=torch.float64)), r"expected particles \[N, 31\], got \[2, 30\]"),
        (dict(particles=torch.zeros(2, 31, dtype=torch.int64)), "expected float32 or float64 particles, got Long"),
        (dict(particles=torch.zeros(2, 31)), "expected maps of the particles' dtype Float, got Double"),
        (dict(particles=torch.zeros(2, 31, dtype=torch.float64, device="meta")), "expected particles on the CPU"),
        (dict(edge_map=pack.edge_err[:3]), r"expected edge_map \[V, H, W\] = \[4, 480, 640\], got \[3, 480, 640\]"),
        (dict(sil_map=pack.sil_err[..., :100]), r"expected sil_map \[V, H, W\] = \[4, 480, 640\]"),
        (dict(edge_map=pack.edge_err.transpose(1, 2).contiguous().transpose(1, 2)), "expected a contiguous edge_map"),
        (dict(ints=pack.ints.double()), "expected ints a contiguous int64"),
        (dict(reals=pack.reals.float()), "expected reals a contiguous float64"),
        (dict(ints=torch.cat([pack.ints[:1] + 1, pack.ints[1:]])), "not a pack of this build's layout"),
        (dict(reals=pack.reals[:100]), "lies outside its tensor"),
    ]
    bad_index = pack.ints.clone()
    bad_index[int(bad_index[op.HEADER.index("cone_frame")])] = 99
    cases.append((dict(ints=bad_index), "index tables out of range"))
    for kw, message in cases:
        with pytest.raises(RuntimeError, match=message):
            call(**kw)
    with pytest.raises(RuntimeError, match="unknown flags 4"):
        torch.ops.torchtrack.pose_cost(**args(), flags=4, invalid_penalty=10.0, bidirectional_weight=0.0)
    with pytest.raises(ValueError, match="needs a pack with foreground points"):
        op.pose_cost(pack, x, bidirectional=True)
    with pytest.raises(RuntimeError, match=r"expected traps \[N, V, L, 4, 2\]"):
        op.trapezoid_sums(torch.zeros(3, 4, 10, 4, dtype=torch.float64), pack.edge_err, pack.sil_err)
    with pytest.raises(RuntimeError, match="expected float64 traps"):
        op.trapezoid_sums(torch.zeros(3, 4, 10, 4, 2), pack.edge_err, pack.sil_err)


def test_backend_validation_and_selection(scene):
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    with pytest.raises(ValueError, match="backend must be one of"):
        PoseCost.framework(model, cams, obs, backend="cpp")
    with pytest.raises(ValueError, match="backend='native' computes"):
        PoseCost.framework(model, cams, obs, backend="native", lookup="bilinear")
    assert PoseCost.framework(model, cams, obs, lookup="bilinear").backend == "torch"
    if op.available():
        assert PoseCost.framework(model, cams, obs).backend == "native"
        assert PoseCost.framework(model.float(), cams, obs).backend == "native"
        assert PoseCost.framework(model, cams, obs, compile=True).backend == "native"   # nothing to compile


def _fresh_op_state(monkeypatch):
    monkeypatch.setattr(native, "_loaded", False)
    monkeypatch.setattr(native, "_failed", None)
    monkeypatch.setattr(torch.ops, "torchtrack", type("NoOps", (), {})())  # as if never loaded


def test_failed_build_falls_back_with_one_warning(scene, monkeypatch):
    """No compiler: auto takes the torch path with ONE warning naming the slowdown, however
    many costs are built; backend='native' raises."""
    lk, obs, cams, shape = scene
    model = BodyModel(shape)
    _fresh_op_state(monkeypatch)
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    with pytest.warns(RuntimeWarning) as caught:
        costs = [PoseCost.framework(model, cams, obs) for _ in range(3)]
    messages = [str(w.message) for w in caught]
    assert len(messages) == 1, messages
    assert "torchtrack::pose_cost is unavailable" in messages[0] and "no C++ compiler" in messages[0]
    assert "slower" in messages[0]
    assert all(c.backend == "torch" for c in costs)
    assert float(costs[0].terms(torch.tensor(lk["poses"][60:61])).edge[0]) == pytest.approx(
        float(lk["edge_mean"][60]), abs=1e-9)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                            # no second warning
        with pytest.raises(RuntimeError, match="backend='native' needs the C.. operator"):
            PoseCost.framework(model, cams, obs, backend="native")
        with pytest.raises(RuntimeError, match="operator torchtrack::pose_cost is unavailable"):
            op.pose_cost(None, torch.zeros(1, 31))


@pytest.mark.skipif(sys.platform == "win32", reason="a shell script as the compiler")
def test_compiler_error_falls_back_in_a_fresh_process(tmp_path):
    """A real failed build (a compiler that answers ``--version`` but fails every compile; a
    fresh extensions cache): the torch path, one warning naming the compiler's error."""
    cxx = tmp_path / "broken-c++"
    cxx.write_text("#!/bin/sh\n"
                   "for a in \"$@\"; do [ \"$a\" = -c ] && { echo 'simulated compiler error' >&2; exit 1; }; done\n"
                   "exec c++ \"$@\"\n")
    cxx.chmod(0o755)
    code = ("import warnings, torch\n"
            "from torchtrack import native\nfrom torchtrack.likelihood import op\n"
            "with warnings.catch_warnings(record=True) as w:\n"
            "    warnings.simplefilter('always')\n"
            "    print(op.available(), op.available())\n"
            "print(sum('pose_cost is unavailable' in str(x.message) for x in w))\n"
            "print(repr(native._failed))\n")
    env = {**os.environ, "CXX": str(cxx), "TORCH_EXTENSIONS_DIR": str(tmp_path / "ext"),
           "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout.splitlines()
    assert out[:2] == ["False False", "1"], proc.stdout + proc.stderr[-2000:]
    assert "Error building extension" in out[2] or "simulated compiler error" in out[2], out[2]


def test_source_hash_keys_the_build(monkeypatch, tmp_path):
    """The build's name is keyed by the sources and flags: an edited header rebuilds."""
    key = native._source_key(native._CFLAGS)
    assert key == native._source_key(native._CFLAGS) and key != native._source_key(native._CFLAGS + ["-g"])
    for name in native.SOURCES:
        (tmp_path / name).write_bytes((native.CSRC / name).read_bytes())
    monkeypatch.setattr(native, "CSRC", tmp_path)
    assert native._source_key(native._CFLAGS) == key
    with open(tmp_path / "sampling.h", "a") as f:
        f.write("\n// edited\n")
    assert native._source_key(native._CFLAGS) != key


def test_sources_ship_with_the_package():
    """The operator's sources exist and are listed as package data (built at first use)."""
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = data["torchtrack"]
    for name in native.SOURCES:
        assert (native.CSRC / name).is_file()
        assert any(Path("csrc", name).match(p) for p in patterns), (name, patterns)


def test_torch_backend_on_device(scene, device):
    lk, obs, cams, shape = scene
    cost = PoseCost.framework(BodyModel(shape).to(device=device), cams, obs)
    assert cost.backend == ("native" if device.type == "cpu" and op.available() else "torch")
    terms = cost.terms(torch.tensor(lk["poses"][55:], device=device))
    assert np.abs(terms.edge.cpu().numpy() - lk["edge_mean"][55:]).max() < 1e-6


@needs_op
@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available")
def test_cuda_torch_path_equals_op(scene, reference):
    """On a GPU the torch path (float64) equals the operator on the CPU to rounding."""
    lk, obs, cams, shape = scene
    poses, _ = reference
    a = PoseCost.framework(BodyModel(shape), cams, obs, bidirectional_weight=3.0).terms(poses)
    cost = PoseCost.framework(BodyModel(shape).cuda(), cams, obs, bidirectional_weight=3.0)
    assert cost.backend == "torch"
    b = _torch_terms(cost, poses.cuda())
    b = type(b)(*(t.cpu() if t is not None else None for t in (
        b.edge, b.silhouette, b.valid, b.edge_count, b.silhouette_count, b.bidirectional, b.limit, b.total)))
    _check(a, b, 1e-12)


def test_failing_compile_falls_back_to_eager(scene):
    lk, obs, cams, shape = scene
    cost = PoseCost.framework(BodyModel(shape), cams, obs, backend="torch")
    eager = cost.terms(torch.tensor(lk["poses"][58:]))

    def broken(x):
        raise RuntimeError("inductor: no compiler")

    cost._geometry = broken                                       # what compile=True installs
    with pytest.warns(RuntimeWarning, match="torch.compile failed"):
        terms = cost.terms(torch.tensor(lk["poses"][58:]))
    assert torch.equal(terms.total, eager.total)
    assert cost._geometry == cost._geometry_tensors


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("TORCHTRACK_SLOW") != "1",
                    reason="compiles graphs (~20-40 s on 2 cores): set TORCHTRACK_SLOW=1")
def test_compiled_torch_path_golden(scene):
    """compile=True (the torch path's compiled geometry graph) keeps the framework's values
    (float32, the tracker's dtype; ~20-40 s of compiling)."""
    lk, obs, cams, shape = scene
    dtype = torch.float32
    cost = PoseCost.framework(BodyModel(shape).to(dtype=dtype), cams, obs, compile=True, backend="torch")
    t0 = time.perf_counter()
    terms = cost.terms(torch.tensor(lk["poses"], dtype=dtype))
    assert time.perf_counter() - t0 < 120
    assert cost._geometry is not cost._geometry_tensors           # compiled, no eager fallback
    check_golden_terms(terms, lk, dtype)
    assert int(torch.argmin(terms.total)) == 60
