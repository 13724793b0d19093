// The CUDA pillarizer against the CPU one: the same pillars, counts and features on random
// frames that overflow every limit (printed seed). Skipped (exit 77) without a CUDA device.
#define CATCH_CONFIG_RUNNER
#include <catch2/catch.hpp>

#include <cstdlib>
#include <iostream>
#include <random>

#include "pillar_test_frames.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"
#include "pointpillars_drone/pillars/pillarizer_cuda.cuh"

using namespace scatterconv::drone;

namespace {

uint64_t g_seed = 0;


}  // namespace

TEST_CASE("CUDA pillarizer equals the CPU pillarizer") {
  std::mt19937_64 rng(g_seed);
  for (int trial = 0; trial < 20; ++trial) {
    PillarConfig c;
    if (trial % 2) c.range = {0, -10.24, -3, 20.48, 10.24, 3};
    c.max_points_per_pillar = 1 + int(rng() % 100);
    c.max_pillars = 50 + int(rng() % 12000);
    c.use_intensity = trial % 3 != 0;
    const int n = trial == 0 ? 0 : int(rng() % 60000);
    INFO("trial " << trial << " seed " << g_seed << " points " << n << " max points " << c.max_points_per_pillar
                  << " max pillars " << c.max_pillars);
    const auto pts = testing::clumped_frame(rng, c, n);
    Pillars cpu_out, gpu_out;
    Pillarizer(c).run(pts.data(), int64_t(pts.size()), cpu_out);
    gpu::PillarizerCuda pillarizer_gpu(c);
    gpu_out.features.assign(5, NAN);  // poison
    pillarizer_gpu.run_host(pts.data(), int64_t(pts.size()), gpu_out);
    REQUIRE(gpu_out.stats.points_in == cpu_out.stats.points_in);
    REQUIRE(gpu_out.stats.points_out_of_range == cpu_out.stats.points_out_of_range);
    REQUIRE(gpu_out.stats.pillars_over_limit == cpu_out.stats.pillars_over_limit);
    REQUIRE(gpu_out.stats.points_in_dropped_pillars == cpu_out.stats.points_in_dropped_pillars);
    REQUIRE(gpu_out.stats.points_over_pillar_limit == cpu_out.stats.points_over_pillar_limit);
    REQUIRE(gpu_out.stats.points_used == cpu_out.stats.points_used);
    REQUIRE(gpu_out.coords == cpu_out.coords);
    REQUIRE(gpu_out.offsets == cpu_out.offsets);
    REQUIRE(gpu_out.features.size() == cpu_out.features.size());
    size_t mismatches = 0;
    for (size_t i = 0; i < cpu_out.features.size(); ++i) mismatches += gpu_out.features[i] != cpu_out.features[i];
    REQUIRE(mismatches == 0);  // bit for bit: same double arithmetic, same order
  }
}

int main(int argc, char** argv) {
  int devices = 0;
  if (cudaGetDeviceCount(&devices) != cudaSuccess || devices == 0) {
    std::cout << "SKIPPED: no CUDA device (the CUDA pillarizer tests run on a GPU machine)\n";
    return 77;
  }
  const char* env = std::getenv("SCATTERCONV_TEST_SEED");
  g_seed = env ? std::strtoull(env, nullptr, 10) : std::random_device{}();
  std::cout << "CUDA pillarizer test seed: " << g_seed << "  (replay: SCATTERCONV_TEST_SEED=" << g_seed << ")\n";
  return Catch::Session().run(argc, argv);
}
