// Sparse concat: feature maps of one grid joined along channels over the union of their sites.
// A site missing from one input gets zeros in that input's channels (inactive means zero).
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "scatterconv/site_index.hpp"
#include "scatterconv/sparse_tensor.hpp"

namespace scatterconv {

// out is overwritten, its buffers reused. The union is found as the operators find their output
// sites: mark every input site in a SiteIndex and take the prefix sum. out_index, when given,
// receives that index (the layer after a concat, e.g. a head, needs it) and its grid is reused.
template <class T>
void sparse_concat_into(const std::vector<const SparseTensor<T>*>& inputs, SparseTensor<T>& out,
                        SiteIndex* out_index = nullptr) {
  constexpr const char* op = "sparse_concat";
  if (inputs.empty()) detail::fail(op, "inputs is empty");
  for (size_t i = 0; i < inputs.size(); ++i) {
    if (!inputs[i]) detail::fail(op, "inputs[", i, "] is null");
    if (inputs[i] == &out) detail::fail(op, "inputs[", i, "] is the output tensor");
    const auto name = detail::concat("inputs[", i, "]");
    detail::check_sparse_tensor(op, name.c_str(), *inputs[i]);
    const auto& a = *inputs[0];
    const auto& b = *inputs[i];
    if (b.batch != a.batch || b.height != a.height || b.width != a.width)
      detail::fail(op, name, " grid ", b.batch, " x ", b.height, " x ", b.width,
                   " differs from inputs[0] grid ", a.batch, " x ", a.height, " x ", a.width);
  }
  out.batch = inputs[0]->batch;
  out.height = inputs[0]->height;
  out.width = inputs[0]->width;
  out.channels = 0;
  for (const auto* t : inputs) out.channels += t->channels;
  SiteIndex local_index;
  SiteIndex& index = out_index ? *out_index : local_index;
  index.reset(out.batch, out.height, out.width);
  for (const auto* t : inputs)
    for (int64_t r = 0; r < t->num_sites(); ++r)
      index.mark(t->coords[3 * r], t->coords[3 * r + 1], t->coords[3 * r + 2]);
  index.finish_marking(out.coords);
  out.features.assign(size_t(index.num_sites()) * size_t(out.channels), T(0));
  int offset = 0;
  for (const auto* t : inputs) {
    for (int64_t r = 0; r < t->num_sites(); ++r) {
      const int64_t row = index(t->coords[3 * r], t->coords[3 * r + 1], t->coords[3 * r + 2]);
      std::copy_n(t->features.data() + r * t->channels, t->channels,
                  out.features.data() + row * out.channels + offset);
    }
    offset += t->channels;
  }
}

template <class T>
SparseTensor<T> sparse_concat(const std::vector<const SparseTensor<T>*>& inputs) {
  SparseTensor<T> out;
  sparse_concat_into(inputs, out);
  return out;
}

template <class T>
SparseTensor<T> sparse_concat(const SparseTensor<T>& a, const SparseTensor<T>& b) {
  return sparse_concat<T>({&a, &b});
}

}  // namespace scatterconv
