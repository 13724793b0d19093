// The GEMM both the scatter operators and the dense transposed baseline run: every tap's
// product for every row, P = X * Wp.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#include "scatterconv/detail/parallel.hpp"

namespace scatterconv::detail {

// Wp[c, t Cout + o] = W[t, c, o]: the kernel_h x kernel_w x Cin x Cout weight as one GEMM operand.
template <class T>
void pack_weight(const T* weight, int taps, int cin, int cout, std::vector<T>& packed) {
  packed.resize(size_t(cin) * taps * cout);
  for (int t = 0; t < taps; ++t)
    for (int c = 0; c < cin; ++c)
      std::memcpy(&packed[(size_t(c) * taps + t) * cout], weight + (size_t(t) * cin + c) * cout,
                  sizeof(T) * size_t(cout));
}

// P[0..n) = X[r0 .. r0 + n) * Wp for one chunk of rows, a single-threaded Eigen product.
template <class T>
void chunk_products(const T* x, int64_t r0, int64_t n, int cin, const T* packed, int64_t cols,
                    T* products) {
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  Eigen::Map<Mat>(products, n, cols).noalias() =
      Eigen::Map<const Mat>(x + r0 * cin, n, cin) * Eigen::Map<const Mat>(packed, cin, cols);
}

// P = X * Wp over all rows in fixed chunks of `chunk` rows, the chunks shared among threads.
// Eigen does not parallelise inside an OpenMP region with more than one thread, so each chunk's
// product is the same whatever the thread count.
template <class T>
void site_products(const T* x, int64_t rows, int cin, const T* packed, int64_t cols, T* products,
                   int64_t chunk = kGemmRowChunk) {
  const int64_t chunks = num_chunks(rows, chunk);
#pragma omp parallel for schedule(static)
  for (int64_t k = 0; k < chunks; ++k) {
    const int64_t r0 = k * chunk;
    chunk_products(x, r0, std::min(chunk, rows - r0), cin, packed, cols, products + r0 * cols);
  }
}

}  // namespace scatterconv::detail
