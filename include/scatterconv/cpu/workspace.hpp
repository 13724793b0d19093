// Scratch memory of the CPU operators, reusable across calls so that a steady stream of frames
// does not allocate (and fault in fresh pages) on every layer.
#pragma once

#include <cstdint>
#include <vector>

namespace scatterconv::cpu {

template <class T>
struct Workspace {
  std::vector<T> packed_weight;  // in_channels x (taps x out_channels)
  std::vector<T> products;       // per thread: one chunk of rows x (taps x out_channels)
  std::vector<T> gathered;       // per thread: one block's rows of one tap x in_channels
  std::vector<int64_t> targets;  // per thread: one block of rows x taps, each tap's output row
};

}  // namespace scatterconv::cpu
