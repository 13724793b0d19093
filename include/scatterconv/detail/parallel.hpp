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

// Rows per block of the scatter engine (a multiple of kScatterChunk). A block whose taps reach
// active outputs for fewer than kCompactBelow of its (row, tap) pairs multiplies only those
// pairs, tap by tap; the others take the chunked GEMM of all taps. On the detector's frames a
// stride-2 conv reaches its output lattice with 25% of its pairs and the submanifold convs with
// 65-85%; measured there (docs/benchmarks.md, session 17), compacting at 85% still paid, so only
// blocks that reach nearly everything (a transposed conv with kernel == stride: 100%) keep the
// one GEMM. Both are fixed by the problem, so the choice, like the chunks, never depends on the
// thread count.
constexpr int64_t kScatterBlock = 256;
constexpr double kCompactBelow = 0.95;

inline int max_threads() {
#if defined(_OPENMP)
  return omp_get_max_threads();
#else
  return 1;
#endif
}

inline int64_t num_chunks(int64_t rows, int64_t chunk) { return (rows + chunk - 1) / chunk; }

}  // namespace scatterconv::detail
