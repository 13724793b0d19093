// Pillarization as in PointPillars, on the CPU: a frame's points binned into vertical pillars of
// a BEV grid, each kept point described by nine features. The rules are the contract of
// docs/weights.md ("Pillarizer"), which the training reference (ppdrone/pillars.py) follows too:
//
//   - a point is in range iff 0 <= ix < nx, 0 <= iy < ny and z0 <= z < z1, with
//     ix = floor((x - x0) / pillar_x), iy = floor((y - y0) / pillar_y) computed in double;
//   - pillars are admitted in the order of their first point, at most max_pillars; later pillars
//     are dropped with all their points; a pillar keeps its first max_points_per_pillar points;
//   - kept pillars are listed in raster order (iy, ix): the sites of the input SparseTensor;
//   - features: x, y, z, intensity * scale (0 without intensity), offsets to the pillar's mean
//     of kept points (3), offsets to the pillar's centre in x and y (2); double, then float.
//
// Nothing is dropped silently: every point and pillar over a limit is counted in the stats,
// and Limits::error turns any overflow into an exception for callers that must not lose points.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "pointpillars_drone/frames/frame_splitter.hpp"

namespace scatterconv::drone {

struct PillarConfig {
  std::array<double, 6> range{0.0, -40.32, -10.5, 80.64, 40.32, 10.5};  // x0 y0 z0 x1 y1 z1 (m)
  std::array<double, 2> pillar_size{0.16, 0.16};                        // x, y (m)
  int max_points_per_pillar = 100;
  int max_pillars = 12000;
  bool use_intensity = true;
  double intensity_scale = 1.0;

  int nx() const { return int(std::lround((range[3] - range[0]) / pillar_size[0])); }
  int ny() const { return int(std::lround((range[4] - range[1]) / pillar_size[1])); }

  void validate() const {
    const auto bad = [](const std::string& what) { throw std::invalid_argument("pillar config: " + what); };
    if (!(range[3] > range[0] && range[4] > range[1] && range[5] > range[2]))
      bad("range must have x1 > x0, y1 > y0, z1 > z0");
    if (!(pillar_size[0] > 0 && pillar_size[1] > 0)) bad("pillar_size must be positive");
    for (int a = 0; a < 2; ++a) {
      const double cells = (range[3 + a] - range[a]) / pillar_size[a];
      if (std::abs(cells - std::round(cells)) > 1e-6)
        bad(std::string("the range along ") + (a ? "y" : "x") + " is not a whole number of pillars");
    }
    if (max_points_per_pillar < 1) bad("max_points_per_pillar must be >= 1");
    if (max_pillars < 1) bad("max_pillars must be >= 1");
    if (int64_t(nx()) * ny() > INT32_MAX) bad("grid too large");
  }
};

struct PillarStats {
  int64_t points_in = 0;                  // points handed to the pillarizer
  int64_t points_out_of_range = 0;        // outside the range (or not finite)
  int64_t points_over_pillar_limit = 0;   // beyond max_points_per_pillar in their pillar
  int64_t pillars_over_limit = 0;         // pillars beyond max_pillars, dropped
  int64_t points_in_dropped_pillars = 0;  // the points of those pillars
  int64_t points_used = 0;
  int64_t pillars = 0;

  bool lost_points() const {
    return points_over_pillar_limit + points_in_dropped_pillars > 0 || pillars_over_limit > 0;
  }
};

constexpr int kPointFeatures = 9;

// The pillarizer's output: P pillars in raster order; pillar p's kept points are rows
// offsets[p] .. offsets[p + 1] of features (arrival order), kPointFeatures floats each.
struct Pillars {
  int nx = 0, ny = 0;
  std::vector<int32_t> coords;   // P x 2: (iy, ix)
  std::vector<int32_t> offsets;  // P + 1
  std::vector<float> features;   // points_used x 9
  PillarStats stats;

  int64_t num_pillars() const { return int64_t(coords.size() / 2); }
};

class Pillarizer {
 public:
  enum class Limits { count, error };

  explicit Pillarizer(PillarConfig config, Limits limits = Limits::count)
      : cfg_(std::move(config)), limits_(limits) {
    cfg_.validate();
    nx_ = cfg_.nx();
    ny_ = cfg_.ny();
    slot_of_cell_.assign(size_t(nx_) * ny_, kEmpty);
  }

  const PillarConfig& config() const { return cfg_; }

  // Pillarizes one frame into out (its buffers are reused across frames).
  void run(const DetectorPoint* points, int64_t n, Pillars& out) {
    out.nx = nx_;
    out.ny = ny_;
    out.stats = PillarStats{};
    PillarStats& st = out.stats;
    st.points_in = n;
    slots_.clear();
    point_cell_.resize(size_t(n));
    const double x0 = cfg_.range[0], y0 = cfg_.range[1], z0 = cfg_.range[2], z1 = cfg_.range[5];
    const double px = cfg_.pillar_size[0], py = cfg_.pillar_size[1];

    // Pass 1: cell of every point, admission of pillars in first-point order, counts.
    for (int64_t i = 0; i < n; ++i) {
      const DetectorPoint& p = points[i];
      point_cell_[size_t(i)] = -1;
      const double fx = std::floor((double(p.x) - x0) / px), fy = std::floor((double(p.y) - y0) / py);
      const double z = p.z;
      if (!(fx >= 0 && fx < nx_ && fy >= 0 && fy < ny_ && z >= z0 && z < z1)) {  // NaN fails too
        ++st.points_out_of_range;
        continue;
      }
      const int32_t cell = int32_t(fy) * nx_ + int32_t(fx);
      int32_t& slot = slot_of_cell_[size_t(cell)];
      if (slot == kEmpty) {
        if (int64_t(slots_.size()) >= cfg_.max_pillars) {
          slot = kDropped;
          dropped_cells_.push_back(cell);
          ++st.pillars_over_limit;
        } else {
          slot = int32_t(slots_.size());
          slots_.push_back({cell, 0, {0, 0, 0}});
        }
      }
      if (slot == kDropped) {
        ++st.points_in_dropped_pillars;
        continue;
      }
      Slot& s = slots_[size_t(slot)];
      if (s.count >= cfg_.max_points_per_pillar) {
        ++st.points_over_pillar_limit;
        continue;
      }
      ++s.count;
      s.sum[0] += double(p.x);
      s.sum[1] += double(p.y);
      s.sum[2] += double(p.z);
      point_cell_[size_t(i)] = cell;
    }
    if (limits_ == Limits::error && st.lost_points()) {
      reset_cells();
      std::ostringstream msg;
      msg << "pillarizer: frame over its limits: " << st.pillars_over_limit << " pillars beyond max_pillars "
          << cfg_.max_pillars << " (" << st.points_in_dropped_pillars << " points), "
          << st.points_over_pillar_limit << " points beyond max_points_per_pillar " << cfg_.max_points_per_pillar;
      throw std::runtime_error(msg.str());
    }

    // Raster order of the kept pillars (a counting sort by row, then by column: two linear
    // passes instead of a comparison sort), and each one's first feature row.
    const size_t pillars = slots_.size();  // <= max_pillars (an int)
    sort_slots_by_cell();
    out.coords.resize(2 * pillars);
    out.offsets.resize(pillars + 1);
    int32_t row = 0;
    for (size_t k = 0; k < pillars; ++k) {
      Slot& s = slots_[size_t(order_[k])];
      out.coords[2 * k] = s.cell / nx_;
      out.coords[2 * k + 1] = s.cell % nx_;
      out.offsets[k] = row;
      s.next_row = row;
      row += s.count;
    }
    out.offsets[pillars] = row;
    st.points_used = row;
    st.pillars = int64_t(pillars);

    // Pass 2: features of the kept points, in arrival order within each pillar.
    out.features.resize(size_t(row) * kPointFeatures);
    const double scale = cfg_.use_intensity ? cfg_.intensity_scale : 0.0;
    for (int64_t i = 0; i < n; ++i) {
      const int32_t cell = point_cell_[size_t(i)];
      if (cell < 0) continue;
      Slot& s = slots_[size_t(slot_of_cell_[size_t(cell)])];
      const DetectorPoint& p = points[i];
      const double x = p.x, y = p.y, z = p.z;
      const double cx = x0 + (cell % nx_ + 0.5) * px, cy = y0 + (cell / nx_ + 0.5) * py;
      float* f = out.features.data() + size_t(s.next_row++) * kPointFeatures;
      f[0] = float(x);
      f[1] = float(y);
      f[2] = float(z);
      f[3] = float(double(p.intensity) * scale);
      f[4] = float(x - s.sum[0] / s.count);
      f[5] = float(y - s.sum[1] / s.count);
      f[6] = float(z - s.sum[2] / s.count);
      f[7] = float(x - cx);
      f[8] = float(y - cy);
    }
    reset_cells();
  }

 private:
  static constexpr int32_t kEmpty = -1, kDropped = -2;
  struct Slot {
    int32_t cell;
    int32_t count;
    double sum[3];
    int32_t next_row = 0;
  };

  // order_ = slot ids by ascending cell: LSD radix sort, column digit then row digit.
  void sort_slots_by_cell() {
    const size_t n = slots_.size();
    scratch_.resize(n);
    order_.resize(n);
    const auto pass = [this, n](const int32_t* in, int32_t* out, int buckets, auto digit) {
      counts_.assign(size_t(buckets) + 1, 0);
      for (size_t k = 0; k < n; ++k) ++counts_[size_t(digit(in ? in[k] : int32_t(k))) + 1];
      for (int b = 0; b < buckets; ++b) counts_[size_t(b) + 1] += counts_[size_t(b)];
      for (size_t k = 0; k < n; ++k) {
        const int32_t id = in ? in[k] : int32_t(k);
        out[counts_[size_t(digit(id))]++] = id;
      }
    };
    pass(nullptr, scratch_.data(), nx_, [this](int32_t id) { return slots_[size_t(id)].cell % nx_; });
    pass(scratch_.data(), order_.data(), ny_, [this](int32_t id) { return slots_[size_t(id)].cell / nx_; });
  }

  // Only the touched cells go back to empty: the grid (254k cells) is not cleared per frame.
  void reset_cells() {
    for (const Slot& s : slots_) slot_of_cell_[size_t(s.cell)] = kEmpty;
    for (int32_t c : dropped_cells_) slot_of_cell_[size_t(c)] = kEmpty;
    dropped_cells_.clear();
  }

  PillarConfig cfg_;
  Limits limits_;
  int nx_ = 0, ny_ = 0;
  std::vector<int32_t> slot_of_cell_;  // ny x nx: slot, kEmpty or kDropped
  std::vector<Slot> slots_;
  std::vector<int32_t> dropped_cells_, point_cell_, order_, scratch_, counts_;
};

}  // namespace scatterconv::drone
