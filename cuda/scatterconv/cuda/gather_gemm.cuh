// The gather-GEMM path: the products of a layer as one dense cuBLAS GEMM over its output rows.
//
// For every output row and tap the input row that reaches it (the tiled path's inverse map
// through the input's site index) is copied into a gathered matrix G (out rows x taps Cin, zeros
// where a tap reaches no input); then out = G W with W the HWIO weights read as one
// (taps Cin) x Cout matrix, in fp32 (TF32 when allowed, tensor cores for half), with bias, ReLU
// and the cast in cuBLASLt's epilogue (lt_gemm.cuh; else the gemm_scatter epilogue kernel).
// No atomics; each output's sum is one GEMM dot product. It spends taps x the useful
// multiply-adds where few taps are active, but it hands the multiply to cuBLAS at full tile
// efficiency, which is what fp32 layers with many channels and few sites need (the FFMA tiles
// are latency-bound there; see docs/cuda.md).
#pragma once

#include <cublas_v2.h>
#include <cuda_fp16.h>

#include <climits>
#include <cstdint>

#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/gemm_scatter.cuh"
#include "scatterconv/cuda/numeric.cuh"
#include "scatterconv/cuda/sites.cuh"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cuda::detail {

// Elements moved per thread: 16-byte vectors when every row segment is 16-byte aligned.
template <class T>
constexpr int kGatherVec = 16 / sizeof(T);

// One thread per (row, tap, vector of V channels). Rows at or past the device count are left
// alone: the epilogue never reads their products. copy_coords / copy_count (a submanifold
// conv, whose output sites are its input's: out_coords / out_count are then the input's) also
// receive the rows' coords and the count, so the output needs no copy nodes of its own (two
// per layer in a graph, as the tiled kernel does it).
template <class T, int V>
__global__ void gather_rows_kernel(const T* __restrict__ x, int cin,
                                   const int32_t* __restrict__ in_index, int in_h, int in_w,
                                   const int32_t* __restrict__ out_coords,
                                   const int32_t* __restrict__ out_count, int64_t rows,
                                   TapGeometry inv, T* __restrict__ gathered,
                                   int32_t* __restrict__ copy_coords,
                                   int32_t* __restrict__ copy_count) {
  enter_dependent_grid();
  const int taps = inv.taps();
  const int vecs = cin / V;
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (copy_count && e == 0) *copy_count = *out_count;
  const int64_t rt = e / vecs;
  const int64_t r = rt / taps;
  if (r >= rows || r >= *out_count) return;
  const int t = int(rt % taps), v = int(e % vecs);
  const int32_t* c = out_coords + 3 * r;
  if (copy_coords && t == 0 && v == 0)
    for (int q = 0; q < 3; ++q) copy_coords[3 * r + q] = c[q];
  int iy, ix;
  int32_t nb = -1;
  if (inv.target(c[1], c[2], t, iy, ix)) nb = in_index[(int64_t(c[0]) * in_h + iy) * in_w + ix];
  T* dst = gathered + (r * taps + t) * int64_t(cin) + int64_t(v) * V;
  if (V * sizeof(T) == 16) {
    uint4 val = make_uint4(0, 0, 0, 0);
    if (nb >= 0) val = *reinterpret_cast<const uint4*>(x + int64_t(nb) * cin + int64_t(v) * V);
    *reinterpret_cast<uint4*>(dst) = val;
  } else {
    for (int q = 0; q < V; ++q)
      dst[q] = nb >= 0 ? x[int64_t(nb) * cin + int64_t(v) * V + q] : Num<T>::from_float(0.f);
  }
}

// out (out rows x cout) = epilogue(G W) for the output sites out_coords / out_count; with
// copy_coords / copy_count (both or neither) those are copied there too (gather_rows_kernel;
// with no rows the caller gives the count: conv_products).
template <class T>
void gather_gemm_conv(Context& ctx, const T* x, int cin, const DeviceSiteIndex& in_index,
                      const int32_t* out_coords, const int32_t* out_count, int64_t out_rows,
                      const TapGeometry& inv, const T* weight, const T* bias, int cout, bool relu,
                      T* out, int32_t* copy_coords = nullptr, int32_t* copy_count = nullptr) {
  if (out_rows == 0) return;
  const int taps = inv.taps();
  const int64_t depth = int64_t(taps) * cin;
  if (out_rows > INT_MAX || depth > INT_MAX)
    scatterconv::detail::fail("cuda::gather_gemm", "out rows = ", out_rows, ", taps x Cin = ", depth,
                              " exceed int");
  cudaStream_t s = ctx.stream();
  ctx.ws.gathered.reserve(sizeof(T) * size_t(out_rows * depth));
  T* g = reinterpret_cast<T*>(ctx.ws.gathered.data());
  constexpr int V = kGatherVec<T>;
  const bool vec = cin % V == 0;
  const int64_t threads = out_rows * taps * (vec ? cin / V : cin);
  launch_kernel(ctx.programmatic(), vec ? gather_rows_kernel<T, V> : gather_rows_kernel<T, 1>,
                blocks_for(threads), kThreads, 0, s, "gather_rows_kernel", x, cin,
                in_index.grid.data(), in_index.height, in_index.width, out_coords, out_count,
                out_rows, inv, g, copy_coords, copy_count);

  // Column-major view: out^T (Cout x rows) = W^T (Cout x depth, ld Cout) * G^T (depth x rows).
  cublasComputeType_t compute = CUBLAS_COMPUTE_32F;
  if (std::is_same<T, float>::value && ctx.allow_tf32) compute = CUBLAS_COMPUTE_32F_FAST_TF32;
  // (A bias needs 16 bytes of alignment for the fused epilogue: else the unfused path.)
  if (ctx.fused_gemm_epilogue && reinterpret_cast<uintptr_t>(bias) % 16 == 0) {
    // Rows at or past the device count are computed and stored too (from gathered rows that
    // the gather left alone): rows of out's buffer past its count, which no reader takes.
    LtPlan& plan = ctx.ws.lt.plan(cout, int(out_rows), int(depth), Num<T>::cuda_type, compute, bias,
                                  relu, ctx.ws.cublas.capacity(), weight, g, out);
    // run() false: cuBLASLt refused the algorithm at run time (NOT_SUPPORTED, nothing enqueued);
    // the plan is now unusable, and this call and later ones of its key take the unfused path.
    if (plan.usable && ctx.ws.lt.run(plan, weight, g, bias, out, ctx.ws.cublas.data(), s)) {
      ++ctx.ws.fused_gemm_calls;
      return;
    }
  }
  ctx.ws.accum.reserve(size_t(out_rows * cout));
  const float alpha = 1.f, beta = 0.f;
  SCATTERCONV_CUBLAS_CHECK(cublasGemmEx(ctx.cublas(), CUBLAS_OP_N, CUBLAS_OP_N, cout,
                                        int(out_rows), int(depth), &alpha, weight,
                                        Num<T>::cuda_type, cout, g, Num<T>::cuda_type, int(depth),
                                        &beta, ctx.ws.accum.data(), CUDA_R_32F, cout, compute,
                                        CUBLAS_GEMM_DEFAULT));
  launch_kernel(ctx.programmatic(), epilogue_kernel<T>, blocks_for(out_rows * cout), kThreads, 0,
                s, "epilogue_kernel", ctx.ws.accum.data(), bias, relu, out_count, out_rows, cout,
                out);
}

}  // namespace scatterconv::cuda::detail
