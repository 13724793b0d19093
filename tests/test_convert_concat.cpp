#include <catch2/catch.hpp>

#include "test_support.hpp"

using namespace scatterconv;

TEST_CASE("densify puts each feature row at its site and zeros elsewhere; sparsify inverts it") {
  testing::Rng rng(testing::test_seed());
  const auto s = testing::random_sparse<float>(rng, 2, 9, 14, 3, 0.25);
  const auto d = densify(s);
  REQUIRE(d.data.size() == size_t(2 * 9 * 14 * 3));
  size_t nonzero_rows = 0;
  for (int b = 0; b < 2; ++b)
    for (int y = 0; y < 9; ++y)
      for (int x = 0; x < 14; ++x) nonzero_rows += (d.at(b, y, x)[0] != 0.0f);
  REQUIRE(nonzero_rows == size_t(s.num_sites()));  // features are never exactly zero here
  const auto back = sparsify(d);
  REQUIRE(back.coords == s.coords);
  REQUIRE(back.features == s.features);
  const auto gathered = gather_sites(d, s.coords);
  REQUIRE(gathered.features == s.features);
}

TEST_CASE("sparse_concat joins channels over the union of sites") {
  SparseTensor<float> a, b;
  a.height = b.height = 4;
  a.width = b.width = 4;
  a.channels = 1;
  b.channels = 2;
  a.coords = {0, 0, 1, 0, 2, 2};
  a.features = {1, 2};
  b.coords = {0, 0, 0, 0, 2, 2, 0, 3, 3};
  b.features = {10, 11, 20, 21, 30, 31};
  const auto c = sparse_concat(a, b);
  REQUIRE(c.channels == 3);
  REQUIRE(c.coords == std::vector<int32_t>{0, 0, 0, 0, 0, 1, 0, 2, 2, 0, 3, 3});
  REQUIRE(c.features == std::vector<float>{0, 10, 11, 1, 0, 0, 2, 20, 21, 0, 30, 31});
}

TEST_CASE("sparse_concat of random maps equals concatenating their dense forms") {
  testing::Rng rng(testing::test_seed() + 5);
  const auto a = testing::random_sparse<double>(rng, 2, 17, 11, 3, 0.3);
  const auto b = testing::random_sparse<double>(rng, 2, 17, 11, 4, 0.2);
  const auto e = testing::random_sparse<double>(rng, 2, 17, 11, 2, 0.0);
  const auto c = sparse_concat<double>({&a, &b, &e});
  const auto da = densify(a), db = densify(b), dc = densify(c);
  for (int64_t p = 0; p < dc.pixels(); ++p)
    for (int k = 0; k < 9; ++k) {
      const double want = k < 3 ? da.data[size_t(p * 3 + k)] : k < 7 ? db.data[size_t(p * 4 + k - 3)] : 0.0;
      REQUIRE(dc.data[size_t(p * 9 + k)] == want);
    }
  // Every site of either input is there, and no other.
  std::vector<uint8_t> ma = testing::active_mask(a), mb = testing::active_mask(b), mc = testing::active_mask(c);
  for (size_t i = 0; i < mc.size(); ++i) REQUIRE(mc[i] == (ma[i] | mb[i]));
}

TEST_CASE("sparse_concat_into hands out the union's site index") {
  testing::Rng rng(testing::test_seed() + 9);
  const auto a = testing::random_sparse<float>(rng, 1, 13, 9, 2, 0.3);
  const auto b = testing::random_sparse<float>(rng, 1, 13, 9, 3, 0.3);
  SparseTensor<float> out;
  SiteIndex index;
  sparse_concat_into<float>({&a, &b}, out, &index);
  REQUIRE(index.matches(out));
  REQUIRE(out.coords == sparse_concat(a, b).coords);
}
