// The evaluation's report: a readable table and JSON (docs/evaluation.md "Output").
#pragma once

#include <cstdio>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "evaluate.hpp"

namespace scatterconv::drone::eval {

/// Names of the range bins: "0-20", "20-40", "40-68", ">68" for the default edges.
inline std::vector<std::string> range_bin_names(const EvalConfig& cfg) {
  auto num = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v);
    return std::string(buf);
  };
  std::vector<std::string> names;
  double lo = 0;
  for (double e : cfg.range_edges) {
    names.push_back(num(lo) + "-" + num(e));
    lo = e;
  }
  names.push_back(">" + num(lo));
  return names;
}

inline nlohmann::json optional_json(const std::optional<double>& v) {
  return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}

inline nlohmann::json counts_json(const Counts& c) {
  return {{"tp", c.tp},
          {"fp", c.fp},
          {"fn", c.fn},
          {"hard", c.hard},
          {"ignored", c.ignored},
          {"precision", optional_json(c.precision())},
          {"recall", optional_json(c.recall())},
          {"f1", optional_json(c.f1())},
          {"mean_iou", optional_json(c.mean_iou())}};
}

/// The whole result as JSON (the --json file).
inline nlohmann::json to_json(const EvalResult& r, const EvalConfig& cfg) {
  nlohmann::json j;
  j["config"] = {{"iou_threshold", cfg.iou_threshold},
                 {"min_points", cfg.min_points},
                 {"score_threshold", std::isfinite(cfg.score_threshold) ? nlohmann::json(cfg.score_threshold)
                                                                        : nlohmann::json(nullptr)},
                 {"range_edges", cfg.range_edges},
                 {"layer_bottom", cfg.layer_bottom},
                 {"layer_height", cfg.layer_height},
                 {"num_layers", cfg.num_layers}};
  j["overall"] = counts_json(r.overall);
  const std::vector<std::string> names = range_bin_names(cfg);
  j["by_range"] = nlohmann::json::array();
  for (std::size_t i = 0; i < r.by_range.size(); ++i) {
    nlohmann::json b = counts_json(r.by_range[i]);
    b["bin"] = names[i];
    b["min"] = i == 0 ? 0.0 : cfg.range_edges[i - 1];
    b["max"] = i < cfg.range_edges.size() ? nlohmann::json(cfg.range_edges[i]) : nlohmann::json(nullptr);
    j["by_range"].push_back(b);
  }
  j["by_layer"] = nlohmann::json::array();
  for (std::size_t i = 0; i < r.by_layer.size(); ++i) {
    nlohmann::json b = counts_json(r.by_layer[i]);
    b["layer"] = i;
    b["z_min"] = cfg.layer_bottom + static_cast<double>(i) * cfg.layer_height;
    b["z_max"] = cfg.layer_bottom + static_cast<double>(i + 1) * cfg.layer_height;
    j["by_layer"].push_back(b);
  }
  j["counts"] = {{"frames", r.frames},
                 {"frames_with_gt", r.frames_with_gt},
                 {"gt_boxes", r.gt_boxes},
                 {"detections", r.detections},
                 {"below_score_threshold", r.below_score},
                 {"unlabelled_detections", r.unlabelled},
                 {"time_mismatches", r.time_mismatches}};
  return j;
}

namespace detail {
inline std::string fmt_opt(const std::optional<double>& v) {
  if (!v) return "n/a";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4f", *v);
  return buf;
}

inline void table_row(std::ostream& os, const std::string& name, const Counts& c) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-14s %7lld %7lld %7lld %7lld %7lld %9s %9s %9s %9s\n", name.c_str(),
                static_cast<long long>(c.tp), static_cast<long long>(c.fp), static_cast<long long>(c.fn),
                static_cast<long long>(c.hard), static_cast<long long>(c.ignored), fmt_opt(c.precision()).c_str(),
                fmt_opt(c.recall()).c_str(), fmt_opt(c.f1()).c_str(), fmt_opt(c.mean_iou()).c_str());
  os << buf;
}

inline void table_header(std::ostream& os, const char* first) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-14s %7s %7s %7s %7s %7s %9s %9s %9s %9s\n", first, "TP", "FP", "FN", "hard",
                "ignored", "precision", "recall", "F1", "mean IoU");
  os << buf;
}
}  // namespace detail

/// The readable report: overall, by range, by layer (layers with nothing in them are left out).
inline void print_table(std::ostream& os, const EvalResult& r, const EvalConfig& cfg) {
  char buf[256];
  std::snprintf(buf, sizeof buf, "3D IoU >= %g, hard cases: fewer than %lld points", cfg.iou_threshold,
                static_cast<long long>(cfg.min_points));
  os << buf;
  if (std::isfinite(cfg.score_threshold)) {
    std::snprintf(buf, sizeof buf, ", score >= %g", cfg.score_threshold);
    os << buf;
  }
  os << "\n";
  os << "frames " << r.frames << " (" << r.frames_with_gt << " with drones), ground-truth boxes " << r.gt_boxes
     << ", detections " << r.detections << " (below score threshold " << r.below_score << ", unlabelled frames "
     << r.unlabelled << ", time mismatches " << r.time_mismatches << ")\n\n";
  detail::table_header(os, "");
  detail::table_row(os, "overall", r.overall);
  os << "\n";
  detail::table_header(os, "range (m)");
  const std::vector<std::string> names = range_bin_names(cfg);
  for (std::size_t i = 0; i < r.by_range.size(); ++i) detail::table_row(os, names[i], r.by_range[i]);
  os << "\n";
  detail::table_header(os, "layer (z, m)");
  for (std::size_t i = 0; i < r.by_layer.size(); ++i) {
    const Counts& c = r.by_layer[i];
    if (c.tp + c.fp + c.fn + c.hard + c.ignored == 0) continue;
    const double z0 = cfg.layer_bottom + static_cast<double>(i) * cfg.layer_height;
    std::snprintf(buf, sizeof buf, "%2zu [%g,%g)", i, z0, z0 + cfg.layer_height);
    detail::table_row(os, buf, c);
  }
}

}  // namespace scatterconv::drone::eval
