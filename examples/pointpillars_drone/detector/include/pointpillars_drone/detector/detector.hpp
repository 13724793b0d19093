// The detector of one frame: pillarize, run the network, decode and suppress. Everything it
// needs comes from the weights file: the tensors and, in its metadata, the network's config
// (docs/weights.md), so the C++ detector and the training reference cannot drift apart.
//
// Two devices: the CPU (the Network of network.hpp, float) and CUDA (CudaNetwork of
// network_cuda.hpp, float or half, the whole frame on the GPU: pillarizer, network, candidate
// selection; anchor decoding, the score threshold and NMS stay on the CPU, the same code for both).
#pragma once

#include <algorithm>
#include <chrono>
#include <memory>
#include <string>
#include <vector>

#include "pointpillars_drone/network/network.hpp"
#include "pointpillars_drone/network/network_cuda.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"
#include "pointpillars_drone/postprocess/postprocess.hpp"
#include "refine_altitude.hpp"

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

// Milliseconds of the three stages of one frame, as the paper's timing table splits them.
// CPU: wall clock of each stage. CUDA: pillarize_ms is the device time of the point upload and
// the GPU pillarizer (CUDA events), network_ms the wall clock of the rest of the GPU part
// (network, candidate download and unpacking), postprocess_ms the CPU's decode + NMS.
struct StageTimes {
  double pillarize_ms = 0, network_ms = 0, postprocess_ms = 0;
};

enum class Device { cpu, cuda };

struct DetectorOptions {
  Device device = Device::cpu;
  CudaNetworkOptions cuda;  // precision, graph, device ordinal (Device::cuda only)
  AltitudeRefineOptions refine_altitude;  // after NMS, on the host, both devices (refine_altitude.hpp)
};

class Detector {
 public:
  // Device::cuda throws CudaUnavailable when there is no GPU or no CUDA backend in this build.
  explicit Detector(const std::string& weights_path, DetectorOptions options = {})
      : network_(SafetensorsFile::load(weights_path)),
        pillarizer_(network_.config().pillars),
        post_(postprocess_config(network_.config())),
        options_(options) {
    if (options_.refine_altitude.enabled) options_.refine_altitude.check();
    if (options_.device == Device::cuda)
      cuda_ = std::make_unique<CudaNetwork>(network_.layers(), network_.config().pillars, options_.cuda);
  }

  const DetectorOptions& options() const { return options_; }
  // The GPU network (null on the CPU): device name, graph captures, last frame's counts.
  const CudaNetwork* cuda_network() const { return cuda_.get(); }
  const CudaFrameTimes& last_cuda_times() const { return cuda_times_; }

  const NetworkConfig& config() const { return network_.config(); }
  const Network& network() const { return network_; }
  const NetworkLayers& layers() const { return network_.layers(); }
  PostprocessConfig& postprocess() { return post_; }

  // Points in the detector frame -> detections; the pillarizer's counts of lost points are in
  // last_pillars().stats.
  std::vector<Detection> detect(const std::vector<DetectorPoint>& points, StageTimes* times = nullptr) {
    if (cuda_) return detect_cuda(points, times);
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    pillarizer_.run(points.data(), int64_t(points.size()), pillars_);
    const auto t1 = clock::now();
    network_.run(pillars_, head_);
    const auto t2 = clock::now();
    auto dets = drone::postprocess(post_, head_.sites, head_.cls, head_.box, head_.dir);
    refine_altitude(dets, points.data(), points.size(), post_.anchors, options_.refine_altitude, refine_scratch_);
    const auto t3 = clock::now();
    if (times) {
      const auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
      *times = {ms(t0, t1), ms(t1, t2), ms(t2, t3)};
    }
    return dets;
  }

  // CPU: the frame's pillars. CUDA: only stats (the pillars stay on the GPU).
  const Pillars& last_pillars() const { return pillars_; }
  // CPU: every head output. CUDA: the candidate view (CudaNetwork::run_candidates), which
  // post-processes to the same detections.
  const HeadOutput& last_head() const { return head_; }

 private:
  std::vector<Detection> detect_cuda(const std::vector<DetectorPoint>& points, StageTimes* times) {
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    pillars_.nx = network_.layers().input_width;
    pillars_.ny = network_.layers().input_height;
    pillars_.coords.clear();
    pillars_.offsets.clear();
    pillars_.features.clear();
    cuda_->detect(points.data(), int64_t(points.size()), post_.post.score_threshold, head_, pillars_.stats,
                  &cuda_times_);
    const auto t1 = clock::now();
    auto dets = drone::postprocess(post_, head_.sites, head_.cls, head_.box, head_.dir);
    refine_altitude(dets, points.data(), points.size(), post_.anchors, options_.refine_altitude, refine_scratch_);
    const auto t2 = clock::now();
    if (times) {
      const auto ms = [](auto a, auto b) { return std::chrono::duration<double, std::milli>(b - a).count(); };
      const double pillarize = cuda_times_.upload_ms + cuda_times_.pillarize_ms;
      *times = {pillarize, std::max(0.0, ms(t0, t1) - pillarize), ms(t1, t2)};
    }
    return dets;
  }

  Network network_;  // holds its own (folded) copy of the weights
  Pillarizer pillarizer_;
  PostprocessConfig post_;
  DetectorOptions options_;
  AltitudeRefineScratch refine_scratch_;  // kept across frames: no allocation per frame
  std::unique_ptr<CudaNetwork> cuda_;  // Device::cuda: the GPU network (its own copy of the layers)
  CudaFrameTimes cuda_times_;
  Pillars pillars_;
  HeadOutput head_;
};

}  // namespace scatterconv::drone
