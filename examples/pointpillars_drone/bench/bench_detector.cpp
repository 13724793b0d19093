// The whole detector per Avia-like 100 ms frame (24,000 returns of the synthetic ray-cast scene
// of examples/common/synthetic_sites.hpp), by stage, on the CPU: pillarization, the sparse
// backbone + head (the detector's own path), the same network run densely (im2col / col2im on
// the densified pillar map, the same folded weights), and post-processing.
//
//   python3 -m ppdrone.export --random --seed 1 --out /tmp/random.safetensors   (cwd: train/)
//   DETECTOR_WEIGHTS=/tmp/random.safetensors bench_detector
//
// Random weights: the decoded boxes mean nothing, and with random weights many anchors pass the
// score threshold, so the post-processing time is an upper bound of a trained model's.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <random>

#include "../../common/synthetic_sites.hpp"
#include "pointpillars_drone/detector/detector.hpp"

using namespace scatterconv;
using namespace scatterconv::drone;

namespace {

const std::vector<DetectorPoint>& frame() {
  static const std::vector<DetectorPoint> pts = [] {
    std::mt19937_64 rng(3);
    std::vector<DetectorPoint> p;
    double x, y, z;
    while (p.size() < 24000)
      if (examples::synthetic_return(rng, x, y, z)) p.push_back({float(x), float(y), float(z), float(rng() % 256), 0.0});
    return p;
  }();
  return pts;
}

Detector* detector() {
  static Detector* d = [] {
    const char* path = std::getenv("DETECTOR_WEIGHTS");
    if (!path) {
      std::fprintf(stderr, "bench_detector: set DETECTOR_WEIGHTS to a safetensors file (see the file's header)\n");
      std::exit(2);
    }
    return new Detector(path);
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
  size_t dets = 0;
  for (auto _ : st) {
    dets = d->detect(frame(), &t).size();
    sum.pillarize_ms += t.pillarize_ms;
    sum.network_ms += t.network_ms;
    sum.postprocess_ms += t.postprocess_ms;
  }
  const double n = double(st.iterations());
  st.counters["pillarize_ms"] = sum.pillarize_ms / n;
  st.counters["network_ms"] = sum.network_ms / n;
  st.counters["post_ms"] = sum.postprocess_ms / n;
  st.counters["pillars"] = double(d->last_pillars().num_pillars());
  st.counters["head_sites"] = double(d->last_head().num_sites());
  st.counters["detections"] = double(dets);
}

void BM_DenseNetwork(benchmark::State& st) {
  auto* d = detector();
  d->detect(frame());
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
