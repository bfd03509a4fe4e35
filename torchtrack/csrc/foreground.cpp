// torchtrack::plate_foreground: the per-pixel test of the single-colour background model
// (torchtrack/observe/plate.py RecordingBackground.foreground_raw holds the torch reference and
// the semantics) in one pass over the pixels, float32, the reference's operations in its order:
//   sigma = clamp(noise, floor, ceiling); foreground where |x_c - plate_c| > threshold * sigma
//   in some channel; with shadows (C = 3), not where the brightness ratio |x| / |plate| lies in
//   [low, high] and the normalised colours differ by at most chroma (|x| = sqrt of the sum of
//   squares, each norm at least 1e-6).
// Parallel over views and rows (at::parallel_for).
//
// torchtrack::plate_mode: the per-pixel mode colour of a recording's samples
// (torchtrack/observe/plate.py _mode_block holds the torch reference and the semantics): for
// each pixel, the valid sample with the most valid samples within `tolerance` of it in every
// channel (the first such sample on ties), and the mean of that group; NaN where no sample is
// valid. The reference's comparisons in float32; the mean is summed in sample order, so it may
// differ from the reference's reduction in the last bit.
//
// Ops (schemas in TORCH_LIBRARY_FRAGMENT below):
//   plate_foreground(images [V, C, H, W], plate [V, C, H, W], noise [V, 1, H, W] float32,
//                    threshold, noise_floor, noise_ceiling, shadows, shadow_low, shadow_high,
//                    shadow_chroma) -> [V, 1, H, W] bool
//   plate_mode(samples [T, V, C, H, W] float32, valid [T, V, 1, H, W] bool, tolerance)
//              -> [V, C, H, W] float32
#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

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

at::Tensor plate_mode(const at::Tensor& samples, const at::Tensor& valid, double tolerance) {
    TORCH_CHECK(samples.device().is_cpu() && valid.device().is_cpu(), "torchtrack::plate_mode: expected CPU tensors");
    TORCH_CHECK(samples.scalar_type() == at::kFloat && valid.scalar_type() == at::kBool,
                "torchtrack::plate_mode: expected float32 samples and bool valid");
    TORCH_CHECK(samples.dim() == 5 && valid.dim() == 5 && valid.size(0) == samples.size(0) &&
                valid.size(1) == samples.size(1) && valid.size(2) == 1 && valid.size(3) == samples.size(3) &&
                valid.size(4) == samples.size(4),
                "torchtrack::plate_mode: expected samples [T, V, C, H, W] and valid [T, V, 1, H, W], got ",
                samples.sizes(), " and ", valid.sizes());
    const at::Tensor s_c = samples.contiguous(), v_c = valid.contiguous();
    const float* ps = s_c.data_ptr<float>();
    const bool* pv = v_c.data_ptr<bool>();
    const int64_t T = samples.size(0), V = samples.size(1), C = samples.size(2), H = samples.size(3),
                  W = samples.size(4), plane = H * W;
    at::Tensor out = at::empty({V, C, H, W}, samples.options());
    float* po = out.data_ptr<float>();
    const float tol = static_cast<float>(tolerance);
    const float nan = std::numeric_limits<float>::quiet_NaN();
    at::parallel_for(0, V * H, 4, [&](int64_t begin, int64_t end) {
        std::vector<float> x(static_cast<size_t>(T * C));
        std::vector<char> ok(static_cast<size_t>(T));
        for (int64_t vr = begin; vr < end; ++vr) {
            const int64_t v = vr / H, row = (vr % H) * W;
            for (int64_t i = 0; i < W; ++i) {
                for (int64_t t = 0; t < T; ++t) {       // the pixel's samples, [T, C]
                    ok[t] = pv[(t * V + v) * plane + row + i];
                    for (int64_t c = 0; c < C; ++c) x[t * C + c] = ps[((t * V + v) * C + c) * plane + row + i];
                }
                auto near = [&](int64_t a, int64_t b) {
                    for (int64_t c = 0; c < C; ++c)
                        if (!(std::fabs(x[a * C + c] - x[b * C + c]) <= tol)) return false;
                    return true;
                };
                int64_t best = 0, most = -1;
                for (int64_t a = 0; a < T; ++a) {
                    int64_t support = 0;
                    if (ok[a])
                        for (int64_t b = 0; b < T; ++b) support += ok[b] && near(a, b);
                    if (support > most) { most = support; best = a; }
                }
                for (int64_t c = 0; c < C; ++c) {
                    float sum = 0.0f, count = 0.0f;
                    if (ok[best])
                        for (int64_t b = 0; b < T; ++b)
                            if (ok[b] && near(best, b)) { sum += x[b * C + c]; count += 1.0f; }
                    po[(v * C + c) * plane + row + i] = count > 0.0f ? sum / count : nan;
                }
            }
        }
    });
    return out;
}

}  // namespace
}  // namespace torchtrack

TORCH_LIBRARY_FRAGMENT(torchtrack, m) {
    m.def("plate_mode(Tensor samples, Tensor valid, float tolerance) -> Tensor");
    m.def("plate_foreground(Tensor images, Tensor plate, Tensor noise, float threshold, float noise_floor, "
          "float noise_ceiling, bool shadows, float shadow_low, float shadow_high, float shadow_chroma) -> Tensor");
}

TORCH_LIBRARY_IMPL(torchtrack, CompositeExplicitAutograd, m) {
    m.impl("plate_foreground", &torchtrack::plate_foreground);
    m.impl("plate_mode", &torchtrack::plate_mode);
}
