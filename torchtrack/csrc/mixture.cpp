// torchtrack::mixture_foreground: the Gaussian-mixture background model's per-pixel test
// (torchtrack/observe/background.py classify_foreground holds the torch reference and the
// semantics) in one pass over the pixels, float32, the reference's operations in its order:
//   background where a background component k (is_bg) has d2 = mean_c (x_c - mu_kc)^2 below
//   threshold^2 * var_k; with shadows, a pixel no component explains is a shadow where a
//   background component has ratio = sum_c x_c mu_kc / max(sum_c mu_kc^2, 1e-12) in
//   [shadow_tau, 1] and mean_c (x_c - ratio mu_kc)^2 below threshold^2 ratio^2 var_k.
// Parallel over views and rows (at::parallel_for).
//
// Op (schema in TORCH_LIBRARY_FRAGMENT below):
//   mixture_foreground(images [V, C, H, W], means [V, K, C, H, W], variances [V, K, 1, H, W]
//                      float32, is_bg [V, K, 1, H, W] bool, threshold2, shadows, shadow_tau)
//     -> [2, V, 1, H, W] bool: the foreground with shadows removed, and without the shadow test
#include <ATen/Parallel.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <torch/library.h>

#include <algorithm>
#include <cstdint>

namespace torchtrack {
namespace {

// sum over the C channels of a pixel, in channel order (the reference's reduction)
template <typename F>
inline float channel_sum(int64_t C, F term) {
    float s = term(0);
    for (int64_t c = 1; c < C; ++c) s = s + term(c);
    return s;
}

at::Tensor mixture_foreground(const at::Tensor& images, const at::Tensor& means, const at::Tensor& variances,
                              const at::Tensor& is_bg, double threshold2, bool shadows, double shadow_tau) {
    TORCH_CHECK(images.device().is_cpu() && means.device().is_cpu() && variances.device().is_cpu() &&
                is_bg.device().is_cpu(), "torchtrack::mixture_foreground: expected CPU tensors");
    TORCH_CHECK(images.scalar_type() == at::kFloat && means.scalar_type() == at::kFloat &&
                variances.scalar_type() == at::kFloat && is_bg.scalar_type() == at::kBool,
                "torchtrack::mixture_foreground: expected float32 images, means, variances and bool is_bg");
    TORCH_CHECK(images.dim() == 4 && means.dim() == 5, "torchtrack::mixture_foreground: expected images "
                "[V, C, H, W] and means [V, K, C, H, W], got ", images.sizes(), " and ", means.sizes());
    const int64_t V = images.size(0), C = images.size(1), H = images.size(2), W = images.size(3), K = means.size(1);
    TORCH_CHECK(means.size(0) == V && means.size(2) == C && means.size(3) == H && means.size(4) == W &&
                variances.sizes() == at::IntArrayRef({V, K, 1, H, W}) && is_bg.sizes() == variances.sizes(),
                "torchtrack::mixture_foreground: expected means [V, K, C, H, W], variances and is_bg "
                "[V, K, 1, H, W] matching images ", images.sizes(), ", got ", means.sizes(), ", ",
                variances.sizes(), ", ", is_bg.sizes());
    const at::Tensor x_c = images.contiguous(), m_c = means.contiguous(), v_c = variances.contiguous(),
                     b_c = is_bg.contiguous();
    const float* px = x_c.data_ptr<float>();
    const float* pm = m_c.data_ptr<float>();
    const float* pv = v_c.data_ptr<float>();
    const bool* pb = b_c.data_ptr<bool>();
    const int64_t plane = H * W;
    at::Tensor out = at::empty({2, V, 1, H, W}, images.options().dtype(at::kBool));
    bool* fg = out.data_ptr<bool>();
    bool* fg_all = fg + V * plane;
    const float thr2 = static_cast<float>(threshold2), tau = static_cast<float>(shadow_tau);
    const float fc = static_cast<float>(C);
    at::parallel_for(0, V * H, 16, [&](int64_t begin, int64_t end) {
        for (int64_t vr = begin; vr < end; ++vr) {
            const int64_t v = vr / H, row = (vr % H) * W;
            const float* x = px + v * C * plane + row;
            for (int64_t i = 0; i < W; ++i) {
                bool background = false;
                for (int64_t k = 0; k < K && !background; ++k) {
                    const int64_t vk = (v * K + k) * plane + row + i;
                    if (!pb[vk]) continue;
                    const float* mu = pm + (v * K + k) * C * plane + row + i;
                    const float d2 = channel_sum(C, [&](int64_t c) {
                        const float d = x[c * plane + i] - mu[c * plane];
                        return d * d;
                    }) / fc;
                    background = d2 < thr2 * pv[vk];
                }
                bool shadow = false;
                if (!background && shadows) {
                    for (int64_t k = 0; k < K && !shadow; ++k) {
                        const int64_t vk = (v * K + k) * plane + row + i;
                        if (!pb[vk]) continue;
                        const float* mu = pm + (v * K + k) * C * plane + row + i;
                        const float xm = channel_sum(C, [&](int64_t c) { return x[c * plane + i] * mu[c * plane]; });
                        const float mm = channel_sum(C, [&](int64_t c) { return mu[c * plane] * mu[c * plane]; });
                        const float ratio = xm / std::max(mm, 1e-12f);
                        const float distortion = channel_sum(C, [&](int64_t c) {
                            const float d = x[c * plane + i] - ratio * mu[c * plane];
                            return d * d;
                        }) / fc;
                        shadow = ratio >= tau && ratio <= 1.0f && distortion < (thr2 * (ratio * ratio)) * pv[vk];
                    }
                }
                const int64_t o = v * plane + row + i;
                fg_all[o] = !background;
                fg[o] = !(background || shadow);
            }
        }
    });
    return out;
}

}  // namespace
}  // namespace torchtrack

TORCH_LIBRARY_FRAGMENT(torchtrack, m) {
    m.def("mixture_foreground(Tensor images, Tensor means, Tensor variances, Tensor is_bg, float threshold2, "
          "bool shadows, float shadow_tau) -> Tensor");
}

TORCH_LIBRARY_IMPL(torchtrack, CompositeExplicitAutograd, m) {
    m.impl("mixture_foreground", &torchtrack::mixture_foreground);
}
