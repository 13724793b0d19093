// Synthetic pillar grids for the demo and the benchmarks: exactly N active sites on a grid,
// either uniform at random or LiDAR-like (arcs of returns at several ranges from a sensor on the
// left edge looking along +x, plus compact blobs for objects), with random features.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <scatterconv/sparse_tensor.hpp>

namespace scatterconv::examples {

enum class SiteLayout { uniform, lidar };

inline SparseTensor<float> synthetic_sites(int height, int width, int64_t n, int channels,
                                           SiteLayout layout, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> taken(size_t(height) * width, 0);
  int64_t placed = 0;
  const auto put = [&](int y, int x) {
    if (y < 0 || y >= height || x < 0 || x >= width || placed >= n) return;
    uint8_t& t = taken[size_t(y) * width + x];
    placed += !t;
    t = 1;
  };
  std::uniform_real_distribution<double> u(0.0, 1.0);
  if (layout == SiteLayout::uniform) {
    while (placed < n) put(int(u(rng) * height), int(u(rng) * width));
  } else {
    std::normal_distribution<double> g(0.0, 1.0);
    const double half_fov = 35.2 * M_PI / 180.0;
    while (placed < n) {
      if (u(rng) < 0.6) {  // a scan arc: a range ring inside the field of view
        const double r = 10 + u(rng) * (width - 10), a0 = (2 * u(rng) - 1) * half_fov;
        for (int k = 0; k < 40; ++k) {
          const double a = a0 + k * 0.6 / r;
          put(int(height / 2 + r * std::sin(a)), int(r * std::cos(a)));
        }
      } else {  // an object: a compact blob
        const double cy = u(rng) * height, cx = u(rng) * width, s = 1 + 3 * u(rng);
        for (int k = 0; k < 30; ++k) put(int(cy + s * g(rng)), int(cx + s * g(rng)));
      }
    }
  }
  SparseTensor<float> t;
  t.height = height;
  t.width = width;
  t.channels = channels;
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      if (taken[size_t(y) * width + x]) t.coords.insert(t.coords.end(), {0, y, x});
  std::uniform_real_distribution<float> f(-1.0f, 1.0f);
  t.features.resize(size_t(t.num_sites()) * channels);
  for (auto& v : t.features) v = f(rng);
  return t;
}

inline std::vector<float> random_weights(size_t n, uint64_t seed, float scale) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> f(-scale, scale);
  std::vector<float> w(n);
  for (auto& v : w) v = f(rng);
  return w;
}

}  // namespace scatterconv::examples
