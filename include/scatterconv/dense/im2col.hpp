// The dense baseline: im2col + Eigen GEMM, and GEMM + col2im for the transposed convolution,
// with the library's HWIO weight layout. What a dense PointPillars backbone does, measured
// against the scatter operators on the same data and weights.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <vector>

#include "scatterconv/conv_params.hpp"
#include "scatterconv/convert.hpp"
#include "scatterconv/dense_tensor.hpp"
#include "scatterconv/detail/gemm.hpp"

namespace scatterconv::dense {

namespace detail {
using scatterconv::detail::fail;

template <class T>
void check_args(const char* op, const DenseTensor<T>& input, const T* weight, int out_channels,
                const Conv2dParams& params) {
  scatterconv::detail::check_dense(op, input);
  scatterconv::detail::check_params(op, params);
  if (!weight) fail(op, "weight is null");
  if (out_channels < 1) fail(op, "out_channels = ", out_channels, " must be >= 1");
}

template <class T>
void finish(DenseTensor<T>& out, const T* bias, bool relu) {
  const int c = out.channels;
  if (bias)
    for (int64_t i = 0; i < int64_t(out.data.size()); ++i) out.data[size_t(i)] += bias[i % c];
  if (relu)
    for (auto& v : out.data) v = std::max(v, T(0));
}
}  // namespace detail

// Output pixels per im2col tile: bounds the column buffer (tile x K Cin per thread) whatever the
// grid, instead of one B H W x K Cin matrix.
constexpr int64_t kIm2colTile = 1024;

template <class T>
DenseTensor<T> conv2d_im2col(const DenseTensor<T>& input,
                             const scatterconv::detail::identity_t<T>* weight,
                             const scatterconv::detail::identity_t<T>* bias, int out_channels,
                             const Conv2dParams& params, bool relu = false) {
  constexpr const char* op = "dense::conv2d_im2col";
  detail::check_args(op, input, weight, out_channels, params);
  const auto grid = conv_output_grid(input.height, input.width, params, op);
  DenseTensor<T> out(input.batch, grid[0], grid[1], out_channels);
  const int cin = input.channels, taps = params.kernel_volume();
  const int64_t depth = int64_t(taps) * cin, pixels = out.pixels();
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const Mat> w(weight, depth, out_channels);
  const int64_t tiles = scatterconv::detail::num_chunks(pixels, kIm2colTile);
#pragma omp parallel
  {
    std::vector<T> col(size_t(kIm2colTile * depth));
#pragma omp for schedule(static)
    for (int64_t tile = 0; tile < tiles; ++tile) {
      const int64_t p0 = tile * kIm2colTile, n = std::min(kIm2colTile, pixels - p0);
      for (int64_t p = p0; p < p0 + n; ++p) {
        const int b = int(p / (int64_t(grid[0]) * grid[1]));
        const int oy = int(p / grid[1] % grid[0]), ox = int(p % grid[1]);
        T* row = col.data() + (p - p0) * depth;
        for (int m = 0; m < params.kernel[0]; ++m)
          for (int k = 0; k < params.kernel[1]; ++k, row += cin) {
            const int iy = oy * params.stride[0] - params.padding[0] + m * params.dilation[0];
            const int ix = ox * params.stride[1] - params.padding[1] + k * params.dilation[1];
            if (iy < 0 || iy >= input.height || ix < 0 || ix >= input.width)
              std::fill_n(row, cin, T(0));
            else
              std::copy_n(input.at(b, iy, ix), cin, row);
          }
      }
      Eigen::Map<Mat>(out.data.data() + p0 * out_channels, n, out_channels).noalias() =
          Eigen::Map<const Mat>(col.data(), n, depth) * w;
    }
  }
  detail::finish(out, bias, relu);
  return out;
}

// GEMM of every input pixel with all taps, then col2im: each tap's products are added at
// o = i s - p + m d. Materialises B H W x (K Cout) products.
template <class T>
DenseTensor<T> conv_transpose2d_col2im(const DenseTensor<T>& input,
                                       const scatterconv::detail::identity_t<T>* weight,
                                       const scatterconv::detail::identity_t<T>* bias,
                                       int out_channels, const Conv2dParams& params,
                                       bool relu = false) {
  constexpr const char* op = "dense::conv_transpose2d_col2im";
  detail::check_args(op, input, weight, out_channels, params);
  const auto grid = conv_transpose_output_grid(input.height, input.width, params, op);
  DenseTensor<T> out(input.batch, grid[0], grid[1], out_channels);
  const int cin = input.channels, taps = params.kernel_volume();
  const int64_t cols = int64_t(taps) * out_channels, pixels = input.pixels();
  std::vector<T> packed, products(size_t(pixels * cols));
  scatterconv::detail::pack_weight(weight, taps, cin, out_channels, packed);
  scatterconv::detail::site_products(input.data.data(), pixels, cin, packed.data(), cols,
                                     products.data());
  // Within one tap the map i -> o is injective, so a tap's pixels scatter in parallel.
#pragma omp parallel
  for (int t = 0; t < taps; ++t) {
    const int m = t / params.kernel[1], kx = t % params.kernel[1];
#pragma omp for schedule(static)
    for (int64_t p = 0; p < pixels; ++p) {
      const int b = int(p / (int64_t(input.height) * input.width));
      const int iy = int(p / input.width % input.height), ix = int(p % input.width);
      const int oy = iy * params.stride[0] - params.padding[0] + m * params.dilation[0];
      const int ox = ix * params.stride[1] - params.padding[1] + kx * params.dilation[1];
      if (oy < 0 || oy >= grid[0] || ox < 0 || ox >= grid[1]) continue;
      T* dst = out.at(b, oy, ox);
      const T* src = products.data() + p * cols + int64_t(t) * out_channels;
      for (int o = 0; o < out_channels; ++o) dst[o] += src[o];
    }
  }
  detail::finish(out, bias, relu);
  return out;
}

}  // namespace scatterconv::dense
