// Scratch memory of the CPU operators, reusable across calls so that a steady stream of frames
// does not allocate (and fault in fresh pages) on every layer.
#pragma once

#include <vector>

namespace scatterconv::cpu {

template <class T>
struct Workspace {
  std::vector<T> packed_weight;  // in_channels x (taps x out_channels)
  std::vector<T> products;       // per thread: one chunk of rows x (taps x out_channels)
};

}  // namespace scatterconv::cpu
