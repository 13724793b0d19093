// The pillarizer against a direct per-point reference written from the rules of docs/weights.md,
// on random frames (printed seed) that overflow every limit.
#include <catch2/catch.hpp>

#include <cstdlib>
#include <iostream>
#include <map>
#include <random>

#include "pillar_test_frames.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"

using namespace scatterconv::drone;

namespace {

uint64_t seed() {
  static const uint64_t s = [] {
    const char* env = std::getenv("SCATTERCONV_TEST_SEED");
    const uint64_t v = env ? std::strtoull(env, nullptr, 10) : std::random_device{}();
    std::cout << "pillarizer test seed: " << v << "  (replay: SCATTERCONV_TEST_SEED=" << v << ")\n";
    return v;
  }();
  return s;
}


struct RefPillar {
  int order;
  std::vector<size_t> kept;
};

void check_against_reference(const PillarConfig& c, const std::vector<DetectorPoint>& pts) {
  Pillarizer pillarizer(c);
  Pillars out;
  out.features.assign(7, -1.0f);  // stale contents must not survive
  pillarizer.run(pts.data(), int64_t(pts.size()), out);

  // Reference: straight from the rules.
  std::map<int64_t, RefPillar> kept;  // key iy * nx + ix
  std::map<int64_t, bool> dropped;
  PillarStats want;
  want.points_in = int64_t(pts.size());
  int admitted = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto& p = pts[i];
    const double fx = std::floor((double(p.x) - c.range[0]) / c.pillar_size[0]);
    const double fy = std::floor((double(p.y) - c.range[1]) / c.pillar_size[1]);
    if (!std::isfinite(fx) || !std::isfinite(fy) || fx < 0 || fx >= c.nx() || fy < 0 || fy >= c.ny() ||
        !(p.z >= c.range[2] && p.z < c.range[5])) {
      ++want.points_out_of_range;
      continue;
    }
    const int64_t key = int64_t(fy) * c.nx() + int64_t(fx);
    if (!kept.count(key) && !dropped.count(key)) {
      if (admitted < c.max_pillars) kept[key] = {admitted++, {}};
      else {
        dropped[key] = true;
        ++want.pillars_over_limit;
      }
    }
    if (dropped.count(key)) {
      ++want.points_in_dropped_pillars;
      continue;
    }
    auto& pil = kept[key];
    if (int(pil.kept.size()) >= c.max_points_per_pillar) {
      ++want.points_over_pillar_limit;
      continue;
    }
    pil.kept.push_back(i);
  }
  REQUIRE(out.stats.points_in == want.points_in);
  REQUIRE(out.stats.points_out_of_range == want.points_out_of_range);
  REQUIRE(out.stats.pillars_over_limit == want.pillars_over_limit);
  REQUIRE(out.stats.points_in_dropped_pillars == want.points_in_dropped_pillars);
  REQUIRE(out.stats.points_over_pillar_limit == want.points_over_pillar_limit);
  REQUIRE(out.stats.pillars == int64_t(kept.size()));
  // Every point is accounted for exactly once.
  REQUIRE(out.stats.points_used + out.stats.points_out_of_range + out.stats.points_in_dropped_pillars +
              out.stats.points_over_pillar_limit == out.stats.points_in);

  REQUIRE(out.num_pillars() == int64_t(kept.size()));
  REQUIRE(out.features.size() == size_t(out.stats.points_used) * kPointFeatures);
  int64_t p = 0;
  for (const auto& [key, pil] : kept) {  // std::map iterates in raster order
    INFO("pillar " << p << " key " << key);
    REQUIRE(out.coords[size_t(2 * p)] == key / c.nx());
    REQUIRE(out.coords[size_t(2 * p + 1)] == key % c.nx());
    REQUIRE(out.offsets[size_t(p + 1)] - out.offsets[size_t(p)] == int32_t(pil.kept.size()));
    double mean[3] = {0, 0, 0};
    for (size_t i : pil.kept) {
      mean[0] += pts[i].x;
      mean[1] += pts[i].y;
      mean[2] += pts[i].z;
    }
    for (double& m : mean) m /= double(pil.kept.size());
    const double cx = c.range[0] + (double(key % c.nx()) + 0.5) * c.pillar_size[0];
    const double cy = c.range[1] + (double(key / c.nx()) + 0.5) * c.pillar_size[1];
    for (size_t k = 0; k < pil.kept.size(); ++k) {
      const auto& q = pts[pil.kept[k]];
      const float* f = out.features.data() + size_t(out.offsets[size_t(p)] + int32_t(k)) * kPointFeatures;
      const double want_f[9] = {q.x, q.y, q.z, c.use_intensity ? q.intensity * c.intensity_scale : 0.0,
                                q.x - mean[0], q.y - mean[1], q.z - mean[2], q.x - cx, q.y - cy};
      for (int j = 0; j < 9; ++j) REQUIRE(f[j] == Approx(want_f[j]).margin(1e-5));
    }
    ++p;
  }
}

}  // namespace

TEST_CASE("pillarization matches the per-point reference, limits counted", "[pillars]") {
  std::mt19937_64 rng(seed());
  for (int trial = 0; trial < 12; ++trial) {
    PillarConfig c;
    c.range = {0, -10.24, -3, 20.48, 10.24, 3};
    c.max_points_per_pillar = 1 + int(rng() % 40);
    c.max_pillars = 50 + int(rng() % 2000);
    c.use_intensity = trial % 3 != 0;
    c.intensity_scale = 1.0 / 255;
    INFO("trial " << trial << " seed " << seed() << " max points " << c.max_points_per_pillar << " max pillars "
                  << c.max_pillars);
    check_against_reference(c, testing::clumped_frame(rng, c, 200 + int(rng() % 20000)));
  }
}

TEST_CASE("an empty frame gives no pillars and the output is reused cleanly", "[pillars]") {
  Pillarizer pz{PillarConfig{}};
  Pillars out;
  std::mt19937_64 rng(seed() + 1);
  const auto pts = testing::clumped_frame(rng, PillarConfig{}, 5000);
  pz.run(pts.data(), int64_t(pts.size()), out);
  REQUIRE(out.num_pillars() > 0);
  pz.run(nullptr, 0, out);
  REQUIRE(out.num_pillars() == 0);
  REQUIRE(out.offsets == std::vector<int32_t>{0});
  REQUIRE(out.features.empty());
  // The grid state was reset: the same frame again gives the same pillars.
  Pillars again, first;
  pz.run(pts.data(), int64_t(pts.size()), first);
  pz.run(pts.data(), int64_t(pts.size()), again);
  REQUIRE(first.coords == again.coords);
  REQUIRE(first.features == again.features);
}

TEST_CASE("limits can be an error, and bad configs are rejected", "[pillars]") {
  PillarConfig c;
  c.max_points_per_pillar = 2;
  Pillarizer strict(c, Pillarizer::Limits::error);
  const std::vector<DetectorPoint> pts(3, DetectorPoint{1.0f, 0.0f, 0.0f, 0.0f, 0.0});
  REQUIRE_THROWS_WITH(strict.run(pts.data(), 3, *std::make_unique<Pillars>()),
                      Catch::Matchers::Contains("1 points beyond max_points_per_pillar 2"));
  Pillars ok;
  strict.run(pts.data(), 2, ok);  // and the pillarizer stays usable after the error
  REQUIRE(ok.num_pillars() == 1);
  PillarConfig bad;
  bad.pillar_size = {0.15, 0.16};  // 80.64 / 0.15 is not whole
  REQUIRE_THROWS_WITH(Pillarizer(bad), Catch::Matchers::Contains("not a whole number of pillars"));
  bad = PillarConfig{};
  bad.max_pillars = 0;
  REQUIRE_THROWS_AS(Pillarizer(bad), std::invalid_argument);
}
