// The three CPU scatter operators against the direct double-precision reference, over
// randomized configurations drawn from a printed seed.
#include <catch2/catch.hpp>

#include "test_support.hpp"

using namespace scatterconv;
using testing::Rng;
using testing::uniform_int;

namespace {

enum class Op { sparse, submanifold, transposed };

const char* name(Op op) {
  return op == Op::sparse ? "sparse_conv2d"
                          : op == Op::submanifold ? "submanifold_conv2d" : "sparse_conv_transpose2d";
}

struct Config {
  int batch, height, width, cin, cout;
  Conv2dParams params;
  double density;  // < 0: one site
  bool relu, bias;
};

std::ostream& operator<<(std::ostream& s, const Config& c) {
  return s << "batch " << c.batch << ", grid " << c.height << "x" << c.width << ", cin " << c.cin
           << ", cout " << c.cout << ", kernel " << c.params.kernel[0] << "x" << c.params.kernel[1]
           << ", stride " << c.params.stride[0] << "," << c.params.stride[1] << ", padding "
           << c.params.padding[0] << "," << c.params.padding[1] << ", dilation "
           << c.params.dilation[0] << "," << c.params.dilation[1] << ", density " << c.density
           << ", relu " << c.relu << ", bias " << c.bias;
}

// Log-uniform sizes, so that small and large grids and channel counts both come up often.
int log_uniform(Rng& rng, int lo, int hi) {
  std::uniform_real_distribution<double> u(std::log(lo), std::log(hi + 1.0));
  return std::min(hi, int(std::exp(u(rng))));
}

double random_density(Rng& rng) {
  switch (uniform_int(rng, 0, 5)) {
    case 0: return 0.0;   // empty
    case 1: return -1.0;  // one site
    case 2: return 1.0;   // fully dense
    default: return std::uniform_real_distribution<double>(0.01, 0.6)(rng);
  }
}

Config random_config(Rng& rng, Op op) {
  for (;;) {
    Config c{};
    c.batch = uniform_int(rng, 1, 3);
    c.height = log_uniform(rng, 1, 64);
    c.width = log_uniform(rng, 1, 64);
    c.cin = log_uniform(rng, 1, 64);
    c.cout = log_uniform(rng, 1, 64);
    for (int a = 0; a < 2; ++a) {
      c.params.dilation[a] = uniform_int(rng, 1, 2);
      if (op == Op::submanifold) {
        c.params.kernel[a] = 2 * uniform_int(rng, 0, 2) + 1;
        c.params.stride[a] = 1;
        c.params.padding[a] = c.params.dilation[a] * (c.params.kernel[a] - 1) / 2;
      } else {
        c.params.kernel[a] = uniform_int(rng, 1, 5);
        c.params.stride[a] = uniform_int(rng, 1, 3);
        c.params.padding[a] = uniform_int(rng, 0, 2);
      }
    }
    c.density = random_density(rng);
    c.relu = uniform_int(rng, 0, 1);
    c.bias = uniform_int(rng, 0, 3) != 0;
    int64_t ho, wo;
    const auto& p = c.params;
    if (op == Op::transposed) {
      ho = conv_transpose_output_extent(c.height, p.kernel[0], p.stride[0], p.padding[0], p.dilation[0]);
      wo = conv_transpose_output_extent(c.width, p.kernel[1], p.stride[1], p.padding[1], p.dilation[1]);
    } else {
      ho = conv_output_extent(c.height, p.kernel[0], p.stride[0], p.padding[0], p.dilation[0]);
      wo = conv_output_extent(c.width, p.kernel[1], p.stride[1], p.padding[1], p.dilation[1]);
    }
    if (ho <= 0 || wo <= 0) continue;
    // Keep the naive reference affordable: at most ~2e7 multiply-adds.
    if (double(c.batch) * ho * wo * p.kernel_volume() * c.cin * c.cout > 2e7) continue;
    return c;
  }
}

template <class T>
void check_config(Rng& rng, Op op, const Config& c) {
  auto input = testing::random_sparse<T>(rng, c.batch, c.height, c.width, c.cin, c.density);
  const auto weight = testing::random_values<T>(rng, size_t(c.params.kernel_volume()) * c.cin * c.cout);
  const auto bias_values = testing::random_values<T>(rng, size_t(c.cout));
  const T* bias = c.bias ? bias_values.data() : nullptr;

  const auto dense_in = testing::densify_ref(input);
  const auto ref = op == Op::transposed
                       ? testing::reference_conv_transpose2d(dense_in, weight, bias, c.cout, c.params)
                       : testing::reference_conv2d(dense_in, weight, bias, c.cout, c.params);
  const auto want_sites =
      op == Op::submanifold
          ? input.coords
          : testing::reference_conv_sites(testing::active_mask(input), c.batch, c.height, c.width,
                                          ref.height, ref.width, c.params, op == Op::transposed);

  // The output is poisoned with NaN at its final size: an element the operator forgets to write
  // stays NaN and fails the comparison.
  SparseTensor<T> out;
  testing::poison(out.features, want_sites.size() / 3 * size_t(c.cout));
  if (op == Op::sparse)
    cpu::sparse_conv2d_into(input, weight.data(), bias, c.cout, c.params, c.relu, out);
  else if (op == Op::transposed)
    cpu::sparse_conv_transpose2d_into(input, weight.data(), bias, c.cout, c.params, c.relu, out);
  else
    cpu::submanifold_conv2d_into(input, SiteIndex(input), weight.data(), bias, c.cout, c.params,
                                 c.relu, out);

  REQUIRE(out.batch == c.batch);
  REQUIRE(out.height == ref.height);
  REQUIRE(out.width == ref.width);
  REQUIRE(out.channels == c.cout);
  REQUIRE(out.coords == want_sites);
  REQUIRE(out.features.size() == size_t(out.num_sites()) * c.cout);
  const double err = testing::worst_relative_error(out, ref, c.relu);
  INFO("worst error / rounding scale = " << err);
  REQUIRE(err <= testing::tolerance<T>());
}

template <class T>
void run_random(Op op, int configs) {
  const uint64_t seed = testing::test_seed() ^ (uint64_t(op) * 0x9E3779B97F4A7C15ull) ^
                        (sizeof(T) * 0x51ED27ull);
  Rng rng(seed);
  for (int i = 0; i < configs; ++i) {
    const Config c = random_config(rng, op);
    INFO(name(op) << "<" << (sizeof(T) == 4 ? "float" : "double") << "> config " << i
                  << " of seed " << testing::test_seed() << ": " << c);
    check_config<T>(rng, op, c);
  }
}

}  // namespace

TEST_CASE("sparse_conv2d matches the direct reference on random configurations") {
  run_random<float>(Op::sparse, 150);
  run_random<double>(Op::sparse, 60);
}

TEST_CASE("submanifold_conv2d matches the direct reference on random configurations") {
  run_random<float>(Op::submanifold, 150);
  run_random<double>(Op::submanifold, 60);
}

TEST_CASE("sparse_conv_transpose2d matches the direct reference on random configurations") {
  run_random<float>(Op::transposed, 150);
  run_random<double>(Op::transposed, 60);
}

TEST_CASE("the scatter engine's two paths (every tap, only the reaching taps) match the reference") {
  // scatter_engine.hpp multiplies a block of 256 input rows for every tap when >= 95% of its
  // (row, tap) pairs reach an active output, else only the reaching pairs, tap by tap. These
  // configurations keep every block on one side of that line, whatever the seed:
  Rng rng(testing::test_seed() + 7);
  auto conv = [](int h, int w, Conv2dParams p, double density) {
    Config c{};
    c.batch = 2, c.height = h, c.width = w, c.cin = 24, c.cout = 40;
    c.params = p, c.density = density, c.relu = true, c.bias = true;
    return c;
  };
  SECTION("every tap: a 1x3 submanifold conv on a dense 40 x 200 grid (reach 598 / 600 a row)") {
    check_config<float>(rng, Op::submanifold, conv(40, 200, {{1, 3}, {1, 1}, {0, 1}, {1, 1}}, 1.0));
    check_config<double>(rng, Op::submanifold, conv(40, 200, {{1, 3}, {1, 1}, {0, 1}, {1, 1}}, 1.0));
  }
  SECTION("reaching taps: a 3x3 stride-2 conv on a dense grid (reach ~1/4)") {
    check_config<float>(rng, Op::sparse, conv(40, 60, {{3, 3}, {2, 2}, {1, 1}, {1, 1}}, 1.0));
    check_config<double>(rng, Op::sparse, conv(40, 60, {{3, 3}, {2, 2}, {1, 1}, {1, 1}}, 1.0));
  }
  SECTION("reaching taps: a 3x3 submanifold conv at density 0.2 (reach ~0.3)") {
    check_config<float>(rng, Op::submanifold, conv(60, 60, {{3, 3}, {1, 1}, {1, 1}, {1, 1}}, 0.2));
    check_config<double>(rng, Op::submanifold, conv(60, 60, {{3, 3}, {1, 1}, {1, 1}, {1, 1}}, 0.2));
  }
}

TEST_CASE("transposed convolution with kernel == stride reaches disjoint outputs") {
  // PointPillars' upsampling: every input site owns a k x k block of the output.
  Rng rng(testing::test_seed());
  auto input = testing::random_sparse<float>(rng, 1, 16, 16, 8, 0.3);
  const Conv2dParams p{{4, 4}, {4, 4}, {0, 0}, {1, 1}};
  const auto w = testing::random_values<float>(rng, 16 * 8 * 5);
  const auto out = cpu::sparse_conv_transpose2d(input, w.data(), nullptr, 5, p);
  REQUIRE(out.height == 64);
  REQUIRE(out.num_sites() == 16 * input.num_sites());
  const auto ref = testing::reference_conv_transpose2d(testing::densify_ref(input), w, nullptr, 5, p);
  REQUIRE(testing::worst_relative_error(out, ref, false) <= 1e-5);
}

TEST_CASE("the returning overloads give what the _into overloads give") {
  Rng rng(testing::test_seed() + 1);
  auto input = testing::random_sparse<double>(rng, 2, 20, 17, 6, 0.2);
  const Conv2dParams p{{3, 3}, {2, 2}, {1, 1}, {1, 1}}, same{{3, 3}, {1, 1}, {1, 1}, {1, 1}};
  const auto w = testing::random_values<double>(rng, 9 * 6 * 4);
  const auto b = testing::random_values<double>(rng, 4);
  SparseTensor<double> into;
  SiteIndex out_index;
  cpu::sparse_conv2d_into(input, w.data(), b.data(), 4, p, true, into, &out_index);
  const auto ret = cpu::sparse_conv2d(input, w.data(), b.data(), 4, p, true);
  REQUIRE(ret.coords == into.coords);
  REQUIRE(ret.features == into.features);
  // The index handed out describes the output, so a following submanifold layer can reuse it.
  REQUIRE(out_index.matches(into));
  const auto w2 = testing::random_values<double>(rng, 9 * 4 * 3);
  const auto a = cpu::submanifold_conv2d(into, out_index, w2.data(), nullptr, 3, same);
  const auto c = cpu::submanifold_conv2d(into, w2.data(), nullptr, 3, same);
  REQUIRE(a.features == c.features);
}
