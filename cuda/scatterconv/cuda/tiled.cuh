// The tiled path: one kernel per convolution, no products in DRAM, no atomics.
//
// The scatter  out[target(i, t)] += X[i] W_t  is regrouped by output: a block owns a tile of
// output rows x output channels, and for each tap t it fetches, through the input's site index,
// the input row i that reaches each of its outputs (the inverse of TapGeometry's map: the same
// formula with the direction flipped), stages those rows and W_t in shared memory and
// accumulates the tile's products in registers (fp32 FFMA for float, tensor cores through WMMA
// with fp32 accumulation for __half). Taps that reach none of the tile's outputs are skipped.
// Bias, ReLU and the cast are applied once, when the tile is written. Each output sums its taps
// in a fixed order, so results do not depend on scheduling: tap order, as on the CPU, except for
// __half with two tap groups, where each group sums its steps in order and the two fp32 partial
// sums are added group 0 first. The number of groups follows the grid's size (tiled_conv below),
// so an eager call launched over the exact site count and a graph launched over a capacity may
// take different numbers and differ in the last bits; with the same number they agree bitwise.
#pragma once

#include <cuda_fp16.h>
#include <mma.h>

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/numeric.cuh"
#include "scatterconv/cuda/sites.cuh"
#include "scatterconv/cuda/wmma_tile.cuh"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cuda::detail {

template <class T>
struct TiledArgs {
  const T* x;  // input features, in rows x cin
  int cin;
  const int32_t* in_index;  // input site grid, batch x in_h x in_w
  int in_h, in_w;
  const int32_t* out_coords;  // output sites (b, y, x)
  const int32_t* out_count;
  TapGeometry inv;  // output position -> input position, per tap
  const T* w;       // taps x cin x cout
  const T* bias;    // cout or null
  int cout;
  bool relu;
  T* out;  // out rows x cout
  // Optional (submanifold): copy the output sites (= the input's) and their count here.
  int32_t* copy_coords;
  int32_t* copy_count;
  bool pipeline;  // double-buffered shared memory, next chunk's loads in flight during the MMAs
};

// The inverse map: an output o and tap m come from input i = o s - p + m d (forward conv) or
// i = (o + p - m d) / s when exact (transposed), which are TapGeometry's two formulas swapped.
inline TapGeometry inverse_geometry(const TapGeometry& g, int in_h, int in_w) {
  TapGeometry inv = g;
  inv.direction = g.direction == ConvDirection::forward ? ConvDirection::transposed
                                                        : ConvDirection::forward;
  inv.out_height = in_h;
  inv.out_width = in_w;
  return inv;
}

// Shared prologue: the input row feeding each (tap, tile row), -1 when none, and per tap
// whether any row of the tile has one. Also copies coords for submanifold outputs.
template <class T, int BM, int NT>
__device__ inline void tile_neighbours(const TiledArgs<T>& a, int row0, int n_out, int32_t* s_nb,
                                       int32_t* s_any) {
  const int taps = a.inv.taps(), tid = threadIdx.x;
  for (int i = tid; i < taps; i += NT) s_any[i] = 0;
  if (a.copy_coords && blockIdx.y == 0) {
    for (int i = tid; i < BM * 3; i += NT) {
      const int64_t e = int64_t(row0) * 3 + i;
      if (e < int64_t(n_out) * 3) a.copy_coords[e] = a.out_coords[e];
    }
  }
  __syncthreads();
  for (int i = tid; i < taps * BM; i += NT) {
    const int t = i / BM, r = i % BM, row = row0 + r;
    int32_t nb = -1;
    if (row < n_out) {
      const int32_t* c = a.out_coords + 3 * int64_t(row);
      int iy, ix;
      if (a.inv.target(c[1], c[2], t, iy, ix))
        nb = a.in_index[(int64_t(c[0]) * a.in_h + iy) * a.in_w + ix];
    }
    s_nb[i] = nb;
    if (nb >= 0) s_any[t] = 1;
  }
  __syncthreads();
  // s_any[0 .. n) becomes the list of active taps, n in s_any[taps].
  if (tid == 0) {
    int n = 0;
    for (int t = 0; t < taps; ++t)
      if (s_any[t]) s_any[n++] = t;
    s_any[taps] = n;
  }
  __syncthreads();
}

// ---- float: FFMA, BM x BN tile, TM x TN outputs per thread --------------------------------
template <int BM, int BN, int BK, int TM, int TN>
__device__ inline void mma_f32(const float (*As)[BM + 4], const float (*Bs)[BN], int tx, int ty,
                               float (&acc)[TM][TN]) {
#pragma unroll
  for (int kk = 0; kk < BK; ++kk) {
    float av[TM], bv[TN];
#pragma unroll
    for (int i = 0; i < TM; ++i) av[i] = As[kk][ty * TM + i];
#pragma unroll
    for (int j = 0; j < TN; ++j) bv[j] = Bs[kk][tx * TN + j];
#pragma unroll
    for (int i = 0; i < TM; ++i)
#pragma unroll
      for (int j = 0; j < TN; ++j) acc[i][j] = fmaf(av[i], bv[j], acc[i][j]);
  }
}

template <int BM, int BN, int BK, int TM, int TN>
__global__ void __launch_bounds__((BM / TM) * (BN / TN))
    tiled_conv_f32_kernel(TiledArgs<float> a) {
  enter_dependent_grid();
  constexpr int NT = (BM / TM) * (BN / TN);
  extern __shared__ int32_t s_dyn[];
  __shared__ __align__(16) float As[2][BK][BM + 4];
  __shared__ __align__(16) float Bs[2][BK][BN];
  const int row0 = blockIdx.x * BM, n0 = blockIdx.y * BN;
  const int n_out = *a.out_count;
  if (a.copy_count && blockIdx.x == 0 && blockIdx.y == 0 && threadIdx.x == 0)
    *a.copy_count = n_out;  // before any early exit: the count may be 0 on the device
  if (row0 >= n_out) return;
  const int taps = a.inv.taps();
  int32_t* s_nb = s_dyn;
  int32_t* s_any = s_dyn + taps * BM;
  tile_neighbours<float, BM, NT>(a, row0, n_out, s_nb, s_any);

  const int tid = threadIdx.x, tx = tid % (BN / TN), ty = tid / (BN / TN);
  const int cin = a.cin, cout = a.cout;
  float acc[TM][TN];
#pragma unroll
  for (int i = 0; i < TM; ++i)
#pragma unroll
    for (int j = 0; j < TN; ++j) acc[i][j] = 0.f;

  const int n_act = s_any[taps];
  if (!a.pipeline) {
    for (int it = 0; it < n_act; ++it) {
      const int t = s_any[it];
      const int32_t* nb = s_nb + t * BM;
      const float* wt = a.w + int64_t(t) * cin * cout;
      for (int k0 = 0; k0 < cin; k0 += BK) {
        for (int i = tid; i < BM * BK; i += NT) {
          const int r = i / BK, k = i % BK, row = nb[r];
          As[0][k][r] = (row >= 0 && k0 + k < cin) ? a.x[int64_t(row) * cin + k0 + k] : 0.f;
        }
        for (int i = tid; i < BK * BN; i += NT) {
          const int k = i / BN, n = i % BN;
          Bs[0][k][n] = (k0 + k < cin && n0 + n < cout) ? wt[int64_t(k0 + k) * cout + n0 + n] : 0.f;
        }
        __syncthreads();
        mma_f32<BM, BN, BK, TM, TN>(As[0], Bs[0], tx, ty, acc);
        __syncthreads();
      }
    }
  } else {
    // Two shared stages: while stage s feeds the FFMAs, the next (tap, k-chunk)'s global loads
    // are in flight in registers, then land in stage s ^ 1. One barrier per chunk.
    constexpr int A_PER = BM * BK / NT, B_PER = BK * BN / NT;
    static_assert(A_PER * NT == BM * BK && B_PER * NT == BK * BN, "tile / thread mismatch");
    const int kchunks = (cin + BK - 1) / BK, n_iter = n_act * kchunks;
    float ra[A_PER], rb[B_PER];
    auto load = [&](int it) {
      const int t = s_any[it / kchunks], k0 = (it % kchunks) * BK;
      const int32_t* nb = s_nb + t * BM;
      const float* wt = a.w + int64_t(t) * cin * cout;
#pragma unroll
      for (int q = 0; q < A_PER; ++q) {
        const int i = tid + q * NT, r = i / BK, k = i % BK, row = nb[r];
        ra[q] = (row >= 0 && k0 + k < cin) ? __ldg(a.x + int64_t(row) * cin + k0 + k) : 0.f;
      }
#pragma unroll
      for (int q = 0; q < B_PER; ++q) {
        const int i = tid + q * NT, k = i / BN, n = i % BN;
        rb[q] = (k0 + k < cin && n0 + n < cout) ? __ldg(wt + int64_t(k0 + k) * cout + n0 + n) : 0.f;
      }
    };
    auto store = [&](int st) {
#pragma unroll
      for (int q = 0; q < A_PER; ++q) {
        const int i = tid + q * NT;
        As[st][i % BK][i / BK] = ra[q];
      }
#pragma unroll
      for (int q = 0; q < B_PER; ++q) {
        const int i = tid + q * NT;
        Bs[st][i / BN][i % BN] = rb[q];
      }
    };
    if (n_iter > 0) {
      load(0);
      store(0);
    }
    __syncthreads();
    for (int it = 0; it < n_iter; ++it) {
      const int st = it & 1;
      if (it + 1 < n_iter) load(it + 1);
      mma_f32<BM, BN, BK, TM, TN>(As[st], Bs[st], tx, ty, acc);
      if (it + 1 < n_iter) store(st ^ 1);
      __syncthreads();
    }
  }
#pragma unroll
  for (int i = 0; i < TM; ++i) {
    const int row = row0 + ty * TM + i;
    if (row >= n_out) continue;
#pragma unroll
    for (int j = 0; j < TN; ++j) {
      const int n = n0 + tx * TN + j;
      if (n >= cout) continue;
      float v = acc[i][j];
      if (a.bias) v += a.bias[n];
      if (a.relu) v = fmaxf(v, 0.f);
      a.out[int64_t(row) * cout + n] = v;
    }
  }
}

// ---- __half: WMMA 16x16x16 (wmma_tile.cuh), WM x WN warps of FM x FN fragments ------------
// BK input channels per step (32 or 64), STAGES shared stages (2 or 3) when pipelined. A block
// walks (active tap, k-chunk) steps one after the other, each a global gather and a few MMAs:
// at the paper's sparsity the kernel is bound by that chain's latency, not by the tensor cores.
// So 64 channels per step where there are 64 or more input channels (half the steps, twice the
// bytes per load), and the steps' gathers issued STAGES - 1 steps ahead (cp.async), so that
// that many are in flight while the tensor cores work.
// G tap groups (1 or 2; 2 only pipelined with 16-byte loads): G copies of the warp tile in one
// block, group g taking steps g, g + G, ... with its own stages; their fp32 tiles are added in
// group order at the end. Where the grid has few blocks (all resident at once, one or two per
// multiprocessor), the time is one block's chain of steps, and each warp issues 1 / G of them.
// The sum is still in a fixed order (the groups' partial sums, group 0 first), so results do not
// depend on scheduling; it is not the CPU's tap order, which fp16's tolerance covers.
template <int WM, int WN, int FM, int FN, int BK, int STAGES, int G>
__global__ void __launch_bounds__(WM * WN * 32 * G) tiled_conv_f16_kernel(TiledArgs<__half> a) {
#if !defined(__CUDA_ARCH__) || __CUDA_ARCH__ >= 700
  enter_dependent_grid();
  static_assert(G == 1 || G == 2, "1 or 2 tap groups");
  using Tile = WmmaTile<WM, WN, FM, FN, BK>;
  constexpr int BM = Tile::BM, BN = Tile::BN, NTG = Tile::NT, NT = NTG * G;
  constexpr int LDA = Tile::LDA, LDB = Tile::LDB, LDC = Tile::LDC;
  constexpr size_t kGroupSmem = wmma_tile_smem(BM, BN, BK, STAGES);
  extern __shared__ int32_t s_dyn[];
  __shared__ __align__(128) unsigned char s_raw[kGroupSmem * G];
  const int row0 = blockIdx.x * BM, n0 = blockIdx.y * BN;
  const int n_out = *a.out_count;
  if (a.copy_count && blockIdx.x == 0 && blockIdx.y == 0 && threadIdx.x == 0)
    *a.copy_count = n_out;  // before any early exit: the count may be 0 on the device
  if (row0 >= n_out) return;
  const int taps = a.inv.taps();
  int32_t* s_nb = s_dyn;
  int32_t* s_any = s_dyn + taps * BM;
  tile_neighbours<__half, BM, NT>(a, row0, n_out, s_nb, s_any);

  const int tid = threadIdx.x, group = tid / NTG, gtid = tid % NTG;
  unsigned char* const g_raw = s_raw + kGroupSmem * group;
  __half* const s_ab = reinterpret_cast<__half*>(g_raw);
  const int cin = a.cin, cout = a.cout;
  // 16-byte loads when every row segment of 8 halves is whole and aligned.
  const bool vec = (cin % 8 == 0) && (cout % 8 == 0) &&
                   (reinterpret_cast<uintptr_t>(a.x) % 16 == 0) &&
                   (reinterpret_cast<uintptr_t>(a.w) % 16 == 0);
  Tile tile(gtid / 32);
  const __half zero = __float2half(0.f);
  const int n_act = s_any[taps];
  const int kchunks = (cin + BK - 1) / BK, n_iter = n_act * kchunks;
  // The host launches G = 2 only where vec and a.pipeline hold (tiled_conv below); else the
  // copies below would be misaligned, and the single-stage branch would sum every step twice.
  if (G > 1 && !(vec && a.pipeline)) __trap();
  if (G > 1 || (vec && a.pipeline)) {
    // Local step j of this group is the block's step j G + group.
    const int n_local = (n_iter + G - 1) / G;
    tile.template pipelined<STAGES>(
        n_local, s_ab,
        [&](int j, __half* As, __half* Bs) {
          const int it = j * G + group;
          const int t = s_any[it / kchunks], k0 = (it % kchunks) * BK;
          const int32_t* nb = s_nb + t * BM;
          const __half* wt = a.w + int64_t(t) * cin * cout;
          for (int i = gtid; i < BM * (BK / 8); i += NTG) {
            const int r = i / (BK / 8), k = (i % (BK / 8)) * 8, row = nb[r];
            const bool ok = row >= 0 && k0 + k < cin;
            copy16_async(&As[r * LDA + k], ok ? a.x + int64_t(row) * cin + k0 + k : a.x, ok);
          }
          for (int i = gtid; i < BK * (BN / 8); i += NTG) {
            const int k = i / (BN / 8), n = (i % (BN / 8)) * 8;
            const bool ok = k0 + k < cin && n0 + n < cout;
            copy16_async(&Bs[k * LDB + n], ok ? wt + int64_t(k0 + k) * cout + n0 + n : a.w, ok);
          }
        },
        [&](int j) { return j * G + group < n_iter; });
  } else {
    __half* As = s_ab;
    __half* Bs = s_ab + BM * LDA;
    for (int it = 0; it < n_iter; ++it) {
      const int t = s_any[it / kchunks], k0 = (it % kchunks) * BK;
      const int32_t* nb = s_nb + t * BM;
      const __half* wt = a.w + int64_t(t) * cin * cout;
      if (vec) {
        for (int i = tid; i < BM * (BK / 8); i += NT) {
          const int r = i / (BK / 8), k = (i % (BK / 8)) * 8, row = nb[r];
          uint4 v = make_uint4(0, 0, 0, 0);
          if (row >= 0 && k0 + k < cin)
            v = *reinterpret_cast<const uint4*>(a.x + int64_t(row) * cin + k0 + k);
          *reinterpret_cast<uint4*>(&As[r * LDA + k]) = v;
        }
        for (int i = tid; i < BK * (BN / 8); i += NT) {
          const int k = i / (BN / 8), n = (i % (BN / 8)) * 8;
          uint4 v = make_uint4(0, 0, 0, 0);
          if (k0 + k < cin && n0 + n < cout)
            v = *reinterpret_cast<const uint4*>(wt + int64_t(k0 + k) * cout + n0 + n);
          *reinterpret_cast<uint4*>(&Bs[k * LDB + n]) = v;
        }
      } else {
        for (int i = tid; i < BM * BK; i += NT) {
          const int r = i / BK, k = i % BK, row = nb[r];
          As[r * LDA + k] = (row >= 0 && k0 + k < cin) ? a.x[int64_t(row) * cin + k0 + k] : zero;
        }
        for (int i = tid; i < BK * BN; i += NT) {
          const int k = i / BN, n = i % BN;
          Bs[k * LDB + n] =
              (k0 + k < cin && n0 + n < cout) ? wt[int64_t(k0 + k) * cout + n0 + n] : zero;
        }
      }
      __syncthreads();
      tile.mma(As, Bs);
      __syncthreads();
    }
  }
  // Each group's fp32 tile into its own stages' memory (store ends with a barrier).
  tile.store(reinterpret_cast<float*>(g_raw));
  const float* const Cs = reinterpret_cast<const float*>(s_raw);
  constexpr int kGroupFloats = int(kGroupSmem / sizeof(float));
  if (vec) {
    for (int i = tid; i < BM * (BN / 8); i += NT) {
      const int r = i / (BN / 8), n = (i % (BN / 8)) * 8, row = row0 + r;
      if (row >= n_out || n0 + n >= cout) continue;
      float v[8];
#pragma unroll
      for (int q = 0; q < 8; ++q) v[q] = Cs[r * LDC + n + q];
#pragma unroll
      for (int g = 1; g < G; ++g)
#pragma unroll
        for (int q = 0; q < 8; ++q) v[q] += Cs[g * kGroupFloats + r * LDC + n + q];
      write_half8(v, a.bias ? a.bias + n0 + n : nullptr, a.relu,
                  a.out + int64_t(row) * cout + n0 + n);
    }
  } else {
    for (int i = tid; i < BM * BN; i += NT) {
      const int r = i / BN, n = i % BN, row = row0 + r;
      if (row >= n_out || n0 + n >= cout) continue;
      float v = Cs[r * LDC + n];
      for (int g = 1; g < G; ++g) v += Cs[g * kGroupFloats + r * LDC + n];
      if (a.bias) v += __half2float(a.bias[n0 + n]);
      if (a.relu) v = fmaxf(v, 0.f);
      a.out[int64_t(row) * cout + n0 + n] = __float2half_rn(v);
    }
  }
#else
  __trap();  // the host dispatch never picks this kernel below sm_70
#endif
}

// Dynamic shared memory of the prologue: taps x BM neighbour rows and taps flags.
inline size_t prologue_smem(int taps, int bm) {
  return sizeof(int32_t) * (size_t(taps) * (bm + 1) + 1);
}
constexpr size_t kTiledMaxDynamicSmem = 16 * 1024;  // keeps every config under 48 KiB in all

inline bool tiled_supported(const Context& ctx, int taps, bool half) {
  if (half && ctx.compute_capability() < 70) return false;
  return prologue_smem(taps, 64) <= kTiledMaxDynamicSmem;
}

template <class T>
void launch_tiled(bool programmatic, void (*kernel)(TiledArgs<T>), dim3 grid, int threads,
                  size_t smem, cudaStream_t s, const TiledArgs<T>& a) {
  launch_kernel(programmatic, kernel, grid, threads, smem, s, "tiled_conv kernel", a);
}

// Picks a tile shape: narrow tiles for few output channels, short tiles when there are too
// few blocks to fill the GPU.
inline void tiled_conv(Context& ctx, const TiledArgs<float>& a, int64_t out_rows) {
  if (out_rows == 0) return;
  const int taps = a.inv.taps();
  const int64_t wide_blocks = ((out_rows + 63) / 64) * ((a.cout + 63) / 64);
  const bool tall = wide_blocks >= 2 * ctx.sm_count();
  const bool narrow = a.cout <= 32;
  const int bm = tall ? 64 : 32, bn = narrow ? 32 : 64;
  const dim3 grid(unsigned((out_rows + bm - 1) / bm), unsigned((a.cout + bn - 1) / bn));
  const size_t smem = prologue_smem(taps, bm);
  cudaStream_t s = ctx.stream();
  const bool p = ctx.programmatic();
  if (tall && !narrow)
    launch_tiled(p, tiled_conv_f32_kernel<64, 64, 16, 4, 4>, grid, 256, smem, s, a);
  else if (tall)
    launch_tiled(p, tiled_conv_f32_kernel<64, 32, 16, 4, 4>, grid, 128, smem, s, a);
  else if (!narrow)
    launch_tiled(p, tiled_conv_f32_kernel<32, 64, 16, 4, 4>, grid, 128, smem, s, a);
  else
    launch_tiled(p, tiled_conv_f32_kernel<32, 32, 16, 4, 4>, grid, 64, smem, s, a);
}

// One tile shape; a shape whose G x S stages would pass 48 KiB of static shared memory (the
// host never picks it: `fits` below) is not instantiated and takes 2 stages, one group.
// Returns the tap groups of the kernel it launched.
template <int WM, int WN, int FM, int FN, int BK, int S, int G>
int launch_tiled_f16(bool p, dim3 grid, size_t smem, cudaStream_t s, const TiledArgs<__half>& a) {
  constexpr int bm = WM * FM * 16, bn = WN * FN * 16, threads = WM * WN * 32;
  if constexpr (G * wmma_tile_smem(bm, bn, BK, S) <= 48 * 1024) {
    launch_tiled(p, tiled_conv_f16_kernel<WM, WN, FM, FN, BK, S, G>, grid, threads * G, smem, s, a);
    return G;
  } else {
    launch_tiled(p, tiled_conv_f16_kernel<WM, WN, FM, FN, BK, 2, 1>, grid, threads, smem, s, a);
    return 1;
  }
}

template <int BK, int S, int G>
int tiled_conv_f16(bool p, const TiledArgs<__half>& a, bool tall, int bn, dim3 grid, size_t smem, cudaStream_t s) {
  if (tall) {  // many blocks: never two groups (tiled_conv below)
    if (bn == 64) return launch_tiled_f16<2, 2, 2, 2, BK, S, 1>(p, grid, smem, s, a);
    if (bn == 32) return launch_tiled_f16<2, 2, 2, 1, BK, S, 1>(p, grid, smem, s, a);
    return launch_tiled_f16<2, 1, 2, 1, BK, S, 1>(p, grid, smem, s, a);
  }
  if (bn == 64) return launch_tiled_f16<2, 2, 1, 2, BK, S, G>(p, grid, smem, s, a);
  if (bn == 32) return launch_tiled_f16<2, 2, 1, 1, BK, S, G>(p, grid, smem, s, a);
  return launch_tiled_f16<2, 1, 1, 1, BK, S, G>(p, grid, smem, s, a);
}

template <int BK, int S>
int tiled_conv_f16(bool p, const TiledArgs<__half>& a, bool tall, int bn, int groups, dim3 grid,
                   size_t smem, cudaStream_t s) {
  if (groups == 2) return tiled_conv_f16<BK, S, 2>(p, a, tall, bn, grid, smem, s);
  return tiled_conv_f16<BK, S, 1>(p, a, tall, bn, grid, smem, s);
}

// The __half tile's columns: 16, 32 or 64, the narrowest that holds cout (up to 64).
inline int tiled_f16_bn(int cout) { return cout <= 16 ? 16 : cout <= 32 ? 32 : 64; }

// Whether the __half kernels take the tall tile (64 rows; one tap group): where its grid
// over out_rows would give every multiprocessor at least 2 blocks.
inline bool tiled_f16_tall(const Context& ctx, int64_t out_rows, int cout) {
  const int bn = tiled_f16_bn(cout);
  return ((out_rows + 63) / 64) * ((cout + bn - 1) / bn) >= 2 * int64_t(ctx.sm_count());
}

// ctx.tiled_k_chunk: input channels per step, 32 or 64; 0 picks 64 from 64 input channels on.
// ctx.tiled_stages: shared stages of the pipelined kernel, 2 or 3; 0 picks 3 where they fit.
// ctx.tiled_tap_groups: 1 or 2 warp tiles per block splitting the steps. Two only where the
// kernel is pipelined with 16-byte loads, the tile is not tall and two groups' stages fit (a 2
// is ignored elsewhere); 0 picks 2 where, besides, the grid is short (fewer blocks than
// multiprocessors twice over: all resident at once, so the time is one block's chain of steps)
// and the layer has at least 4 steps a block. Two groups halve each warp's steps, not the
// block's loads. The grid follows out_rows, so an eager call over the exact count and a graph
// over the capacity may choose differently (fp16 results then differ in the last bits).
inline void tiled_conv(Context& ctx, const TiledArgs<__half>& a, int64_t out_rows) {
  const int k_chunk = ctx.tiled_k_chunk, stages = ctx.tiled_stages, want_groups = ctx.tiled_tap_groups;
  if (k_chunk != 0 && k_chunk != 32 && k_chunk != 64)
    throw std::invalid_argument("cuda::Context::tiled_k_chunk must be 0, 32 or 64 (got " +
                                std::to_string(k_chunk) + ")");
  if (stages != 0 && stages != 2 && stages != 3)
    throw std::invalid_argument("cuda::Context::tiled_stages must be 0, 2 or 3 (got " +
                                std::to_string(stages) + ")");
  if (want_groups != 0 && want_groups != 1 && want_groups != 2)
    throw std::invalid_argument("cuda::Context::tiled_tap_groups must be 0, 1 or 2 (got " +
                                std::to_string(want_groups) + ")");
  if (out_rows == 0) return;
  const int taps = a.inv.taps();
  const int bn = tiled_f16_bn(a.cout);
  const bool tall = tiled_f16_tall(ctx, out_rows, a.cout);
  const int bm = tall ? 64 : 32;
  const dim3 grid(unsigned((out_rows + bm - 1) / bm), unsigned((a.cout + bn - 1) / bn));
  const size_t smem = prologue_smem(taps, bm);
  // Two groups need the pipelined kernel with 16-byte loads (the kernel's own test).
  const bool vec = a.cin % 8 == 0 && a.cout % 8 == 0 && reinterpret_cast<uintptr_t>(a.x) % 16 == 0 &&
                   reinterpret_cast<uintptr_t>(a.w) % 16 == 0;
  const bool can_split = !tall && a.pipeline && vec;
  // The kernel's static stages (per group) plus the prologue must fit 48 KiB: 64 channels per
  // step only where two stages do (taps <= 47 at the largest tile), three stages only where
  // they do at the chosen step; else 32 channels, 2 stages, also when asked for more (a speed
  // choice only).
  auto fits = [&](int bk, int st, int g) { return g * wmma_tile_smem(bm, bn, bk, st) + smem <= 48 * 1024; };
  auto pick = [&](int g, int& bk, int& st) {
    bk = fits(64, 2, g) && (k_chunk == 64 || (k_chunk == 0 && a.cin >= 64)) ? 64 : 32;
    st = a.pipeline && stages != 2 && fits(bk, 3, g) ? 3 : 2;
    return fits(bk, st, g);
  };
  int bk = 0, st = 0, groups = 1;
  const int64_t blocks = int64_t(grid.x) * grid.y;
  const int steps = taps * ((a.cin + 31) / 32);  // a bound: active taps are known on the device
  const bool split =
      can_split && (want_groups == 2 || (want_groups == 0 && blocks < 2 * ctx.sm_count() && steps >= 4));
  if (split && pick(2, bk, st)) groups = 2;
  else pick(1, bk, st);
  cudaStream_t s = ctx.stream();
  int launched = 1;  // the groups of the kernel launched (the tests read the count below)
  const bool p = ctx.programmatic();
  if (bk == 64 && st == 3) launched = tiled_conv_f16<64, 3>(p, a, tall, bn, groups, grid, smem, s);
  else if (bk == 64) launched = tiled_conv_f16<64, 2>(p, a, tall, bn, groups, grid, smem, s);
  else if (st == 3) launched = tiled_conv_f16<32, 3>(p, a, tall, bn, groups, grid, smem, s);
  else launched = tiled_conv_f16<32, 2>(p, a, tall, bn, groups, grid, smem, s);
  if (launched == 2) ++ctx.ws.tiled_two_group_launches;
}

}  // namespace scatterconv::cuda::detail
