// Test support: seeded random inputs and the independent reference, a direct convolution in
// double written from PyTorch's definitions (gather form), not from the scatter formula.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <scatterconv/scatterconv.hpp>

namespace testing {

// One seed per test binary: from SCATTERCONV_TEST_SEED when set (to replay a failure), else
// fresh. Printed once, and attached to every failing check by the tests.
inline uint64_t test_seed() {
  static const uint64_t seed = [] {
    const char* env = std::getenv("SCATTERCONV_TEST_SEED");
    const uint64_t s = env ? std::strtoull(env, nullptr, 10)
                           : (uint64_t(std::random_device{}()) << 32) ^ std::random_device{}();
    std::cout << "scatterconv test seed: " << s << "  (replay: SCATTERCONV_TEST_SEED=" << s
              << ")\n";
    return s;
  }();
  return seed;
}

using Rng = std::mt19937_64;

inline int uniform_int(Rng& rng, int lo, int hi) {
  return std::uniform_int_distribution<int>(lo, hi)(rng);
}

template <class T>
std::vector<T> random_values(Rng& rng, size_t n) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<T> v(n);
  for (auto& x : v) x = T(u(rng));
  return v;
}

// Sites of a batch x height x width grid, each active with probability density; density < 0
// asks for exactly one site.
template <class T>
scatterconv::SparseTensor<T> random_sparse(Rng& rng, int batch, int height, int width,
                                           int channels, double density) {
  scatterconv::SparseTensor<T> s;
  s.batch = batch;
  s.height = height;
  s.width = width;
  s.channels = channels;
  if (density < 0) {
    s.coords = {uniform_int(rng, 0, batch - 1), uniform_int(rng, 0, height - 1),
                uniform_int(rng, 0, width - 1)};
  } else {
    std::bernoulli_distribution active(std::min(1.0, density));
    for (int b = 0; b < batch; ++b)
      for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
          if (density >= 1.0 || active(rng)) s.coords.insert(s.coords.end(), {b, y, x});
  }
  s.features = random_values<T>(rng, size_t(s.num_sites()) * channels);
  return s;
}

// A dense NHWC grid in double with, per element, the sum of the absolute values of the terms
// that made it (the scale of its rounding error).
struct RefGrid {
  int batch = 0, height = 0, width = 0, channels = 0;
  std::vector<double> value, magnitude;
  size_t at(int b, int y, int x, int c) const {
    return ((size_t(b) * height + y) * width + x) * channels + c;
  }
};

template <class T>
RefGrid densify_ref(const scatterconv::SparseTensor<T>& s) {
  RefGrid g{s.batch, s.height, s.width, s.channels, {}, {}};
  g.value.assign(size_t(s.batch) * s.height * s.width * s.channels, 0.0);
  g.magnitude = g.value;
  for (int64_t r = 0; r < s.num_sites(); ++r)
    for (int c = 0; c < s.channels; ++c)
      g.value[g.at(s.coords[3 * r], s.coords[3 * r + 1], s.coords[3 * r + 2], c)] =
          double(s.features[size_t(r * s.channels + c)]);
  return g;
}

// PyTorch Conv2d: out[o] = bias + sum_{m, c} in[o s - p + m d, c] w[m, c, o].
template <class T>
RefGrid reference_conv2d(const RefGrid& in, const std::vector<T>& w, const scatterconv::detail::identity_t<T>* bias, int cout,
                         const scatterconv::Conv2dParams& p) {
  const int ho = int(std::floor(double(in.height + 2 * p.padding[0] - p.dilation[0] * (p.kernel[0] - 1) - 1) / p.stride[0])) + 1;
  const int wo = int(std::floor(double(in.width + 2 * p.padding[1] - p.dilation[1] * (p.kernel[1] - 1) - 1) / p.stride[1])) + 1;
  RefGrid out{in.batch, ho, wo, cout, {}, {}};
  out.value.assign(size_t(in.batch) * ho * wo * cout, 0.0);
  out.magnitude = out.value;
  for (int b = 0; b < in.batch; ++b)
    for (int oy = 0; oy < ho; ++oy)
      for (int ox = 0; ox < wo; ++ox)
        for (int o = 0; o < cout; ++o) {
          double sum = bias ? double(bias[o]) : 0.0, mag = std::abs(sum);
          for (int m = 0; m < p.kernel[0]; ++m)
            for (int n = 0; n < p.kernel[1]; ++n) {
              const int iy = oy * p.stride[0] - p.padding[0] + m * p.dilation[0];
              const int ix = ox * p.stride[1] - p.padding[1] + n * p.dilation[1];
              if (iy < 0 || iy >= in.height || ix < 0 || ix >= in.width) continue;
              for (int c = 0; c < in.channels; ++c) {
                const double term = in.value[in.at(b, iy, ix, c)] *
                    double(w[((size_t(m) * p.kernel[1] + n) * in.channels + c) * cout + o]);
                sum += term;
                mag += std::abs(term);
              }
            }
          out.value[out.at(b, oy, ox, o)] = sum;
          out.magnitude[out.at(b, oy, ox, o)] = mag;
        }
  return out;
}

// PyTorch ConvTranspose2d (output_padding 0): out[o] = bias + sum over (i, m) with
// o = i s - p + m d of in[i, c] w[m, c, o], written as a gather over o.
template <class T>
RefGrid reference_conv_transpose2d(const RefGrid& in, const std::vector<T>& w, const scatterconv::detail::identity_t<T>* bias,
                                   int cout, const scatterconv::Conv2dParams& p) {
  const int ho = (in.height - 1) * p.stride[0] - 2 * p.padding[0] + p.dilation[0] * (p.kernel[0] - 1) + 1;
  const int wo = (in.width - 1) * p.stride[1] - 2 * p.padding[1] + p.dilation[1] * (p.kernel[1] - 1) + 1;
  RefGrid out{in.batch, ho, wo, cout, {}, {}};
  out.value.assign(size_t(in.batch) * std::max(ho, 0) * std::max(wo, 0) * cout, 0.0);
  out.magnitude = out.value;
  for (int b = 0; b < in.batch; ++b)
    for (int oy = 0; oy < ho; ++oy)
      for (int ox = 0; ox < wo; ++ox)
        for (int o = 0; o < cout; ++o) {
          double sum = bias ? double(bias[o]) : 0.0, mag = std::abs(sum);
          for (int m = 0; m < p.kernel[0]; ++m)
            for (int n = 0; n < p.kernel[1]; ++n) {
              const int ny = oy + p.padding[0] - m * p.dilation[0];
              const int nx = ox + p.padding[1] - n * p.dilation[1];
              if (ny < 0 || nx < 0 || ny % p.stride[0] || nx % p.stride[1]) continue;
              const int iy = ny / p.stride[0], ix = nx / p.stride[1];
              if (iy >= in.height || ix >= in.width) continue;
              for (int c = 0; c < in.channels; ++c) {
                const double term = in.value[in.at(b, iy, ix, c)] *
                    double(w[((size_t(m) * p.kernel[1] + n) * in.channels + c) * cout + o]);
                sum += term;
                mag += std::abs(term);
              }
            }
          out.value[out.at(b, oy, ox, o)] = sum;
          out.magnitude[out.at(b, oy, ox, o)] = mag;
        }
  return out;
}

// Output sites, found by gathering: o is active when some tap reads an active input there.
inline std::vector<int32_t> reference_conv_sites(const std::vector<uint8_t>& active, int batch,
                                                 int h, int w, int ho, int wo,
                                                 const scatterconv::Conv2dParams& p,
                                                 bool transposed) {
  std::vector<int32_t> coords;
  for (int b = 0; b < batch; ++b)
    for (int oy = 0; oy < ho; ++oy)
      for (int ox = 0; ox < wo; ++ox) {
        bool hit = false;
        for (int m = 0; m < p.kernel[0] && !hit; ++m)
          for (int n = 0; n < p.kernel[1] && !hit; ++n) {
            int iy, ix;
            if (!transposed) {
              iy = oy * p.stride[0] - p.padding[0] + m * p.dilation[0];
              ix = ox * p.stride[1] - p.padding[1] + n * p.dilation[1];
            } else {
              const int ny = oy + p.padding[0] - m * p.dilation[0];
              const int nx = ox + p.padding[1] - n * p.dilation[1];
              if (ny < 0 || nx < 0 || ny % p.stride[0] || nx % p.stride[1]) continue;
              iy = ny / p.stride[0];
              ix = nx / p.stride[1];
            }
            if (iy < 0 || iy >= h || ix < 0 || ix >= w) continue;
            hit = active[(size_t(b) * h + iy) * w + ix] != 0;
          }
        if (hit) coords.insert(coords.end(), {b, oy, ox});
      }
  return coords;
}

template <class T>
std::vector<uint8_t> active_mask(const scatterconv::SparseTensor<T>& s) {
  std::vector<uint8_t> m(size_t(s.batch) * s.height * s.width, 0);
  for (int64_t r = 0; r < s.num_sites(); ++r)
    m[(size_t(s.coords[3 * r]) * s.height + s.coords[3 * r + 1]) * s.width + s.coords[3 * r + 2]] = 1;
  return m;
}

template <class T>
constexpr double tolerance() {
  return std::is_same<T, float>::value ? 1e-5 : 1e-12;
}

// Largest error of got's features against ref at got's sites, in units of the element's
// rounding scale (|err| / max(magnitude, 1e-30)), after ReLU when relu is set. NaN counts as
// infinitely wrong, so an element the operator never wrote (poisoned) fails.
template <class T>
double worst_relative_error(const scatterconv::SparseTensor<T>& got, const RefGrid& ref,
                            bool relu) {
  double worst = 0;
  for (int64_t r = 0; r < got.num_sites(); ++r)
    for (int c = 0; c < got.channels; ++c) {
      const size_t i = ref.at(got.coords[3 * r], got.coords[3 * r + 1], got.coords[3 * r + 2], c);
      const double want = relu ? std::max(ref.value[i], 0.0) : ref.value[i];
      const double v = double(got.features[size_t(r * got.channels + c)]);
      const double err = std::isfinite(v) ? std::abs(v - want) / std::max(ref.magnitude[i], 1e-30)
                                          : std::numeric_limits<double>::infinity();
      worst = std::max(worst, err);
    }
  return worst;
}

template <class T>
void poison(std::vector<T>& v, size_t n) {
  v.assign(n, std::numeric_limits<T>::quiet_NaN());
}

}  // namespace testing
