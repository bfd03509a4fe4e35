// torchtrack::edge_map_exact: the framework's smoothed edge map (PARSEC bodytrack
// ImageMeasurements), bit for bit, as one CPU operator (torchtrack/observe/edges.py holds the
// torch reference and the semantics):
//   1. binary Sobel edges of the 0-255 grey image: 255 where sx^2 + sy^2 >= limit, 0 elsewhere
//      and on the 1-px border (integers, exact);
//   2. a valid-only blur along the rows, then along the columns, each accumulated in float32
//      tap by tap in kernel order (separate multiply and add: built with -ffp-contract=off),
//      floored and clamped to 0..255; each pass's k/2-px border is 0.
// Parallel over views and rows (at::parallel_for).
//
// Ops (schemas in TORCH_LIBRARY_FRAGMENT below):
//   grey_levels(image [V, C, H, W] float32) -> [V, 1, H, W] int32   (the levels below)
//   edge_map_exact(image, limit, taps [k] float32) -> [V, 1, H, W] uint8, where image is either
//     the grey levels [V, 1, H, W] int32 (0..255), or the float32 image [V, C, H, W] in [0, 1]
//     (C = 1: round(255 x); C = 3: round(255 ((0.299 R + 0.587 G) + 0.114 B)) in float32, the
//     products and sums in that order, ties to even, clipped to 0..255: to_grey255's numbers)
#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <ATen/ops/zeros.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace torchtrack {
namespace {

// [V, C, H, W] float32 in [0, 1] -> [V, 1, H, W] int32 grey levels (see the header).
at::Tensor grey_levels(const at::Tensor& image) {
    const at::Tensor x = image.contiguous();
    const int64_t V = x.size(0), C = x.size(1), plane = x.size(2) * x.size(3);
    at::Tensor out = at::empty({V, 1, x.size(2), x.size(3)}, x.options().dtype(at::kInt));
    const float* px = x.data_ptr<float>();
    int32_t* po = out.data_ptr<int32_t>();
    at::parallel_for(0, V, 1, [&](int64_t begin, int64_t end) {
        for (int64_t v = begin; v < end; ++v) {
            const float* r = px + v * C * plane;
            int32_t* o = po + v * plane;
            for (int64_t i = 0; i < plane; ++i) {
                float grey = r[i];
                if (C == 3) grey = (r[i] * 0.299f + r[plane + i] * 0.587f) + r[2 * plane + i] * 0.114f;
                const float level = std::nearbyint(grey * 255.0f);        // ties to even (default rounding)
                o[i] = static_cast<int32_t>(std::min(std::max(level, 0.0f), 255.0f));
            }
        }
    });
    return out;
}

at::Tensor grey_levels_op(const at::Tensor& image) {
    TORCH_CHECK(image.device().is_cpu() && image.dim() == 4 && image.scalar_type() == at::kFloat &&
                (image.size(1) == 1 || image.size(1) == 3),
                "torchtrack::grey_levels: expected a CPU image [V, C, H, W] float32 with C = 1 or 3, got ",
                image.sizes(), " ", image.scalar_type(), " on ", image.device());
    return grey_levels(image);
}

at::Tensor edge_map_exact(const at::Tensor& image, int64_t limit, const at::Tensor& taps) {
    TORCH_CHECK(image.device().is_cpu() && taps.device().is_cpu(),
                "torchtrack::edge_map_exact: expected CPU tensors, got ", image.device(), " and ", taps.device());
    const bool levels = image.scalar_type() == at::kInt;
    TORCH_CHECK(image.dim() == 4 && ((levels && image.size(1) == 1) ||
                (image.scalar_type() == at::kFloat && (image.size(1) == 1 || image.size(1) == 3))),
                "torchtrack::edge_map_exact: expected grey levels [V, 1, H, W] int32 or an image [V, C, H, W] "
                "float32 with C = 1 or 3, got ", image.sizes(), " ", image.scalar_type());
    const at::Tensor grey = levels ? image : grey_levels(image);
    TORCH_CHECK(taps.dim() == 1 && taps.size(0) % 2 == 1 && taps.scalar_type() == at::kFloat,
                "torchtrack::edge_map_exact: expected taps [k] float32 with k odd, got ", taps.sizes(), " ",
                taps.scalar_type());
    const int64_t V = grey.size(0), H = grey.size(2), W = grey.size(3), k = taps.size(0), half = k / 2;
    TORCH_CHECK(H >= 3 && W >= 3 && k <= std::min(H, W),
                "torchtrack::edge_map_exact: expected an image of at least 3 x 3 and k taps <= its sides, got ",
                grey.sizes(), " and k = ", k);
    const at::Tensor g_c = grey.contiguous();
    const at::Tensor t_c = taps.contiguous();
    const int32_t* g = g_c.data_ptr<int32_t>();
    const float* t = t_c.data_ptr<float>();
    at::Tensor out = at::zeros({V, 1, H, W}, grey.options().dtype(at::kByte));
    uint8_t* o = out.data_ptr<uint8_t>();
    const int64_t plane = H * W;
    std::vector<float> binary(V * plane, 0.0f), rows(V * plane, 0.0f);

    // 1. Sobel edges of the interior pixels.
    at::parallel_for(0, V * H, 16, [&](int64_t begin, int64_t end) {
        for (int64_t vr = begin; vr < end; ++vr) {
            const int64_t v = vr / H, r = vr % H;
            if (r == 0 || r == H - 1) continue;
            const int32_t* top = g + v * plane + (r - 1) * W;
            const int32_t* mid = top + W;
            const int32_t* bot = mid + W;
            float* b = binary.data() + v * plane + r * W;
            for (int64_t c = 1; c < W - 1; ++c) {
                const int64_t sx = (top[c + 1] + 2 * mid[c + 1] + bot[c + 1]) - (top[c - 1] + 2 * mid[c - 1] + bot[c - 1]);
                const int64_t sy = (bot[c - 1] + 2 * bot[c] + bot[c + 1]) - (top[c - 1] + 2 * top[c] + top[c + 1]);
                b[c] = (sx * sx + sy * sy >= limit) ? 255.0f : 0.0f;
            }
        }
    });
    // 2a. Blur along the rows (valid columns only).
    at::parallel_for(0, V * H, 16, [&](int64_t begin, int64_t end) {
        for (int64_t vr = begin; vr < end; ++vr) {
            const float* x = binary.data() + vr * W;
            float* y = rows.data() + vr * W;
            const int64_t n = W - 2 * half;
            std::vector<float> acc(n, 0.0f);        // tap-outer loops: the same order per pixel, vectorised
            for (int64_t j = 0; j < k; ++j) {
                const float tj = t[j];
                const float* xj = x + j;
                for (int64_t c = 0; c < n; ++c) acc[c] = acc[c] + tj * xj[c];
            }
            for (int64_t c = 0; c < n; ++c) y[half + c] = std::min(std::max(std::floor(acc[c]), 0.0f), 255.0f);
        }
    });
    // 2b. Blur along the columns (valid rows only), written as uint8.
    at::parallel_for(0, V * H, 16, [&](int64_t begin, int64_t end) {
        for (int64_t vr = begin; vr < end; ++vr) {
            const int64_t v = vr / H, r = vr % H;
            if (r < half || r >= H - half) continue;
            const float* x = rows.data() + v * plane + (r - half) * W;
            uint8_t* y = o + v * plane + r * W;
            std::vector<float> acc(W, 0.0f);
            for (int64_t j = 0; j < k; ++j) {
                const float tj = t[j];
                const float* xj = x + j * W;
                for (int64_t c = 0; c < W; ++c) acc[c] = acc[c] + tj * xj[c];
            }
            for (int64_t c = 0; c < W; ++c) y[c] = static_cast<uint8_t>(std::min(std::max(std::floor(acc[c]), 0.0f), 255.0f));
        }
    });
    return out;
}

}  // namespace
}  // namespace torchtrack

TORCH_LIBRARY_FRAGMENT(torchtrack, m) {
    m.def("edge_map_exact(Tensor image, int limit, Tensor taps) -> Tensor");
    m.def("grey_levels(Tensor image) -> Tensor");
}

TORCH_LIBRARY_IMPL(torchtrack, CompositeExplicitAutograd, m) {
    m.impl("edge_map_exact", &torchtrack::edge_map_exact);
    m.impl("grey_levels", &torchtrack::grey_levels_op);
}
