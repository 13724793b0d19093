// Pillarization of one Avia-like 100 ms frame (24,000 returns from synthetic_return, the
// ray-cast scene of the CPU benchmarks), single-threaded.
#include <benchmark/benchmark.h>

#include <random>

#include "../../common/synthetic_sites.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"

using namespace scatterconv::drone;

static void BM_Pillarize24k(benchmark::State& st) {
  std::mt19937_64 rng(3);
  std::vector<DetectorPoint> pts;
  double x, y, z;
  while (pts.size() < 24000)
    if (scatterconv::examples::synthetic_return(rng, x, y, z))
      pts.push_back({float(x), float(y), float(z), float(rng() % 256), 0.0});
  Pillarizer pz{PillarConfig{}};
  Pillars out;
  for (auto _ : st) {
    pz.run(pts.data(), int64_t(pts.size()), out);
    benchmark::DoNotOptimize(out.features.data());
  }
  st.counters["points"] = double(pts.size());
  st.counters["pillars"] = double(out.num_pillars());
  st.counters["points/s"] = benchmark::Counter(double(pts.size()), benchmark::Counter::kIsIterationInvariantRate);
  st.SetLabel(out.stats.lost_points() ? "LOST POINTS" : "no point lost");
}
BENCHMARK(BM_Pillarize24k)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
