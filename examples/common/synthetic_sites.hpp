// Synthetic pillar grids for the demo and the benchmarks: exactly N active sites on a grid,
// either uniform at random or LiDAR-like (the cells hit by a forward-looking sensor's rays),
// with random features.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include <scatterconv/sparse_tensor.hpp>

namespace scatterconv::examples {

enum class SiteLayout { uniform, lidar };

// One ray of a forward-looking sensor (70.4 x 77.2 deg field of view, directions uniform in
// angle) 8 m above flat ground, with a wall 60 m ahead and a few poles: writes the return's
// position (x forward, y left, z up, metres) and returns true, or false when the ray hits
// nothing within 90 m.
template <class Rng>
bool synthetic_return(Rng& rng, double& x, double& y, double& z) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const double height_above_ground = 8.0, max_range = 90.0;
  const double half_az = 35.2 * M_PI / 180.0, half_el = 38.6 * M_PI / 180.0;
  const double poles[4][2] = {{18.0, -6.0}, {27.0, 9.0}, {41.0, -15.0}, {52.0, 3.0}};
  const double az = (2 * u(rng) - 1) * half_az, el = (2 * u(rng) - 1) * half_el;
  const double dx = std::cos(el) * std::cos(az), dy = std::cos(el) * std::sin(az), dz = std::sin(el);
  double t = max_range;
  if (dz < 0) t = std::min(t, height_above_ground / -dz);  // ground
  if (dx > 0) {                                             // wall at x = 60, |y + 5| < 15, z < 5
    const double tw = 60.0 / dx;
    if (std::abs(tw * dy + 5) < 15 && tw * dz < 5) t = std::min(t, tw);
  }
  for (const auto& p : poles) {  // poles of radius 0.3 m, 6 m tall
    const double b = dx * p[0] + dy * p[1], c = p[0] * p[0] + p[1] * p[1] - 0.09;
    const double a = dx * dx + dy * dy, disc = b * b - a * c;
    if (a > 0 && disc >= 0) {
      const double tp = (b - std::sqrt(disc)) / a;
      if (tp > 0 && tp * dz < 6) t = std::min(t, tp);
    }
  }
  if (t >= max_range) return false;  // sky
  x = t * dx;
  y = t * dy;
  z = t * dz;
  return true;
}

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
    // The cells hit by rays of a forward-looking sensor (synthetic_return), added until exactly
    // n cells hold a return: dense near the sensor, scattered far away, lines on the wall, as
    // a real frame's pillars are.
    const double cell = 0.16;
    double x, y, z;
    while (placed < n)
      if (synthetic_return(rng, x, y, z))
        put(int(std::floor((y + height * cell / 2) / cell)), int(std::floor(x / cell)));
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
