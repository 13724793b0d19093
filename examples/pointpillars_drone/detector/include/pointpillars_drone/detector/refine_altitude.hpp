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
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "pointpillars_drone/postprocess/anchors.hpp"
#include "pointpillars_drone/postprocess/types.hpp"

namespace scatterconv::drone {

struct AltitudeRefineOptions {
  bool enabled = true;      // the detector as shipped refines; drone-detect --no-refine-altitude
  double search_m = 2.5;   // windows lie within +-search_m of the network's z
  double window_m = 0.5;   // height of the z window whose point count is maximised
  int min_points = 3;      // fewer points in the best accepted window: no cluster
  // What a drone in free air looks like, so that the ground, a roof, a wall or a pole in the same
  // column is not taken for it: the window's points span at most max_extent_m in bird's-eye
  // view (the Iris is 0.53 x 0.70 m; a surface fills the 1.6 m footprint), and the guard_m
  // shells just below and above the window hold at most guard_ratio times the window's count
  // (a pole or a tree continues there). max_extent_m <= 0 or guard_ratio < 0 turn a test off.
  // The defaults were chosen on the twin's validation scenarios (docs/postprocess.md).
  double max_extent_m = 1.0;
  double guard_m = 0.5;
  double guard_ratio = 0.25;
  // And nothing much beside it at its height: the returns within ring_m outside the footprint
  // with z within 0.1 m of the window's are at most ring_ratio times the window's count (a roof
  // edge or a wall continues past the footprint; a second drone a metre away has about as many
  // returns as the first, hence a ratio above 1). ring_m <= 0 turns the test off.
  double ring_m = 0.0;
  double ring_ratio = 2.0;
  // And not a patch of something larger: the returns connected to the window's (3D chains of
  // steps of at most connect_m, through the frame's returns near the box) still span at most
  // max_extent_m in bird's-eye view. The scan pattern covers a wall, a roof edge or the ground
  // in stripes, so a stripe's part inside the footprint can look like a drone in the window and
  // its shells; the rest of the stripe, outside the footprint, is connected to it. A drone
  // closer than connect_m to a structure is lost with it. connect_m <= 0 turns the test off
  // (or max_extent_m <= 0). Chosen on the twin's validation scenarios (docs/postprocess.md).
  double connect_m = 0.25;
  // A detection with no accepted cluster: true (the default) drops it: no drone-like returns
  // inside the box, nothing to place in 3D; false keeps it with the network's z.
  bool drop_unsupported = true;

  void check() const {
    if (!(search_m > 0) || !(window_m > 0) || !std::isfinite(search_m) || !std::isfinite(window_m) || min_points < 1)
      throw std::invalid_argument("altitude refinement needs search > 0, window > 0 and min points >= 1 (got " +
                                  std::to_string(search_m) + ", " + std::to_string(window_m) + ", " +
                                  std::to_string(min_points) + ")");
    if (!std::isfinite(ring_m) || !(ring_ratio >= 0) || !std::isfinite(ring_ratio))
      throw std::invalid_argument("altitude refinement needs a finite ring and a ring ratio >= 0 (got " +
                                  std::to_string(ring_m) + ", " + std::to_string(ring_ratio) + ")");
    if (!std::isfinite(connect_m))
      throw std::invalid_argument("altitude refinement needs a finite connect step (got " + std::to_string(connect_m) + ")");
    if (!std::isfinite(max_extent_m) || !std::isfinite(guard_ratio) || !(guard_m >= 0) || !std::isfinite(guard_m))
      throw std::invalid_argument("altitude refinement needs finite max extent and guard ratio and a guard >= 0 (got " +
                                  std::to_string(max_extent_m) + ", " + std::to_string(guard_ratio) + ", " +
                                  std::to_string(guard_m) + ")");
  }
};

// What refine_altitude works on, kept by a caller across frames (no allocation per frame once
// grown): the returns inside one box's footprint (height and position in the box's frame),
// sorted by height, and the candidate windows [first, last] over them.
struct AltitudeRefineScratch {
  struct FootprintPoint {
    double z, u, v;
    int32_t near = -1;  // its index in `near` (the connectivity test's points), -1 when off
  };
  struct Window {
    std::size_t first, last;
    double gap;  // |window centre - network z|
  };
  std::vector<FootprintPoint> points;
  std::vector<Window> windows;
  std::vector<double> ring;  // heights of the returns in the ring around the footprint, sorted
  // The connectivity test: the returns near the box (box frame u, v and z), a grid of cells of
  // connect_m over them (cell keys sorted with the point indices), the component's frontier.
  std::vector<FootprintPoint> near;
  std::vector<std::pair<int64_t, int32_t>> cells;
  std::vector<int32_t> frontier;
  std::vector<char> reached;
};

namespace detail {
// Cell key of a point for the connectivity test's grid (cells of `step`): 21 bits per axis,
// offset to be non-negative (+-1e6 cells, far beyond a box's neighbourhood).
inline int64_t connect_cell(double u, double v, double z, double step) {
  const auto q = [step](double x) { return int64_t(std::floor(x / step)) + (int64_t(1) << 20); };
  return (q(u) << 42) | (q(v) << 21) | q(z);
}

// The grid over scratch.near: (cell key, index) sorted.
inline void build_connect_cells(double step, AltitudeRefineScratch& s) {
  s.cells.clear();
  for (std::size_t i = 0; i < s.near.size(); ++i)
    s.cells.push_back({connect_cell(s.near[i].u, s.near[i].v, s.near[i].z, step), int32_t(i)});
  std::sort(s.cells.begin(), s.cells.end());
}

// Whether the returns connected to fp[first..last] (steps <= step, in 3D, through s.near, which
// holds fp's points too: FootprintPoint::near; with s.cells built) span at most extent in (u, v).
// Breadth-first: each point is looked at once, and the search stops as soon as the span passes
// extent.
inline bool connected_span_within(const std::vector<AltitudeRefineScratch::FootprintPoint>& fp, std::size_t first,
                                  std::size_t last, double step, double extent, AltitudeRefineScratch& s) {
  const auto& near = s.near;
  const auto cell_range = [&s](int64_t k) {
    return std::equal_range(s.cells.begin(), s.cells.end(), std::make_pair(k, int32_t(0)),
                            [](const std::pair<int64_t, int32_t>& a, const std::pair<int64_t, int32_t>& b) {
                              return a.first < b.first;
                            });
  };
  s.reached.assign(near.size(), 0);
  s.frontier.clear();
  for (std::size_t i = first; i <= last; ++i) {  // the seeds: the window's own points
    s.reached[std::size_t(fp[i].near)] = 1;
    s.frontier.push_back(fp[i].near);
  }
  double u0 = fp[first].u, u1 = u0, v0 = fp[first].v, v1 = v0;
  const double step2 = step * step;
  const int64_t du = int64_t(1) << 42, dv = int64_t(1) << 21;
  for (std::size_t head = 0; head < s.frontier.size(); ++head) {
    const auto& p = near[std::size_t(s.frontier[head])];
    u0 = std::min(u0, p.u), u1 = std::max(u1, p.u), v0 = std::min(v0, p.v), v1 = std::max(v1, p.v);
    if (std::hypot(u1 - u0, v1 - v0) > extent) return false;
    const int64_t k = connect_cell(p.u, p.v, p.z, step);
    for (int64_t a = -1; a <= 1; ++a)
      for (int64_t b = -1; b <= 1; ++b)
        for (int64_t c = -1; c <= 1; ++c) {
          const auto r = cell_range(k + a * du + b * dv + c);
          for (auto it = r.first; it != r.second; ++it) {
            const std::size_t j = std::size_t(it->second);
            if (s.reached[j]) continue;
            const double x = near[j].u - p.u, y = near[j].v - p.v, z = near[j].z - p.z;
            if (x * x + y * y + z * z > step2) continue;
            s.reached[j] = 1;
            s.frontier.push_back(it->second);
          }
        }
  }
  return true;
}
}  // namespace detail

/// For each detection: the points (any type with float x, y, z) inside its rotated BEV
/// footprint (l x w at yaw); the windows [z_i, z_i + window_m] inside +-search_m of its z,
/// tried from the most points down (ties: the window whose centre is nearest the network's z);
/// the first that holds at least min_points and looks like a drone (max_extent_m, guard_ratio,
/// ring_m, connect_m)
/// is the cluster: the box's z becomes the median z of its points and `layer` the anchor layer
/// containing the new z (clamped to the layers). A detection without a cluster keeps its z, or
/// is removed with drop_unsupported. Returns how many boxes moved (removed ones not counted).
/// `scratch`: see AltitudeRefineScratch.
template <class Point>
int refine_altitude(std::vector<Detection>& dets, const Point* points, std::size_t n, const AnchorConfig& anchors,
                    const AltitudeRefineOptions& opt, AltitudeRefineScratch& scratch) {
  using FootprintPoint = AltitudeRefineScratch::FootprintPoint;
  using Window = AltitudeRefineScratch::Window;
  if (!opt.enabled) return 0;
  opt.check();
  int moved = 0;
  std::vector<FootprintPoint>& fp = scratch.points;
  std::vector<Window>& windows = scratch.windows;
  std::vector<double>& ring = scratch.ring;
  std::size_t kept = 0;
  for (std::size_t k = 0; k < dets.size(); ++k) {
    Detection d = dets[k];
    const double c = std::cos(double(d.box.yaw)), s = std::sin(double(d.box.yaw));
    const double hl = d.box.l / 2.0, hw = d.box.w / 2.0, z0 = d.box.z;
    const double reach = opt.search_m + opt.window_m + opt.guard_m;  // windows plus their guard shells
    const double ring_m = std::max(0.0, opt.ring_m);
    // A component that spans at most max_extent_m stays within max_extent_m of the footprint.
    const bool connect = opt.connect_m > 0 && opt.max_extent_m > 0;
    const double margin = std::max(ring_m, connect ? opt.max_extent_m + opt.connect_m : 0.0);
    const double z_margin = connect ? opt.max_extent_m + opt.connect_m : 0.0;
    fp.clear();
    ring.clear();
    scratch.near.clear();
    for (std::size_t i = 0; i < n; ++i) {
      const double dx = double(points[i].x) - d.box.x, dy = double(points[i].y) - d.box.y;
      const double u = c * dx + s * dy, v = -s * dx + c * dy;  // in the box's frame
      if (std::abs(u) > hl + margin || std::abs(v) > hw + margin) continue;
      const double pz = points[i].z;
      if (connect && std::abs(pz - z0) <= reach + z_margin) scratch.near.push_back({pz, u, v});
      if (std::abs(u) > hl + ring_m || std::abs(v) > hw + ring_m) continue;
      if (std::abs(pz - z0) > reach) continue;
      if (std::abs(u) > hl || std::abs(v) > hw)
        ring.push_back(pz);
      else
        fp.push_back({pz, u, v, connect ? int32_t(scratch.near.size()) - 1 : -1});
    }
    std::sort(fp.begin(), fp.end(), [](const FootprintPoint& a, const FootprintPoint& b) { return a.z < b.z; });
    std::sort(ring.begin(), ring.end());
    // Windows start at a point within the search; [first, last] are their point ranges.
    windows.clear();
    for (std::size_t i = 0, j = 0; i < fp.size(); ++i) {
      if (std::abs(fp[i].z - z0) > opt.search_m) continue;
      if (j < i) j = i;
      while (j + 1 < fp.size() && fp[j + 1].z - fp[i].z <= opt.window_m) ++j;
      if (int(j - i + 1) >= opt.min_points) windows.push_back({i, j, std::abs(0.5 * (fp[i].z + fp[j].z) - z0)});
    }
    // A total order (first breaks the remaining ties), so std::sort needs no stable_sort buffer.
    std::sort(windows.begin(), windows.end(), [](const Window& a, const Window& b) {
      const std::size_t ca = a.last - a.first, cb = b.last - b.first;
      if (ca != cb) return ca > cb;
      if (a.gap != b.gap) return a.gap < b.gap;
      return a.first < b.first;
    });
    const Window* cluster = nullptr;
    bool cells_built = false;  // the connectivity grid, built at the first window that needs it
    for (const Window& w : windows) {
      const std::size_t count = w.last - w.first + 1;
      if (opt.max_extent_m > 0) {
        double u0 = fp[w.first].u, u1 = u0, v0 = fp[w.first].v, v1 = v0;
        bool compact = true;
        for (std::size_t i = w.first + 1; i <= w.last && compact; ++i) {
          u0 = std::min(u0, fp[i].u), u1 = std::max(u1, fp[i].u);
          v0 = std::min(v0, fp[i].v), v1 = std::max(v1, fp[i].v);
          compact = std::hypot(u1 - u0, v1 - v0) <= opt.max_extent_m;
        }
        if (!compact) continue;
      }
      if (opt.guard_ratio >= 0) {
        const double lo = fp[w.first].z, hi = fp[w.last].z;
        const auto below = std::lower_bound(fp.begin(), fp.end(), lo - opt.guard_m,
                                            [](const FootprintPoint& p, double z) { return p.z < z; });
        const auto above = std::upper_bound(fp.begin(), fp.end(), hi + opt.guard_m,
                                            [](double z, const FootprintPoint& p) { return z < p.z; });
        const std::size_t shells = std::size_t(above - below) - count;
        if (double(shells) > opt.guard_ratio * double(count)) continue;
      }
      if (ring_m > 0) {
        const auto r0 = std::lower_bound(ring.begin(), ring.end(), fp[w.first].z - 0.1);
        const auto r1 = std::upper_bound(ring.begin(), ring.end(), fp[w.last].z + 0.1);
        if (double(r1 - r0) > opt.ring_ratio * double(count)) continue;
      }
      if (connect) {
        if (!cells_built) detail::build_connect_cells(opt.connect_m, scratch);
        cells_built = true;
        if (!detail::connected_span_within(fp, w.first, w.last, opt.connect_m, opt.max_extent_m, scratch)) continue;
      }
      cluster = &w;
      break;
    }
    if (cluster) {
      const std::size_t count = cluster->last - cluster->first + 1, m = cluster->first + count / 2;
      const double median = count % 2 ? fp[m].z : 0.5 * (fp[m - 1].z + fp[m].z);
      if (float(median) != d.box.z) ++moved;
      d.box.z = float(median);
      d.layer = anchors.clamped_layer_of_z(median);
    } else if (opt.drop_unsupported) {
      continue;
    }
    dets[kept++] = d;
  }
  dets.resize(kept);
  return moved;
}

template <class Point>
int refine_altitude(std::vector<Detection>& dets, const Point* points, std::size_t n, const AnchorConfig& anchors,
                    const AltitudeRefineOptions& opt) {
  AltitudeRefineScratch scratch;
  return refine_altitude(dets, points, n, anchors, opt, scratch);
}

}  // namespace scatterconv::drone
