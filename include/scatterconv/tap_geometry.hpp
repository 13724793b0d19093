// Where a kernel tap scatters an input site: the one formula every backend shares.
//
// A forward convolution (PyTorch Conv2d) computes out[o] = sum_m in[o s - p + m d] w[m], so input
// position i feeds output o = (i + p - m d) / s through tap m, when that division is exact and o
// is inside the output. A transposed convolution (ConvTranspose2d) computes
// out[i s - p + m d] += in[i] w[m] directly. For a fixed tap both maps are injective in i: two
// different input sites never reach the same output through the same tap. The backends rely on
// that to scatter one tap at a time without write conflicts.
#pragma once

#include <cstdint>

#include "scatterconv/config.hpp"
#include "scatterconv/conv_params.hpp"

namespace scatterconv {

enum class ConvDirection { forward, transposed };

// Output position along one axis, or -1 when this tap of this input reaches no output.
SCATTERCONV_HD inline int forward_tap_target(int i, int m, int s, int p, int d, int out_extent) {
  const int shifted = i + p - m * d;
  if (shifted < 0) return -1;
  int o = shifted;
  if (s != 1) {  // an integer division costs tens of cycles: skip it in the common stride-1 case
    if (shifted % s != 0) return -1;
    o = shifted / s;
  }
  return o < out_extent ? o : -1;
}

SCATTERCONV_HD inline int transposed_tap_target(int i, int m, int s, int p, int d, int out_extent) {
  const int o = i * s - p + m * d;
  return (o >= 0 && o < out_extent) ? o : -1;
}

// The 2-D map of one convolution: kernel taps in row-major order t = m * kernel_w + n, matching
// the weight layout kernel_h x kernel_w x in_channels x out_channels.
struct TapGeometry {
  int kernel_h, kernel_w, stride_y, stride_x, pad_y, pad_x, dil_y, dil_x;
  int out_height, out_width;
  ConvDirection direction;

  static TapGeometry make(const Conv2dParams& p, int out_height, int out_width,
                          ConvDirection direction) {
    return {p.kernel[0],   p.kernel[1],  p.stride[0], p.stride[1], p.padding[0],
            p.padding[1],  p.dilation[0], p.dilation[1], out_height, out_width, direction};
  }

  SCATTERCONV_HD int taps() const { return kernel_h * kernel_w; }

  // A band of input rows (y) holding every input that can reach output rows oy_lo..oy_hi
  // through some tap; it may be wider than needed, never narrower.
  SCATTERCONV_HD void input_rows_reaching(int oy_lo, int oy_hi, int& iy_lo, int& iy_hi) const {
    if (direction == ConvDirection::forward) {
      iy_lo = oy_lo * stride_y - pad_y;
      iy_hi = oy_hi * stride_y - pad_y + (kernel_h - 1) * dil_y;
    } else {  // o = i s - p + m d  =>  (o + p - (k - 1) d) / s <= i <= (o + p) / s
      const int lo = oy_lo + pad_y - (kernel_h - 1) * dil_y;
      iy_lo = lo >= 0 ? lo / stride_y : -((-lo + stride_y - 1) / stride_y);
      iy_hi = (oy_hi + pad_y) / stride_y;
    }
  }

  // Output row / column that input row iy / column ix reaches through kernel row m / column n,
  // or -1.
  SCATTERCONV_HD int target_y(int iy, int m) const {
    return direction == ConvDirection::forward
               ? forward_tap_target(iy, m, stride_y, pad_y, dil_y, out_height)
               : transposed_tap_target(iy, m, stride_y, pad_y, dil_y, out_height);
  }
  SCATTERCONV_HD int target_x(int ix, int n) const {
    return direction == ConvDirection::forward
               ? forward_tap_target(ix, n, stride_x, pad_x, dil_x, out_width)
               : transposed_tap_target(ix, n, stride_x, pad_x, dil_x, out_width);
  }

  // Writes the output (y, x) that input (y, x) reaches through tap t; false when it reaches none.
  SCATTERCONV_HD bool target(int iy, int ix, int t, int& oy, int& ox) const {
    oy = target_y(iy, t / kernel_w);
    ox = target_x(ix, t % kernel_w);
    return oy >= 0 && ox >= 0;
  }
};

}  // namespace scatterconv
