// The dense GPU baseline with the library's HWIO weights: im2col + cuBLAS, then bias, ReLU and
// the cast. What a dense backbone pays on the same data and weights.
#pragma once

#include <algorithm>
#include <climits>
#include <cstdint>

#include "scatterconv/conv_params.hpp"
#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/gemm_scatter.cuh"
#include "scatterconv/cuda/numeric.cuh"
#include "scatterconv/cuda/tensor.cuh"

namespace scatterconv::cuda {
namespace detail {

// col[p - p0, (m kw + n) Cin + c] = in[b, oy s - pad + m d, ox s - pad + n d, c] or 0.
struct Im2colGeometry {
  int kh, kw, sy, sx, py, px, dy, dx;
};

template <class T>
__global__ void im2col_kernel(const T* __restrict__ in, int height, int width, int cin,
                              int out_h, int out_w, Im2colGeometry p, int64_t p0, int64_t n_pix,
                              T* __restrict__ col) {
  const int taps = p.kh * p.kw;
  const int64_t depth = int64_t(taps) * cin;
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (e >= n_pix * depth) return;
  const int64_t q = e / depth, pix = p0 + q;
  const int rest = int(e % depth), t = rest / cin, c = rest % cin;
  const int m = t / p.kw, n = t % p.kw;
  const int b = int(pix / (int64_t(out_h) * out_w));
  const int oy = int(pix / out_w % out_h), ox = int(pix % out_w);
  const int iy = oy * p.sy - p.py + m * p.dy;
  const int ix = ox * p.sx - p.px + n * p.dx;
  T v = Num<T>::from_float(0.f);
  if (iy >= 0 && iy < height && ix >= 0 && ix < width)
    v = in[((int64_t(b) * height + iy) * width + ix) * cin + c];
  col[e] = v;
}

}  // namespace detail

// Output pixels per im2col chunk: bounds the column buffer whatever the grid.
constexpr int64_t kDenseIm2colChunk = 65536;

template <class T>
void dense_conv2d_im2col_into(Context& ctx, const DeviceDenseTensor<T>& input,
                              const scatterconv::detail::identity_t<T>* weight,
                              const scatterconv::detail::identity_t<T>* bias, int out_channels,
                              const Conv2dParams& params, bool relu, DeviceDenseTensor<T>& output) {
  constexpr const char* op = "cuda::dense_conv2d_im2col";
  static_assert(detail::is_supported_v<T>, "float or __half");
  scatterconv::detail::check_grid(op, "input", input.batch, input.height, input.width);
  if (input.channels < 1) scatterconv::detail::fail(op, "input.channels = ", input.channels, " must be >= 1");
  if (!weight) scatterconv::detail::fail(op, "weight is null");
  if (out_channels < 1) scatterconv::detail::fail(op, "out_channels = ", out_channels, " must be >= 1");
  if (&output == &input) scatterconv::detail::fail(op, "output must not be the input tensor");
  const auto grid = conv_output_grid(input.height, input.width, params, op);
  output.shape(input.batch, grid[0], grid[1], out_channels);
  const int cin = input.channels, taps = params.kernel_volume();
  const int64_t depth = int64_t(taps) * cin, pixels = output.pixels();
  if (depth > INT_MAX) scatterconv::detail::fail(op, "im2col depth ", depth, " exceeds int");
  const int64_t chunk = std::min(pixels, kDenseIm2colChunk);
  const size_t col_bytes = sizeof(T) * size_t(chunk * depth);
  const size_t acc_bytes = sizeof(float) * size_t(chunk * out_channels);
  const size_t col_aligned = (col_bytes + 255) / 256 * 256;
  ctx.ws.dense.reserve(col_aligned + acc_bytes);
  T* col = reinterpret_cast<T*>(ctx.ws.dense.data());
  float* acc = reinterpret_cast<float*>(ctx.ws.dense.data() + col_aligned);
  cudaStream_t s = ctx.stream();
  const float alpha = 1.f, beta = 0.f;
  cublasComputeType_t compute = CUBLAS_COMPUTE_32F;
  if (std::is_same<T, float>::value && ctx.allow_tf32) compute = CUBLAS_COMPUTE_32F_FAST_TF32;
  const detail::Im2colGeometry geo{params.kernel[0],  params.kernel[1],  params.stride[0],
                                   params.stride[1],  params.padding[0], params.padding[1],
                                   params.dilation[0], params.dilation[1]};
  for (int64_t p0 = 0; p0 < pixels; p0 += chunk) {
    const int64_t n = std::min(chunk, pixels - p0);
    detail::im2col_kernel<T><<<detail::blocks_for(n * depth), detail::kThreads, 0, s>>>(
        input.data.data(), input.height, input.width, cin, grid[0], grid[1], geo, p0, n, col);
    SCATTERCONV_CUDA_CHECK_LAUNCH("im2col_kernel");
    // acc[n x Cout] = col[n x depth] * W[depth x Cout], row-major via the transposed problem.
    SCATTERCONV_CUBLAS_CHECK(cublasGemmEx(ctx.cublas(), CUBLAS_OP_N, CUBLAS_OP_N, out_channels,
                                          int(n), int(depth), &alpha, weight,
                                          detail::Num<T>::cuda_type, out_channels, col,
                                          detail::Num<T>::cuda_type, int(depth), &beta, acc,
                                          CUDA_R_32F, out_channels, compute, CUBLAS_GEMM_DEFAULT));
    detail::epilogue_kernel<T><<<detail::blocks_for(n * out_channels), detail::kThreads, 0, s>>>(
        acc, bias, relu, nullptr, n, out_channels, output.data.data() + p0 * out_channels);
    SCATTERCONV_CUDA_CHECK_LAUNCH("epilogue_kernel");
  }
}

template <class T>
DeviceDenseTensor<T> dense_conv2d_im2col(Context& ctx, const DeviceDenseTensor<T>& input,
                                         const scatterconv::detail::identity_t<T>* weight,
                                         const scatterconv::detail::identity_t<T>* bias,
                                         int out_channels, const Conv2dParams& params,
                                         bool relu = false) {
  DeviceDenseTensor<T> out;
  dense_conv2d_im2col_into(ctx, input, weight, bias, out_channels, params, relu, out);
  return out;
}

}  // namespace scatterconv::cuda
