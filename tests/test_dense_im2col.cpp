// The dense baseline against the same direct reference as the sparse operators.
#include <catch2/catch.hpp>

#include "test_support.hpp"

using namespace scatterconv;

namespace {
template <class T>
double worst_dense_error(const DenseTensor<T>& got, const testing::RefGrid& ref) {
  REQUIRE(got.batch == ref.batch);
  REQUIRE(got.height == ref.height);
  REQUIRE(got.width == ref.width);
  REQUIRE(got.channels == ref.channels);
  double worst = 0;
  for (size_t i = 0; i < got.data.size(); ++i)
    worst = std::max(worst, std::abs(double(got.data[i]) - ref.value[i]) /
                                std::max(ref.magnitude[i], 1e-30));
  return worst;
}
}  // namespace

TEST_CASE("dense conv2d_im2col and conv_transpose2d_col2im match the direct reference") {
  testing::Rng rng(testing::test_seed());
  for (int i = 0; i < 60; ++i) {
    Conv2dParams p;
    for (int a = 0; a < 2; ++a) {
      p.kernel[a] = testing::uniform_int(rng, 1, 5);
      p.stride[a] = testing::uniform_int(rng, 1, 3);
      p.padding[a] = testing::uniform_int(rng, 0, 2);
      p.dilation[a] = testing::uniform_int(rng, 1, 2);
    }
    const int b = testing::uniform_int(rng, 1, 2), h = testing::uniform_int(rng, 1, 40),
              w = testing::uniform_int(rng, 1, 40), cin = testing::uniform_int(rng, 1, 24),
              cout = testing::uniform_int(rng, 1, 24);
    const bool transposed = i % 2;
    const int64_t ho = transposed ? conv_transpose_output_extent(h, p.kernel[0], p.stride[0], p.padding[0], p.dilation[0])
                                  : conv_output_extent(h, p.kernel[0], p.stride[0], p.padding[0], p.dilation[0]);
    const int64_t wo = transposed ? conv_transpose_output_extent(w, p.kernel[1], p.stride[1], p.padding[1], p.dilation[1])
                                  : conv_output_extent(w, p.kernel[1], p.stride[1], p.padding[1], p.dilation[1]);
    if (ho <= 0 || wo <= 0) continue;
    INFO("seed " << testing::test_seed() << " case " << i << (transposed ? " transposed" : " forward"));
    const auto sparse = testing::random_sparse<float>(rng, b, h, w, cin, 1.0);
    const auto input = densify(sparse);
    const auto weight = testing::random_values<float>(rng, size_t(p.kernel_volume()) * cin * cout);
    const auto bias = testing::random_values<float>(rng, size_t(cout));
    const auto ref_in = testing::densify_ref(sparse);
    if (transposed) {
      const auto got = dense::conv_transpose2d_col2im(input, weight.data(), bias.data(), cout, p);
      REQUIRE(worst_dense_error(got, testing::reference_conv_transpose2d(ref_in, weight, bias.data(), cout, p)) <= 1e-5);
    } else {
      const auto got = dense::conv2d_im2col(input, weight.data(), bias.data(), cout, p);
      REQUIRE(worst_dense_error(got, testing::reference_conv2d(ref_in, weight, bias.data(), cout, p)) <= 1e-5);
    }
  }
}

TEST_CASE("a sparse operator equals the dense one at its output sites") {
  // The semantics of DESIGN.md: densify, run the dense op, keep the values at the output sites.
  testing::Rng rng(testing::test_seed() + 3);
  const auto input = testing::random_sparse<double>(rng, 2, 31, 23, 5, 0.15);
  const Conv2dParams p{{3, 3}, {2, 2}, {1, 1}, {1, 1}};
  const auto w = testing::random_values<double>(rng, 9 * 5 * 7);
  const auto b = testing::random_values<double>(rng, 7);
  const auto sparse = cpu::sparse_conv2d(input, w.data(), b.data(), 7, p, true);
  const auto dense = gather_sites(dense::conv2d_im2col(densify(input), w.data(), b.data(), 7, p, true),
                                  sparse.coords);
  REQUIRE(sparse.features.size() == dense.features.size());
  for (size_t i = 0; i < sparse.features.size(); ++i)
    REQUIRE(sparse.features[i] == Approx(dense.features[i]).epsilon(1e-12).margin(1e-12));
}
