// Altitude-stratified anchors (docs/weights.md "Anchors"; ppdrone/anchors.py).
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "types.hpp"

namespace scatterconv::drone {

/// The config values the anchors depend on: the JSON config's `pillars` (range, pillar size),
/// the head grid (derived from `backbone`; see docs/weights.md "Derived sizes") and `anchors`.
/// Defaults are the default config's.
struct AnchorConfig {
  // pillars
  std::array<double, 6> point_cloud_range{0.0, -40.32, -10.5, 80.64, 40.32, 10.5};  // x0 y0 z0 x1 y1 z1
  std::array<double, 2> pillar_size{0.16, 0.16};                                   // x, y
  // head grid: rows (along y) x columns (along x)
  int head_h = 252;
  int head_w = 252;
  // anchors
  int num_layers = 21;
  double layer_height = 1.0;
  double sensor_z = 0.0;
  std::array<double, 3> size{1.6, 1.6, 1.0};  // l, w, h
  std::vector<double> rotations_deg{0.0, 90.0};

  int num_rotations() const { return static_cast<int>(rotations_deg.size()); }
  /// A = L x R anchors per head cell.
  int anchors_per_cell() const { return num_layers * num_rotations(); }
  /// Pillar grid columns nx = round((x1 - x0) / pillar_x).
  int grid_nx() const {
    return static_cast<int>(std::lround((point_cloud_range[3] - point_cloud_range[0]) / pillar_size[0]));
  }
  /// Pillars per head cell along each axis (nx / W, integer division as in config.py).
  int head_stride() const { return grid_nx() / head_w; }
  double cell_x() const { return pillar_size[0] * head_stride(); }
  double cell_y() const { return pillar_size[1] * head_stride(); }
  /// z of layer l's centre: sensor_z + (l - (L - 1) / 2) h.
  double layer_center(int layer) const {
    return sensor_z + (layer - (num_layers - 1) / 2.0) * layer_height;
  }
  /// Bottom of layer 0: sensor_z - L h / 2.
  double layer_bottom() const { return sensor_z - num_layers * layer_height / 2.0; }
  /// The layer holding height z, clamped to 0..L-1 (a box just outside the layers keeps the
  /// nearest one).
  int clamped_layer_of_z(double z) const {
    const int l = static_cast<int>(std::floor((z - layer_bottom()) / layer_height));
    return l < 0 ? 0 : (l >= num_layers ? num_layers - 1 : l);
  }
  /// Rotation r in radians (Python's math.radians: deg * (pi / 180)).
  double rotation_rad(int r) const { return rotations_deg[static_cast<std::size_t>(r)] * (kPi / 180.0); }

  /// Throws std::invalid_argument on an inconsistent configuration.
  void validate() const {
    auto fail = [](const std::string& m) { throw std::invalid_argument("AnchorConfig: " + m); };
    if (!(point_cloud_range[3] > point_cloud_range[0] && point_cloud_range[4] > point_cloud_range[1]))
      fail("point_cloud_range must have x1 > x0 and y1 > y0");
    if (!(pillar_size[0] > 0 && pillar_size[1] > 0)) fail("pillar_size must be positive");
    if (head_h < 1 || head_w < 1) fail("head grid must be at least 1 x 1");
    if (head_stride() < 1) fail("head grid wider than the pillar grid");
    if (num_layers < 1 || !(layer_height > 0)) fail("num_layers >= 1 and layer_height > 0 required");
    if (rotations_deg.empty()) fail("rotations_deg must not be empty");
  }
};

/// Layer of anchor index a (a = layer * R + r).
inline int anchor_layer(const AnchorConfig& cfg, int a) { return a / cfg.num_rotations(); }
/// Rotation index of anchor index a.
inline int anchor_rotation(const AnchorConfig& cfg, int a) { return a % cfg.num_rotations(); }

/// The anchor at head cell (y, x), anchor index a, in double (as ppdrone builds them):
/// [x0 + (x + 0.5) cell_x, y0 + (y + 0.5) cell_y, centre(layer), l, w, h, rotation r].
inline Box3dF64 anchor_at_f64(const AnchorConfig& cfg, int y, int x, int a) {
  const int layer = anchor_layer(cfg, a);
  const int r = anchor_rotation(cfg, a);
  Box3dF64 b;
  b.x = cfg.point_cloud_range[0] + (x + 0.5) * cfg.cell_x();
  b.y = cfg.point_cloud_range[1] + (y + 0.5) * cfg.cell_y();
  b.z = cfg.layer_center(layer);
  b.l = cfg.size[0];
  b.w = cfg.size[1];
  b.h = cfg.size[2];
  b.yaw = cfg.rotation_rad(r);
  return b;
}

/// The anchor of (y, x, a) as floats.
inline Box3d anchor_at(const AnchorConfig& cfg, int y, int x, int a) { return to_float(anchor_at_f64(cfg, y, x, a)); }

/// All anchors, (H, W, A) row-major: element (y * W + x) * A + a, i.e. the flat anchor index n.
inline std::vector<Box3d> make_anchors(const AnchorConfig& cfg) {
  cfg.validate();
  const int a_n = cfg.anchors_per_cell();
  std::vector<Box3d> out;
  out.reserve(static_cast<std::size_t>(cfg.head_h) * cfg.head_w * a_n);
  for (int y = 0; y < cfg.head_h; ++y)
    for (int x = 0; x < cfg.head_w; ++x)
      for (int a = 0; a < a_n; ++a) out.push_back(anchor_at(cfg, y, x, a));
  return out;
}

}  // namespace scatterconv::drone
