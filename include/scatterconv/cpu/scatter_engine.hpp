// The CPU scatter engine shared by the three operators: one GEMM over the active input sites,
// then a scatter-add of each product chunk into the output row its tap reaches.
//
//   P[N x (K Cout)] = X[N x Cin] * Wp[Cin x (K Cout)],  Wp[c, t Cout + o] = W[t, c, o]
//   for each tap t (in order), for each input row r: out[index(target(r, t))] += P[r, t]
//
// Within one tap, different inputs reach different outputs (tap_geometry.hpp), so the rows of a
// tap are scattered in parallel without atomics, and every output sums its contributions in
// tap order: the result does not depend on the thread count.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#include "scatterconv/cpu/workspace.hpp"
#include "scatterconv/detail/parallel.hpp"
#include "scatterconv/site_index.hpp"
#include "scatterconv/sparse_tensor.hpp"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cpu::detail {

using scatterconv::detail::kGemmRowChunk;
using scatterconv::detail::num_chunks;

// Wp[c, t Cout + o] = W[t, c, o]: the kernel_h x kernel_w x Cin x Cout weight as one GEMM operand.
template <class T>
void pack_weight(const T* weight, int taps, int cin, int cout, std::vector<T>& packed) {
  packed.resize(size_t(cin) * taps * cout);
  for (int t = 0; t < taps; ++t)
    for (int c = 0; c < cin; ++c)
      std::memcpy(&packed[(size_t(c) * taps + t) * cout], weight + (size_t(t) * cin + c) * cout,
                  sizeof(T) * size_t(cout));
}

// P = X * Wp in fixed chunks of rows, each chunk a single-threaded Eigen product (Eigen does not
// parallelise inside an OpenMP region with more than one thread).
template <class T>
void site_products(const T* x, int64_t rows, int cin, const T* packed, int64_t cols, T* products) {
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const Mat> wp(packed, cin, cols);
  const int64_t chunks = num_chunks(rows, kGemmRowChunk);
#pragma omp parallel for schedule(static)
  for (int64_t k = 0; k < chunks; ++k) {
    const int64_t r0 = k * kGemmRowChunk, n = std::min(kGemmRowChunk, rows - r0);
    Eigen::Map<Mat> p(products + r0 * cols, n, cols);
    p.noalias() = Eigen::Map<const Mat>(x + r0 * cin, n, cin) * wp;
  }
}

// out (out_index.num_sites() x cout) = bias + scatter of the products of input's sites; ReLU
// last. Every output element is written.
template <class T>
void scatter_conv(const SparseTensor<T>& input, const T* weight, const T* bias, int cout,
                  const TapGeometry& geometry, const SiteIndex& out_index, bool relu, T* out,
                  Workspace<T>& ws) {
  const int taps = geometry.taps(), cin = input.channels;
  const int64_t n_in = input.num_sites(), n_out = out_index.num_sites();
  const int64_t cols = int64_t(taps) * cout;

  for (int64_t r = 0; r < n_out; ++r)
    for (int o = 0; o < cout; ++o) out[r * cout + o] = bias ? bias[o] : T(0);
  if (n_in > 0) {
    pack_weight(weight, taps, cin, cout, ws.packed_weight);
    ws.products.resize(size_t(n_in * cols));
    site_products(input.features.data(), n_in, cin, ws.packed_weight.data(), cols,
                  ws.products.data());
    const T* products = ws.products.data();
    const int32_t* coords = input.coords.data();
#pragma omp parallel
    for (int t = 0; t < taps; ++t) {
      // The implicit barrier at the end of each omp for keeps taps in order.
#pragma omp for schedule(static)
      for (int64_t r = 0; r < n_in; ++r) {
        int oy, ox;
        if (!geometry.target(coords[3 * r + 1], coords[3 * r + 2], t, oy, ox)) continue;
        const int32_t row = out_index(coords[3 * r], oy, ox);
        if (row < 0) continue;  // submanifold: the product lands on an inactive site
        T* dst = out + int64_t(row) * cout;
        const T* src = products + r * cols + int64_t(t) * cout;
        for (int o = 0; o < cout; ++o) dst[o] += src[o];
      }
    }
  }
  if (relu)
    for (int64_t i = 0; i < n_out * cout; ++i) out[i] = std::max(out[i], T(0));
}

// Marks every output position that at least one active input reaches and turns the marks into
// the output's index and raster-ordered coordinates.
template <class T>
void reached_sites(const SparseTensor<T>& input, const TapGeometry& geometry, SiteIndex& out_index,
                   std::vector<int32_t>& out_coords) {
  out_index.reset(input.batch, geometry.out_height, geometry.out_width);
  const int64_t n = input.num_sites();
  const int32_t* c = input.coords.data();
  for (int64_t r = 0; r < n; ++r)
    for (int t = 0; t < geometry.taps(); ++t) {
      int oy, ox;
      if (geometry.target(c[3 * r + 1], c[3 * r + 2], t, oy, ox)) out_index.mark(c[3 * r], oy, ox);
    }
  out_index.finish_marking(out_coords);
}

}  // namespace scatterconv::cpu::detail
