// Safety users replay flights and expect the same boxes: the CPU operators give the same bits
// for every thread count and every run.
#include <catch2/catch.hpp>

#include <cstring>

#include "test_support.hpp"

using namespace scatterconv;

TEST_CASE("results are bitwise identical for 1 to 4 threads and across runs") {
  testing::Rng rng(testing::test_seed());
  const auto input = testing::random_sparse<float>(rng, 2, 96, 96, 48, 0.2);  // ~3700 sites: many GEMM chunks
  const auto w = testing::random_values<float>(rng, 9 * 48 * 40);
  const auto b = testing::random_values<float>(rng, 40);
  const Conv2dParams s2{{3, 3}, {2, 2}, {1, 1}, {1, 1}}, same{{3, 3}, {1, 1}, {1, 1}, {1, 1}};
  const Conv2dParams up{{2, 2}, {2, 2}, {0, 0}, {1, 1}};
  std::vector<std::vector<float>> results;
  const int counts[] = {1, 2, 3, 4, 1};
  for (int threads : counts) {
#if defined(_OPENMP)
    omp_set_num_threads(threads);
#else
    (void)threads;
#endif
    std::vector<float> all;
    const auto append = [&all](const SparseTensor<float>& out) {
      all.insert(all.end(), out.features.begin(), out.features.end());
    };
    append(cpu::sparse_conv2d(input, w.data(), b.data(), 40, s2, true));
    append(cpu::submanifold_conv2d(input, w.data(), b.data(), 40, same));
    append(cpu::sparse_conv_transpose2d(input, w.data(), b.data(), 40, up));
    results.push_back(std::move(all));
  }
#if !defined(_OPENMP)
  WARN("built without OpenMP: only run-to-run identity is checked");
#endif
  for (size_t i = 1; i < results.size(); ++i) {
    INFO("thread count " << counts[i] << " against " << counts[0]);
    REQUIRE(results[i].size() == results[0].size());
    REQUIRE(std::memcmp(results[i].data(), results[0].data(), results[0].size() * sizeof(float)) == 0);
  }
}

TEST_CASE("thread count does not change the bits on random geometries either") {
  // Large enough that every operator runs multi-threaded; batch 3 puts band edges across batches.
  testing::Rng rng(testing::test_seed() + 11);
  for (int trial = 0; trial < 6; ++trial) {
    Conv2dParams p;
    for (int a = 0; a < 2; ++a) {
      p.kernel[a] = testing::uniform_int(rng, 1, 5);
      p.stride[a] = testing::uniform_int(rng, 1, 3);
      p.padding[a] = testing::uniform_int(rng, 0, 2);
      p.dilation[a] = testing::uniform_int(rng, 1, 2);
    }
    const auto input = testing::random_sparse<float>(rng, 3, 60, 50, 24, 0.25);
    const auto w = testing::random_values<float>(rng, size_t(p.kernel_volume()) * 24 * 20);
    const bool transposed = trial % 2;
    std::vector<float> results[3];
    const int counts[3] = {1, 2, 3};
    for (int k = 0; k < 3; ++k) {
#if defined(_OPENMP)
      omp_set_num_threads(counts[k]);
#endif
      results[k] = (transposed ? cpu::sparse_conv_transpose2d(input, w.data(), nullptr, 20, p)
                               : cpu::sparse_conv2d(input, w.data(), nullptr, 20, p))
                       .features;
    }
    INFO("trial " << trial << (transposed ? " transposed" : " forward") << " kernel " << p.kernel[0] << "x"
                  << p.kernel[1] << " stride " << p.stride[0] << "," << p.stride[1]);
    for (int k = 1; k < 3; ++k) {
      REQUIRE(results[k].size() == results[0].size());
      REQUIRE(std::memcmp(results[k].data(), results[0].data(), results[0].size() * sizeof(float)) == 0);
    }
  }
}
