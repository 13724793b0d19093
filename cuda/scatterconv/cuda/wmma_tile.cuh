// The __half tensor-core tile shared by the tiled kernels (tiled.cuh: gathered rows, every tap;
// one_to_one.cuh: contiguous rows, one tap per column block): WM x WN warps of FM x FN WMMA
// 16x16x16 fragments with fp32 accumulators, fed from STAGES shared stages of A (BM x BK) and
// B (BK x BN) halves that cp.async fills STAGES - 1 steps ahead of the MMAs.
#pragma once

#include <cuda_fp16.h>
#include <mma.h>

#include <cstddef>
#include <cstdint>

namespace scatterconv::cuda::detail {

// A tile's static shared memory: `stages` stages of A (BM x BK) and B (BK x BN) halves, rows
// padded by 8; the fp32 epilogue tile (BM x BN, rows padded by 4) reuses them. One formula for
// the kernels and the hosts' choices of BK and stages.
__host__ __device__ constexpr size_t wmma_tile_smem(int bm, int bn, int bk, int stages) {
  return size_t(stages) * (size_t(bm) * (bk + 8) + size_t(bk) * (bn + 8)) * 2 > size_t(bm) * (bn + 4) * 4
             ? size_t(stages) * (size_t(bm) * (bk + 8) + size_t(bk) * (bn + 8)) * 2
             : size_t(bm) * (bn + 4) * 4;
}

// 16 bytes global -> shared, asynchronous on sm_80+ (cp.async; with valid = false the copy
// zero-fills and reads nothing); below sm_80 an ordinary load and store, which the same
// barriers order. commit / wait mark and await groups of such copies (no-ops below sm_80).
__device__ inline void copy16_async(void* smem, const void* gmem, bool valid) {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 800
  const unsigned dst = static_cast<unsigned>(__cvta_generic_to_shared(smem));
  asm volatile("cp.async.cg.shared.global [%0], [%1], 16, %2;\n" ::"r"(dst), "l"(gmem),
               "r"(valid ? 16 : 0));
#else
  *reinterpret_cast<uint4*>(smem) =
      valid ? *reinterpret_cast<const uint4*>(gmem) : make_uint4(0, 0, 0, 0);
#endif
}
__device__ inline void copy_async_commit() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 800
  asm volatile("cp.async.commit_group;\n" ::);
#endif
}
template <int Pending>
__device__ inline void copy_async_wait() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 800
  asm volatile("cp.async.wait_group %0;\n" ::"n"(Pending));
#endif
}

// 8 outputs of a finished fp32 tile row into 16 aligned bytes: + bias (8 halves or null),
// ReLU, round to half.
__device__ inline void write_half8(const float* v, const __half* bias, bool relu, __half* dst) {
  alignas(16) __half h[8];
#pragma unroll
  for (int q = 0; q < 8; ++q) {
    float x = v[q];
    if (bias) x += __half2float(bias[q]);
    if (relu) x = fmaxf(x, 0.f);
    h[q] = __float2half_rn(x);
  }
  *reinterpret_cast<uint4*>(dst) = *reinterpret_cast<const uint4*>(h);
}

template <int WM, int WN, int FM, int FN, int BK>
struct WmmaTile {
  static_assert(BK == 32 || BK == 64, "BK is 32 or 64 input channels per step");
  static constexpr int BM = WM * FM * 16, BN = WN * FN * 16, NT = WM * WN * 32;
  static constexpr int LDA = BK + 8, LDB = BN + 8, LDC = BN + 4;
  static constexpr int STAGE = BM * LDA + BK * LDB;  // halves of one stage: A, then B

  nvcuda::wmma::fragment<nvcuda::wmma::accumulator, 16, 16, 16, float> acc[FM][FN];
  int wm, wn;  // this warp's place in the WM x WN grid of warps

  __device__ WmmaTile() : WmmaTile(int(threadIdx.x / 32)) {}
  // warp: this warp's index among the tile's WM x WN warps (a block of several tiles numbers
  // its warps per tile).
  __device__ explicit WmmaTile(int warp) : wm(warp / WN), wn(warp % WN) {
#pragma unroll
    for (int i = 0; i < FM; ++i)
#pragma unroll
      for (int j = 0; j < FN; ++j) nvcuda::wmma::fill_fragment(acc[i][j], 0.f);
  }

  // acc += As (BM x BK, ld LDA) * Bs (BK x BN, ld LDB), this warp's fragments.
  __device__ void mma(const __half* As, const __half* Bs) {
    using namespace nvcuda;
#pragma unroll
    for (int kk = 0; kk < BK; kk += 16) {
      wmma::fragment<wmma::matrix_a, 16, 16, 16, __half, wmma::row_major> fa[FM];
      wmma::fragment<wmma::matrix_b, 16, 16, 16, __half, wmma::row_major> fb[FN];
#pragma unroll
      for (int i = 0; i < FM; ++i)
        wmma::load_matrix_sync(fa[i], &As[((wm * FM + i) * 16) * LDA + kk], LDA);
#pragma unroll
      for (int j = 0; j < FN; ++j)
        wmma::load_matrix_sync(fb[j], &Bs[kk * LDB + (wn * FN + j) * 16], LDB);
#pragma unroll
      for (int i = 0; i < FM; ++i)
#pragma unroll
        for (int j = 0; j < FN; ++j) wmma::mma_sync(acc[i][j], fa[i], fb[j], acc[i][j]);
    }
  }

  // n_iter steps over STAGES stages at s_ab: issue(it, As, Bs) starts step it's cp.async copies
  // into its stage. At step it: wait for this thread's copies of step it, one barrier (everyone's
  // copies of it landed, everyone is done with step it - 1's stage), issue step it + STAGES - 1
  // into that stage, then the MMAs. A group is committed every step, empty or not, so that the
  // count of pending groups is the same at every step. Ends with a barrier: the caller may
  // reuse the stages (the epilogue's Cs).
  // Several tiles in one block (the tiled kernel's tap groups) run the same number of steps
  // n_iter, barriers shared; live(it) false: this tile has nothing at step it (no copies were
  // issued for it, so its MMAs are skipped).
  template <int STAGES, class Issue, class Live>
  __device__ void pipelined(int n_iter, __half* s_ab, Issue&& issue, Live&& live) {
    static_assert(STAGES == 2 || STAGES == 3, "2 or 3 shared stages");
#pragma unroll
    for (int it = 0; it < STAGES - 1; ++it) {
      if (it < n_iter && live(it)) issue(it, s_ab + it * STAGE, s_ab + it * STAGE + BM * LDA);
      copy_async_commit();
    }
    for (int it = 0; it < n_iter; ++it) {
      copy_async_wait<STAGES - 2>();
      __syncthreads();
      const int next = it + STAGES - 1;
      if (next < n_iter && live(next)) {
        __half* As = s_ab + (next % STAGES) * STAGE;
        issue(next, As, As + BM * LDA);
      }
      copy_async_commit();
      const __half* As = s_ab + (it % STAGES) * STAGE;
      if (live(it)) mma(As, As + BM * LDA);
    }
    copy_async_wait<0>();
    __syncthreads();
  }
  template <int STAGES, class Issue>
  __device__ void pipelined(int n_iter, __half* s_ab, Issue&& issue) {
    pipelined<STAGES>(n_iter, s_ab, issue, [](int) { return true; });
  }

  // The accumulators into the fp32 tile Cs (BM x BN, ld LDC), then a barrier.
  __device__ void store(float* Cs) {
#pragma unroll
    for (int i = 0; i < FM; ++i)
#pragma unroll
      for (int j = 0; j < FN; ++j)
        nvcuda::wmma::store_matrix_sync(&Cs[((wm * FM + i) * 16) * LDC + (wn * FN + j) * 16], acc[i][j], LDC,
                                        nvcuda::wmma::mem_row_major);
    __syncthreads();
  }
};

}  // namespace scatterconv::cuda::detail
