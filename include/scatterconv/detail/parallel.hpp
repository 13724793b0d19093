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

inline int64_t num_chunks(int64_t rows, int64_t chunk) { return (rows + chunk - 1) / chunk; }

}  // namespace scatterconv::detail
