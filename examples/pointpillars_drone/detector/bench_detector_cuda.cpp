// The whole detector on the GPU per 100 ms frame, by stage: point upload, the CUDA pillarizer,
// the network (PFN .. head + candidate selection; a CUDA graph replay, or eager launches), the
// candidate download, and the CPU's decode + NMS; fp32 and fp16; the sparse backbone against
// the same weights run densely; the split head against the whole head; overlapped upsamples
// against one stream; the concat's sites from the upsamples' indices against marked ones; the
// graph with speculative site capacities against the graph at the bounds; the in-graph
// pillarizer against PillarizerCuda (docs/network.md, "Measured").
// Frames: by default 8 Avia-like frames of the synthetic ray-cast scene of
// examples/common/synthetic_sites.hpp (--points returns each), replayed in turn; with --las
// the 100 ms frames with points of a LAS file (the CPU benchmark's reader, las_frames.hpp),
// replayed in turn, with the pillars of each frame printed. The timed frames of each mode are an
// NVTX range named "timed" (scripts/device/profile_detector.sh profiles them with ncu).
//
//   bench_detector_cuda [--weights FILE] [--las FILE] [--frames N] [--points N] [--score-threshold S]
//                       [--scenes N] [--mode NAME/PREC]... [--json FILE]
//
// Without --weights: a random-weight model of the default config (random_model.hpp). With
// random weights many anchors pass the score threshold, so the download and NMS times are
// upper bounds of a trained model's; the candidate count is printed with them.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <nvtx3/nvToolsExt.h>

#include "../../common/synthetic_sites.hpp"
#include "pointpillars_drone/detector/detector.hpp"
#include "pointpillars_drone/frames/las_frames.hpp"
#include "pointpillars_drone/network/random_model.hpp"

using namespace scatterconv::drone;

namespace {

[[noreturn]] void usage(const std::string& msg) {
  std::fprintf(stderr,
               "bench_detector_cuda: %s\n"
               "usage: bench_detector_cuda [--weights FILE] [--las FILE] [--frames N] [--points N] "
               "[--score-threshold S] [--scenes N] [--mode NAME/PREC]... [--json FILE]\n"
               "  --weights FILE        safetensors model (default: a random model of the default config, seed 1)\n"
               "  --las FILE            replay the 100 ms frames with points of this LAS file (pillars per frame\n"
               "                        printed) instead of 8 synthetic Avia-like frames\n"
               "  --frames N            timed frames per mode, after a warm-up of every frame once (at least 10; default 100)\n"
               "  --points N            returns per synthetic frame (default 24000; not with --las)\n"
               "  --score-threshold S   the post-processing threshold (default: the model's)\n"
               "  --scenes N            only the first N frames (synthetic or of the LAS file; e.g. to profile few)\n"
               "  --mode NAME/PREC      run only this mode (repeatable), e.g. 'sparse eager/fp16' (default: all;\n"
               "                        the names are the table's, the precisions fp16 and fp32)\n"
               "  --json FILE           also write the results as JSON\n",
               msg.c_str());
  std::exit(2);
}

std::vector<DetectorPoint> avia_frame(uint64_t seed, int n) {
  std::mt19937_64 rng(seed);
  std::vector<DetectorPoint> p;
  double x, y, z;
  while (int(p.size()) < n)
    if (scatterconv::examples::synthetic_return(rng, x, y, z))
      p.push_back({float(x), float(y), float(z), float(rng() % 256) / 255.0f, 0.0});
  return p;
}

struct Stats {
  double median = 0, mean = 0, p90 = 0, min = 0;
};
int64_t median_of(std::vector<int64_t> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

Stats stats_of(std::vector<double> v) {
  Stats s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  s.median = v[v.size() / 2];
  s.p90 = v[std::min(v.size() - 1, v.size() * 9 / 10)];
  s.min = v.front();
  for (double x : v) s.mean += x;
  s.mean /= double(v.size());
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  std::string weights, json_out, las;
  std::vector<std::string> only;  // --mode filters
  int frames = 100, points = 24000, max_scenes = 0;
  bool points_given = false;
  double score_threshold = NAN;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(a + " needs a value");
      return argv[++i];
    };
    if (a == "--weights") weights = value();
    else if (a == "--frames") frames = std::max(1, std::atoi(value().c_str()));
    else if (a == "--las") las = value();
    else if (a == "--points") points = std::max(0, std::atoi(value().c_str())), points_given = true;
    else if (a == "--score-threshold") score_threshold = std::atof(value().c_str());
    else if (a == "--json") json_out = value();
    else if (a == "--mode") only.push_back(value());
    else if (a == "--scenes") max_scenes = std::max(1, std::atoi(value().c_str()));
    else if (a == "--help" || a == "-h") usage("the whole detector per frame on the GPU, by stage");
    else usage("unknown option " + a);
  }
  if (!las.empty() && points_given) usage("--points is for the synthetic frames, not with --las");
  std::string why;
  if (cuda_device_count(&why) == 0) {
    std::fprintf(stderr, "bench_detector_cuda: %s\n", why.c_str());
    return 77;
  }
  try {
    const SafetensorsFile file = weights.empty()
                                     ? SafetensorsFile::parse("random default model (seed 1)",
                                                              random_model_bytes(default_config_json(), 1))
                                     : SafetensorsFile::load(weights);
    const Network cpu(file);
    PostprocessConfig post = postprocess_config(cpu.config());
    if (!std::isnan(score_threshold)) post.post.score_threshold = score_threshold;
    // The frames, replayed in turn: eight different synthetic ones (inputs do not all sit in
    // the cache), or the LAS file's.
    std::vector<std::vector<DetectorPoint>> scenes;
    if (las.empty()) {
      for (int s = 0; s < 8; ++s) scenes.push_back(avia_frame(3 + uint64_t(s), points));
    } else {
      scenes = las_frames_with_points(las);
      if (scenes.empty()) throw std::runtime_error(las + " has no frame with points");
    }
    if (max_scenes > 0 && size_t(max_scenes) < scenes.size()) scenes.resize(size_t(max_scenes));
    // Pillars per frame, from the CPU Pillarizer (the GPU pillarizers' counts are its, bit for bit).
    std::vector<int64_t> scene_points, scene_pillars;
    {
      Pillarizer pz(cpu.config().pillars);
      Pillars pl;
      for (const auto& sc : scenes) {
        pz.run(sc.data(), int64_t(sc.size()), pl);
        scene_points.push_back(int64_t(sc.size()));
        scene_pillars.push_back(pl.num_pillars());
      }
    }

    nlohmann::json report;
    report["model"] = file.name();
    report["source"] = las.empty() ? "synthetic" : las;
    report["scenes"] = scenes.size();
    report["points_per_scene"] = scene_points;
    report["pillars_per_scene"] = scene_pillars;
    report["frames"] = frames;
    report["score_threshold"] = post.post.score_threshold;
    std::string device;
    struct Mode {
      const char* name;
      Precision precision;
      BackboneMode backbone;
      bool graph;
      PillarizerMode pillarizer;
      bool speculative;  // CudaNetworkOptions::speculative_capacities
      bool split_head = true;  // CudaNetworkOptions::split_head
      bool overlap = false;    // CudaNetworkOptions::overlap_upsamples
      ConvAlgo algo = ConvAlgo::automatic;  // CudaNetworkOptions::conv_algo
      bool pdl = false;                     // CudaNetworkOptions::programmatic_launch
      bool concat_from_indices = true;      // CudaNetworkOptions::concat_sites_from_indices
      bool sites_ahead = true;              // CudaNetworkOptions::sites_ahead
    };
    const auto sparse = BackboneMode::sparse, dense = BackboneMode::dense;
    const auto in_graph = PillarizerMode::in_graph, thrust = PillarizerMode::thrust;
    const Mode modes[] = {{"sparse graph", Precision::fp16, sparse, true, in_graph, true},
                          {"sparse graph, whole head", Precision::fp16, sparse, true, in_graph, true, false},
                          {"sparse graph, overlapped upsamples", Precision::fp16, sparse, true, in_graph, true, true, true},
                          {"sparse graph, tiled convs", Precision::fp16, sparse, true, in_graph, true, true, false,
                           ConvAlgo::tiled},
                          {"sparse graph, PDL", Precision::fp16, sparse, true, in_graph, true, true, false,
                           ConvAlgo::automatic, true},
                          {"sparse graph, marked concat sites", Precision::fp16, sparse, true, in_graph, true, true,
                           false, ConvAlgo::automatic, false, false},
                          {"sparse graph, site passes in line", Precision::fp16, sparse, true, in_graph, true, true,
                           false, ConvAlgo::automatic, false, true, false},
                          {"sparse graph, bound capacities", Precision::fp16, sparse, true, in_graph, false},
                          {"sparse graph, thrust pillarizer", Precision::fp16, sparse, true, thrust, true},
                          {"sparse eager", Precision::fp16, sparse, false, in_graph, true},
                          {"sparse eager, marked concat sites", Precision::fp16, sparse, false, in_graph, true, true,
                           false, ConvAlgo::automatic, false, false},
                          {"dense graph", Precision::fp16, dense, true, in_graph, true},
                          {"sparse graph", Precision::fp32, sparse, true, in_graph, true},
                          {"sparse graph, whole head", Precision::fp32, sparse, true, in_graph, true, false},
                          {"sparse graph, overlapped upsamples", Precision::fp32, sparse, true, in_graph, true, true, true},
                          {"sparse graph, PDL", Precision::fp32, sparse, true, in_graph, true, true, false,
                           ConvAlgo::automatic, true},
                          {"sparse graph, marked concat sites", Precision::fp32, sparse, true, in_graph, true, true,
                           false, ConvAlgo::automatic, false, false},
                          {"sparse graph, site passes in line", Precision::fp32, sparse, true, in_graph, true, true,
                           false, ConvAlgo::automatic, false, true, false},
                          {"sparse graph, bound capacities", Precision::fp32, sparse, true, in_graph, false},
                          {"sparse eager", Precision::fp32, sparse, false, in_graph, true},
                          {"dense graph", Precision::fp32, dense, true, in_graph, true}};
    const auto key = [](const Mode& m) { return std::string(m.name) + "/" + precision_name(m.precision); };
    for (const std::string& want : only) {
      bool known = false;
      for (const Mode& m : modes) known |= want == key(m);
      if (!known) usage("--mode " + want + " is not a mode of this benchmark (NAME/PREC, e.g. 'sparse eager/fp16')");
    }
    std::vector<std::string> rows;
    for (const Mode& m : modes) {
      if (!only.empty() && std::find(only.begin(), only.end(), key(m)) == only.end()) continue;
      CudaNetworkOptions o;
      o.precision = m.precision;
      o.backbone = m.backbone;
      o.graph = m.graph;
      o.pillarizer = m.pillarizer;
      o.speculative_capacities = m.speculative;
      o.split_head = m.split_head;
      o.overlap_upsamples = m.overlap;
      o.conv_algo = m.algo;
      o.programmatic_launch = m.pdl;
      o.concat_sites_from_indices = m.concat_from_indices;
      o.sites_ahead = m.sites_ahead;
      CudaNetwork gpu(cpu.layers(), cpu.config().pillars, o);
      device = gpu.device_name();
      HeadOutput head;
      PillarStats ps;
      std::vector<double> up, pil, net, down, pp, wall;
      std::vector<int64_t> pillars, sites, cands, dets;
      // Every frame once before timing (at least 10): buffers sized by the largest frame, so the
      // timed frames allocate nothing (a LAS file's frames differ in size).
      const int warmup = std::max<int>(10, int(scenes.size()));
      int64_t allocations_warm = 0, captures_warm = 0, regrows_warm = 0;
      for (int f = 0; f < warmup + frames; ++f) {
        if (f == warmup) {
          // The timed frames are one NVTX range "timed" (ncu --nvtx --nvtx-include "timed/"
          // profiles them alone: not the warm-up, not the constructor's sizing pass).
          nvtxRangePushA("timed");
          allocations_warm = cuda_allocation_count();
          captures_warm = gpu.graph_captures();
          regrows_warm = gpu.capacity_regrows();
        }
        const auto& pts = scenes[size_t(f) % scenes.size()];
        CudaFrameTimes t;
        const auto t0 = std::chrono::steady_clock::now();
        gpu.detect(pts.data(), int64_t(pts.size()), post.post.score_threshold, head, ps, &t);
        const auto t1 = std::chrono::steady_clock::now();
        const auto d = postprocess(post, head.sites, head.cls, head.box, head.dir);
        const auto t2 = std::chrono::steady_clock::now();
        if (f < warmup) continue;
        up.push_back(t.upload_ms);
        pil.push_back(t.pillarize_ms);
        net.push_back(t.network_ms);
        down.push_back(t.download_ms);
        pp.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
        wall.push_back(std::chrono::duration<double, std::milli>(t2 - t0).count());
        pillars.push_back(ps.pillars);
        sites.push_back(gpu.last_head_sites());
        cands.push_back(gpu.last_candidates());
        dets.push_back(int64_t(d.size()));
      }
      nvtxRangePop();
      const int64_t steady_allocations = cuda_allocation_count() - allocations_warm;
      const int64_t captures = gpu.graph_captures() - captures_warm, regrows = gpu.capacity_regrows() - regrows_warm;
      const Stats su = stats_of(up), sp = stats_of(pil), sn = stats_of(net), sd = stats_of(down), sq = stats_of(pp),
                  sw = stats_of(wall);
      char row[512];
      std::snprintf(row, sizeof row,
                    "| %-34s | %s | %7.3f | %7.3f | %7.3f (%7.3f) | %7.3f | %7.3f | %8.3f (%8.3f) | %6lld | %6lld | "
                    "%8lld | %4lld | %lld | %lld (%lld) | %lld (%lld) | %lld |",
                    m.name, precision_name(m.precision), su.median, sp.median, sn.median, sn.min, sd.median, sq.median,
                    sw.median, sw.p90, (long long)median_of(pillars), (long long)median_of(sites),
                    (long long)median_of(cands), (long long)median_of(dets), (long long)steady_allocations,
                    (long long)captures, (long long)gpu.graph_captures(), (long long)regrows,
                    (long long)gpu.capacity_regrows(), (long long)gpu.graph_nodes());
      rows.push_back(row);
      std::fprintf(stderr, "%s\n", row);
      nlohmann::json r;
      r["mode"] = m.name;
      r["precision"] = precision_name(m.precision);
      r["graph_captures"] = gpu.graph_captures();
      r["graph_captures_timed"] = captures;
      r["capacity_regrows"] = gpu.capacity_regrows();
      r["capacity_regrows_timed"] = regrows;
      r["graph_nodes"] = gpu.graph_nodes();
      r["speculative_capacities"] = m.speculative;
      r["split_head"] = m.split_head;
      r["overlap_upsamples"] = m.overlap;
      r["programmatic_launch"] = m.pdl;
      r["concat_sites_from_indices"] = m.concat_from_indices;
      r["sites_ahead"] = m.sites_ahead;
      r["site_capacities"] = gpu.site_capacities();
      r["pillarizer"] = m.pillarizer == PillarizerMode::in_graph ? "in_graph" : "thrust";
      const auto put = [&](const char* k, const Stats& s) {
        r[k] = {{"median_ms", s.median}, {"mean_ms", s.mean}, {"p90_ms", s.p90}, {"min_ms", s.min}};
      };
      put("upload", su);
      put("pillarize", sp);
      put("network", sn);
      put("download", sd);
      put("postprocess_cpu", sq);
      put("frame_wall", sw);
      r["pillars_median"] = median_of(pillars);
      r["head_sites_median"] = median_of(sites);
      r["candidates_median"] = median_of(cands);
      r["detections_median"] = median_of(dets);
      r["network_ms_per_frame"] = net;
      r["steady_state_allocations"] = steady_allocations;
      report["runs"].push_back(r);
    }
    report["device"] = device;
    if (las.empty())
      std::printf("bench_detector_cuda: %s, %s, %d frames of %d points (%zu scenes in turn), score threshold %g\n",
                  device.c_str(), file.name().c_str(), frames, points, scenes.size(), post.post.score_threshold);
    else
      std::printf("bench_detector_cuda: %s, %s, %d frames of %s (its %zu frames with points in turn), score "
                  "threshold %g\n",
                  device.c_str(), file.name().c_str(), frames, las.c_str(), scenes.size(), post.post.score_threshold);
    std::printf("pillars per frame:");
    for (int64_t p : scene_pillars) std::printf(" %lld", (long long)p);
    std::printf("\n");
    std::printf("median ms per frame (network: median (min)); upload .. network by CUDA events, download, post and "
                "frame by wall "
                "clock; frame = detect() + post-processing; pillars .. dets: medians over the timed frames; "
                "allocs, captures, regrows: during the timed frames (in all); graph nodes: of the graph captured last\n");
    std::printf("| mode | prec | upload | pillarize | network | download | post (CPU) | frame (p90) | pillars | "
                "head sites | candidates | dets | allocs | captures | regrows | graph nodes |\n"
                "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for (const auto& r : rows) std::printf("%s\n", r.c_str());
    if (!json_out.empty()) std::ofstream(json_out) << report.dump(2) << "\n";
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_detector_cuda: %s\n", e.what());
    return 1;
  }
  return 0;
}
