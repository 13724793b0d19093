// Weight layouts and batch-norm folding.
//
// The library's weight layout is kernel_h x kernel_w x in_channels x out_channels (HWIO),
// row-major: each kernel tap is one in x out matrix, the GEMM operand of the scatter.
#pragma once

#include <cmath>
#include <vector>

#include "scatterconv/detail/check.hpp"

namespace scatterconv {

// From PyTorch's Conv2d weight (out, in, kh, kw) to HWIO.
template <class T>
std::vector<T> weights_from_torch_conv2d(const T* oihw, int out_channels, int in_channels,
                                         int kernel_h, int kernel_w) {
  if (!oihw) detail::fail("weights_from_torch_conv2d", "weight is null");
  if (out_channels < 1 || in_channels < 1 || kernel_h < 1 || kernel_w < 1)
    detail::fail("weights_from_torch_conv2d", "shape (", out_channels, ", ", in_channels, ", ",
                 kernel_h, ", ", kernel_w, ") must be positive");
  std::vector<T> hwio(size_t(out_channels) * in_channels * kernel_h * kernel_w);
  for (int o = 0; o < out_channels; ++o)
    for (int c = 0; c < in_channels; ++c)
      for (int m = 0; m < kernel_h; ++m)
        for (int n = 0; n < kernel_w; ++n)
          hwio[((size_t(m) * kernel_w + n) * in_channels + c) * out_channels + o] =
              oihw[((size_t(o) * in_channels + c) * kernel_h + m) * kernel_w + n];
  return hwio;
}

// From PyTorch's ConvTranspose2d weight (in, out, kh, kw) to HWIO. No flip: ConvTranspose2d
// adds in[i] * w[c, o, m, n] at output i s - p + m d, exactly the scatter of tap (m, n).
template <class T>
std::vector<T> weights_from_torch_conv_transpose2d(const T* iohw, int in_channels,
                                                   int out_channels, int kernel_h, int kernel_w) {
  if (!iohw) detail::fail("weights_from_torch_conv_transpose2d", "weight is null");
  if (out_channels < 1 || in_channels < 1 || kernel_h < 1 || kernel_w < 1)
    detail::fail("weights_from_torch_conv_transpose2d", "shape (", in_channels, ", ",
                 out_channels, ", ", kernel_h, ", ", kernel_w, ") must be positive");
  std::vector<T> hwio(size_t(out_channels) * in_channels * kernel_h * kernel_w);
  for (int c = 0; c < in_channels; ++c)
    for (int o = 0; o < out_channels; ++o)
      for (int m = 0; m < kernel_h; ++m)
        for (int n = 0; n < kernel_w; ++n)
          hwio[((size_t(m) * kernel_w + n) * in_channels + c) * out_channels + o] =
              iohw[((size_t(c) * out_channels + o) * kernel_h + m) * kernel_w + n];
  return hwio;
}

// Inference batch norm y = gamma (x - mean) / sqrt(var + eps) + beta, per output channel.
template <class T>
struct BatchNormParams {
  const T* gamma = nullptr;
  const T* beta = nullptr;
  const T* running_mean = nullptr;
  const T* running_var = nullptr;
  double eps = 1e-5;
};

// Folds a batch norm that follows a convolution into its weight (any layout whose last axis is
// the output channel, as HWIO) and bias (empty means no bias; it is resized to out_channels).
// Computed in double, so folding float weights loses no more than one rounding.
template <class T>
void fold_batch_norm(std::vector<T>& weight, std::vector<T>& bias, int out_channels,
                     const BatchNormParams<T>& bn) {
  constexpr const char* op = "fold_batch_norm";
  if (out_channels < 1) detail::fail(op, "out_channels = ", out_channels, " must be >= 1");
  if (weight.empty() || weight.size() % size_t(out_channels) != 0)
    detail::fail(op, "weight.size() = ", weight.size(), " is not a positive multiple of out_channels = ",
                 out_channels);
  if (!bn.gamma || !bn.beta || !bn.running_mean || !bn.running_var)
    detail::fail(op, "a batch-norm parameter (gamma, beta, running_mean, running_var) is null");
  if (!bias.empty() && bias.size() != size_t(out_channels))
    detail::fail(op, "bias.size() = ", bias.size(), " must be 0 or out_channels = ", out_channels);
  if (bias.empty()) bias.assign(size_t(out_channels), T(0));
  std::vector<double> scale(static_cast<size_t>(out_channels));
  for (int o = 0; o < out_channels; ++o) {
    const double v = double(bn.running_var[o]) + bn.eps;
    if (!(v > 0)) detail::fail(op, "running_var[", o, "] + eps = ", v, " must be > 0");
    scale[size_t(o)] = double(bn.gamma[o]) / std::sqrt(v);
    bias[size_t(o)] = T((double(bias[size_t(o)]) - double(bn.running_mean[o])) * scale[size_t(o)] +
                        double(bn.beta[o]));
  }
  for (size_t i = 0; i < weight.size(); ++i)
    weight[i] = T(double(weight[i]) * scale[i % size_t(out_channels)]);
}

}  // namespace scatterconv
