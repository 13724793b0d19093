// SiteIndex: the dense B x H x W int32 grid holding the row of each active site, or -1.
//
// It is all the "rulebook" the scatter convolutions need: an output position is looked up in
// O(1) without a hash table. It is built from a 0/1 mask by an exclusive prefix sum, which also
// yields the sites in raster order. Consecutive submanifold layers on the same sites share one.
#pragma once

#include <cstdint>
#include <vector>

#include "scatterconv/detail/check.hpp"
#include "scatterconv/sparse_tensor.hpp"

namespace scatterconv {

class SiteIndex {
 public:
  SiteIndex() = default;

  // Index of the sites of a tensor (validated first).
  template <class T>
  explicit SiteIndex(const SparseTensor<T>& tensor) {
    detail::check_sparse_tensor("SiteIndex", "tensor", tensor);
    assign(tensor.batch, tensor.height, tensor.width, tensor.coords);
  }

  // Index of already validated raster-ordered coordinates.
  void assign(int batch, int height, int width, const std::vector<int32_t>& coords) {
    reset(batch, height, width);
    const int64_t n = int64_t(coords.size() / 3);
    for (int64_t r = 0; r < n; ++r)
      grid_[size_t(raster_key(coords[3 * r], coords[3 * r + 1], coords[3 * r + 2], height_,
                              width_))] = int32_t(r);
    num_sites_ = n;
  }

  // Sets every cell to -1: the state in which mark() and finish_marking() build an index.
  void reset(int batch, int height, int width) {
    detail::check_grid("SiteIndex", "grid", batch, height, width);
    batch_ = batch;
    height_ = height;
    width_ = width;
    grid_.assign(size_t(int64_t(batch) * height * width), -1);
    num_sites_ = 0;
  }

  // Marks a cell active (idempotent). Call finish_marking() once all cells are marked.
  void mark(int b, int y, int x) { grid_[size_t(raster_key(b, y, x, height_, width_))] = 1; }

  // Turns the marks into rows by an exclusive prefix sum over the mask and appends the active
  // sites' (b, y, x) to coords, in raster order.
  void finish_marking(std::vector<int32_t>& coords) {
    coords.clear();
    int32_t next = 0;
    const int64_t plane = int64_t(height_) * width_;
    for (int64_t key = 0; key < int64_t(grid_.size()); ++key) {
      if (grid_[size_t(key)] < 0) continue;
      grid_[size_t(key)] = next++;
      const int64_t b = key / plane, yx = key % plane;
      coords.push_back(int32_t(b));
      coords.push_back(int32_t(yx / width_));
      coords.push_back(int32_t(yx % width_));
    }
    num_sites_ = next;
  }

  // Row of site (b, y, x), or -1 when the site is not active. No bounds check.
  int32_t operator()(int b, int y, int x) const {
    return grid_[size_t(raster_key(b, y, x, height_, width_))];
  }

  int batch() const { return batch_; }
  int height() const { return height_; }
  int width() const { return width_; }
  int64_t num_sites() const { return num_sites_; }
  const int32_t* data() const { return grid_.data(); }

  // True when this index describes exactly the sites of tensor (same grid, same rows). O(N).
  template <class T>
  bool matches(const SparseTensor<T>& tensor) const {
    if (tensor.batch != batch_ || tensor.height != height_ || tensor.width != width_ ||
        tensor.num_sites() != num_sites_)
      return false;
    for (int64_t r = 0; r < num_sites_; ++r) {
      const int b = tensor.coords[3 * r], y = tensor.coords[3 * r + 1], x = tensor.coords[3 * r + 2];
      if (b < 0 || b >= batch_ || y < 0 || y >= height_ || x < 0 || x >= width_ ||
          (*this)(b, y, x) != r)
        return false;
    }
    return true;
  }

 private:
  int batch_ = 0, height_ = 0, width_ = 0;
  int64_t num_sites_ = 0;
  std::vector<int32_t> grid_;
};

}  // namespace scatterconv
