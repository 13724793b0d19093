// Every bad input named in the library's contract gets a std::invalid_argument that names the
// field and the value; empty input is valid.
#include <catch2/catch.hpp>

#include "test_support.hpp"

using namespace scatterconv;
using Catch::Matchers::Contains;

// The call throws std::invalid_argument, and its message contains the text.
#define REQUIRE_INVALID(expr, text)                \
  do {                                             \
    REQUIRE_THROWS_AS(expr, std::invalid_argument); \
    REQUIRE_THROWS_WITH(expr, Contains(text));     \
  } while (0)

namespace {

SparseTensor<float> small_input() {
  SparseTensor<float> t;
  t.height = 6;
  t.width = 5;
  t.channels = 2;
  t.coords = {0, 1, 1, 0, 2, 3, 0, 4, 0};
  t.features = {1, 2, 3, 4, 5, 6};
  return t;
}

const std::vector<float> kWeight(25 * 2 * 3, 0.5f);
const Conv2dParams kSame{{3, 3}, {1, 1}, {1, 1}, {1, 1}};

// Runs all three operators on the same arguments and expects each to throw with the text.
void all_ops_throw(const SparseTensor<float>& in, const float* w, int cout, const Conv2dParams& p,
                   const std::string& text) {
  REQUIRE_INVALID(cpu::sparse_conv2d(in, w, nullptr, cout, p), text);
  REQUIRE_INVALID(cpu::sparse_conv_transpose2d(in, w, nullptr, cout, p), text);
  REQUIRE_INVALID(cpu::submanifold_conv2d(in, w, nullptr, cout, p), text);
}

}  // namespace

TEST_CASE("coordinates outside the grid are rejected with the site and the grid") {
  for (const auto& bad : {std::vector<int32_t>{0, 6, 1}, std::vector<int32_t>{0, 1, 5},
                          std::vector<int32_t>{0, -1, 0}, std::vector<int32_t>{1, 0, 0}}) {
    auto in = small_input();
    in.coords = {0, 0, 0, 0, 0, 1, bad[0], bad[1], bad[2]};  // raster order up to the bad site
    INFO("bad site (" << bad[0] << ", " << bad[1] << ", " << bad[2] << ")");
    all_ops_throw(in, kWeight.data(), 3, kSame, "is outside the grid 1 x 6 x 5");
  }
}

TEST_CASE("duplicate and unsorted coordinates are rejected") {
  auto dup = small_input();
  dup.coords = {0, 1, 1, 0, 1, 1, 0, 4, 0};
  all_ops_throw(dup, kWeight.data(), 3, kSame, "input.coords site 1 = (0, 1, 1) duplicates");
  auto unsorted = small_input();
  unsorted.coords = {0, 2, 3, 0, 1, 1, 0, 4, 0};
  all_ops_throw(unsorted, kWeight.data(), 3, kSame, "raster order");
  all_ops_throw(unsorted, kWeight.data(), 3, kSame, "site 1 = (0, 1, 1) comes before site 0 = (0, 2, 3)");
}

TEST_CASE("features that are not N x C are rejected") {
  auto in = small_input();
  in.features.pop_back();
  all_ops_throw(in, kWeight.data(), 3, kSame, "input.features.size() = 5 but num_sites x channels = 3 x 2 = 6");
  auto odd = small_input();
  odd.coords.push_back(0);
  all_ops_throw(odd, kWeight.data(), 3, kSame, "input.coords.size() = 10 is not a multiple of 3");
}

TEST_CASE("shape fields must be positive") {
  auto in = small_input();
  in.channels = 0;
  all_ops_throw(in, kWeight.data(), 3, kSame, "input.channels = 0");
  in = small_input();
  in.batch = 0;
  all_ops_throw(in, kWeight.data(), 3, kSame, "input.batch = 0");
  in = small_input();
  all_ops_throw(in, kWeight.data(), 0, kSame, "out_channels = 0");
}

TEST_CASE("a null weight is rejected") {
  all_ops_throw(small_input(), nullptr, 3, kSame, "weight is null");
}

TEST_CASE("kernel, stride and dilation below 1 and negative padding are rejected") {
  const auto in = small_input();
  Conv2dParams p = kSame;
  p.kernel[1] = 0;
  all_ops_throw(in, kWeight.data(), 3, p, "params.kernel[1] (x) = 0 must be >= 1");
  p = kSame;
  p.stride[0] = 0;
  all_ops_throw(in, kWeight.data(), 3, p, "params.stride[0] (y) = 0 must be >= 1");
  p = kSame;
  p.dilation[1] = -2;
  all_ops_throw(in, kWeight.data(), 3, p, "params.dilation[1] (x) = -2 must be >= 1");
  p = kSame;
  p.padding[0] = -1;
  all_ops_throw(in, kWeight.data(), 3, p, "params.padding[0] (y) = -1 must be >= 0");
}

TEST_CASE("an output grid of size <= 0 is rejected") {
  const auto in = small_input();  // 6 x 5
  const Conv2dParams big{{5, 7}, {1, 1}, {0, 0}, {1, 1}};
  REQUIRE_INVALID(cpu::sparse_conv2d(in, kWeight.data(), nullptr, 3, big), "output width = 0 <= 0 for input width 5");
  SparseTensor<float> one;
  one.height = one.width = 1;
  one.channels = 2;
  const Conv2dParams pad{{1, 1}, {1, 1}, {1, 1}, {1, 1}};  // (1 - 1) 1 - 2 + 0 + 1 = -1
  REQUIRE_INVALID(cpu::sparse_conv_transpose2d(one, kWeight.data(), nullptr, 3, pad), "output height = -1 <= 0");
}

TEST_CASE("submanifold needs an odd kernel, stride 1 and same padding") {
  const auto in = small_input();
  Conv2dParams p = kSame;
  p.kernel = {2, 3};
  REQUIRE_INVALID(cpu::submanifold_conv2d(in, kWeight.data(), nullptr, 3, p), "params.kernel[0] (y) = 2 must be odd for submanifold conv");
  p = kSame;
  p.stride = {1, 2};
  REQUIRE_INVALID(cpu::submanifold_conv2d(in, kWeight.data(), nullptr, 3, p), "params.stride[1] (x) = 2 must be 1 for submanifold conv");
  p = kSame;
  p.padding = {0, 1};
  REQUIRE_INVALID(cpu::submanifold_conv2d(in, kWeight.data(), nullptr, 3, p), "params.padding[0] (y) = 0 must be dilation * (kernel - 1) / 2 = 1");
}

TEST_CASE("a site index of other sites is rejected") {
  const auto in = small_input();
  auto other = in;
  other.coords[8] = 1;
  REQUIRE_INVALID(cpu::submanifold_conv2d(in, SiteIndex(other), kWeight.data(), nullptr, 3, kSame), "does not describe the sites of input");
}

TEST_CASE("empty input is valid and gives an empty output of the right shape") {
  SparseTensor<float> empty;
  empty.batch = 2;
  empty.height = 7;
  empty.width = 9;
  empty.channels = 2;
  const Conv2dParams s2{{3, 3}, {2, 2}, {1, 1}, {1, 1}};
  const auto a = cpu::sparse_conv2d(empty, kWeight.data(), nullptr, 3, s2);
  REQUIRE(a.batch == 2);
  REQUIRE(a.height == 4);
  REQUIRE(a.width == 5);
  REQUIRE(a.channels == 3);
  REQUIRE(a.num_sites() == 0);
  REQUIRE(a.features.empty());
  const auto b = cpu::submanifold_conv2d(empty, kWeight.data(), nullptr, 3, kSame);
  REQUIRE((b.height == 7 && b.width == 9 && b.channels == 3 && b.num_sites() == 0));
  const auto c = cpu::sparse_conv_transpose2d(empty, kWeight.data(), nullptr, 3, s2);
  REQUIRE((c.height == 13 && c.width == 17 && c.channels == 3 && c.num_sites() == 0));
}

TEST_CASE("helpers reject bad input too") {
  auto in = small_input();
  in.coords[1] = 9;
  REQUIRE_INVALID(densify(in), "outside the grid");
  REQUIRE_INVALID(SiteIndex(in), "outside the grid");
  auto a = small_input(), b = small_input();
  b.width = 4;
  b.coords = {0, 0, 0};
  b.features = {1, 2};
  REQUIRE_INVALID(sparse_concat(a, b), "differs from inputs[0] grid");
  DenseTensor<float> d(1, 2, 2, 1);
  d.data.pop_back();
  REQUIRE_INVALID(dense::conv2d_im2col(d, kWeight.data(), nullptr, 1, Conv2dParams{{1, 1}, {1, 1}, {0, 0}, {1, 1}}), "input.data.size() = 3");
  std::vector<float> w(4), bias;
  REQUIRE_INVALID(fold_batch_norm(w, bias, 3, BatchNormParams<float>{}), "weight.size() = 4 is not a positive multiple of out_channels = 3");
}
