// SECOND / PointPillars residual box coder and the direction bins (docs/weights.md
// "Decoding"; ppdrone/box_coder.py). Computed in double: the parity reference decodes in
// float64 (parity_dump casts the model and the anchors to double).
#pragma once

#include <array>
#include <cmath>

#include "types.hpp"

namespace scatterconv::drone {

/// The JSON config's `box_coder` section (code_size 7 and name second_residual are implied).
struct BoxCoderConfig {
  int num_dir_bins = 2;
  double dir_offset = kPi / 4;
  double dir_limit_offset = 0.0;
};

/// v shifted by whole periods into [-offset * period, (1 - offset) * period).
inline double limit_period(double v, double offset, double period) {
  return v - std::floor(v / period + offset) * period;
}

/// Residuals t of box against anchor: (t_x, t_y, t_z, t_l, t_w, t_h, t_yaw).
inline std::array<double, 7> encode(const Box3dF64& box, const Box3dF64& anchor) {
  const double diag = std::sqrt(anchor.l * anchor.l + anchor.w * anchor.w);
  return {(box.x - anchor.x) / diag, (box.y - anchor.y) / diag, (box.z - anchor.z) / anchor.h,
          std::log(box.l / anchor.l), std::log(box.w / anchor.w), std::log(box.h / anchor.h), box.yaw - anchor.yaw};
}

/// The box of residuals t at anchor, yaw = t_yaw + anchor yaw (no direction rule).
template <class T>
inline Box3dF64 decode(const T* t, const Box3dF64& anchor) {
  const double diag = std::sqrt(anchor.l * anchor.l + anchor.w * anchor.w);
  Box3dF64 b;
  b.x = static_cast<double>(t[0]) * diag + anchor.x;
  b.y = static_cast<double>(t[1]) * diag + anchor.y;
  b.z = static_cast<double>(t[2]) * anchor.h + anchor.z;
  b.l = std::exp(static_cast<double>(t[3])) * anchor.l;
  b.w = std::exp(static_cast<double>(t[4])) * anchor.w;
  b.h = std::exp(static_cast<double>(t[5])) * anchor.h;
  b.yaw = static_cast<double>(t[6]) + anchor.yaw;
  return b;
}

inline Box3dF64 decode(const std::array<double, 7>& t, const Box3dF64& anchor) { return decode(t.data(), anchor); }

/// Direction bin of 2 logits: 1 iff dir[1] > dir[0] (a tie, or a NaN, gives 0). With
/// num_dir_bins != 2, the first maximal bin.
template <class T>
inline int direction_bin(const T* dir, int num_dir_bins = 2) {
  int best = 0;
  for (int d = 1; d < num_dir_bins; ++d)
    if (dir[d] > dir[best]) best = d;
  return best;
}

/// Final yaw from the regressed yaw and the direction bin, wrapped into [-pi, pi).
inline double apply_direction(double yaw, int bin, const BoxCoderConfig& bc) {
  const double period = 2 * kPi / bc.num_dir_bins;
  const double rot = limit_period(yaw - bc.dir_offset, bc.dir_limit_offset, period);
  const double out = rot + bc.dir_offset + period * static_cast<double>(bin);
  return limit_period(out, 0.5, 2 * kPi);
}

/// Direction-bin target of a yaw (ppdrone direction_target): floor(limit_period(yaw -
/// dir_offset, 0, 2 pi) / period), clamped to [0, bins - 1].
inline int direction_target(double yaw, const BoxCoderConfig& bc) {
  const double period = 2 * kPi / bc.num_dir_bins;
  const double rot = limit_period(yaw - bc.dir_offset, 0.0, 2 * kPi);
  int b = static_cast<int>(std::floor(rot / period));
  return b < 0 ? 0 : (b > bc.num_dir_bins - 1 ? bc.num_dir_bins - 1 : b);
}

/// decode + the direction rule: the box the detector reports.
template <class T, class U>
inline Box3dF64 decode_with_direction(const T* t, const U* dir, const Box3dF64& anchor, const BoxCoderConfig& bc) {
  Box3dF64 b = decode(t, anchor);
  b.yaw = apply_direction(b.yaw, direction_bin(dir, bc.num_dir_bins), bc);
  return b;
}

}  // namespace scatterconv::drone
