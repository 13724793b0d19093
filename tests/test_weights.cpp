#include <catch2/catch.hpp>

#include "test_support.hpp"

using namespace scatterconv;

TEST_CASE("PyTorch OIHW and IOHW weights convert to HWIO") {
  // Values encode their own indices, so every element's destination is checked.
  const int o = 3, i = 2, kh = 2, kw = 3;
  std::vector<double> oihw(size_t(o * i * kh * kw)), iohw(oihw.size());
  for (int a = 0; a < o; ++a)
    for (int c = 0; c < i; ++c)
      for (int m = 0; m < kh; ++m)
        for (int n = 0; n < kw; ++n) {
          oihw[size_t(((a * i + c) * kh + m) * kw + n)] = 1000 * a + 100 * c + 10 * m + n;
          iohw[size_t(((c * o + a) * kh + m) * kw + n)] = 1000 * a + 100 * c + 10 * m + n;
        }
  const auto w1 = weights_from_torch_conv2d(oihw.data(), o, i, kh, kw);
  const auto w2 = weights_from_torch_conv_transpose2d(iohw.data(), i, o, kh, kw);
  for (int m = 0; m < kh; ++m)
    for (int n = 0; n < kw; ++n)
      for (int c = 0; c < i; ++c)
        for (int a = 0; a < o; ++a) {
          const size_t k = size_t(((m * kw + n) * i + c) * o + a);
          REQUIRE(w1[k] == 1000 * a + 100 * c + 10 * m + n);
          REQUIRE(w2[k] == 1000 * a + 100 * c + 10 * m + n);
        }
}

TEST_CASE("a folded batch norm equals conv followed by batch norm") {
  testing::Rng rng(testing::test_seed());
  const int cin = 4, cout = 6;
  const auto input = testing::random_sparse<double>(rng, 1, 12, 12, cin, 0.3);
  const Conv2dParams p{{3, 3}, {1, 1}, {1, 1}, {1, 1}};
  auto w = testing::random_values<double>(rng, 9 * cin * cout);
  auto b = testing::random_values<double>(rng, cout);
  auto gamma = testing::random_values<double>(rng, cout), beta = testing::random_values<double>(rng, cout),
       mean = testing::random_values<double>(rng, cout), var = testing::random_values<double>(rng, cout);
  for (auto& v : var) v = std::abs(v) + 0.1;
  const double eps = 1e-3;
  const auto plain = cpu::submanifold_conv2d(input, w.data(), b.data(), cout, p);
  fold_batch_norm(w, b, cout, BatchNormParams<double>{gamma.data(), beta.data(), mean.data(), var.data(), eps});
  const auto folded = cpu::submanifold_conv2d(input, w.data(), b.data(), cout, p);
  for (int64_t r = 0; r < plain.num_sites(); ++r)
    for (int c = 0; c < cout; ++c) {
      const double x = plain.features[size_t(r * cout + c)];
      const double want = gamma[size_t(c)] * (x - mean[size_t(c)]) / std::sqrt(var[size_t(c)] + eps) + beta[size_t(c)];
      REQUIRE(folded.features[size_t(r * cout + c)] == Approx(want).epsilon(1e-12).margin(1e-12));
    }
}

TEST_CASE("folding without a bias starts from zero bias") {
  std::vector<float> w{1, 2, 3, 4}, b;  // 2 taps x 1 x 2 channels
  const float gamma[2] = {2, 1}, beta[2] = {1, 0}, mean[2] = {0.5f, 0}, var[2] = {3, 0};
  fold_batch_norm(w, b, 2, BatchNormParams<float>{gamma, beta, mean, var, 1.0});
  REQUIRE(b.size() == 2);
  REQUIRE(b[0] == Approx((0 - 0.5) * 2 / 2.0 + 1));
  REQUIRE(b[1] == Approx(0.0));
  REQUIRE(w == std::vector<float>{1, 2, 3, 4});  // scales 2/sqrt(4) = 1 and 1/sqrt(1) = 1
}
