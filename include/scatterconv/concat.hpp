// Sparse concat: feature maps of one grid joined along channels over the union of their sites.
// A site missing from one input gets zeros in that input's channels (inactive means zero).
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

#include "scatterconv/sparse_tensor.hpp"

namespace scatterconv {

template <class T>
SparseTensor<T> sparse_concat(const std::vector<const SparseTensor<T>*>& inputs) {
  constexpr const char* op = "sparse_concat";
  if (inputs.empty()) detail::fail(op, "inputs is empty");
  for (size_t i = 0; i < inputs.size(); ++i) {
    if (!inputs[i]) detail::fail(op, "inputs[", i, "] is null");
    const auto name = detail::concat("inputs[", i, "]");
    detail::check_sparse_tensor(op, name.c_str(), *inputs[i]);
    const auto& a = *inputs[0];
    const auto& b = *inputs[i];
    if (b.batch != a.batch || b.height != a.height || b.width != a.width)
      detail::fail(op, name, " grid ", b.batch, " x ", b.height, " x ", b.width,
                   " differs from inputs[0] grid ", a.batch, " x ", a.height, " x ", a.width);
  }
  SparseTensor<T> out;
  out.batch = inputs[0]->batch;
  out.height = inputs[0]->height;
  out.width = inputs[0]->width;
  out.channels = 0;
  std::vector<int> offset;
  for (const auto* t : inputs) {
    offset.push_back(out.channels);
    out.channels += t->channels;
  }
  // k-way merge of the raster-ordered site lists.
  const auto key = [&](const SparseTensor<T>& t, int64_t r) {
    return r < t.num_sites() ? raster_key(t.coords[3 * r], t.coords[3 * r + 1],
                                          t.coords[3 * r + 2], out.height, out.width)
                             : std::numeric_limits<int64_t>::max();
  };
  std::vector<int64_t> cursor(inputs.size(), 0);
  for (;;) {
    int64_t next = std::numeric_limits<int64_t>::max();
    for (size_t i = 0; i < inputs.size(); ++i) next = std::min(next, key(*inputs[i], cursor[i]));
    if (next == std::numeric_limits<int64_t>::max()) break;
    const size_t row = out.features.size();
    out.features.resize(row + size_t(out.channels), T(0));
    bool placed = false;
    for (size_t i = 0; i < inputs.size(); ++i) {
      const auto& t = *inputs[i];
      if (key(t, cursor[i]) != next) continue;
      if (!placed)
        out.coords.insert(out.coords.end(), t.coords.begin() + 3 * cursor[i],
                          t.coords.begin() + 3 * cursor[i] + 3);
      placed = true;
      std::copy_n(t.features.data() + cursor[i] * t.channels, t.channels,
                  out.features.data() + row + size_t(offset[i]));
      ++cursor[i];
    }
  }
  return out;
}

template <class T>
SparseTensor<T> sparse_concat(const SparseTensor<T>& a, const SparseTensor<T>& b) {
  return sparse_concat<T>({&a, &b});
}

}  // namespace scatterconv
