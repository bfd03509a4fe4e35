"""Optional C++ CPU kernels of the likelihood: the edge and silhouette sums, and the whole cost.

Two entry points share the per-trapezoid sums:

- :func:`native_terms` computes, per particle, what the torch path computes with
  :func:`~.trapezoids.guard_trapezoids`, the segment counts of :mod:`.fused` and the fused sums
  (edge and silhouette error sums, counts and means) straight from the unguarded trapezoids,
  looping per trapezoid over its own counts (no padded slot grid, no materialised samples)
  (``PoseCost(backend="cpp")``);
- :func:`native_cost` computes the WHOLE cost of N particles in one call, straight from the
  particles: forward kinematics, the geometry test, the outline trapezoids and their
  projection, the guard, the same sums and the two-way silhouette term, from constants packed
  once by :func:`pack_cost` (``PoseCost(backend="native")``, the CPU default). At the tracker's
  small batches (N = 10) the torch path's cost is almost all per-operation dispatch overhead
  (~200 small operations); this is one ctypes call.

Sample positions follow the torch path operation by operation (``frac = k / n``,
``u = start + frac * delta``, ``col = trunc(u + 0.5)``, each step rounded in the trapezoids'
dtype; the kernel is built with ``-ffp-contract=off`` so that no multiply-add is fused, and
side lengths are ``sqrt(fma(dy, dy, dx * dx))``, the rounding of ``torch.linalg.vector_norm``
over two elements), so samples and counts are identical to the torch path's; the sums are
accumulated in float64 (the torch path sums in the input dtype: float32 means differ by
about 1e-7). :func:`native_terms` works in the trapezoids' dtype; :func:`native_cost` computes
all its geometry in float64 whatever the particles' dtype, so with float32 particles and maps
its counts are the float64 torch path's and its means differ from that path's only by the
float32 maps. Its two-way term is smooth and needs no bit-exact rounding: its inner loop uses
fused multiply-adds and AVX-512 / AVX2 where the CPU has them (picked at load) and agrees with
the torch path's to about 1e-15.

The kernels are plain C++ (no torch headers), built once with the system's ``g++`` into the
torch extensions folder (``~/.cache/torch_extensions``, or ``$TORCH_EXTENSIONS_DIR``), keyed
by a hash of their source, and loaded with :mod:`ctypes` (building takes a few seconds). They
run in parallel over particles with OpenMP when N >= 32, using ``torch.get_num_threads()``
threads (the OpenMP runtime is the one torch already loaded). Nothing requires them: where no
compiler is found or the build fails, :func:`available` is False (with one warning) and the
cost uses the torch path.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from .samples import MAX_SEGMENTS

assert MAX_SEGMENTS <= 4096, "the kernel's column buffer holds 4096 fractions"

_SOURCE = r"""
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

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

// Constants of the sample layout and the image, in the trapezoids' dtype T.
template <typename T>
struct SampleParams {
    T half, Wf, Hf, es_step, ss_step, lo, hi_u, hi_v, minimum, cap;
    int64_t H, W, HW, max_cols;
    SampleParams(int64_t H_, int64_t W_, double edge_step, double sil_step, double min_segments,
                 double margin, double max_segments)
        : half(T(0.5)), Wf(T(W_)), Hf(T(H_)), es_step(T(edge_step)), ss_step(T(sil_step)),
          lo(T(-margin)), hi_u(T(W_) + T(margin)), hi_v(T(H_) + T(margin)),
          minimum(T(min_segments)), cap(T(max_segments)), H(H_), W(W_), HW(H_ * W_),
          max_cols(std::min<int64_t>((int64_t)max_segments, 4096)) {}
};

// The edge and silhouette sums of ONE particle: traps [V, L, 4, 2] (unguarded: a trapezoid
// with a non-finite corner or one beyond the margin adds nothing, as guard_trapezoids), maps
// [V, H, W] of type M; fks a scratch buffer of 4097 T. Sums in float64.
// A sample at (u, v) reads map[int(v + 0.5), int(u + 0.5)] (C truncation) when
// 0 <= int(u + 0.5) < W and 0 <= int(v + 0.5) < H, i.e. -1 < u + 0.5 < W and -1 < v + 0.5 < H
// (NaN fails both); the casts to int64 truncate as std::trunc does, without a libm call.
template <typename T, typename M>
static inline void trapezoid_sums(const T* traps, const M* edge_err, const M* sil_err, int64_t V,
                                  int64_t L, const SampleParams<T>& sp, T* fks, double& es,
                                  int64_t& ec, double& ss, int64_t& sc) {
    const T half = sp.half, Wf = sp.Wf, Hf = sp.Hf, es_step = sp.es_step, ss_step = sp.ss_step;
    const T lo = sp.lo, hi_u = sp.hi_u, hi_v = sp.hi_v, minimum = sp.minimum, cap = sp.cap;
    const int64_t W = sp.W, HW = sp.HW, max_cols = sp.max_cols;
    es = 0.0; ss = 0.0; ec = 0; sc = 0;
    for (int64_t v = 0; v < V; ++v) {
        const M* E = edge_err + v * HW;
        const M* F = sil_err + v * HW;
        for (int64_t l = 0; l < L; ++l) {
            const T* p = traps + (v * L + l) * 8;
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
}

// native_terms: the sums of N particles from their trapezoids [N, V, L, 4, 2] -> out [N, 6].
template <typename T>
static void terms(const T* traps, const T* edge_err, const T* sil_err, int64_t N, int64_t V,
                  int64_t L, int64_t H, int64_t W, double edge_step, double sil_step,
                  double min_segments, double margin, double max_segments, T* out, int threads) {
    const SampleParams<T> sp(H, W, edge_step, sil_step, min_segments, margin, max_segments);
    #pragma omp parallel for num_threads(threads) schedule(dynamic, 4) if (threads > 1 && N >= 32)
    for (int64_t n = 0; n < N; ++n) {
        T fks[4097];                    // k / n2 of one trapezoid's columns (n2 <= 4096)
        double es, ss;
        int64_t ec, sc;
        trapezoid_sums<T, T>(traps + n * V * L * 8, edge_err, sil_err, V, L, sp, fks, es, ec, ss, sc);
        const T e_sum = T(es), e_n = T(ec), s_sum = T(ss), s_n = T(sc);
        T* o = out + n * 6;
        o[0] = ec > 0 ? e_sum / e_n : T(1);
        o[1] = sc > 0 ? s_sum / s_n : T(1);
        o[2] = e_sum; o[3] = e_n; o[4] = s_sum; o[5] = s_n;
    }
}

// ---------------------------------------------------------------- native_cost: the whole cost
// The packed constants (pack_cost in native.py writes them; the header's order is HEADER
// there): ints = [header (H_COUNT), int tables], reals = float64 tables; each *_OFF entry is
// the start of its table in ints or reals.
enum Header : int {
    H_NF, H_NC, H_V, H_H, H_W, H_NP, H_SA, H_SB, H_NPTS,
    H_ANGLE_OFF, H_ORDER_OFF, H_CONE_FRAME_OFF, H_PAIR_A_OFF, H_PAIR_B_OFF, H_VIEW_PTS_OFF,
    H_PARAMS_OFF, H_AR_OFF, H_A_OFF, H_B_OFF, H_COLS_OFF, H_COEF_OFF, H_HEIGHT_OFF,
    H_OFFA_OFF, H_OFFB_OFF, H_R2_OFF, H_EYE_OFF, H_RCAM_OFF, H_TCAM_OFF, H_K_OFF, H_DIST_OFF,
    H_PTS_OFF, H_COUNT
};
// params (reals at H_PARAMS_OFF)
enum Param : int {
    P_EDGE_STEP, P_SIL_STEP, P_MIN_SEGMENTS, P_MARGIN, P_MAX_SEGMENTS, P_TAU, P_INV_DEPTH_EPS,
    P_OFF_IMAGE, P_NUM_POINTS, P_COUNT
};
enum Flags : int64_t { F_REJECT_INVALID = 1, F_BIDIRECTIONAL = 2 };
constexpr int MAX_FRAMES = 32, MAX_CONES = 32;
// |x| beyond which 1 + exp(-|x|) rounds to 1 in float64 (exp(-37) = 8.5e-17 < 2^-53)
constexpr double LOGSIG_CUT = 37.0;

struct Pack {
    int64_t NF, NC, V, H, W, NP, SA, SB, NPTS;
    const int64_t *angle, *order, *cone_frame, *pair_a, *pair_b, *view_pts;
    const double *params, *AR, *a, *b, *cols, *coef, *height, *offa, *offb, *r2;
    const double *eye, *Rc, *tc, *K, *dist, *pts;
    Pack(const int64_t* I, const double* D)
        : NF(I[H_NF]), NC(I[H_NC]), V(I[H_V]), H(I[H_H]), W(I[H_W]), NP(I[H_NP]), SA(I[H_SA]),
          SB(I[H_SB]), NPTS(I[H_NPTS]),
          angle(I + I[H_ANGLE_OFF]), order(I + I[H_ORDER_OFF]), cone_frame(I + I[H_CONE_FRAME_OFF]),
          pair_a(I + I[H_PAIR_A_OFF]), pair_b(I + I[H_PAIR_B_OFF]), view_pts(I + I[H_VIEW_PTS_OFF]),
          params(D + I[H_PARAMS_OFF]), AR(D + I[H_AR_OFF]), a(D + I[H_A_OFF]), b(D + I[H_B_OFF]),
          cols(D + I[H_COLS_OFF]), coef(D + I[H_COEF_OFF]), height(D + I[H_HEIGHT_OFF]),
          offa(D + I[H_OFFA_OFF]), offb(D + I[H_OFFB_OFF]), r2(D + I[H_R2_OFF]),
          eye(D + I[H_EYE_OFF]), Rc(D + I[H_RCAM_OFF]), tc(D + I[H_TCAM_OFF]), K(D + I[H_K_OFF]),
          dist(D + I[H_DIST_OFF]), pts(D + I[H_PTS_OFF]) {}
};

// The two-way term needs no bit-exact rounding (it is smooth; agreement to ~1e-15 is the
// aim), so its inner loop uses fused multiply-adds where the CPU has them: madd<true> is
// fma(a, b, c), madd<false> a * b + c (rounded twice: -ffp-contract=off).
template <bool FMA>
static inline double madd(double a, double b, double c) {
    if constexpr (FMA) return __builtin_fma(a, b, c);
    else return a * b + c;
}

// exp(-a) for 0 <= a <= 700, branch-free (vectorisable): -a = k ln 2 + r with k an integer
// (Cody-Waite split of ln 2: k * LN2_HI is exact), exp(r) by its Taylor series to r^12
// (|r| <= ln 2 / 2: truncation < 2e-16 relative), 2^k from the exponent bits. Relative error
// a few 1e-16.
template <bool FMA>
static inline double exp_neg(double a) {
    const double SHIFT = 6755399441055744.0;                          // 1.5 * 2^52
    const double y = -a;
    const double t = madd<FMA>(y, 1.4426950408889634, SHIFT);          // SHIFT + round(y / ln 2)
    const double k = t - SHIFT;
    const double r = madd<FMA>(-k, 1.42860682030941723212e-6, madd<FMA>(-k, 6.93145751953125e-1, y));
    double p = 2.08767569878680989792e-9;                             // 1 / 12!
    p = madd<FMA>(p, r, 2.50521083854417187751e-8);                   // 1 / 11!
    p = madd<FMA>(p, r, 2.75573192239858906526e-7);
    p = madd<FMA>(p, r, 2.75573192239858906526e-6);
    p = madd<FMA>(p, r, 2.48015873015873015873e-5);
    p = madd<FMA>(p, r, 1.98412698412698412698e-4);
    p = madd<FMA>(p, r, 1.38888888888888888889e-3);
    p = madd<FMA>(p, r, 8.33333333333333333333e-3);
    p = madd<FMA>(p, r, 4.16666666666666666667e-2);
    p = madd<FMA>(p, r, 1.66666666666666666667e-1);
    p = madd<FMA>(p, r, 0.5);
    p = madd<FMA>(p, r, 1.0);
    p = madd<FMA>(p, r, 1.0);
    int64_t bits;
    std::memcpy(&bits, &t, 8);
    const int64_t e = (bits - 0x4338000000000000LL + 1023) << 52;     // 2^k
    double scale;
    std::memcpy(&scale, &e, 8);
    return p * scale;
}

// One projected cone's share of the two-way term at M foreground points (u pu, v pv): with
// x = d / tau, d = the largest signed distance to the 4 edge lines (nx, ny, cc; given already
// divided by tau), neg += min(x, 0) and prod *= 1 + exp(-|x|) (the factor is exactly 1 where
// |x| >= LOGSIG_CUT).
template <bool FMA>
static inline void cover_points_impl(const double* __restrict__ pu, const double* __restrict__ pv,
                                     int64_t M, const double* nx, const double* ny, const double* cc,
                                     double* __restrict__ neg, double* __restrict__ prod) {
    const double ax0 = nx[0], ax1 = nx[1], ax2 = nx[2], ax3 = nx[3];
    const double ay0 = ny[0], ay1 = ny[1], ay2 = ny[2], ay3 = ny[3];
    const double c0 = cc[0], c1 = cc[1], c2 = cc[2], c3 = cc[3];
    for (int64_t m = 0; m < M; ++m) {
        const double u = pu[m], w = pv[m];
        const double d01 = std::max(madd<FMA>(ax0, u, madd<FMA>(ay0, w, c0)), madd<FMA>(ax1, u, madd<FMA>(ay1, w, c1)));
        const double d23 = std::max(madd<FMA>(ax2, u, madd<FMA>(ay2, w, c2)), madd<FMA>(ax3, u, madd<FMA>(ay3, w, c3)));
        const double x = std::max(d01, d23);
        const double a = std::fabs(x);
        neg[m] += std::min(x, 0.0);
        const double z = exp_neg<FMA>(std::min(a, 64.0));
        prod[m] = madd<FMA>(prod[m], a < LOGSIG_CUT ? z : 0.0, prod[m]);
    }
}

// The uncovered share of each of M points: neg[m] <- exp(neg[m]) / prod[m] (neg <= 0; exp of
// neg < -700 is taken as 0 instead of a value below 1e-304).
template <bool FMA>
static inline void uncovered_impl(int64_t M, double* __restrict__ neg, const double* __restrict__ prod) {
    for (int64_t m = 0; m < M; ++m) {
        const double a = -neg[m];
        const double z = exp_neg<FMA>(std::min(a, 700.0));
        neg[m] = (a < 700.0 ? z : 0.0) / prod[m];
    }
}

// Each inner loop of the two-way term compiled for AVX-512, AVX2 (both with FMA) and the
// baseline; the widest the CPU runs is picked once at load.
struct Cover {
    void (*points)(const double*, const double*, int64_t, const double*, const double*,
                   const double*, double*, double*);
    void (*uncovered)(int64_t, double*, const double*);
};
#define TT_COVER_VARIANT(NAME, ATTR, FMA)                                                        \
    ATTR static void NAME##_points(const double* pu, const double* pv, int64_t M,              \
                                   const double* nx, const double* ny, const double* cc,       \
                                   double* neg, double* prod) {                                 \
        cover_points_impl<FMA>(pu, pv, M, nx, ny, cc, neg, prod);                              \
    }                                                                                           \
    ATTR static void NAME##_uncovered(int64_t M, double* neg, const double* prod) {             \
        uncovered_impl<FMA>(M, neg, prod);                                                      \
    }
TT_COVER_VARIANT(cover_base, , false)
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
TT_COVER_VARIANT(cover_avx512, __attribute__((target("avx512f,avx2,fma"))), true)
TT_COVER_VARIANT(cover_avx2, __attribute__((target("avx2,fma"))), true)
#endif
static Cover pick_cover() {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("fma"))
        return {cover_avx512_points, cover_avx512_uncovered};
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
        return {cover_avx2_points, cover_avx2_uncovered};
#endif
    return {cover_base_points, cover_base_uncovered};
}
static const Cover cover = pick_cover();

// euler_zxy_cs: Rz(z) Rx(x) Ry(y) of the angles (x, y, z), row-major
static inline void euler_zxy(double x, double y, double z, double* E) {
    const double cx = std::cos(x), cy = std::cos(y), cz = std::cos(z);
    const double sx = std::sin(x), sy = std::sin(y), sz = std::sin(z);
    const double szsx = sz * sx, czsx = cz * sx;
    E[0] = cz * cy - szsx * sy; E[1] = -sz * cx; E[2] = cz * sy + szsx * cy;
    E[3] = sz * cy + czsx * sy; E[4] = cz * cx;  E[5] = sz * sy - czsx * cy;
    E[6] = -cx * sy;            E[7] = sx;       E[8] = cx * cy;
}

// One particle's whole cost, geometry in float64: out8 = (edge mean, silhouette mean, edge
// sum, edge count, silhouette sum, silhouette count, invalid 0/1, bidirectional or 0).
// traps: scratch [V, NC, 4, 2]; fks: scratch [4097]; neg, prod: scratch [max points of a view].
template <typename T>
static void cost_one(const T* pose, const Pack& P, const T* edge_err, const T* sil_err,
                     const SampleParams<double>& sp, int64_t flags, double* traps, double* fks,
                     double* neg, double* prod, T* out8) {
    const int64_t NF = P.NF, NC = P.NC, V = P.V;
    // 1. forward kinematics (lean_frames + BodyModel.forward): frame 0 = Trans(t) E(r); a
    //    child = parent * A * E^-1 * B, frames computed in the tree plan's order
    double R[MAX_FRAMES][9], t[MAX_FRAMES][3];
    auto angle = [&](int64_t f, int j) {
        const int64_t i = P.angle[f * 3 + j];
        return i < 31 ? (double)pose[i] : 0.0;                          // 31: the zero angle
    };
    euler_zxy(angle(0, 0), angle(0, 1), angle(0, 2), R[0]);
    t[0][0] = (double)pose[3]; t[0][1] = (double)pose[4]; t[0][2] = (double)pose[5];
    for (int64_t s = 0; s < NF - 1; ++s) {
        const int64_t f = P.order[2 * s], pf = P.order[2 * s + 1], i = f - 1;
        double E[9], Rl[9], tl[3];
        euler_zxy(angle(f, 0), angle(f, 1), angle(f, 2), E);
        const double* A = P.AR + i * 9;
        for (int r = 0; r < 3; ++r)                                     // R_local = A_R E^T
            for (int c = 0; c < 3; ++c)
                Rl[r * 3 + c] = A[r * 3] * E[c * 3] + A[r * 3 + 1] * E[c * 3 + 1] + A[r * 3 + 2] * E[c * 3 + 2];
        const double* bb = P.b + i * 3;
        for (int r = 0; r < 3; ++r)                                     // t_local = R_local b + a
            tl[r] = Rl[r * 3] * bb[0] + Rl[r * 3 + 1] * bb[1] + Rl[r * 3 + 2] * bb[2] + P.a[i * 3 + r];
        const double* Rp = R[pf];
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c)
                R[f][r * 3 + c] = Rp[r * 3] * Rl[c] + Rp[r * 3 + 1] * Rl[3 + c] + Rp[r * 3 + 2] * Rl[6 + c];
            t[f][r] = Rp[r * 3] * tl[0] + Rp[r * 3 + 1] * tl[1] + Rp[r * 3 + 2] * tl[2] + t[pf][r];
        }
    }
    // cone frames: rotation columns scaled by the cone's column scales, origin
    double A[MAX_CONES][9], O[MAX_CONES][3];
    for (int64_t c = 0; c < NC; ++c) {
        const int64_t f = P.cone_frame[c];
        for (int r = 0; r < 3; ++r) {
            for (int j = 0; j < 3; ++j) A[c][r * 3 + j] = R[f][r * 3 + j] * P.cols[c * 3 + j];
            O[c][r] = t[f][r];
        }
    }
    // 2. self_intersecting: spheres along the tested pairs overlap ((ra + rb)^2 > d^2; the
    //    packed r2 is -inf where the pair of spheres is not tested)
    bool invalid = false;
    if (flags & F_REJECT_INVALID) {
        const int64_t SA = P.SA, SB = P.SB;
        std::vector<double> cb(3 * SB);
        for (int64_t p = 0; p < P.NP && !invalid; ++p) {
            const int64_t ia = P.pair_a[p], ib = P.pair_b[p];
            for (int64_t j = 0; j < SB; ++j) {
                const double o = P.offb[p * SB + j];
                for (int r = 0; r < 3; ++r) cb[3 * j + r] = O[ib][r] + o * A[ib][r * 3 + 2];
            }
            for (int64_t i = 0; i < SA && !invalid; ++i) {
                const double o = P.offa[p * SA + i];
                const double ca0 = O[ia][0] + o * A[ia][2], ca1 = O[ia][1] + o * A[ia][5],
                             ca2 = O[ia][2] + o * A[ia][8];
                const double* r2 = P.r2 + (p * SA + i) * SB;
                for (int64_t j = 0; j < SB; ++j) {
                    double d = ca0 - cb[3 * j], d2 = d * d;
                    d = ca1 - cb[3 * j + 1]; d2 = d2 + d * d;
                    d = ca2 - cb[3 * j + 2]; d2 = d2 + d * d;
                    if (r2[j] > d2) { invalid = true; break; }
                }
            }
        }
    }
    // 3. outline trapezoids (trapezoid_corners_world), world_to_camera, project_points with
    //    the 1/Z clamp and nan_to_num, distortion; then guard_trapezoids
    const double inv_eps = P.params[P_INV_DEPTH_EPS], off_image = P.params[P_OFF_IMAGE];
    const double margin = P.params[P_MARGIN];
    for (int64_t v = 0; v < V; ++v) {
        const double* eye = P.eye + v * 3;
        const double* Rv = P.Rc + v * 9;
        const double* tv = P.tc + v * 3;
        const double* K = P.K + v * 9;
        const double k1 = P.dist[v * 5], k2 = P.dist[v * 5 + 1], p1 = P.dist[v * 5 + 2],
                     p2 = P.dist[v * 5 + 3], k3 = P.dist[v * 5 + 4];
        for (int64_t l = 0; l < NC; ++l) {
            const double* Al = A[l];
            const double* o = O[l];
            const double rel0 = eye[0] - o[0], rel1 = eye[1] - o[1], rel2 = eye[2] - o[2];
            double e[2], d[2], D[3];
            for (int j = 0; j < 2; ++j) {                               // e = S^-2 A^T rel
                const double s2 = Al[j] * Al[j] + Al[3 + j] * Al[3 + j] + Al[6 + j] * Al[6 + j];
                e[j] = (Al[j] * rel0 + Al[3 + j] * rel1 + Al[6 + j] * rel2) * (1.0 / s2);
            }
            const double norm = std::sqrt(std::fma(e[1], e[1], e[0] * e[0]));
            d[0] = e[1] / norm; d[1] = -e[0] / norm;
            for (int r = 0; r < 3; ++r) D[r] = Al[r * 3] * d[0] + Al[r * 3 + 1] * d[1];
            double* q = traps + (v * NC + l) * 8;
            bool ok = true;
            for (int k = 0; k < 4; ++k) {
                const double h = P.height[l * 4 + k], cf = P.coef[l * 4 + k];
                double w[3];
                for (int r = 0; r < 3; ++r) w[r] = (o[r] + h * Al[r * 3 + 2]) + cf * D[r];
                double cam[3];
                for (int r = 0; r < 3; ++r)
                    cam[r] = (Rv[r * 3] * w[0] + Rv[r * 3 + 1] * w[1] + Rv[r * 3 + 2] * w[2]) + tv[r];
                double iz = 1.0 / cam[2];
                iz = std::isnan(iz) ? 0.0 : std::min(std::max(iz, -inv_eps), inv_eps);
                const double x = cam[0] * iz, y = cam[1] * iz;
                const double x2 = x * x, y2 = y * y, xy2 = 2.0 * x * y, r2 = x2 + y2;
                const double radial = (k1 + r2 * (k2 + r2 * k3)) * r2 + 1.0;
                const double xd = (p1 * xy2 + x * radial) + p2 * (r2 + 2.0 * x2);
                const double yd = (p2 * xy2 + y * radial) + p1 * (r2 + 2.0 * y2);
                const double u = (K[2] + K[0] * xd) + K[1] * yd;
                const double vv = K[5] + K[4] * yd;
                q[2 * k] = u; q[2 * k + 1] = vv;
                ok = ok && std::isfinite(u) && std::isfinite(vv) && u > -margin && u < sp.Wf + margin
                     && vv > -margin && vv < sp.Hf + margin;
            }
            if (!ok) for (int k = 0; k < 8; ++k) q[k] = off_image;      // guard_trapezoids
        }
    }
    // 4. the edge and silhouette sums (the guard above leaves nothing for them to skip twice)
    double es, ss;
    int64_t ec, sc;
    trapezoid_sums<double, T>(traps, edge_err, sil_err, V, NC, sp, fks, es, ec, ss, sc);
    // 5. the two-way silhouette term on the guarded trapezoids: per foreground point,
    //    uncovered = exp(sum over cones of logsigmoid(d / tau)), d = the largest signed
    //    distance to the 4 edge lines; logsigmoid(x) = min(x, 0) - log1p(exp(-|x|)), summed as
    //    sum min(x, 0) - log(prod (1 + exp(-|x|))) (each factor in (1, 2], no overflow), so
    //    uncovered = exp(sum min(x, 0)) / prod; factors with |x| > LOGSIG_CUT are exactly 1.
    double bidir = 0.0;
    if (flags & F_BIDIRECTIONAL) {
        const double tau = P.params[P_TAU];
        double total = 0.0;
        for (int64_t v = 0; v < V; ++v) {
            const int64_t m0 = P.view_pts[v], m1 = P.view_pts[v + 1], M = m1 - m0;
            if (M <= 0) continue;
            const double* pu = P.pts + m0;                              // u of the view's points
            const double* pv = P.pts + P.NPTS + m0;                     // v
            for (int64_t m = 0; m < M; ++m) { neg[m] = 0.0; prod[m] = 1.0; }
            for (int64_t l = 0; l < NC; ++l) {
                const double* q = traps + (v * NC + l) * 8;
                double ex[4], ey[4], nx[4], ny[4], cc[4], area = 0.0;
                for (int k = 0; k < 4; ++k) {
                    const int k1 = (k + 1) & 3;
                    ex[k] = q[2 * k1] - q[2 * k]; ey[k] = q[2 * k1 + 1] - q[2 * k + 1];
                    area += q[2 * k] * ey[k] - q[2 * k + 1] * ex[k];
                }
                const double sign = area < 0 ? -1.0 : 1.0;
                for (int k = 0; k < 4; ++k) {
                    const double len = std::max(std::sqrt(std::fma(ey[k], ey[k], ex[k] * ex[k])), 1e-9);
                    nx[k] = sign * ey[k] / len;
                    ny[k] = -sign * ex[k] / len;
                    cc[k] = -(nx[k] * q[2 * k] + ny[k] * q[2 * k + 1]);
                    nx[k] /= tau; ny[k] /= tau; cc[k] /= tau;            // lines of x = d / tau
                }
                cover.points(pu, pv, M, nx, ny, cc, neg, prod);
            }
            cover.uncovered(M, neg, prod);
            for (int64_t m = 0; m < M; ++m) total += neg[m];
        }
        bidir = total / P.params[P_NUM_POINTS];
    }
    out8[0] = T(ec > 0 ? es / double(ec) : 1.0);
    out8[1] = T(sc > 0 ? ss / double(sc) : 1.0);
    out8[2] = T(es); out8[3] = T(ec); out8[4] = T(ss); out8[5] = T(sc);
    out8[6] = T(invalid ? 1.0 : 0.0);
    out8[7] = T(bidir);
}

template <typename T>
static void cost(const T* particles, int64_t N, const int64_t* ints, const double* reals,
                 const T* edge_err, const T* sil_err, T* out, int64_t flags, int threads) {
    const Pack P(ints, reals);
    const double* prm = P.params;
    const SampleParams<double> sp(P.H, P.W, prm[P_EDGE_STEP], prm[P_SIL_STEP], prm[P_MIN_SEGMENTS],
                                  prm[P_MARGIN], prm[P_MAX_SEGMENTS]);
    int64_t max_pts = 1;
    for (int64_t v = 0; v < P.V; ++v) max_pts = std::max(max_pts, P.view_pts[v + 1] - P.view_pts[v]);
    #pragma omp parallel num_threads(threads) if (threads > 1 && N >= 32)
    {
        std::vector<double> traps(P.V * P.NC * 8), fks(4097), neg(max_pts), prod(max_pts);
        #pragma omp for schedule(dynamic, 4)
        for (int64_t n = 0; n < N; ++n)
            cost_one<T>(particles + n * 31, P, edge_err, sil_err, sp, flags, traps.data(), fks.data(),
                        neg.data(), prod.data(), out + n * 8);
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
void tt_cost_f32(const float* x, int64_t N, const int64_t* ints, const double* reals,
                 const float* e, const float* f, float* out, int64_t flags, int threads) {
    cost<float>(x, N, ints, reals, e, f, out, flags, threads);
}
void tt_cost_f64(const double* x, int64_t N, const int64_t* ints, const double* reals,
                 const double* e, const double* f, double* out, int64_t flags, int threads) {
    cost<double>(x, N, ints, reals, e, f, out, flags, threads);
}
int64_t tt_cost_layout(int64_t which) {       // the header and params sizes, checked at load
    return which == 0 ? (int64_t)H_COUNT : (int64_t)P_COUNT;
}
int64_t tt_cost_limits(int64_t which) {
    return which == 0 ? (int64_t)MAX_FRAMES : (int64_t)MAX_CONES;
}
}
"""

_FLAGS = ("-O3", "-shared", "-fPIC", "-std=c++17", "-ffp-contract=off", "-fno-fast-math", "-fno-trapping-math")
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
    for name in ("tt_cost_f32", "tt_cost_f64"):
        fn = getattr(handle, name)
        fn.argtypes = [ptr, i64, ptr, ptr, ptr, ptr, ptr, i64, ctypes.c_int]
        fn.restype = None
    for name in ("tt_cost_layout", "tt_cost_limits"):
        getattr(handle, name).argtypes = [i64]
        getattr(handle, name).restype = i64
    layout = (handle.tt_cost_layout(0), handle.tt_cost_layout(1), handle.tt_cost_limits(0),
              handle.tt_cost_limits(1))
    if layout != (len(HEADER), len(PARAMS), _MAX_FRAMES, _MAX_CONES):
        raise RuntimeError(f"kernel layout {layout} != {(len(HEADER), len(PARAMS), _MAX_FRAMES, _MAX_CONES)}")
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


# ------------------------------------------------------------------ the whole cost in one call
#: The packed header of :func:`native_cost` (the kernel's ``Header`` enum, same order): the
#: dimensions, then the start of each int64 table in ``ints`` and of each float64 table in
#: ``reals``.
HEADER = ("NF", "NC", "V", "H", "W", "NP", "SA", "SB", "NPTS",
          "angle_index", "order", "cone_frame", "pair_a", "pair_b", "view_points",
          "params", "A_R", "a", "b", "col_scale", "coef", "height", "off_a", "off_b", "r2",
          "eye", "R", "t", "K", "dist", "points")
#: The float64 parameters (the kernel's ``Param`` enum, same order).
PARAMS = ("edge_step", "silhouette_step", "min_segments", "margin", "max_segments", "tau",
          "inv_depth_eps", "off_image", "num_points")
_INT_TABLES = HEADER[9:15]
_REAL_TABLES = HEADER[15:]
_MAX_FRAMES = _MAX_CONES = 32          # the kernel's MAX_FRAMES, MAX_CONES


@dataclass(frozen=True, eq=False)
class CostPack:
    """The constants of :func:`native_cost`, packed once (contiguous CPU tensors).

    Attributes:
        ints: [I] int64, the header (:data:`HEADER`) then the int tables: angle_index
            [F, 3] (31 = the zero angle), order [F - 1, 2] (frame, parent frame) in computation
            order, cone_frame [C], pair_a [P], pair_b [P], view_points [V + 1] (start of each
            view's foreground points).
        reals: [R] float64: params (:data:`PARAMS`), A_R [F - 1, 3, 3], a [F - 1, 3],
            b [F - 1, 3], col_scale [C, 3], coef [C, 4], height [C, 4] (outline constants),
            off_a [P, Sa], off_b [P, Sb], r2 [P, Sa, Sb] (-inf where a sphere pair is not
            tested), eye [V, 3], R [V, 3, 3], t [V, 3], K [V, 3, 3], dist [V, 5], points
            [2, Q] (u row, v row) of the Q valid foreground points, by view.
        edge_err, sil_err: [V, H, W] per-pixel errors ``(1 - E)^2`` and ``1 - F`` (the
            cost's dtype, float32 or float64: the particles and the result share it).
        has_points: whether foreground points are packed (the two-way term needs them).
    """

    ints: torch.Tensor
    reals: torch.Tensor
    edge_err: torch.Tensor
    sil_err: torch.Tensor
    has_points: bool

    @property
    def dtype(self) -> torch.dtype:
        return self.edge_err.dtype

    def header(self) -> dict[str, int]:
        """The header as a dict (name -> value), for inspection."""
        return dict(zip(HEADER, self.ints[:len(HEADER)].tolist()))


def _tree_order(tree) -> torch.Tensor:
    """[F - 1, 2] (frame, parent frame) of the lean tree's plan, in computation order."""
    order = [0]
    rows = []
    k = 0
    while f"level{k}_parents" in tree:
        for pos, loc in zip(tree[f"level{k}_parents"].tolist(), tree[f"level{k}_locals"].tolist()):
            frame = loc + 1                                   # local i is frame i + 1
            rows.append((frame, order[pos]))
            order.append(frame)
        k += 1
    inverse = tree["frame_inverse"].tolist()
    if sorted(order) != list(range(len(order))) or [order[i] for i in inverse] != list(range(len(order))):
        raise ValueError("pack_cost: the tree plan does not cover every frame once")
    return torch.tensor(rows, dtype=torch.int64).reshape(-1, 2)


def pack_cost(tree, pairs, outline, cameras, edge_err: torch.Tensor, sil_err: torch.Tensor,
              points: torch.Tensor | None = None, point_valid: torch.Tensor | None = None, *,
              edge_step: float = 5.0, silhouette_step: float = 10.0, min_segments: int = 4,
              margin: float | None = None, render_tau: float = 2.0) -> CostPack:
    """Pack the constants of :func:`native_cost` (once per cost; everything as float64).

    Args:
        tree: a mapping with a :class:`~torchtrack.body.BodyModel`'s buffers ``tree_A_R``
            [F - 1, 3, 3], ``tree_a``, ``tree_b`` [F - 1, 3], ``angle_index`` [F, 3],
            ``level{k}_parents`` / ``level{k}_locals``, ``frame_inverse`` [F],
            ``cone_frame_index`` [C], ``col_scale`` [C, 1, 3].
        pairs: :func:`~torchtrack.body.geometry.pair_constants` (a [P], b [P], off_a [P, Sa],
            off_b [P, Sb], r2 [P, Sa, Sb], mask [P, Sa, Sb]).
        outline: :func:`~.trapezoids.outline_constants` (coef [C, 4], height [C, 4]).
        cameras: (eyes [V, 3], R [V, 3, 3], t [V, 3], K [V, 3, 3], dist [V, 5]).
        edge_err, sil_err: [V, H, W] per-pixel errors, float32 or float64 (the dtype of the
            particles :func:`native_cost` takes).
        points, point_valid: [V, M, 2] foreground pixels (u, v) and [V, M] bool, for the
            two-way term (``render_tau`` px softness); None: no two-way term.
        edge_step, silhouette_step, min_segments, margin: as :func:`native_terms`.
    Returns:
        :class:`CostPack`.
    """
    from torchtrack.cameras.projection import DEPTH_EPS

    from .trapezoids import OFF_IMAGE

    f64 = dict(dtype=torch.float64, device="cpu")
    dtype = edge_err.dtype
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(f"pack_cost: expected float32/float64 maps, got {dtype}")
    V, H, W = edge_err.shape
    if sil_err.shape != (V, H, W) or sil_err.dtype != dtype:
        raise ValueError(f"pack_cost: maps {list(edge_err.shape)} {edge_err.dtype} and "
                         f"{list(sil_err.shape)} {sil_err.dtype} differ")
    eyes, R, t, K, dist = (torch.as_tensor(x).to(**f64).contiguous() for x in cameras)
    if eyes.shape != (V, 3) or R.shape != (V, 3, 3) or t.shape != (V, 3) or K.shape != (V, 3, 3) \
            or dist.shape != (V, 5):
        raise ValueError(f"pack_cost: expected {V} cameras (eyes [V, 3], R [V, 3, 3], t [V, 3], "
                         f"K [V, 3, 3], dist [V, 5])")
    angle_index = tree["angle_index"].to("cpu", torch.int64)
    F = angle_index.shape[0]
    cone_frame = tree["cone_frame_index"].to("cpu", torch.int64)
    C = cone_frame.shape[0]
    if F > _MAX_FRAMES or C > _MAX_CONES or int(angle_index.max()) > 31:
        raise ValueError(f"pack_cost: {F} frames / {C} cones / angle index beyond the kernel's limits")
    pa, pb, off_a, off_b, r2, mask = pairs
    off_a, off_b = off_a.to(**f64), off_b.to(**f64)
    r2 = torch.where(mask.cpu(), r2.to(**f64), torch.tensor(-float("inf"), **f64))
    coef, height = (x.to(**f64) for x in outline)
    if points is None:
        pts, counts = torch.zeros(2, 0, **f64), [0] * V
    else:
        ok = point_valid.cpu()
        pts = torch.cat([points.to(**f64)[v][ok[v]] for v in range(V)]).T.contiguous()   # [2, Q]
        counts = ok.sum(1).tolist()
    view_points = torch.tensor([0] + counts, dtype=torch.int64).cumsum(0)
    params = torch.tensor([edge_step, silhouette_step, float(min_segments),
                           float(max(H, W)) if margin is None else float(margin), float(MAX_SEGMENTS),
                           max(float(render_tau), 1e-6), 1.0 / DEPTH_EPS, OFF_IMAGE,
                           float(max(sum(counts), 1))], **f64)
    order = _tree_order(tree)
    if order.shape[0] != F - 1 or tree["tree_A_R"].shape != (F - 1, 3, 3) or int(cone_frame.max()) >= F:
        raise ValueError(f"pack_cost: the tree's plan, constants and cone frames disagree on {F} frames")
    int_tables = {"angle_index": angle_index, "order": order, "cone_frame": cone_frame,
                  "pair_a": torch.as_tensor(pa, dtype=torch.int64),
                  "pair_b": torch.as_tensor(pb, dtype=torch.int64), "view_points": view_points}
    real_tables = {"params": params, "A_R": tree["tree_A_R"], "a": tree["tree_a"], "b": tree["tree_b"],
                   "col_scale": tree["col_scale"], "coef": coef, "height": height, "off_a": off_a,
                   "off_b": off_b, "r2": r2, "eye": eyes, "R": R, "t": t, "K": K, "dist": dist,
                   "points": pts}
    dims = {"NF": F, "NC": C, "V": V, "H": H, "W": W, "NP": len(pa), "SA": off_a.shape[1],
            "SB": off_b.shape[1], "NPTS": pts.shape[1]}
    header = [dims[k] for k in HEADER[:9]]
    ints, at = [], len(HEADER)
    for name in _INT_TABLES:
        x = int_tables[name].reshape(-1).to("cpu", torch.int64)
        header.append(at)
        ints.append(x)
        at += x.numel()
    reals, at = [], 0
    for name in _REAL_TABLES:
        x = real_tables[name].reshape(-1).to(**f64)
        header.append(at)
        reals.append(x)
        at += x.numel()
    return CostPack(ints=torch.cat([torch.tensor(header, dtype=torch.int64), *ints]).contiguous(),
                    reals=torch.cat(reals).contiguous(),
                    edge_err=edge_err.detach().to("cpu").contiguous(),
                    sil_err=sil_err.detach().to("cpu").contiguous(), has_points=points is not None)


def native_cost(pack: CostPack, particles: torch.Tensor, *, reject_invalid: bool = True,
                bidirectional: bool = False) -> torch.Tensor:
    """The whole likelihood of N particles in one C++ call (CPU, float32 / float64).

    Straight from the particles: forward kinematics as :func:`~torchtrack.body.skeleton.lean_frames`
    and ``BodyModel.forward``, the geometry test :func:`~torchtrack.body.geometry.self_intersecting`
    (when ``reject_invalid``), the outline trapezoids (:func:`~.trapezoids.project_trapezoids`:
    ``trapezoid_corners_world``, ``world_to_camera``, ``project_points`` with the 1/Z clamp and
    ``nan_to_num``, the distortion), :func:`~.trapezoids.guard_trapezoids`, the edge and
    silhouette sums of :func:`native_terms` and (when ``bidirectional``) the two-way
    silhouette term of ``PoseCost._bidirectional`` on the guarded trapezoids. OpenMP over
    particles with ``torch.get_num_threads()`` threads when N >= 32.

    All geometry is computed in float64 whatever the dtype, from the pack's float64 constants:
    with float32 particles and maps the samples, counts, validity and two-way term are those
    of the float64 torch path on the same (float32-valued) particles, and the sums differ from
    it only by the float32 maps (about 1e-7 relative); with float64 everything agrees with the
    float64 torch path to rounding (the sample positions follow it operation by operation).
    No autograd: the result is detached.

    Args:
        pack: :func:`pack_cost` of the cost's constants (with points if ``bidirectional``).
        particles: [N, 31] poses, in the pack's dtype (CPU).
    Returns:
        [N, 8] (edge mean, silhouette mean, edge error sum, edge count, silhouette error sum,
        silhouette count, invalid 0/1 (0 without ``reject_invalid``), two-way term (0 without
        ``bidirectional``)) in the particles' dtype; a mean is 1 where its count is 0.
    """
    if not available():
        raise RuntimeError(f"C++ likelihood kernel unavailable: {_failed}")
    dtype = pack.dtype
    if particles.dtype != dtype or particles.device.type != "cpu":
        raise ValueError(f"native_cost: expected {dtype} CPU particles, got {particles.dtype} on "
                         f"{particles.device}")
    if particles.dim() != 2 or particles.shape[1] != 31:
        raise ValueError(f"native_cost: expected particles [N, 31], got {list(particles.shape)}")
    if bidirectional and not pack.has_points:
        raise ValueError("native_cost: bidirectional needs a pack with foreground points")
    x = particles.detach().contiguous()
    N = x.shape[0]
    out = torch.empty(N, 8, dtype=dtype)
    fn = _lib.tt_cost_f32 if dtype == torch.float32 else _lib.tt_cost_f64
    flags = (1 if reject_invalid else 0) | (2 if bidirectional else 0)
    fn(x.data_ptr(), N, pack.ints.data_ptr(), pack.reals.data_ptr(), pack.edge_err.data_ptr(),
       pack.sil_err.data_ptr(), out.data_ptr(), flags, torch.get_num_threads())
    return out
