// sparse-image-demo: the three scatter operators on a LiDAR-like sparse 504 x 504 image, each
// checked against the dense im2col computation (densify, run dense, keep the output sites).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>

#include <scatterconv/scatterconv.hpp>

#include "../common/synthetic_sites.hpp"

using namespace scatterconv;

namespace {

double max_abs_diff(const SparseTensor<float>& sparse, const DenseTensor<float>& dense) {
  const auto at_sites = gather_sites(dense, sparse.coords);
  double worst = 0;
  for (size_t i = 0; i < sparse.features.size(); ++i)
    worst = std::max(worst, std::abs(double(sparse.features[i]) - at_sites.features[i]));
  return worst;
}

template <class F>
double millis(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

void report(const char* name, const SparseTensor<float>& in, const SparseTensor<float>& out,
            double sparse_ms, double dense_ms, double diff) {
  std::printf("%-24s %4d x %3d x %3d, %5lld sites -> %3d x %3d x %3d, %6lld sites  "
              "sparse %8.2f ms  dense %8.2f ms  (%5.1fx)  max |sparse - dense| %.2e\n",
              name, in.channels, in.height, in.width, (long long)in.num_sites(), out.channels,
              out.height, out.width, (long long)out.num_sites(), sparse_ms, dense_ms,
              dense_ms / sparse_ms, diff);
}

}  // namespace

int main(int argc, char** argv) {
  int channels = 64;
  int64_t sites = 5124;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      std::printf("usage: sparse-image-demo [--channels C] [--sites N]\n"
                  "Runs sparse_conv2d (3x3, stride 2), submanifold_conv2d (3x3) and\n"
                  "sparse_conv_transpose2d (2x2, stride 2) on a LiDAR-like 504 x 504 grid with N\n"
                  "active sites (default 5124) and C channels (default 64), and compares each\n"
                  "with dense im2col on the same data and weights. Exit 1 if they disagree.\n");
      return 0;
    }
    if ((a == "--channels" || a == "--sites") && i + 1 < argc) {
      const long v = std::strtol(argv[++i], nullptr, 10);
      if (v < 1 || v > (a == "--channels" ? 1024 : 504 * 504)) {
        std::fprintf(stderr, "sparse-image-demo: %s %ld is out of range\n", a.c_str(), v);
        return 2;
      }
      if (a == "--channels")
        channels = int(v);
      else
        sites = v;
      continue;
    }
    std::fprintf(stderr, "sparse-image-demo: unknown argument '%s' (see --help)\n", a.c_str());
    return 2;
  }
  const auto image = examples::synthetic_sites(504, 504, sites, channels, examples::SiteLayout::lidar, 42);
  const auto dense_image = densify(image);
  const Conv2dParams down{{3, 3}, {2, 2}, {1, 1}, {1, 1}}, same{{3, 3}, {1, 1}, {1, 1}, {1, 1}},
      up{{2, 2}, {2, 2}, {0, 0}, {1, 1}};
  const auto w3 = examples::random_weights(size_t(9) * channels * channels, 1, 0.1f);
  const auto w2 = examples::random_weights(size_t(4) * channels * channels, 2, 0.1f);
  const auto bias = examples::random_weights(size_t(channels), 3, 0.1f);
  double worst = 0;

  SparseTensor<float> out;
  DenseTensor<float> dense_out;
  double s = millis([&] { out = cpu::sparse_conv2d(image, w3.data(), bias.data(), channels, down, true); });
  double d = millis([&] { dense_out = dense::conv2d_im2col(dense_image, w3.data(), bias.data(), channels, down, true); });
  worst = std::max(worst, max_abs_diff(out, dense_out));
  report("sparse_conv2d 3x3 s2", image, out, s, d, max_abs_diff(out, dense_out));

  s = millis([&] { out = cpu::submanifold_conv2d(image, w3.data(), bias.data(), channels, same, true); });
  d = millis([&] { dense_out = dense::conv2d_im2col(dense_image, w3.data(), bias.data(), channels, same, true); });
  worst = std::max(worst, max_abs_diff(out, dense_out));
  report("submanifold_conv2d 3x3", image, out, s, d, max_abs_diff(out, dense_out));

  s = millis([&] { out = cpu::sparse_conv_transpose2d(image, w2.data(), bias.data(), channels, up, true); });
  d = millis([&] { dense_out = dense::conv_transpose2d_col2im(dense_image, w2.data(), bias.data(), channels, up, true); });
  worst = std::max(worst, max_abs_diff(out, dense_out));
  report("sparse_conv_transpose2d", image, out, s, d, max_abs_diff(out, dense_out));

  std::printf("(one run each, wall clock, this machine; bench/bench_conv_cpu measures properly)\n");
  if (worst > 1e-3) {
    std::fprintf(stderr, "sparse-image-demo: sparse and dense disagree by %.3g\n", worst);
    return 1;
  }
  return 0;
}
