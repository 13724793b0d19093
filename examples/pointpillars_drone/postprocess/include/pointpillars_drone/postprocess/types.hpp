// Boxes and detections of the PointPillars drone detector (docs/postprocess.md).
#pragma once

#include <cstdint>

namespace scatterconv::drone {

/// pi as a double (math.pi).
inline constexpr double kPi = 3.14159265358979323846;

/// A 3D box [x, y, z, l, w, h, yaw]: centre, l along the heading, w across, h vertical, yaw in
/// radians counter-clockwise about +z from +x. The output type (float).
struct Box3d {
  float x = 0, y = 0, z = 0, l = 0, w = 0, h = 0, yaw = 0;
};

/// The same box in double: what anchors, decoding, IoU and NMS compute in.
struct Box3dF64 {
  double x = 0, y = 0, z = 0, l = 0, w = 0, h = 0, yaw = 0;
};

inline Box3d to_float(const Box3dF64& b) {
  return {static_cast<float>(b.x), static_cast<float>(b.y), static_cast<float>(b.z), static_cast<float>(b.l),
          static_cast<float>(b.w), static_cast<float>(b.h), static_cast<float>(b.yaw)};
}

inline Box3dF64 to_double(const Box3d& b) { return {b.x, b.y, b.z, b.l, b.w, b.h, b.yaw}; }

/// One detection: the decoded box, its score (sigmoid of the logit), its anchor layer
/// (a / R), its anchor index a at the head cell, and the flat anchor index
/// n = (y * W + x) * A + a over the frame.
struct Detection {
  Box3d box;
  float score = 0;
  int layer = 0;
  int anchor = 0;
  std::int64_t anchor_index = 0;
};

}  // namespace scatterconv::drone
