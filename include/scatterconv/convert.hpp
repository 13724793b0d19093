// Between sparse and dense: densify a sparse tensor, find the active sites of a dense one, or
// keep a dense tensor's values at given sites (how a dense layer becomes the reference of a
// sparse one: densify, run the dense op, keep the output sites).
#pragma once

#include <algorithm>
#include <vector>

#include "scatterconv/dense_tensor.hpp"
#include "scatterconv/sparse_tensor.hpp"

namespace scatterconv {

template <class T>
DenseTensor<T> densify(const SparseTensor<T>& s) {
  detail::check_sparse_tensor("densify", "input", s);
  DenseTensor<T> d(s.batch, s.height, s.width, s.channels);
  for (int64_t r = 0; r < s.num_sites(); ++r)
    std::copy_n(s.features.data() + r * s.channels, s.channels,
                d.at(s.coords[3 * r], s.coords[3 * r + 1], s.coords[3 * r + 2]));
  return d;
}

namespace detail {
template <class T>
void check_dense(const char* op, const DenseTensor<T>& d) {
  check_grid(op, "input", d.batch, d.height, d.width);
  if (d.channels < 1) fail(op, "input.channels = ", d.channels, " must be >= 1");
  if (int64_t(d.data.size()) != d.pixels() * d.channels)
    fail(op, "input.data.size() = ", d.data.size(), " but batch x height x width x channels = ",
         d.pixels() * d.channels);
}
}  // namespace detail

// The values of d at the listed sites (raster order, no duplicates, inside d's grid).
template <class T>
SparseTensor<T> gather_sites(const DenseTensor<T>& d, const std::vector<int32_t>& coords) {
  detail::check_dense("gather_sites", d);
  SparseTensor<T> s;
  s.batch = d.batch;
  s.height = d.height;
  s.width = d.width;
  s.channels = d.channels;
  s.coords = coords;
  s.features.resize(size_t(s.num_sites()) * d.channels);
  detail::check_sparse_tensor("gather_sites", "coords", s);
  for (int64_t r = 0; r < s.num_sites(); ++r)
    std::copy_n(d.at(coords[3 * r], coords[3 * r + 1], coords[3 * r + 2]), d.channels,
                s.features.data() + r * d.channels);
  return s;
}

// The sites of d where at least one channel is non-zero.
template <class T>
SparseTensor<T> sparsify(const DenseTensor<T>& d) {
  detail::check_dense("sparsify", d);
  std::vector<int32_t> coords;
  for (int b = 0; b < d.batch; ++b)
    for (int y = 0; y < d.height; ++y)
      for (int x = 0; x < d.width; ++x) {
        const T* f = d.at(b, y, x);
        if (std::any_of(f, f + d.channels, [](T v) { return v != T(0); }))
          coords.insert(coords.end(), {b, y, x});
      }
  return gather_sites(d, coords);
}

}  // namespace scatterconv
