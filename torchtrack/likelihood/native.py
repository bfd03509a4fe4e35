"""Optional C++ CPU kernel for the likelihood's edge and silhouette terms.

:func:`native_terms` computes, per particle, what the torch path computes with
:func:`~.trapezoids.guard_trapezoids`, the segment counts of :mod:`.fused` and the fused sums
(edge and silhouette error sums, counts and means) straight from the unguarded trapezoids,
looping per trapezoid over its own counts (no padded slot grid, no materialised samples).
Sample positions follow the torch path operation by operation (``frac = k / n``,
``u = start + frac * delta``, ``col = trunc(u + 0.5)``, each step rounded in the input dtype;
the kernel is built with ``-ffp-contract=off`` so that no multiply-add is fused, and side
lengths are ``sqrt(fma(dy, dy, dx * dx))``, the rounding of ``torch.linalg.vector_norm`` over
two elements), so samples and counts are identical to the torch path's; the sums are
accumulated in float64 (the torch path sums in the input dtype: float32 means differ by
about 1e-7).

The kernel is plain C++ (no torch headers), built once with the system's ``g++`` into the
torch extensions folder (``~/.cache/torch_extensions``, or ``$TORCH_EXTENSIONS_DIR``), keyed
by a hash of its source, and loaded with :mod:`ctypes` (building takes about a second). It runs
in parallel over particles with OpenMP, using ``torch.get_num_threads()`` threads (the
OpenMP runtime is the one torch already loaded). Nothing requires it: where no compiler is
found or the build fails, :func:`available` is False (with one warning) and the cost uses the
torch path.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import torch

from .samples import MAX_SEGMENTS

assert MAX_SEGMENTS <= 4096, "the kernel's column buffer holds 4096 fractions"

_SOURCE = r"""
#include <algorithm>
#include <cmath>
#include <cstdint>

// The framework's segment count max(int(length / step + 0.5), minimum), capped at `cap`, with
// non-finite lengths counting as `minimum`; length = sqrt(fma(dy, dy, dx * dx)), the rounding
// of torch.linalg.vector_norm over two elements.
template <typename T>
static inline T segments(T dx, T dy, T step, T minimum, T cap) {
    const T length = std::sqrt(std::fma(dy, dy, dx * dx));
    const T q = std::floor(length / step + T(0.5));
    if (std::isnan(q)) return minimum;
    return q < minimum ? minimum : (q > cap ? cap : q);
}

// A sample at (u, v) reads map[int(v + 0.5), int(u + 0.5)] (C truncation) when
// 0 <= int(u + 0.5) < W and 0 <= int(v + 0.5) < H, i.e. -1 < u + 0.5 < W and -1 < v + 0.5 < H
// (NaN fails both); the casts to int64 truncate as std::trunc does, without a libm call.
template <typename T>
static void terms(const T* traps, const T* edge_err, const T* sil_err, int64_t N, int64_t V,
                  int64_t L, int64_t H, int64_t W, double edge_step, double sil_step,
                  double min_segments, double margin, double max_segments, T* out, int threads) {
    const T half = T(0.5), Wf = T(W), Hf = T(H), es_step = T(edge_step), ss_step = T(sil_step);
    const T lo = T(-margin), hi_u = T(W) + T(margin), hi_v = T(H) + T(margin);
    const T minimum = T(min_segments), cap = T(max_segments);
    const int64_t HW = H * W, max_cols = std::min<int64_t>((int64_t)max_segments, 4096);
    #pragma omp parallel for num_threads(threads) schedule(dynamic, 4) if (threads > 1 && N >= 32)
    for (int64_t n = 0; n < N; ++n) {
        T fks[4097];                    // k / n2 of one trapezoid's columns (n2 <= 4096)
        double es = 0.0, ss = 0.0;
        int64_t ec = 0, sc = 0;
        for (int64_t v = 0; v < V; ++v) {
            const T* E = edge_err + v * HW;
            const T* F = sil_err + v * HW;
            for (int64_t l = 0; l < L; ++l) {
                const T* p = traps + ((n * V + v) * L + l) * 8;
                // guard_trapezoids: a non-finite corner or one beyond the margin -> no samples
                bool ok = true;
                for (int c = 0; c < 4; ++c) {
                    const T u = p[2 * c], w = p[2 * c + 1];
                    ok = ok && std::isfinite(u) && std::isfinite(w) && u > lo && u < hi_u && w > lo && w < hi_v;
                }
                if (!ok) continue;
                const T x0 = p[0], y0 = p[1], x1 = p[2], y1 = p[3];
                const T x2 = p[4], y2 = p[5], x3 = p[6], y3 = p[7];
                // edge samples: sides p0 -> p1 and p2 -> p3, k = 0..n
                for (int s = 0; s < 2; ++s) {
                    const T sx = s ? x2 : x0, sy = s ? y2 : y0;
                    const T dx = (s ? x3 : x1) - sx, dy = (s ? y3 : y1) - sy;
                    const T cnt = segments(dx, dy, es_step, minimum, cap);
                    const int64_t kmax = (int64_t)cnt;
                    for (int64_t k = 0; k <= kmax; ++k) {
                        const T frac = T(k) / cnt;
                        const T cu = (sx + frac * dx) + half, cv = (sy + frac * dy) + half;
                        if (cu > T(-1) && cu < Wf && cv > T(-1) && cv < Hf) {   // 0 <= trunc < W, H
                            es += (double)E[(int64_t)cv * W + (int64_t)cu];
                            ++ec;
                        }
                    }
                }
                // silhouette grid: rows i = 0..n1 from a = p0 + (i/n1)(p1 - p0) to
                // b = p3 + (i/n1)(p2 - p3), points a + (k/n2)(b - a), k = 0..n2-1
                const T d1x = x1 - x0, d1y = y1 - y0, d2x = x2 - x3, d2y = y2 - y3;
                const T mx = half * (x0 + x1) - half * (x3 + x2), my = half * (y0 + y1) - half * (y3 + y2);
                const T c1 = segments(d1x, d1y, ss_step, minimum, cap);
                const T c2 = segments(mx, my, ss_step, minimum, cap);
                const int64_t imax = (int64_t)c1, kmax = std::min<int64_t>((int64_t)c2, max_cols);
                for (int64_t k = 0; k < kmax; ++k) fks[k] = T(k) / c2;
                for (int64_t i = 0; i <= imax; ++i) {
                    const T fi = T(i) / c1;
                    const T ax = x0 + fi * d1x, ay = y0 + fi * d1y;
                    const T bx = x3 + fi * d2x, by = y3 + fi * d2y;
                    const T abx = bx - ax, aby = by - ay;
                    for (int64_t k = 0; k < kmax; ++k) {
                        const T cu = (ax + fks[k] * abx) + half, cv = (ay + fks[k] * aby) + half;
                        if (cu > T(-1) && cu < Wf && cv > T(-1) && cv < Hf) {
                            ss += (double)F[(int64_t)cv * W + (int64_t)cu];
                            ++sc;
                        }
                    }
                }
            }
        }
        const T e_sum = T(es), e_n = T(ec), s_sum = T(ss), s_n = T(sc);
        T* o = out + n * 6;
        o[0] = ec > 0 ? e_sum / e_n : T(1);
        o[1] = sc > 0 ? s_sum / s_n : T(1);
        o[2] = e_sum; o[3] = e_n; o[4] = s_sum; o[5] = s_n;
    }
}

extern "C" {
void tt_terms_f32(const float* traps, const float* e, const float* f, int64_t N, int64_t V,
                  int64_t L, int64_t H, int64_t W, double es, double ss, double mn, double margin,
                  double cap, float* out, int threads) {
    terms<float>(traps, e, f, N, V, L, H, W, es, ss, mn, margin, cap, out, threads);
}
void tt_terms_f64(const double* traps, const double* e, const double* f, int64_t N, int64_t V,
                  int64_t L, int64_t H, int64_t W, double es, double ss, double mn, double margin,
                  double cap, double* out, int threads) {
    terms<double>(traps, e, f, N, V, L, H, W, es, ss, mn, margin, cap, out, threads);
}
}
"""

_FLAGS = ("-O3", "-shared", "-fPIC", "-std=c++17", "-ffp-contract=off", "-fno-fast-math")
_lib = None
_failed: str | None = None


def _build_dir() -> Path:
    root = os.environ.get("TORCH_EXTENSIONS_DIR")
    if root is None:
        from torch.utils.cpp_extension import get_default_build_root
        root = get_default_build_root()
    return Path(root) / "torchtrack_likelihood"


def _build() -> ctypes.CDLL:
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        raise RuntimeError("no C++ compiler (g++ / c++ / $CXX) found")
    key = hashlib.sha256((_SOURCE + " ".join(_FLAGS)).encode()).hexdigest()[:16]
    folder = _build_dir()
    lib = folder / f"terms_{key}.so"
    if not lib.exists():
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            src = Path(tmp) / "terms.cpp"
            src.write_text(_SOURCE)
            out = Path(tmp) / lib.name
            errors = []
            for omp in (("-fopenmp",), ()):                 # OpenMP if the compiler has it
                proc = subprocess.run([cxx, *_FLAGS, *omp, str(src), "-o", str(out)],
                                      capture_output=True, text=True, timeout=120)
                if proc.returncode == 0:
                    break
                errors.append(proc.stderr.strip()[-400:])
            else:
                raise RuntimeError(f"{cxx} failed: {errors[0]}")
            os.replace(out, lib)                            # atomic: parallel builds are safe
    handle = ctypes.CDLL(str(lib))
    i64, ptr = ctypes.c_int64, ctypes.c_void_p
    f64 = ctypes.c_double
    for name in ("tt_terms_f32", "tt_terms_f64"):
        fn = getattr(handle, name)
        fn.argtypes = [ptr] * 3 + [i64] * 5 + [f64] * 5 + [ptr, ctypes.c_int]
        fn.restype = None
    return handle


def available() -> bool:
    """Whether the C++ kernel is built (building it on first call); never raises."""
    global _lib, _failed
    if _lib is None and _failed is None:
        try:
            _lib = _build()
        except Exception as exc:  # noqa: BLE001 - any failure means: use the torch path
            _failed = f"{type(exc).__name__}: {exc}"
            warnings.warn(f"torchtrack.likelihood: C++ kernel unavailable ({_failed}); "
                          "using the torch path", RuntimeWarning, stacklevel=2)
    return _lib is not None


def native_terms(traps: torch.Tensor, edge_err: torch.Tensor, sil_err: torch.Tensor, *,
                 edge_step: float = 5.0, silhouette_step: float = 10.0, min_segments: int = 4,
                 margin: float | None = None) -> torch.Tensor:
    """Edge and silhouette terms of N particles with the C++ kernel (CPU, float32 / float64).

    Does in one pass what the torch path does with :func:`~.trapezoids.guard_trapezoids`,
    :func:`~.fused.edge_counts`, :func:`~.fused.silhouette_counts` and the fused sums.

    Args:
        traps: [N, V, L, 4, 2] trapezoid corners (unguarded: degenerate ones, as
            :func:`~.trapezoids.guard_trapezoids` defines them with ``margin``, add nothing).
        edge_err, sil_err: [V, H, W] per-pixel errors ``(1 - E)^2`` and ``1 - F``.
    Returns:
        [N, 6] (edge mean, silhouette mean, edge error sum, edge count, silhouette error sum,
        silhouette count) in the traps' dtype; a mean is 1 where its count is 0.
    """
    if not available():
        raise RuntimeError(f"C++ likelihood kernel unavailable: {_failed}")
    dtype = traps.dtype
    if dtype not in (torch.float32, torch.float64) or traps.device.type != "cpu":
        raise ValueError(f"native_terms: expected float32/float64 CPU tensors, got {dtype} on {traps.device}")
    if traps.dim() != 5 or traps.shape[-2:] != (4, 2):
        raise ValueError(f"native_terms: expected traps [N, V, L, 4, 2], got {list(traps.shape)}")
    N, V, L = traps.shape[:3]
    H, W = edge_err.shape[-2:]
    if edge_err.shape != (V, H, W) or sil_err.shape != (V, H, W):
        raise ValueError(f"native_terms: expected maps [{V}, H, W], got {list(edge_err.shape)} "
                         f"and {list(sil_err.shape)}")
    m = float(max(H, W)) if margin is None else float(margin)
    args = [t.detach().to(dtype).contiguous() for t in (traps, edge_err, sil_err)]
    out = torch.empty(N, 6, dtype=dtype)
    fn = _lib.tt_terms_f32 if dtype == torch.float32 else _lib.tt_terms_f64
    fn(*(a.data_ptr() for a in args), N, V, L, H, W, float(edge_step), float(silhouette_step),
       float(min_segments), m, float(MAX_SEGMENTS), out.data_ptr(), torch.get_num_threads())
    return out
