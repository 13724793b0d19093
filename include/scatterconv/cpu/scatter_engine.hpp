// The CPU scatter engine shared by the three operators: one GEMM over the active input sites,
// then a scatter-add of each product chunk into the output row its tap reaches.
//
//   P[N x (K Cout)] = X[N x Cin] * Wp[Cin x (K Cout)],  Wp[c, t Cout + o] = W[t, c, o]
//   for each tap t (in order), for each input row r: out[index(target(r, t))] += P[r, t]
//
// A block of rows whose taps mostly miss the active outputs (a strided conv's off-lattice taps,
// a submanifold conv's empty neighbours) computes instead, per tap, only the products that
// reach an active output: P_t[rows reaching] = X[rows reaching] * W[t].
//
// Within one tap, different inputs reach different outputs (tap_geometry.hpp), so the rows of a
// tap are scattered in parallel without atomics, and every output sums its contributions in
// an order fixed by the problem: the result does not depend on the thread count.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>

#include "scatterconv/cpu/workspace.hpp"
#include "scatterconv/detail/gemm.hpp"
#include "scatterconv/site_index.hpp"
#include "scatterconv/sparse_tensor.hpp"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cpu::detail {

using scatterconv::detail::pack_weight;
using scatterconv::detail::chunk_products;
using scatterconv::detail::site_products;

// First input row whose raster key is >= key (inputs are in raster order).
inline int64_t lower_bound_site(const int32_t* coords, int64_t n, int64_t key, int height,
                                int width) {
  int64_t lo = 0, hi = n;
  while (lo < hi) {
    const int64_t mid = (lo + hi) / 2;
    const int32_t* c = coords + 3 * mid;
    if (raster_key(c[0], c[1], c[2], height, width) < key)
      lo = mid + 1;
    else
      hi = mid;
  }
  return lo;
}

// out (out_index.num_sites() x cout) = bias + scatter of the products of input's sites; ReLU
// last. Every output element is written. out_coords are the output sites (raster order).
//
// Each thread owns a contiguous range of output rows. It visits the band of input rows whose
// taps can reach that range (found by binary search: both lists are raster ordered), widened
// to whole blocks of kScatterBlock rows counted from row 0. For each block it looks up every
// (row, tap) pair's output row once. Where most pairs reach an active output, it computes each
// kScatterChunk of the block's products for all taps in one GEMM (they stay in cache) and adds,
// tap by tap, those that land in its own rows; where few do (kCompactBelow), it gathers, tap by
// tap, the rows whose tap reaches an active output, multiplies them by that tap's weight alone
// and adds the products that land in its own rows. No two threads write one row and no barrier
// is needed; a block on the border of two bands is computed by both. Every output sums its
// contributions in an order fixed by the problem (block, then chunk and tap, or tap), and the
// path of each block depends on the block alone, so the bits do not depend on the thread count.
template <class T>
void scatter_conv(const SparseTensor<T>& input, const T* weight, const T* bias, int cout,
                  const TapGeometry& geometry, const SiteIndex& out_index,
                  const int32_t* out_coords, bool relu, T* out, Workspace<T>& ws) {
  using scatterconv::detail::kCompactBelow;
  using scatterconv::detail::kScatterBlock;
  using scatterconv::detail::kScatterChunk;
  using Mat = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const int taps = geometry.taps(), cin = input.channels;
  const int64_t n_in = input.num_sites(), n_out = out_index.num_sites();
  const int64_t cols = int64_t(taps) * cout;
  if (n_in > 0) pack_weight(weight, taps, cin, cout, ws.packed_weight);
  // Few sites do not pay for waking a second thread.
  const int threads = n_in * cols * cin < (int64_t(1) << 18) ? 1 : scatterconv::detail::max_threads();
  const size_t product_slot = size_t(std::max(kScatterChunk * cols, kScatterBlock * int64_t(cout)));
  ws.products.resize(size_t(threads) * product_slot);
  ws.gathered.resize(size_t(threads) * size_t(kScatterBlock * cin));
  ws.targets.resize(size_t(threads) * size_t(kScatterBlock * taps));
  const T* x = input.features.data();
  const T* packed = ws.packed_weight.data();
  const int32_t* coords = input.coords.data();
#pragma omp parallel num_threads(threads)
  {
    int team = 1, me = 0;
#if defined(_OPENMP)
    team = omp_get_num_threads();
    me = omp_get_thread_num();
#endif
    T* products = ws.products.data() + size_t(me) * product_slot;
    T* gathered = ws.gathered.data() + size_t(me) * size_t(kScatterBlock * cin);
    int64_t* targets = ws.targets.data() + size_t(me) * size_t(kScatterBlock * taps);
    const int64_t o0 = n_out * me / team, o1 = n_out * (me + 1) / team;
    for (int64_t r = o0; r < o1; ++r)
      for (int o = 0; o < cout; ++o) out[r * cout + o] = bias ? bias[o] : T(0);
    if (o0 < o1 && n_in > 0) {
      int iy_lo, iy_hi;
      geometry.input_rows_reaching(out_coords[3 * o0 + 1], out_coords[3 * (o1 - 1) + 1], iy_lo,
                                   iy_hi);
      const int h = input.height, w = input.width;
      const int64_t r_lo = lower_bound_site(
          coords, n_in, raster_key(out_coords[3 * o0], std::max(iy_lo, 0), 0, h, w), h, w);
      const int64_t r_hi = lower_bound_site(
          coords, n_in,
          iy_hi >= h ? raster_key(out_coords[3 * (o1 - 1)] + 1, 0, 0, h, w)
                     : raster_key(out_coords[3 * (o1 - 1)], iy_hi + 1, 0, h, w),
          h, w);
      auto add_row = [&](int64_t row, const T* src) {
        if (row < o0 || row >= o1) return;  // inactive (-1), or another thread's row
        T* dst = out + row * cout;
        for (int o = 0; o < cout; ++o) dst[o] += src[o];
      };
      for (int64_t b0 = r_lo / kScatterBlock * kScatterBlock; b0 < r_hi; b0 += kScatterBlock) {
        const int64_t block = std::min(kScatterBlock, n_in - b0);
        int64_t reaching = 0;
        for (int64_t r = b0; r < b0 + block; ++r)
          for (int t = 0; t < taps; ++t) {
            int oy, ox;
            const int64_t row = geometry.target(coords[3 * r + 1], coords[3 * r + 2], t, oy, ox)
                                    ? out_index(coords[3 * r], oy, ox)
                                    : -1;
            targets[(r - b0) * taps + t] = row;
            reaching += row >= 0;
          }
        if (double(reaching) < kCompactBelow * double(block * taps)) {
          for (int t = 0; t < taps; ++t) {
            int64_t k = 0;  // gathered rows of this tap
            for (int64_t i = 0; i < block; ++i)
              if (targets[i * taps + t] >= 0) {
                std::memcpy(gathered + k * cin, x + (b0 + i) * cin, sizeof(T) * size_t(cin));
                ++k;
              }
            if (k == 0) continue;
            // W[t] is a contiguous Cin x Cout slice of the HWIO weight.
            Eigen::Map<Mat>(products, k, cout).noalias() =
                Eigen::Map<const Mat>(gathered, k, cin) *
                Eigen::Map<const Mat>(weight + int64_t(t) * cin * cout, cin, cout);
            k = 0;
            for (int64_t i = 0; i < block; ++i)
              if (targets[i * taps + t] >= 0) add_row(targets[i * taps + t], products + cout * k++);
          }
          continue;
        }
        for (int64_t c0 = b0; c0 < b0 + block; c0 += kScatterChunk) {
          const int64_t rows = std::min(kScatterChunk, b0 + block - c0);
          chunk_products(x, c0, rows, cin, packed, cols, products);
          for (int t = 0; t < taps; ++t)
            for (int64_t r = c0; r < c0 + rows; ++r)
              add_row(targets[(r - b0) * taps + t], products + (r - c0) * cols + int64_t(t) * cout);
        }
      }
    }
    if (relu)
      for (int64_t i = o0 * cout; i < o1 * cout; ++i) out[i] = std::max(out[i], T(0));
  }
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
