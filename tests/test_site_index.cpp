#include <catch2/catch.hpp>

#include "test_support.hpp"

using namespace scatterconv;

TEST_CASE("SiteIndex maps every active site to its row and every other cell to -1") {
  testing::Rng rng(testing::test_seed());
  const auto t = testing::random_sparse<float>(rng, 2, 13, 29, 3, 0.3);
  const SiteIndex index(t);
  REQUIRE(index.num_sites() == t.num_sites());
  std::vector<int32_t> want(2 * 13 * 29, -1);
  for (int64_t r = 0; r < t.num_sites(); ++r)
    want[size_t((t.coords[3 * r] * 13 + t.coords[3 * r + 1]) * 29 + t.coords[3 * r + 2])] = int32_t(r);
  for (int b = 0; b < 2; ++b)
    for (int y = 0; y < 13; ++y)
      for (int x = 0; x < 29; ++x) REQUIRE(index(b, y, x) == want[size_t((b * 13 + y) * 29 + x)]);
  REQUIRE(index.matches(t));
}

TEST_CASE("marking and the exclusive prefix sum give raster-ordered sites") {
  SiteIndex index;
  index.reset(2, 3, 4);
  // Marked out of order and twice: the scan still lists each site once, in raster order.
  index.mark(1, 2, 3);
  index.mark(0, 0, 1);
  index.mark(1, 0, 0);
  index.mark(0, 0, 1);
  std::vector<int32_t> coords;
  index.finish_marking(coords);
  REQUIRE(coords == std::vector<int32_t>{0, 0, 1, 1, 0, 0, 1, 2, 3});
  REQUIRE(index.num_sites() == 3);
  REQUIRE(index(0, 0, 1) == 0);
  REQUIRE(index(1, 0, 0) == 1);
  REQUIRE(index(1, 2, 3) == 2);
  REQUIRE(index(0, 0, 0) == -1);
}

TEST_CASE("matches rejects an index of other sites") {
  SparseTensor<float> t;
  t.height = t.width = 10;
  t.channels = 1;
  t.coords = {0, 1, 2, 0, 4, 4, 0, 7, 3};
  t.features = {1, 2, 3};
  const SiteIndex index(t);
  REQUIRE(index.matches(t));
  auto moved = t;
  moved.coords.back() = 4;  // same count, the last site one cell to the right
  REQUIRE_FALSE(index.matches(moved));
  auto fewer = t;
  fewer.coords.resize(6);
  fewer.features.resize(2);
  REQUIRE_FALSE(index.matches(fewer));
  auto bigger = t;
  bigger.width = 11;
  REQUIRE_FALSE(index.matches(bigger));
}
