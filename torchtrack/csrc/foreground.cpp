// torchtrack::plate_foreground: the per-pixel test of the single-colour background model
// (torchtrack/observe/plate.py RecordingBackground.foreground_raw holds the torch reference and
// the semantics) in one pass over the pixels, float32, the reference's operations in its order:
//   sigma = clamp(noise, floor, ceiling); foreground where |x_c - plate_c| > threshold * sigma
//   in some channel; with shadows (C = 3), not where the brightness ratio |x| / |plate| lies in
//   [low, high] and the normalised colours differ by at most chroma (|x| = sqrt of the sum of
//   squares, each norm at least 1e-6).
// Parallel over views and rows (at::parallel_for).
//
// Op (schema in TORCH_LIBRARY_FRAGMENT below):
//   plate_foreground(images [V, C, H, W], plate [V, C, H, W], noise [V, 1, H, W] float32,
//                    threshold, noise_floor, noise_ceiling, shadows, shadow_low, shadow_high,
//                    shadow_chroma) -> [V, 1, H, W] bool
#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace torchtrack {
namespace {

at::Tensor plate_foreground(const at::Tensor& images, const at::Tensor& plate, const at::Tensor& noise,
                            double threshold, double noise_floor, double noise_ceiling, bool shadows,
                            double shadow_low, double shadow_high, double shadow_chroma) {
    TORCH_CHECK(images.device().is_cpu() && plate.device().is_cpu() && noise.device().is_cpu(),
                "torchtrack::plate_foreground: expected CPU tensors");
    TORCH_CHECK(images.scalar_type() == at::kFloat && plate.scalar_type() == at::kFloat &&
                noise.scalar_type() == at::kFloat,
                "torchtrack::plate_foreground: expected float32 images, plate and noise");
    TORCH_CHECK(images.dim() == 4 && (images.size(1) == 1 || images.size(1) == 3) && plate.sizes() == images.sizes(),
                "torchtrack::plate_foreground: expected images and plate [V, C, H, W] with C = 1 or 3, got ",
                images.sizes(), " and ", plate.sizes());
    TORCH_CHECK(noise.dim() == 4 && noise.size(0) == images.size(0) && noise.size(1) == 1 &&
                noise.size(2) == images.size(2) && noise.size(3) == images.size(3),
                "torchtrack::plate_foreground: expected noise [V, 1, H, W], got ", noise.sizes());
    const at::Tensor x_c = images.contiguous(), p_c = plate.contiguous(), n_c = noise.contiguous();
    const float* px = x_c.data_ptr<float>();
    const float* pp = p_c.data_ptr<float>();
    const float* pn = n_c.data_ptr<float>();
    const int64_t V = images.size(0), C = images.size(1), H = images.size(2), W = images.size(3), plane = H * W;
    at::Tensor out = at::empty({V, 1, H, W}, images.options().dtype(at::kBool));
    bool* po = out.data_ptr<bool>();
    const float thr = static_cast<float>(threshold), lo_n = static_cast<float>(noise_floor),
                hi_n = static_cast<float>(noise_ceiling), s_lo = static_cast<float>(shadow_low),
                s_hi = static_cast<float>(shadow_high), s_ch = static_cast<float>(shadow_chroma);
    const bool test_shadows = shadows && C == 3;
    at::parallel_for(0, V * H, 16, [&](int64_t begin, int64_t end) {
        for (int64_t vr = begin; vr < end; ++vr) {
            const int64_t v = vr / H, row = (vr % H) * W;
            const float* x = px + v * C * plane + row;
            const float* p = pp + v * C * plane + row;
            const float* n = pn + v * plane + row;
            bool* o = po + v * plane + row;
            for (int64_t i = 0; i < W; ++i) {
                const float limit = thr * std::min(std::max(n[i], lo_n), hi_n);
                bool fg = false;
                for (int64_t c = 0; c < C; ++c) fg = fg || std::fabs(x[c * plane + i] - p[c * plane + i]) > limit;
                if (fg && test_shadows) {
                    const float x0 = x[i], x1 = x[plane + i], x2 = x[2 * plane + i];
                    const float b0 = p[i], b1 = p[plane + i], b2 = p[2 * plane + i];
                    const float nx = std::max(std::sqrt((x0 * x0 + x1 * x1) + x2 * x2), 1e-6f);
                    const float nb = std::max(std::sqrt((b0 * b0 + b1 * b1) + b2 * b2), 1e-6f);
                    const float ratio = nx / nb;
                    const float d0 = x0 / nx - b0 / nb, d1 = x1 / nx - b1 / nb, d2 = x2 / nx - b2 / nb;
                    const float chroma = std::sqrt((d0 * d0 + d1 * d1) + d2 * d2);
                    fg = !(ratio >= s_lo && ratio <= s_hi && chroma <= s_ch);
                }
                o[i] = fg;
            }
        }
    });
    return out;
}

}  // namespace
}  // namespace torchtrack

TORCH_LIBRARY_FRAGMENT(torchtrack, m) {
    m.def("plate_foreground(Tensor images, Tensor plate, Tensor noise, float threshold, float noise_floor, "
          "float noise_ceiling, bool shadows, float shadow_low, float shadow_high, float shadow_chroma) -> Tensor");
}

TORCH_LIBRARY_IMPL(torchtrack, CompositeExplicitAutograd, m) {
    m.impl("plate_foreground", &torchtrack::plate_foreground);
}
