// drone-detect: LAS files in, drones out. Cuts each file into windows of GPS time, runs the
// detector on every frame and prints one JSON line per detection.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "pointpillars_drone/detector/detector.hpp"

#ifndef SCATTERCONV_DRONE_DEFAULT_WEIGHTS  // set by CMake to <source>/models/ppdrone_drone.safetensors
#define SCATTERCONV_DRONE_DEFAULT_WEIGHTS "models/ppdrone_drone.safetensors"
#endif
#include "pointpillars_drone/frames/las_frames.hpp"
#include "pointpillars_drone/alerts/live_outputs.hpp"  // tracking, alerts, ground link, --realtime

using namespace scatterconv::drone;

namespace {

const char* kUsage = R"(usage: drone-detect [options] FILE.las...

Cuts every LAS file into frames of --window ms of GPS time (the point format must carry GPS
time), runs the altitude-stratified PointPillars detector on each frame and prints one JSON
line per detection:
  {"file": F, "frame": N, "time": T, "x": .., "y": .., "z": .., "l": .., "w": .., "h": ..,
   "yaw": .., "score": .., "layer": L}
x forward, y left, z up (metres, detector frame), yaw in radians counter-clockwise from +x,
time = the frame window's start (GPS seconds), layer = the altitude layer of the anchor (with
--refine-altitude: the layer containing the refined z).

options:
  --weights FILE        safetensors weights with their config (default: the bundled
                        models/ppdrone_drone.safetensors of this source tree:
                        )" SCATTERCONV_DRONE_DEFAULT_WEIGHTS R"(; see models/README.md)
  --device cpu|cuda     where the detector runs (default cpu). cuda: the whole frame on the
                        GPU (pillarizer, network replayed from a CUDA graph, candidate
                        selection); anchor decoding and NMS stay on the CPU. Fails with exit
                        status 1 when there is no GPU or this build has no CUDA backend
  --precision fp32|fp16 arithmetic of the GPU network (default fp32; fp16: half storage, fp32
                        accumulation); the CPU runs fp32 only
  --window MS           frame length in milliseconds (default 100)
  --score-threshold S   keep detections with score >= S (default: the weights' config)
  --far-score-threshold R:S
                        and a box whose centre lies more than R metres from the sensor (3D,
                        the network's decoded centre, before --refine-altitude) needs
                        score >= S as well; applied before NMS (default: off;
                        docs/postprocess.md)
  --refine-altitude     (the default) after NMS, move each box's z to the median of the
                        densest drone-like 0.5 m cluster of the frame's points inside its
                        footprint within +-2.5 m of the network's z (at least 3 points) and
                        set its layer to match; a box with no such cluster is dropped
                        (docs/postprocess.md)
  --no-refine-altitude  report the network's z as decoded, keep every box
  --cluster-extent M    a drone-like cluster spans at most M metres in bird's-eye view
                        (default 1.0; 0 turns the test off)
  --cluster-guard R     and the two shells just below and above it (--cluster-guard-height
                        each) hold at most R times its points (default 0.25; a negative R
                        turns the test off)
  --cluster-guard-height M
                        the height of each of those two shells (default 0.5 m)
  --cluster-ring M      and the returns within M metres around its footprint at its height
                        number at most --cluster-ring-ratio R times its points (default M 0:
                        off; R 2)
  --cluster-min-points N  a cluster holds at least N returns (default 3)
  --cluster-connect M   and the returns connected to it (chains of steps <= M metres through
                        the frame's returns) still span at most the --cluster-extent: not a
                        stripe of a wall, an edge or the ground (default 0.25; 0 turns it off)
  --keep-unsupported    keep a box with no drone-like cluster, at the network's z (default:
                        drop it; --drop-unsupported)
  --range x0,y0,z0,x1,y1,z1
                        drop points outside this box (metres, detector frame) before
                        pillarization; the network's own range (from the weights) still applies
  --sensor-transform m00,m01,...,m33
                        sensor-to-detector rigid transform, 16 numbers row-major (default identity)
  --output FILE         write the JSON lines to FILE instead of standard output
  --timing              report per-stage times (pillarization, backbone + head, post-process +
                        NMS: mean, median, max per frame) on standard error at the end
  --help                this text

Points lost to the pillar limits are counted and reported on standard error per frame; time
going backwards in a file is counted and reported, never reordered. Exit status: 0 on success,
1 on a bad file or weights, 2 on bad arguments.
)";

[[noreturn]] void usage_error(const std::string& msg) {
  std::cerr << "drone-detect: " << msg << " (see --help)\n";
  std::exit(2);
}

std::vector<double> parse_numbers(const std::string& option, const std::string& text, size_t count) {
  std::vector<double> v;
  std::stringstream s(text);
  std::string item;
  while (std::getline(s, item, ',')) {
    char* end = nullptr;
    const double d = std::strtod(item.c_str(), &end);
    if (item.empty() || *end != '\0' || !std::isfinite(d)) usage_error(option + ": '" + item + "' is not a number");
    v.push_back(d);
  }
  if (v.size() != count) usage_error(option + " needs " + std::to_string(count) + " comma-separated numbers, got " +
                                     std::to_string(v.size()));
  return v;
}

double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

std::string json_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      o += buf;
    } else {
      o += c;
    }
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  std::string weights, output, device = "cpu";
  std::string precision = "fp32";
  std::vector<std::string> files;
  FrameSplitter::Options frames;
  double score_threshold = NAN;
  double far_range = INFINITY, far_score = 0;  // --far-score-threshold R:S (off: R = inf)
  AltitudeRefineOptions refine;  // --refine-altitude, --cluster-*, --keep-unsupported
  std::vector<double> range;
  bool timing = false;
  alerts::LiveOptions live;  // --tracker, --tracks, --alerts, --alert-port, --realtime, ...
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage_error(a + " needs a value");
      return argv[++i];
    };
    if (a == "--help" || a == "-h") {
      std::cout << kUsage << "\n" << alerts::LiveOptions::help();
      return 0;
    } else if (a == "--weights") {
      weights = value();
    } else if (a == "--device") {
      device = value();
      if (device != "cpu" && device != "cuda") usage_error("--device " + device + ": not cpu or cuda");
    } else if (a == "--precision") {
      precision = value();
      if (precision != "fp32" && precision != "fp16") usage_error("--precision " + precision + ": not fp32 or fp16");
    } else if (a == "--window") {
      const double ms = parse_numbers(a, value(), 1)[0];
      if (!(ms > 0)) usage_error("--window must be a positive number of milliseconds");
      frames.window_s = ms / 1000.0;
    } else if (a == "--score-threshold") {
      score_threshold = parse_numbers(a, value(), 1)[0];
    } else if (a == "--far-score-threshold") {
      const std::string v = value();
      const auto colon = v.find(':');
      if (colon == std::string::npos || v.find(':', colon + 1) != std::string::npos)
        usage_error("--far-score-threshold needs R:S (metres:score), got '" + v + "'");
      far_range = parse_numbers(a, v.substr(0, colon), 1)[0];
      far_score = parse_numbers(a, v.substr(colon + 1), 1)[0];
      if (!(far_range >= 0)) usage_error("--far-score-threshold: R must be a number of metres >= 0");
      if (!(far_score >= 0 && far_score <= 1)) usage_error("--far-score-threshold: S must be a score in [0, 1]");
    } else if (a == "--refine-altitude") {
      refine.enabled = true;
    } else if (a == "--no-refine-altitude") {
      refine.enabled = false;
    } else if (a == "--cluster-extent") {
      refine.max_extent_m = parse_numbers(a, value(), 1)[0];  // parse_numbers refuses non-finite values
    } else if (a == "--cluster-guard") {
      refine.guard_ratio = parse_numbers(a, value(), 1)[0];
    } else if (a == "--cluster-guard-height") {
      refine.guard_m = parse_numbers(a, value(), 1)[0];
      if (!(refine.guard_m >= 0)) usage_error("--cluster-guard-height must be a finite number >= 0");
    } else if (a == "--cluster-ring") {
      refine.ring_m = parse_numbers(a, value(), 1)[0];
    } else if (a == "--cluster-connect") {
      refine.connect_m = parse_numbers(a, value(), 1)[0];
    } else if (a == "--cluster-min-points") {
      const double n = parse_numbers(a, value(), 1)[0];
      if (!(n >= 1 && n <= 1e6 && n == std::floor(n))) usage_error("--cluster-min-points must be a whole number >= 1");
      refine.min_points = int(n);
    } else if (a == "--cluster-ring-ratio") {
      refine.ring_ratio = parse_numbers(a, value(), 1)[0];
      if (!(refine.ring_ratio >= 0)) usage_error("--cluster-ring-ratio must be a finite number >= 0");
    } else if (a == "--drop-unsupported") {
      refine.drop_unsupported = true;
    } else if (a == "--keep-unsupported") {
      refine.drop_unsupported = false;
    } else if (a == "--range") {
      range = parse_numbers(a, value(), 6);
      if (!(range[3] > range[0] && range[4] > range[1] && range[5] > range[2]))
        usage_error("--range needs x1 > x0, y1 > y0, z1 > z0");
    } else if (a == "--sensor-transform") {
      const auto m = parse_numbers(a, value(), 16);
      Eigen::Matrix4d t;
      for (int k = 0; k < 16; ++k) t(k / 4, k % 4) = m[size_t(k)];
      try {
        frames.sensor_to_detector = RigidTransform(t);
      } catch (const std::invalid_argument& e) {
        usage_error(std::string("--sensor-transform: ") + e.what());
      }
    } else if (a == "--output") {
      output = value();
    } else if (a == "--timing") {
      timing = true;
    } else if (live.parse(a, value, usage_error)) {
    } else if (!a.empty() && a[0] == '-') {
      usage_error("unknown option " + a);
    } else {
      files.push_back(a);
    }
  }
  if (weights.empty()) weights = SCATTERCONV_DRONE_DEFAULT_WEIGHTS;
  if (files.empty()) usage_error("no LAS file given");

  std::ofstream out_file;
  if (!output.empty()) {
    out_file.open(output);
    if (!out_file) {
      std::cerr << "drone-detect: cannot write " << output << "\n";
      return 1;
    }
  }
  std::ostream& out = output.empty() ? std::cout : out_file;
  try {
    if (device == "cpu" && precision != "fp32") usage_error("--precision " + precision + " needs --device cuda");
    DetectorOptions detector_options;
    detector_options.refine_altitude = refine;
    if (device == "cuda") {
      detector_options.device = Device::cuda;
      detector_options.cuda.precision = parse_precision(precision);
    }
    Detector detector(weights, detector_options);
    if (!std::isnan(score_threshold)) detector.postprocess().post.score_threshold = score_threshold;
    detector.postprocess().post.far_range_m = far_range;
    detector.postprocess().post.far_score_threshold = far_score;
    live.window_s = frames.window_s;
    alerts::LiveOutputs live_out(live, std::cerr);
    std::vector<double> t_pillar, t_net, t_post;
    std::vector<DetectorPoint> kept;
    int64_t total_frames = 0, total_detections = 0;
    for (const auto& file : files) {
      const auto stats = split_las_file(file, frames, [&](Frame&& frame) {
        live_out.before_frame(file, frame.index);
        const std::vector<DetectorPoint>* points = &frame.points;
        if (!range.empty()) {
          kept.clear();
          for (const auto& p : frame.points)
            if (p.x >= range[0] && p.x < range[3] && p.y >= range[1] && p.y < range[4] && p.z >= range[2] &&
                p.z < range[5])
              kept.push_back(p);
          points = &kept;
        }
        StageTimes st;
        const auto dets = detector.detect(*points, &st);
        t_pillar.push_back(st.pillarize_ms);
        t_net.push_back(st.network_ms);
        t_post.push_back(st.postprocess_ms);
        const auto& ps = detector.last_pillars().stats;
        if (ps.lost_points())
          std::cerr << "drone-detect: " << file << " frame " << frame.index << ": lost "
                    << ps.points_over_pillar_limit + ps.points_in_dropped_pillars << " points to the pillar limits ("
                    << ps.pillars_over_limit << " pillars over max_pillars)\n";
        char buf[512];
        for (const auto& d : dets) {
          std::snprintf(buf, sizeof buf,
                        "\"frame\": %lld, \"time\": %.6f, \"x\": %.4f, \"y\": %.4f, \"z\": %.4f, \"l\": %.4f, "
                        "\"w\": %.4f, \"h\": %.4f, \"yaw\": %.5f, \"score\": %.5f, \"layer\": %d}",
                        static_cast<long long>(frame.index), frame.start_time, d.box.x, d.box.y, d.box.z, d.box.l,
                        d.box.w, d.box.h, d.box.yaw, d.score, d.layer);
          out << "{\"file\": \"" << json_escape(file) << "\", " << buf << "\n";
        }
        ++total_frames;
        total_detections += int64_t(dets.size());
        live_out.after_frame(frame.index, frame.start_time, dets, *points);
      });
      if (stats.backward_steps > 0)
        std::cerr << "drone-detect: " << file << ": GPS time went backwards " << stats.backward_steps
                  << " times (largest step " << stats.largest_backward_step << " s, first at point "
                  << stats.first_backward_point << "); " << stats.late_points
                  << " points older than their frame were kept in it\n";
    }
    out.flush();
    std::cerr << "drone-detect: " << total_frames << " frames, " << total_detections << " detections\n";
    live_out.finish();
    if (timing && !t_pillar.empty()) {
      const auto row = [](const char* name, const std::vector<double>& v) {
        double sum = 0, mx = 0;
        for (double x : v) {
          sum += x;
          mx = std::max(mx, x);
        }
        std::fprintf(stderr, "  %-26s mean %9.3f ms  median %9.3f ms  max %9.3f ms\n", name, sum / double(v.size()),
                     median(v), mx);
      };
      if (detector.cuda_network())
        std::fprintf(stderr,
                     "drone-detect timing over %zu frames (device cuda %s on %s; pillarization: GPU time of upload + "
                     "pillarizer, backbone + head: wall clock of the rest of the GPU part):\n",
                     t_pillar.size(), precision.c_str(), detector.cuda_network()->device_name().c_str());
      else
        std::fprintf(stderr, "drone-detect timing over %zu frames (device cpu, wall clock):\n", t_pillar.size());
      row("pillarization", t_pillar);
      row("backbone + head", t_net);
      row("post-process + NMS", t_post);
    }
  } catch (const CudaUnavailable& e) {
    std::cerr << "drone-detect: --device cuda: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "drone-detect: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
