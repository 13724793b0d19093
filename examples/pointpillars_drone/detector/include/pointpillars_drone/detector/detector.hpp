// The detector of one frame: pillarize, run the network, decode and suppress. Everything it
// needs comes from the weights file: the tensors and, in its metadata, the network's config
// (docs/weights.md), so the C++ detector and the training reference cannot drift apart.
#pragma once

#include <chrono>
#include <string>
#include <vector>

#include "pointpillars_drone/network/network.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"
#include "pointpillars_drone/postprocess/postprocess.hpp"

namespace scatterconv::drone {

// The post-processing parameters of a network config (its pillars, backbone, anchors,
// box_coder and post sections).
inline PostprocessConfig postprocess_config(const NetworkConfig& c) {
  const nlohmann::json& j = c.json;
  PostprocessConfig pc;
  pc.anchors.point_cloud_range = c.pillars.range;
  pc.anchors.pillar_size = c.pillars.pillar_size;
  const auto head = c.head_grid();
  pc.anchors.head_h = head[0];
  pc.anchors.head_w = head[1];
  const auto& a = j.at("anchors");
  pc.anchors.num_layers = a.at("num_layers").get<int>();
  pc.anchors.layer_height = a.at("layer_height").get<double>();
  pc.anchors.sensor_z = a.at("sensor_z").get<double>();
  const auto size = a.at("size").get<std::vector<double>>();
  if (size.size() != 3) throw WeightsError("config anchors.size must have 3 values (l, w, h)");
  pc.anchors.size = {size[0], size[1], size[2]};
  pc.anchors.rotations_deg = a.at("rotations_deg").get<std::vector<double>>();
  const auto& bc = j.at("box_coder");
  pc.box_coder.num_dir_bins = bc.at("num_dir_bins").get<int>();
  pc.box_coder.dir_offset = bc.at("dir_offset").get<double>();
  pc.box_coder.dir_limit_offset = bc.at("dir_limit_offset").get<double>();
  const auto& po = j.at("post");
  pc.post.score_threshold = po.at("score_threshold").get<double>();
  pc.post.nms_pre_max = po.at("nms_pre_max").get<int>();
  pc.post.nms_iou_threshold = po.at("nms_iou_threshold").get<double>();
  pc.post.max_detections = po.at("max_detections").get<int>();
  return pc;
}

// Wall-clock milliseconds of the three stages of one frame, as the paper's timing table splits
// them.
struct StageTimes {
  double pillarize_ms = 0, network_ms = 0, postprocess_ms = 0;
};

class Detector {
 public:
  explicit Detector(const std::string& weights_path)
      : network_(SafetensorsFile::load(weights_path)),
        pillarizer_(network_.config().pillars),
        post_(postprocess_config(network_.config())) {}

  const NetworkConfig& config() const { return network_.config(); }
  const Network& network() const { return network_; }
  const NetworkLayers& layers() const { return network_.layers(); }
  PostprocessConfig& postprocess() { return post_; }

  // Points in the detector frame -> detections; the pillarizer's counts of lost points are in
  // last_pillars().stats.
  std::vector<Detection> detect(const std::vector<DetectorPoint>& points, StageTimes* times = nullptr) {
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    pillarizer_.run(points.data(), int64_t(points.size()), pillars_);
    const auto t1 = clock::now();
    network_.run(pillars_, head_);
    const auto t2 = clock::now();
    auto dets = drone::postprocess(post_, head_.sites, head_.cls, head_.box, head_.dir);
    const auto t3 = clock::now();
    if (times) {
      const auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
      *times = {ms(t0, t1), ms(t1, t2), ms(t2, t3)};
    }
    return dets;
  }

  const Pillars& last_pillars() const { return pillars_; }
  const HeadOutput& last_head() const { return head_; }

 private:
  Network network_;  // holds its own (folded) copy of the weights
  Pillarizer pillarizer_;
  PostprocessConfig post_;
  Pillars pillars_;
  HeadOutput head_;
};

}  // namespace scatterconv::drone
