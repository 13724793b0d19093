// SparseTensor: the active sites of a B x H x W grid and their feature rows.
#pragma once

#include <cstdint>
#include <vector>

#include "scatterconv/detail/check.hpp"

namespace scatterconv {

// Sites are listed in raster order (batch, y, x) without duplicates; a site that is not listed
// has all-zero features. features holds num_sites() x channels values, row-major.
template <class T>
struct SparseTensor {
  int batch = 1, height = 0, width = 0, channels = 0;
  std::vector<int32_t> coords;  // N x 3 (b, y, x)
  std::vector<T> features;      // N x channels

  int64_t num_sites() const { return int64_t(coords.size() / 3); }
};

// Position of (b, y, x) in raster order over a batch x height x width grid.
inline int64_t raster_key(int b, int y, int x, int height, int width) {
  return (int64_t(b) * height + y) * width + x;
}

namespace detail {

inline void check_grid(const char* op, const char* name, int batch, int height, int width) {
  if (batch < 1) fail(op, name, ".batch = ", batch, " must be >= 1");
  if (height < 1) fail(op, name, ".height = ", height, " must be >= 1");
  if (width < 1) fail(op, name, ".width = ", width, " must be >= 1");
}

// Checks the shape fields, the size of features, and that every coordinate is inside the grid
// and strictly after the previous one in raster order (which rules out duplicates). O(N).
template <class T>
void check_sparse_tensor(const char* op, const char* name, const SparseTensor<T>& t) {
  check_grid(op, name, t.batch, t.height, t.width);
  if (t.channels < 1) fail(op, name, ".channels = ", t.channels, " must be >= 1");
  if (t.coords.size() % 3 != 0)
    fail(op, name, ".coords.size() = ", t.coords.size(), " is not a multiple of 3 (b, y, x)");
  const int64_t n = t.num_sites();
  if (int64_t(t.features.size()) != n * t.channels)
    fail(op, name, ".features.size() = ", t.features.size(), " but num_sites x channels = ", n,
         " x ", t.channels, " = ", n * t.channels);
  if (n > INT32_MAX) fail(op, name, " has ", n, " sites; rows are int32");
  int64_t previous = -1;
  for (int64_t r = 0; r < n; ++r) {
    const int b = t.coords[3 * r], y = t.coords[3 * r + 1], x = t.coords[3 * r + 2];
    if (b < 0 || b >= t.batch || y < 0 || y >= t.height || x < 0 || x >= t.width)
      fail(op, name, ".coords site ", r, " = (", b, ", ", y, ", ", x, ") is outside the grid ",
           t.batch, " x ", t.height, " x ", t.width);
    const int64_t key = raster_key(b, y, x, t.height, t.width);
    if (key == previous)
      fail(op, name, ".coords site ", r, " = (", b, ", ", y, ", ", x,
           ") duplicates the site before it");
    if (key < previous)
      fail(op, name, ".coords site ", r, " = (", b, ", ", y, ", ", x, ") comes before site ",
           r - 1, " = (", t.coords[3 * r - 3], ", ", t.coords[3 * r - 2], ", ", t.coords[3 * r - 1],
           "): coordinates must be in raster order (batch, y, x)");
    previous = key;
  }
}

}  // namespace detail
}  // namespace scatterconv
