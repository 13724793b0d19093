// Altitude refinement of detections from the frame's own points (docs/postprocess.md,
// "Altitude refinement").
//
// Why: a pillar network sees a drone's few returns collapsed into bird's-eye-view columns, and
// the altitude layer is what the trained models get wrong most (docs/model.md: boxes in the right
// place in BEV, often one or two layers off). The returns themselves say where the drone is in
// z: inside the box's footprint, the drone is a compact cluster a few centimetres thick, while
// the ground below or a structure behind lies metres away or spreads over every height. The
// refinement moves each box's centre z to the median of the densest such cluster near the
// network's z, the way the paper's tracker re-centres a box on the points inside it.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include "pointpillars_drone/postprocess/anchors.hpp"
#include "pointpillars_drone/postprocess/types.hpp"

namespace scatterconv::drone {

struct AltitudeRefineOptions {
  bool enabled = true;      // the detector as shipped refines; drone-detect --no-refine-altitude
  double search_m = 2.5;   // points within +-search_m of the network's z are candidates
  double window_m = 0.5;   // height of the z window whose point count is maximised
  int min_points = 3;      // fewer points in the best window: the box is left as it is

  void check() const {
    if (!(search_m > 0) || !(window_m > 0) || !std::isfinite(search_m) || !std::isfinite(window_m) || min_points < 1)
      throw std::invalid_argument("altitude refinement needs search > 0, window > 0 and min points >= 1 (got " +
                                  std::to_string(search_m) + ", " + std::to_string(window_m) + ", " +
                                  std::to_string(min_points) + ")");
  }
};

/// For each detection: the points (any type with float x, y, z) inside its rotated BEV
/// footprint (l x w at yaw) and within +-search_m of its z; the window of window_m in z holding
/// the most of them (ties: the window whose centre is nearest the network's z); if it holds at
/// least min_points, the box's z becomes the median z of that window's points and `layer` the
/// anchor layer containing the new z (clamped to the layers). Returns how many boxes moved.
/// `scratch` holds the candidate heights between calls (a caller running every frame keeps one,
/// so that a frame allocates nothing once it has grown).
template <class Point>
int refine_altitude(std::vector<Detection>& dets, const Point* points, std::size_t n, const AnchorConfig& anchors,
                    const AltitudeRefineOptions& opt, std::vector<double>& scratch) {
  if (!opt.enabled) return 0;
  opt.check();
  int moved = 0;
  std::vector<double>& z = scratch;
  for (auto& d : dets) {
    const double c = std::cos(double(d.box.yaw)), s = std::sin(double(d.box.yaw));
    const double hl = d.box.l / 2.0, hw = d.box.w / 2.0, z0 = d.box.z;
    z.clear();
    for (std::size_t i = 0; i < n; ++i) {
      const double dx = double(points[i].x) - d.box.x, dy = double(points[i].y) - d.box.y;
      const double u = c * dx + s * dy, v = -s * dx + c * dy;  // in the box's frame
      if (std::abs(u) > hl || std::abs(v) > hw) continue;
      const double pz = points[i].z;
      if (std::abs(pz - z0) <= opt.search_m) z.push_back(pz);
    }
    if (int(z.size()) < opt.min_points) continue;
    std::sort(z.begin(), z.end());
    std::size_t best_i = 0, best_j = 0, j = 0;
    double best_gap = 0;
    for (std::size_t i = 0; i < z.size(); ++i) {  // window [z[i], z[i] + window_m]
      if (j < i) j = i;
      while (j + 1 < z.size() && z[j + 1] - z[i] <= opt.window_m) ++j;
      const std::size_t count = j - i + 1, best_count = best_j - best_i + 1;
      const double gap = std::abs(0.5 * (z[i] + z[j]) - z0);
      if (i == 0 || count > best_count || (count == best_count && gap < best_gap)) {
        best_i = i, best_j = j, best_gap = gap;
      }
    }
    const std::size_t count = best_j - best_i + 1;
    if (int(count) < opt.min_points) continue;
    const std::size_t m = best_i + count / 2;
    const double median = count % 2 ? z[m] : 0.5 * (z[m - 1] + z[m]);
    if (float(median) != d.box.z) ++moved;
    d.box.z = float(median);
    d.layer = anchors.clamped_layer_of_z(median);
  }
  return moved;
}

template <class Point>
int refine_altitude(std::vector<Detection>& dets, const Point* points, std::size_t n, const AnchorConfig& anchors,
                    const AltitudeRefineOptions& opt) {
  std::vector<double> scratch;
  return refine_altitude(dets, points, n, anchors, opt, scratch);
}

}  // namespace scatterconv::drone
