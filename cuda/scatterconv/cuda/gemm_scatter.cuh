// The paper's path, kept as the reference and the fallback: one cuBLAS GEMM of the input rows
// with every tap, P[N x (K Cout)] in fp32; a scatter of P with atomicAdd into an fp32
// accumulator through the output site index; an epilogue for bias, ReLU and the cast.
// Transposed convolution with kernel == stride (dilation 1), and any 1x1 kernel, reach every
// output once: their scatter stores the finished value (no atomics, no accumulator, no epilogue).
#pragma once

#include <cublas_v2.h>

#include <climits>
#include <cstdint>

#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/numeric.cuh"
#include "scatterconv/cuda/sites.cuh"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cuda::detail {

// P = X * [W_0 .. W_{K-1}] with W_t = weight + t Cin Cout (HWIO, no packing): column-major,
// P^T block t (Cout x N, ld K Cout) = W_t^T (Cout x Cin, ld Cout) * X^T (Cin x N, ld Cin), as one
// strided-batched GEMM over the taps.
template <class T>
void site_products(Context& ctx, const T* x, int64_t rows, int cin, const T* weight, int taps,
                   int cout, float* products) {
  if (rows > INT_MAX) scatterconv::detail::fail("cuda::gemm", "rows = ", rows, " exceed int");
  const float alpha = 1.f, beta = 0.f;
  cublasComputeType_t compute = CUBLAS_COMPUTE_32F;
  if (std::is_same<T, float>::value && ctx.allow_tf32) compute = CUBLAS_COMPUTE_32F_FAST_TF32;
  SCATTERCONV_CUBLAS_CHECK(cublasGemmStridedBatchedEx(
      ctx.cublas(), CUBLAS_OP_N, CUBLAS_OP_N, cout, int(rows), cin, &alpha, weight,
      Num<T>::cuda_type, cout, (long long)cin * cout, x, Num<T>::cuda_type, cin, 0LL, &beta,
      products, CUDA_R_32F, taps * cout, (long long)cout, taps, compute, CUBLAS_GEMM_DEFAULT));
}

// One thread per product element e = (r K + t) Cout + o, which is P's own layout.
template <bool Atomic>
__global__ void scatter_products_kernel(const float* __restrict__ products,
                                        const int32_t* __restrict__ coords,
                                        const int32_t* __restrict__ count_in, int64_t rows,
                                        TapGeometry g, int cout,
                                        const int32_t* __restrict__ out_index,
                                        float* __restrict__ accum) {
  enter_dependent_grid();
  const int taps = g.taps();
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  const int64_t rt = e / cout;
  const int64_t r = rt / taps;
  if (r >= rows || r >= *count_in) return;
  const int t = int(rt % taps), o = int(e % cout);
  const int32_t* c = coords + 3 * r;
  int oy, ox;
  if (!g.target(c[1], c[2], t, oy, ox)) return;
  const int32_t row = out_index[(int64_t(c[0]) * g.out_height + oy) * g.out_width + ox];
  if (row < 0) return;  // submanifold: the product lands on an inactive site
  float* dst = accum + int64_t(row) * cout + o;
  if (Atomic)
    atomicAdd(dst, products[e]);
  else
    *dst = products[e];
}

template <class T>
__global__ void epilogue_kernel(const float* __restrict__ accum, const T* __restrict__ bias,
                                bool relu, const int32_t* __restrict__ count_out, int64_t rows,
                                int cout, T* __restrict__ out) {
  enter_dependent_grid();
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (e >= rows * cout || (count_out && e / cout >= *count_out)) return;
  float v = accum[e];
  if (bias) v += Num<T>::to_float(bias[e % cout]);
  if (relu) v = fmaxf(v, 0.f);
  out[e] = Num<T>::from_float(v);
}

// Each output reached exactly once (transposed, kernel == stride, dilation 1): the value is
// final, so bias, ReLU and the cast happen in the scatter.
template <class T>
__global__ void scatter_store_kernel(const float* __restrict__ products,
                                     const int32_t* __restrict__ coords,
                                     const int32_t* __restrict__ count_in, int64_t rows,
                                     TapGeometry g, int cout, const int32_t* __restrict__ out_index,
                                     const T* __restrict__ bias, bool relu, T* __restrict__ out) {
  enter_dependent_grid();
  const int taps = g.taps();
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  const int64_t rt = e / cout;
  const int64_t r = rt / taps;
  if (r >= rows || r >= *count_in) return;
  const int t = int(rt % taps), o = int(e % cout);
  const int32_t* c = coords + 3 * r;
  int oy, ox;
  if (!g.target(c[1], c[2], t, oy, ox)) return;
  const int32_t row = out_index[(int64_t(c[0]) * g.out_height + oy) * g.out_width + ox];
  if (row < 0) return;
  float v = products[e];
  if (bias) v += Num<T>::to_float(bias[o]);
  if (relu) v = fmaxf(v, 0.f);
  out[int64_t(row) * cout + o] = Num<T>::from_float(v);
}

// Every output is reached exactly once: a 1x1 kernel (input i reaches (i + p) / s or i s - p,
// injective), or a transposed conv with kernel == stride and dilation 1 (i s - p + m, m < s).
inline bool scatter_is_one_to_one(const TapGeometry& g) {
  if (g.kernel_h == 1 && g.kernel_w == 1) return true;
  return g.direction == ConvDirection::transposed && g.kernel_h == g.stride_y &&
         g.kernel_w == g.stride_x && g.dil_y == 1 && g.dil_x == 1;
}

// out (out rows x cout) = epilogue(scatter(X W)) for the input's sites and the output index.
template <class T>
void gemm_scatter_conv(Context& ctx, const DeviceSparseTensor<T>& in, const T* weight,
                       const T* bias, int cout, const TapGeometry& g, const DeviceSiteIndex& out_index,
                       const int32_t* out_count, int64_t out_rows, bool relu, T* out) {
  cudaStream_t s = ctx.stream();
  const int taps = g.taps();
  const int64_t in_rows = in.rows(), cols = int64_t(taps) * cout;
  const bool one_to_one = scatter_is_one_to_one(g);
  if (!one_to_one) {
    ctx.ws.accum.reserve(size_t(std::max<int64_t>(out_rows * cout, 1)));
    SCATTERCONV_CUDA_CHECK(
        cudaMemsetAsync(ctx.ws.accum.data(), 0, sizeof(float) * size_t(out_rows * cout), s));
  }
  if (in_rows > 0) {
    ctx.ws.products.reserve(size_t(in_rows * cols));
    site_products(ctx, in.features.data(), in_rows, in.channels, weight, taps, cout,
                  ctx.ws.products.data());
    const int64_t elems = in_rows * cols;
    if (one_to_one) {
      launch_kernel(ctx.programmatic(), scatter_store_kernel<T>, blocks_for(elems), kThreads, 0, s,
                    "scatter_store_kernel", ctx.ws.products.data(), in.coords.data(),
                    in.count.data(), in_rows, g, cout, out_index.grid.data(), bias, relu, out);
      return;
    }
    launch_kernel(ctx.programmatic(), scatter_products_kernel<true>, blocks_for(elems), kThreads, 0,
                  s, "scatter_products_kernel", ctx.ws.products.data(), in.coords.data(),
                  in.count.data(), in_rows, g, cout, out_index.grid.data(), ctx.ws.accum.data());
  }
  if (one_to_one) return;  // no input: no output sites either
  if (out_rows > 0) {
    launch_kernel(ctx.programmatic(), epilogue_kernel<T>, blocks_for(out_rows * cout), kThreads,
                  0, s, "epilogue_kernel", ctx.ws.accum.data(), bias, relu, out_count, out_rows,
                  cout, out);
  }
}

}  // namespace scatterconv::cuda::detail
