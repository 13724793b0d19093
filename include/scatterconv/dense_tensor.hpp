// DenseTensor: a full B x H x W x C grid, channels last (NHWC), the layout whose rows are the
// SparseTensor's feature rows.
#pragma once

#include <cstdint>
#include <vector>

namespace scatterconv {

template <class T>
struct DenseTensor {
  int batch = 1, height = 0, width = 0, channels = 0;
  std::vector<T> data;  // batch x height x width x channels

  DenseTensor() = default;
  DenseTensor(int b, int h, int w, int c)
      : batch(b), height(h), width(w), channels(c), data(size_t(int64_t(b) * h * w * c), T(0)) {}

  int64_t pixels() const { return int64_t(batch) * height * width; }
  T* at(int b, int y, int x) { return data.data() + ((int64_t(b) * height + y) * width + x) * channels; }
  const T* at(int b, int y, int x) const {
    return data.data() + ((int64_t(b) * height + y) * width + x) * channels;
  }
};

}  // namespace scatterconv
