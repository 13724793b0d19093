// Precision / recall / F1 of the drone detector at a 3D IoU threshold (docs/evaluation.md):
// per frame, greedy matching by descending score to the unmatched ground-truth box of highest
// rotated 3D IoU (pointpillars_drone/postprocess/iou.hpp); overall, by range and by layer.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <map>
#include <sstream>
#include <stdexcept>
#include <optional>
#include <string>
#include <vector>

#include <pointpillars_drone/postprocess/iou.hpp>

#include "records.hpp"

namespace scatterconv::drone::eval {

struct EvalConfig {
  double iou_threshold = 0.3;      // TP iff 3D IoU >= this
  std::int64_t min_points = 10;    // ground truth with fewer returns is a hard case
  double score_threshold = -std::numeric_limits<double>::infinity();  // detections below are dropped
  // Range bins: [0, e0), [e0, e1), ..., [e_last, inf), range = |centre| (3D, from the sensor origin).
  std::vector<double> range_edges{20.0, 40.0, 68.0};
  // Altitude layers: floor((z - layer_bottom) / layer_height), clamped to [0, num_layers - 1].
  double layer_bottom = -10.5;
  double layer_height = 1.0;
  int num_layers = 21;
  // A detection whose time differs from its label frame's by more than this is a warning.
  double time_tolerance = 1e-3;
  // Detections of unlabelled frames and time mismatches: errors instead of warnings.
  bool strict = false;

  /// Throws std::invalid_argument on nonsense values.
  void validate() const {
    if (!(iou_threshold > 0 && iou_threshold <= 1)) throw std::invalid_argument("iou threshold must be in (0, 1]");
    if (min_points < 0) throw std::invalid_argument("min-points must be >= 0");
    if (std::isnan(score_threshold)) throw std::invalid_argument("score threshold is NaN");
    if (!(layer_height > 0) || !std::isfinite(layer_bottom)) throw std::invalid_argument("layer height must be > 0");
    if (num_layers < 1) throw std::invalid_argument("num-layers must be >= 1");
    for (std::size_t i = 0; i < range_edges.size(); ++i)
      if (!(range_edges[i] > (i ? range_edges[i - 1] : 0.0)))
        throw std::invalid_argument("range edges must be positive and increasing");
  }
};

/// Counts of one bin (or overall).
struct Counts {
  std::int64_t tp = 0, fp = 0, fn = 0;
  std::int64_t hard = 0;     // ground-truth boxes with fewer than min_points returns
  std::int64_t ignored = 0;  // detections whose match is a hard case
  double iou_sum = 0;        // sum of the TP IoUs

  /// TP / (TP + FP); nullopt when there is no TP and no FP (0/0).
  std::optional<double> precision() const {
    if (tp + fp == 0) return std::nullopt;
    return static_cast<double>(tp) / static_cast<double>(tp + fp);
  }
  /// TP / (TP + FN); nullopt when there is no countable ground truth (0/0).
  std::optional<double> recall() const {
    if (tp + fn == 0) return std::nullopt;
    return static_cast<double>(tp) / static_cast<double>(tp + fn);
  }
  /// 2 TP / (2 TP + FP + FN) (the harmonic mean of P and R where both exist); nullopt for 0/0.
  std::optional<double> f1() const {
    if (tp + fp + fn == 0) return std::nullopt;
    return 2.0 * static_cast<double>(tp) / static_cast<double>(2 * tp + fp + fn);
  }
  std::optional<double> mean_iou() const {
    if (tp == 0) return std::nullopt;
    return iou_sum / static_cast<double>(tp);
  }
};

enum class Outcome { TP, FP, Ignored };

inline const char* outcome_name(Outcome o) {
  switch (o) {
    case Outcome::TP: return "TP";
    case Outcome::FP: return "FP";
    default: return "ignored";
  }
}

/// What happened to one detection (those at or above the score threshold, in matching order).
struct DetectionOutcome {
  std::size_t line = 0;  // line of the detection file
  std::int64_t frame = 0;
  Outcome outcome = Outcome::FP;
  std::optional<std::size_t> gt;  // index of the matched box in the frame's boxes (TP, Ignored)
  double iou = 0;                 // best IoU with an unmatched box (0 when none)
};

struct EvalResult {
  Counts overall;
  std::vector<Counts> by_range;  // range_edges.size() + 1 bins
  std::vector<Counts> by_layer;  // num_layers bins
  std::int64_t frames = 0;            // label frames
  std::int64_t frames_with_gt = 0;    // label frames with at least one box
  std::int64_t gt_boxes = 0;          // all boxes, hard cases included
  std::int64_t detections = 0;        // detections of labelled frames at or above the score threshold
  std::int64_t below_score = 0;       // detections of labelled frames dropped by the score threshold
  std::int64_t unlabelled = 0;        // detections of frames not in the labels (not evaluated)
  std::int64_t time_mismatches = 0;   // detections whose time differs from the label frame's
  std::vector<std::string> warnings;  // one per unlabelled detection / time mismatch (first 20)
  std::vector<DetectionOutcome> outcomes;
};

/// Range of a box centre from the sensor origin (3D).
inline double centre_range(const Box3dF64& b) { return std::sqrt(b.x * b.x + b.y * b.y + b.z * b.z); }

inline std::size_t range_bin(const EvalConfig& cfg, double r) {
  std::size_t i = 0;
  while (i < cfg.range_edges.size() && r >= cfg.range_edges[i]) ++i;
  return i;
}

inline std::size_t layer_of(const EvalConfig& cfg, double z) {
  const double l = std::floor((z - cfg.layer_bottom) / cfg.layer_height);
  if (!(l > 0)) return 0;
  if (l >= cfg.num_layers - 1) return static_cast<std::size_t>(cfg.num_layers - 1);
  return static_cast<std::size_t>(l);
}

/// Evaluates detections against labels. `det_file` names the detection file in warnings and
/// (with cfg.strict) in the InputError thrown for a detection of an unlabelled frame.
inline EvalResult evaluate(const std::vector<LabelFrame>& labels, const std::vector<DetectionRecord>& dets,
                           const EvalConfig& cfg = {}, const std::string& det_file = "detections") {
  cfg.validate();
  EvalResult res;
  res.by_range.assign(cfg.range_edges.size() + 1, Counts{});
  res.by_layer.assign(static_cast<std::size_t>(cfg.num_layers), Counts{});

  std::map<std::int64_t, std::size_t> frame_index;
  for (std::size_t i = 0; i < labels.size(); ++i) frame_index.emplace(labels[i].frame, i);

  auto warn = [&](std::size_t line, const std::string& msg) {
    if (cfg.strict) throw InputError(det_file, line, msg);
    if (res.warnings.size() < 20) res.warnings.push_back(det_file + ":" + std::to_string(line) + ": " + msg);
  };

  // Detections per labelled frame, in file order.
  std::vector<std::vector<const DetectionRecord*>> per_frame(labels.size());
  for (const DetectionRecord& d : dets) {
    auto it = frame_index.find(d.frame);
    if (it == frame_index.end()) {
      ++res.unlabelled;
      warn(d.line, "detection for frame " + std::to_string(d.frame) + ", which is not in the labels");
      continue;
    }
    const LabelFrame& f = labels[it->second];
    if (std::fabs(d.time - f.time) > cfg.time_tolerance) {
      ++res.time_mismatches;
      std::ostringstream os;
      os.precision(17);
      os << "detection time " << d.time << " differs from frame " << f.frame << "'s label time " << f.time;
      warn(d.line, os.str());
    }
    if (d.score < cfg.score_threshold) {
      ++res.below_score;
      continue;
    }
    per_frame[it->second].push_back(&d);
  }

  auto add = [&](std::size_t rbin, std::size_t lbin, auto&& fn) {
    fn(res.overall);
    fn(res.by_range[rbin]);
    fn(res.by_layer[lbin]);
  };

  for (std::size_t fi = 0; fi < labels.size(); ++fi) {
    const LabelFrame& f = labels[fi];
    ++res.frames;
    if (!f.boxes.empty()) ++res.frames_with_gt;
    res.gt_boxes += static_cast<std::int64_t>(f.boxes.size());
    std::vector<const DetectionRecord*>& fd = per_frame[fi];
    // Descending score; equal scores keep file order.
    std::stable_sort(fd.begin(), fd.end(),
                     [](const DetectionRecord* a, const DetectionRecord* b) { return a->score > b->score; });
    std::vector<char> matched(f.boxes.size(), 0);
    for (const DetectionRecord* d : fd) {
      ++res.detections;
      DetectionOutcome out;
      out.line = d->line;
      out.frame = f.frame;
      std::optional<std::size_t> best;
      double best_iou = 0;
      for (std::size_t g = 0; g < f.boxes.size(); ++g) {
        if (matched[g]) continue;
        const double iou = iou3d(d->box, f.boxes[g].box);
        if (!best || iou > best_iou) {
          best = g;
          best_iou = iou;
        }
      }
      out.iou = best ? best_iou : 0.0;
      if (best && best_iou >= cfg.iou_threshold) {
        const GtBox& g = f.boxes[*best];
        matched[*best] = 1;
        out.gt = best;
        const std::size_t rb = range_bin(cfg, centre_range(g.box)), lb = layer_of(cfg, g.box.z);
        if (g.points < cfg.min_points) {
          out.outcome = Outcome::Ignored;
          add(rb, lb, [](Counts& c) { ++c.ignored; });
        } else {
          out.outcome = Outcome::TP;
          add(rb, lb, [&](Counts& c) {
            ++c.tp;
            c.iou_sum += best_iou;
          });
        }
      } else {
        out.outcome = Outcome::FP;
        add(range_bin(cfg, centre_range(d->box)), layer_of(cfg, d->box.z), [](Counts& c) { ++c.fp; });
      }
      res.outcomes.push_back(out);
    }
    for (std::size_t g = 0; g < f.boxes.size(); ++g) {
      const GtBox& gb = f.boxes[g];
      const std::size_t rb = range_bin(cfg, centre_range(gb.box)), lb = layer_of(cfg, gb.box.z);
      if (gb.points < cfg.min_points)
        add(rb, lb, [](Counts& c) { ++c.hard; });
      else if (!matched[g])
        add(rb, lb, [](Counts& c) { ++c.fn; });
    }
  }
  return res;
}

}  // namespace scatterconv::drone::eval
