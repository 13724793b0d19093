// The whole detector per 100 ms frame, by stage, on the CPU: pillarization, the sparse backbone
// + head (the detector's own path), the same network run densely (im2col / col2im on the
// densified pillar map, the same folded weights), and post-processing.
//
//   bench_detector                                  the bundled weights on the frames of
//                                                   data/demo/demo_lock_inspection.las
//   DETECTOR_LAS=FILE.las bench_detector            the 100 ms frames of another LAS file
//   DETECTOR_LAS=synthetic DETECTOR_WEIGHTS=W bench_detector
//                                                   one frame of 24,000 returns of the synthetic
//                                                   ray-cast scene (examples/common/synthetic_sites.hpp)
//
// DETECTOR_WEIGHTS defaults to models/ppdrone_drone.safetensors. With a LAS file, BM_Frame cycles
// through its frames with points (iteration i runs frame i mod n) and BM_DenseNetwork runs the
// dense network on the frame with the most pillars. Random weights (ppdrone.export --random) let
// many anchors pass the score threshold, so their post-processing time is an upper bound.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <random>

#include "../../common/synthetic_sites.hpp"
#include "pointpillars_drone/detector/detector.hpp"
#include "pointpillars_drone/frames/las_frames.hpp"

using namespace scatterconv;
using namespace scatterconv::drone;

namespace {

#ifndef SCATTERCONV_DRONE_DEMO_LAS
#define SCATTERCONV_DRONE_DEMO_LAS "data/demo/demo_lock_inspection.las"
#endif
#ifndef SCATTERCONV_DRONE_DEFAULT_WEIGHTS
#define SCATTERCONV_DRONE_DEFAULT_WEIGHTS "models/ppdrone_drone.safetensors"
#endif

// The frames the benchmark runs: the LAS file's 100 ms windows with points, or one synthetic frame.
const std::vector<std::vector<DetectorPoint>>& frames() {
  static const std::vector<std::vector<DetectorPoint>> all = [] {
    std::vector<std::vector<DetectorPoint>> f;
    const char* env = std::getenv("DETECTOR_LAS");
    const std::string las = env ? env : SCATTERCONV_DRONE_DEMO_LAS;
    if (las == "synthetic") {
      std::mt19937_64 rng(3);
      std::vector<DetectorPoint> p;
      double x, y, z;
      while (p.size() < 24000)
        if (examples::synthetic_return(rng, x, y, z)) p.push_back({float(x), float(y), float(z), float(rng() % 256), 0.0});
      f.push_back(std::move(p));
    } else {
      try {
        f = las_frames_with_points(las);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "bench_detector: %s\n", e.what());
        std::exit(2);
      }
      if (f.empty()) {
        std::fprintf(stderr, "bench_detector: %s has no points\n", las.c_str());
        std::exit(2);
      }
    }
    std::fprintf(stderr, "bench_detector: %zu frame(s) from %s\n", f.size(), las.c_str());
    return f;
  }();
  return all;
}

Detector* detector() {
  static Detector* d = [] {
    const char* env = std::getenv("DETECTOR_WEIGHTS");
    const std::string path = env ? env : SCATTERCONV_DRONE_DEFAULT_WEIGHTS;
    try {
      return new Detector(path);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "bench_detector: %s\n", e.what());
      std::exit(2);
    }
  }();
  return d;
}

// The network's layers, densely: what a dense PointPillars backbone computes on the same
// weights (inactive pillars are zero; bias and ReLU everywhere).
DenseTensor<float> dense_network(const NetworkLayers& net, const DenseTensor<float>& pillars) {
  DenseTensor<float> x = pillars;
  std::vector<DenseTensor<float>> ups;
  for (size_t b = 0; b < net.blocks.size(); ++b) {
    for (const auto& l : net.blocks[b])
      x = dense::conv2d_im2col(x, l.weight.data(), l.bias.data(), l.out_channels, l.params, l.relu);
    const auto& u = net.upsamples[b];
    ups.push_back(dense::conv_transpose2d_col2im(x, u.weight.data(), u.bias.data(), u.out_channels, u.params, u.relu));
  }
  int channels = 0;
  for (const auto& u : ups) channels += u.channels;
  DenseTensor<float> cat(1, ups[0].height, ups[0].width, channels);
  for (int64_t p = 0; p < cat.pixels(); ++p) {
    int off = 0;
    for (const auto& u : ups) {
      std::copy_n(u.data.data() + p * u.channels, u.channels, cat.data.data() + p * channels + off);
      off += u.channels;
    }
  }
  const auto& h = net.head;
  return dense::conv2d_im2col(cat, h.weight.data(), h.bias.data(), h.out_channels, h.params, false);
}

void BM_Frame(benchmark::State& st) {
  auto* d = detector();
  StageTimes t, sum;
  size_t dets = 0, pillars = 0, sites = 0, i = 0;
  const auto& f = frames();
  for (auto _ : st) {
    dets += d->detect(f[i++ % f.size()], &t).size();
    pillars += size_t(d->last_pillars().num_pillars());
    sites += size_t(d->last_head().num_sites());
    sum.pillarize_ms += t.pillarize_ms;
    sum.network_ms += t.network_ms;
    sum.postprocess_ms += t.postprocess_ms;
  }
  const double n = double(st.iterations());
  st.counters["pillarize_ms"] = sum.pillarize_ms / n;
  st.counters["network_ms"] = sum.network_ms / n;
  st.counters["post_ms"] = sum.postprocess_ms / n;
  st.counters["pillars"] = double(pillars) / n;  // means over the iterations' frames
  st.counters["head_sites"] = double(sites) / n;
  st.counters["detections"] = double(dets) / n;
  st.counters["frames"] = double(f.size());
}

void BM_DenseNetwork(benchmark::State& st) {
  auto* d = detector();
  const auto& f = frames();
  size_t busiest = 0;  // the frame with the most pillars
  int64_t most = -1;
  for (size_t k = 0; k < f.size(); ++k) {
    d->detect(f[k]);
    if (d->last_pillars().num_pillars() > most) most = d->last_pillars().num_pillars(), busiest = k;
  }
  d->detect(f[busiest]);
  st.counters["pillars"] = double(most);
  // The PFN output at the pillars, densified: the dense network's input.
  const auto& layers = d->layers();
  std::vector<float> pfn;
  d->network().pfn(d->last_pillars(), pfn);
  DenseTensor<float> grid(1, layers.input_height, layers.input_width, layers.pfn.out_channels);
  const auto& pc = d->last_pillars().coords;
  for (int64_t q = 0; q < d->last_pillars().num_pillars(); ++q)
    std::copy_n(pfn.data() + q * grid.channels, grid.channels, grid.at(0, pc[size_t(2 * q)], pc[size_t(2 * q + 1)]));
  for (auto _ : st) {
    auto out = dense_network(layers, grid);
    benchmark::DoNotOptimize(out.data.data());
  }
}

}  // namespace

BENCHMARK(BM_Frame)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_DenseNetwork)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
