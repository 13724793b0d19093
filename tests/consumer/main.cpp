#include <scatterconv/scatterconv.hpp>

#include <cstdio>

int main() {
  scatterconv::SparseTensor<float> x;
  x.height = x.width = 8;
  x.channels = 1;
  x.coords = {0, 3, 4};
  x.features = {2.0f};
  const std::vector<float> w(9, 1.0f);
  const auto y = scatterconv::cpu::sparse_conv2d(x, w.data(), nullptr, 1, {});
  // A 3x3 all-ones kernel without padding spreads the site over 3 x 3 outputs of a 6 x 6 grid.
  std::printf("%lld sites on %d x %d\n", static_cast<long long>(y.num_sites()), y.height, y.width);
  return (y.num_sites() == 9 && y.height == 6 && y.features[0] == 2.0f) ? 0 : 1;
}
