// OpenMP is optional: without it every loop runs serially and gives the same bits.
#pragma once

#if defined(_OPENMP)
#include <omp.h>
#endif

#include <cstdint>

namespace scatterconv::detail {

// Rows per GEMM chunk. The chunking depends only on the problem, never on the thread count, so
// each chunk's product (and its rounding) is the same however many threads share the chunks:
// results are bitwise identical for any OMP_NUM_THREADS.
constexpr int64_t kGemmRowChunk = 256;

// Rows per chunk of the fused GEMM + scatter: small enough that a chunk's products
// (rows x taps x out_channels) stay in L2 until they are scattered, large enough for an
// efficient GEMM.
constexpr int64_t kScatterChunk = 64;

inline int max_threads() {
#if defined(_OPENMP)
  return omp_get_max_threads();
#else
  return 1;
#endif
}

inline int64_t num_chunks(int64_t rows, int64_t chunk) { return (rows + chunk - 1) / chunk; }

}  // namespace scatterconv::detail
