// The one-to-one scatters on tensor cores (__half): a 1x1 kernel, or a transposed conv with
// kernel == stride and dilation 1 (PointPillars' upsamples), reach every output at most once,
// so out[target(i, t)] = X[i] W_t + b needs no accumulation. One kernel: a GEMM over the
// input's rows (contiguous, no gather) and the taps' weights side by side, each column block
// inside one tap, whose epilogue stores each finished row at its output through the output's
// site index, with bias, ReLU and the cast. (gemm_scatter does the same as a cuBLAS GEMM into
// fp32 products in DRAM and a store kernel that reads them back.)
#pragma once

#include <cuda_fp16.h>

#include <cstdint>

#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/wmma_tile.cuh"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cuda::detail {

struct OneToOneArgs {
  const __half* x;  // input features, in rows x cin
  int cin;
  const int32_t* in_coords;  // input sites (b, y, x)
  const int32_t* in_count;
  TapGeometry g;               // input position -> output position, per tap
  const int32_t* out_index;    // output site grid -> row, -1 where none (or past the capacity)
  const __half* w;             // taps x cin x cout
  const __half* bias;          // cout or null
  int cout;                    // a multiple of the tile's BN
  bool relu;
  __half* out;  // out rows x cout
  // A 1x1 submanifold conv (output sites = input sites, out_index = the input's index): the
  // input's coords and count are copied here too, so the output needs no copy nodes. Else null.
  int32_t* copy_coords;
  int32_t* copy_count;
};

// Needs cin % 8 == 0, cout % 16 == 0, x, w and out 16-byte aligned (the host checks).
template <int WM, int WN, int FM, int FN, int BK, int STAGES>
__global__ void __launch_bounds__(WM * WN * 32) one_to_one_f16_kernel(OneToOneArgs a) {
#if !defined(__CUDA_ARCH__) || __CUDA_ARCH__ >= 700
  enter_dependent_grid();
  using Tile = WmmaTile<WM, WN, FM, FN, BK>;
  constexpr int BM = Tile::BM, BN = Tile::BN, NT = Tile::NT;
  constexpr int LDA = Tile::LDA, LDB = Tile::LDB, LDC = Tile::LDC;
  __shared__ __align__(128) unsigned char s_raw[wmma_tile_smem(BM, BN, BK, STAGES)];
  __shared__ int32_t s_row[BM];  // each tile row's output row, -1 for none
  __half* const s_ab = reinterpret_cast<__half*>(s_raw);
  float* const Cs = reinterpret_cast<float*>(s_raw);
  const int row0 = blockIdx.x * BM;
  const int cin = a.cin, cout = a.cout;
  const int c0 = blockIdx.y * BN, t = c0 / cout, o0 = c0 % cout;  // BN divides cout
  const int n_in = *a.in_count;
  const int tid = threadIdx.x;
  if (a.copy_count && blockIdx.x == 0 && blockIdx.y == 0 && tid == 0) *a.copy_count = n_in;
  if (row0 >= n_in) return;
  for (int r = tid; r < BM; r += NT) {
    int32_t row = -1;
    if (row0 + r < n_in) {
      const int32_t* c = a.in_coords + 3 * int64_t(row0 + r);
      if (a.copy_coords && blockIdx.y == 0)
        for (int q = 0; q < 3; ++q) a.copy_coords[3 * int64_t(row0 + r) + q] = c[q];
      int oy, ox;
      if (a.g.target(c[1], c[2], t, oy, ox))
        row = a.out_index[(int64_t(c[0]) * a.g.out_height + oy) * a.g.out_width + ox];
    }
    s_row[r] = row;  // read after the pipeline's barriers
  }
  Tile tile;
  const __half* wt = a.w + int64_t(t) * cin * cout;
  tile.template pipelined<STAGES>((cin + BK - 1) / BK, s_ab, [&](int it, __half* As, __half* Bs) {
    const int k0 = it * BK;
    for (int i = tid; i < BM * (BK / 8); i += NT) {
      const int r = i / (BK / 8), k = (i % (BK / 8)) * 8;
      const bool ok = row0 + r < n_in && k0 + k < cin;
      copy16_async(&As[r * LDA + k], ok ? a.x + int64_t(row0 + r) * cin + k0 + k : a.x, ok);
    }
    for (int i = tid; i < BK * (BN / 8); i += NT) {
      const int k = i / (BN / 8), n = (i % (BN / 8)) * 8;
      const bool ok = k0 + k < cin;
      copy16_async(&Bs[k * LDB + n], ok ? wt + int64_t(k0 + k) * cout + o0 + n : a.w, ok);
    }
  });
  tile.store(Cs);
  for (int i = tid; i < BM * (BN / 8); i += NT) {
    const int r = i / (BN / 8), n = (i % (BN / 8)) * 8;
    const int32_t row = s_row[r];
    if (row < 0) continue;
    write_half8(&Cs[r * LDC + n], a.bias ? a.bias + o0 + n : nullptr, a.relu,
                a.out + int64_t(row) * cout + o0 + n);
  }
#else
  __trap();  // the host never picks this kernel below sm_70
#endif
}

// Whether the kernel takes a layer (besides 16-byte aligned pointers: one_to_one_aligned).
inline bool one_to_one_f16_applies(const Context& ctx, const TapGeometry& g, int cin, int cout) {
  return ctx.compute_capability() >= 70 && cin % 8 == 0 && cout % 16 == 0 &&
         int64_t(g.taps()) * cout / 16 <= 65535;  // the grid's y: column blocks
}
inline bool one_to_one_aligned(const void* x, const void* w, const void* out) {
  return reinterpret_cast<uintptr_t>(x) % 16 == 0 && reinterpret_cast<uintptr_t>(w) % 16 == 0 &&
         reinterpret_cast<uintptr_t>(out) % 16 == 0;
}

template <int FN, int WN, int BK>
void launch_one_to_one_f16(bool programmatic, dim3 grid, cudaStream_t s, const OneToOneArgs& a) {
  launch_kernel(programmatic, one_to_one_f16_kernel<2, WN, 1, FN, BK, 3>, grid, 2 * WN * 32, 0, s,
                "one_to_one_f16_kernel", a);
}

// 32 input rows x 64, 32 or 16 product columns a block (the widest that divides cout), 64 input
// channels per step from 64 on, three stages.
inline void one_to_one_f16(Context& ctx, const OneToOneArgs& a, int64_t in_rows) {
  if (in_rows == 0) return;  // (a copy's count with no rows: conv_products gives it)
  const int bn = a.cout % 64 == 0 ? 64 : a.cout % 32 == 0 ? 32 : 16;
  const dim3 grid(unsigned((in_rows + 31) / 32), unsigned(int64_t(a.g.taps()) * a.cout / bn));
  cudaStream_t s = ctx.stream();
  const bool k64 = a.cin >= 64, p = ctx.programmatic();
  if (bn == 64) k64 ? launch_one_to_one_f16<2, 2, 64>(p, grid, s, a) : launch_one_to_one_f16<2, 2, 32>(p, grid, s, a);
  else if (bn == 32) k64 ? launch_one_to_one_f16<1, 2, 64>(p, grid, s, a) : launch_one_to_one_f16<1, 2, 32>(p, grid, s, a);
  else k64 ? launch_one_to_one_f16<1, 1, 64>(p, grid, s, a) : launch_one_to_one_f16<1, 1, 32>(p, grid, s, a);
}

}  // namespace scatterconv::cuda::detail
