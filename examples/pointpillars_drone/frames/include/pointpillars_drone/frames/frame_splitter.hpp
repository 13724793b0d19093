// Frames: consecutive windows of W ms of GPS time (default 100 ms, the Livox Avia's frame),
// cut from a stream of points in file order, each point moved into the detector frame.
//
// Window k holds the points with origin + k W <= t < origin + (k + 1) W, origin being the first
// point's time unless given. Time is expected to increase. When it goes backwards, nothing is
// reordered: every backward step is counted (the largest and the first one are kept), and a
// point older than the frame being filled is either kept in that frame and counted as late
// (the default) or raises an error, by choice.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "pointpillars_drone/frames/rigid_transform.hpp"

namespace scatterconv::drone {

// A point in the detector frame. Coordinates are float: the detector's range is tens of metres,
// where float keeps better than 10 um; time stays double (GPS seconds need it).
struct DetectorPoint {
  float x = 0, y = 0, z = 0, intensity = 0;
  double time = 0;
};

struct Frame {
  int64_t index = 0;            // window number from the origin; gaps show as skipped indices
  double start_time = 0, end_time = 0;  // [start, end) of the window
  std::vector<DetectorPoint> points;
  int64_t late_points = 0;      // points older than start_time kept here (time went backwards)
};

struct FrameSplitterStats {
  int64_t points = 0, frames = 0;
  int64_t backward_steps = 0;          // points whose time is before the previous point's
  int64_t late_points = 0;             // of those, points older than their frame's window
  double largest_backward_step = 0;    // seconds
  int64_t first_backward_point = -1;   // index in the stream, -1 if none
};

class FrameSplitter {
 public:
  enum class LatePoints { keep, error };
  struct Options {
    double window_s = 0.1;
    std::optional<double> origin;        // start of window 0; default: the first point's time
    RigidTransform sensor_to_detector;   // identity by default
    bool emit_empty = false;             // also hand out windows that got no point
    LatePoints late = LatePoints::keep;
  };

  explicit FrameSplitter(Options options) : opt_(std::move(options)) {
    if (!(opt_.window_s > 0) || !std::isfinite(opt_.window_s))
      throw std::invalid_argument("frame window must be a positive number of seconds, got " +
                                  std::to_string(opt_.window_s));
  }

  // Adds one point (sensor frame); on_frame(Frame&&) is called for every window it closes.
  template <class OnFrame>
  void push(double x, double y, double z, double intensity, double time, OnFrame&& on_frame) {
    const int64_t i = stats_.points++;
    if (!std::isfinite(time) || !std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
      std::ostringstream s;
      s << "point " << i << " has a non-finite coordinate or time (" << x << ", " << y << ", " << z
        << ", t " << time << ")";
      throw std::invalid_argument(s.str());
    }
    if (!started_) {
      origin_ = opt_.origin.value_or(time);
      open(window_of(time));
      started_ = true;
    } else if (time < last_time_) {
      ++stats_.backward_steps;
      stats_.largest_backward_step = std::max(stats_.largest_backward_step, last_time_ - time);
      if (stats_.first_backward_point < 0) stats_.first_backward_point = i;
    }
    last_time_ = time;
    const int64_t k = window_of(time);
    if (k < current_.index) {
      if (opt_.late == LatePoints::error) {
        std::ostringstream s;
        s.precision(17);
        s << "point " << i << " at GPS time " << time << " s is older than its frame " << current_.index
          << " [" << current_.start_time << ", " << current_.end_time << "): time went backwards";
        throw std::runtime_error(s.str());
      }
      ++current_.late_points;
      ++stats_.late_points;
    } else if (k > current_.index) {
      const int64_t last = current_.index;  // close() resets current_
      close(on_frame);
      if (opt_.emit_empty)
        for (int64_t e = last + 1; e < k; ++e) {
          open(e);
          close(on_frame);
        }
      open(k);
    }
    opt_.sensor_to_detector.apply(x, y, z);
    current_.points.push_back({float(x), float(y), float(z), float(intensity), time});
  }

  // Hands out the last, partly filled window.
  template <class OnFrame>
  void finish(OnFrame&& on_frame) {
    if (started_ && (!current_.points.empty() || opt_.emit_empty)) close(on_frame);
    started_ = false;
  }

  const FrameSplitterStats& stats() const { return stats_; }

 private:
  int64_t window_of(double t) const { return int64_t(std::floor((t - origin_) / opt_.window_s)); }

  void open(int64_t k) {
    current_ = Frame{};
    current_.index = k;
    current_.start_time = origin_ + double(k) * opt_.window_s;
    current_.end_time = origin_ + double(k + 1) * opt_.window_s;
  }

  template <class OnFrame>
  void close(OnFrame& on_frame) {
    ++stats_.frames;
    on_frame(std::move(current_));
    current_ = Frame{};
  }

  Options opt_;
  bool started_ = false;
  double origin_ = 0, last_time_ = -std::numeric_limits<double>::infinity();
  Frame current_;
  FrameSplitterStats stats_;
};

}  // namespace scatterconv::drone
