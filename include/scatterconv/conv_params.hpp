// Convolution parameters and the output geometry they imply (PyTorch's Conv2d and
// ConvTranspose2d with output_padding 0 and groups 1).
#pragma once

#include <array>
#include <cstdint>

#include "scatterconv/config.hpp"
#include "scatterconv/detail/check.hpp"

namespace scatterconv {

// Per-axis parameters, index 0 is y (height), index 1 is x (width).
struct Conv2dParams {
  std::array<int, 2> kernel{3, 3}, stride{1, 1}, padding{0, 0}, dilation{1, 1};

  int kernel_volume() const { return kernel[0] * kernel[1]; }
};

// Output extent of a forward convolution along one axis:
// floor((in + 2 p - d (k - 1) - 1) / s) + 1, or <= 0 when the kernel does not fit.
SCATTERCONV_HD inline int64_t conv_output_extent(int64_t in, int k, int s, int p, int d) {
  const int64_t span = in + 2 * int64_t(p) - int64_t(d) * (k - 1) - 1;
  return span < 0 ? 0 : span / s + 1;
}

// Output extent of a transposed convolution along one axis: (in - 1) s - 2 p + d (k - 1) + 1.
SCATTERCONV_HD inline int64_t conv_transpose_output_extent(int64_t in, int k, int s, int p, int d) {
  return (in - 1) * s - 2 * int64_t(p) + int64_t(d) * (k - 1) + 1;
}

namespace detail {

inline void check_params(const char* op, const Conv2dParams& p) {
  static const char* axis[2] = {"[0] (y)", "[1] (x)"};
  for (int a = 0; a < 2; ++a) {
    if (p.kernel[a] < 1) fail(op, "params.kernel", axis[a], " = ", p.kernel[a], " must be >= 1");
    if (p.stride[a] < 1) fail(op, "params.stride", axis[a], " = ", p.stride[a], " must be >= 1");
    if (p.dilation[a] < 1)
      fail(op, "params.dilation", axis[a], " = ", p.dilation[a], " must be >= 1");
    if (p.padding[a] < 0)
      fail(op, "params.padding", axis[a], " = ", p.padding[a], " must be >= 0");
  }
}

// Submanifold convolution keeps the grid and the sites, which needs stride 1, an odd kernel and
// "same" padding d (k - 1) / 2.
inline void check_submanifold_params(const char* op, const Conv2dParams& p) {
  static const char* axis[2] = {"[0] (y)", "[1] (x)"};
  for (int a = 0; a < 2; ++a) {
    if (p.stride[a] != 1)
      fail(op, "params.stride", axis[a], " = ", p.stride[a], " must be 1 for submanifold conv");
    if (p.kernel[a] % 2 == 0)
      fail(op, "params.kernel", axis[a], " = ", p.kernel[a], " must be odd for submanifold conv");
    const int same = p.dilation[a] * (p.kernel[a] - 1) / 2;
    if (p.padding[a] != same)
      fail(op, "params.padding", axis[a], " = ", p.padding[a],
           " must be dilation * (kernel - 1) / 2 = ", same, " for submanifold conv");
  }
}

inline int checked_extent(const char* op, const char* what, int64_t extent, int in) {
  if (extent <= 0) fail(op, "output ", what, " = ", extent, " <= 0 for input ", what, " ", in);
  if (extent > INT32_MAX) fail(op, "output ", what, " = ", extent, " does not fit in int32");
  return int(extent);
}

}  // namespace detail

// Output grid (height, width) of a forward convolution; throws std::invalid_argument when the
// parameters are invalid or the grid would be empty.
inline std::array<int, 2> conv_output_grid(int height, int width, const Conv2dParams& p,
                                           const char* op = "conv_output_grid") {
  detail::check_params(op, p);
  return {detail::checked_extent(op, "height", conv_output_extent(height, p.kernel[0], p.stride[0],
                                                                   p.padding[0], p.dilation[0]),
                                 height),
          detail::checked_extent(op, "width", conv_output_extent(width, p.kernel[1], p.stride[1],
                                                                 p.padding[1], p.dilation[1]),
                                 width)};
}

inline std::array<int, 2> conv_transpose_output_grid(int height, int width, const Conv2dParams& p,
                                                     const char* op = "conv_transpose_output_grid") {
  detail::check_params(op, p);
  return {detail::checked_extent(op, "height",
                                 conv_transpose_output_extent(height, p.kernel[0], p.stride[0],
                                                              p.padding[0], p.dilation[0]),
                                 height),
          detail::checked_extent(op, "width",
                                 conv_transpose_output_extent(width, p.kernel[1], p.stride[1],
                                                              p.padding[1], p.dilation[1]),
                                 width)};
}

}  // namespace scatterconv
