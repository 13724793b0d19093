// Parity of the C++ pillarizer, PFN and network with the PyTorch reference (float64):
// the fixture written by `python3 -m ppdrone.parity_dump --tiny --frames 3 --seed 7` into
// PARITY_DIR (the CTest fixture step network_parity_fixture). Tolerance (docs/weights.md):
// |cpp - ref| <= 1e-4 max(|ref|, 1); pillar coords, counts, stats and head sites exactly.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "pointpillars_drone/network/network.hpp"

using namespace scatterconv::drone;

namespace {

std::string parity_dir() {
  if (const char* env = std::getenv("NETWORK_PARITY_DIR")) return env;
  return PARITY_DIR;
}

// max over i of |a - b| / max(|b|, 1); fails the test when above tol.
double max_relative_error(const std::string& what, const std::vector<float>& cpp, const std::vector<float>& ref,
                          double tol = 1e-4) {
  REQUIRE(cpp.size() == ref.size());
  double worst = 0;
  size_t at = 0;
  for (size_t i = 0; i < ref.size(); ++i) {
    const double e = std::abs(double(cpp[i]) - double(ref[i])) / std::max(std::abs(double(ref[i])), 1.0);
    if (!(e <= worst)) {
      worst = e;
      at = i;
    }
  }
  INFO(what << ": worst at " << at << " cpp " << (cpp.empty() ? 0.f : cpp[at]) << " ref "
            << (ref.empty() ? 0.f : ref[at]));
  CHECK(worst <= tol);
  return worst;
}

}  // namespace

TEST_CASE("network parity with the PyTorch reference", "[parity]") {
  const std::string dir = parity_dir();
  const auto model = SafetensorsFile::load(dir + "/model.safetensors");
  SafetensorsFile::Options ref_opts;
  ref_opts.allowed_dtypes = {"F32", "I32", "I64"};
  const auto ref = SafetensorsFile::load(dir + "/reference.safetensors", ref_opts);
  Network net(model);
  const NetworkConfig& cfg = net.config();
  Pillarizer pillarizer(cfg.pillars);
  Pillars pillars;
  HeadOutput out;
  std::vector<float> pfn;
  const int frames = std::stoi(ref.metadata_value("frames"));
  REQUIRE(frames >= 1);
  double worst[4] = {0, 0, 0, 0};
  const char* names[4] = {"pfn", "cls", "box", "dir"};
  std::vector<DetectorPoint> points_of_last;
  for (int i = 0; i < frames; ++i) {
    const std::string f = "frame" + std::to_string(i) + ".";
    INFO("frame " << i);
    std::ifstream in(dir + "/frame" + std::to_string(i) + ".bin", std::ios::binary);
    REQUIRE(in);
    in.seekg(0, std::ios::end);
    const auto bytes = size_t(in.tellg());
    in.seekg(0);
    REQUIRE(bytes % 16 == 0);
    std::vector<float> xyzi(bytes / 4);
    in.read(reinterpret_cast<char*>(xyzi.data()), std::streamsize(bytes));
    REQUIRE(xyzi == ref.floats(f + "points"));
    std::vector<DetectorPoint> points(xyzi.size() / 4);
    for (size_t k = 0; k < points.size(); ++k)
      points[k] = {xyzi[4 * k], xyzi[4 * k + 1], xyzi[4 * k + 2], xyzi[4 * k + 3], 0.0};

    points_of_last = points;
    pillarizer.run(points.data(), int64_t(points.size()), pillars);
    const auto coords = ref.integers(f + "pillar_coords");
    const auto counts = ref.integers(f + "pillar_counts");
    const auto stats = ref.integers(f + "pillar_stats");
    REQUIRE(int64_t(coords.size()) == 2 * pillars.num_pillars());
    for (size_t k = 0; k < coords.size(); ++k) REQUIRE(coords[k] == pillars.coords[k]);
    REQUIRE(int64_t(counts.size()) == pillars.num_pillars());
    for (size_t k = 0; k < counts.size(); ++k) REQUIRE(counts[k] == pillars.offsets[k + 1] - pillars.offsets[k]);
    const PillarStats& s = pillars.stats;
    const int64_t mine[7] = {s.points_in, s.points_out_of_range, s.points_over_pillar_limit,
                             s.pillars_over_limit, s.points_in_dropped_pillars, s.points_used, s.pillars};
    REQUIRE(stats.size() == 7);
    for (int k = 0; k < 7; ++k) CHECK(stats[size_t(k)] == mine[k]);

    net.pfn(pillars, pfn);
    worst[0] = std::max(worst[0], max_relative_error(f + "pfn", pfn, ref.floats(f + "pfn")));

    net.run(pillars, out);
    const auto sites = ref.integers(f + "sites");
    REQUIRE(int64_t(sites.size()) == 2 * out.num_sites());
    for (size_t k = 0; k < sites.size(); ++k) REQUIRE(sites[k] == out.sites[k]);
    worst[1] = std::max(worst[1], max_relative_error(f + "cls", out.cls, ref.floats(f + "cls")));
    worst[2] = std::max(worst[2], max_relative_error(f + "box", out.box, ref.floats(f + "box")));
    worst[3] = std::max(worst[3], max_relative_error(f + "dir", out.dir, ref.floats(f + "dir")));
    std::printf("frame %d: %lld points, %lld pillars, %lld head sites (grid %d x %d)\n", i,
                (long long)points.size(), (long long)pillars.num_pillars(), (long long)out.num_sites(), out.height,
                out.width);
  }
  for (int k = 0; k < 4; ++k) std::printf("max relative error %s: %.3g\n", names[k], worst[k]);

  // The buffers are reused across frames: an empty frame, then the last frame again, gives
  // the same bits as its first run.
  const HeadOutput last = out;
  const std::vector<DetectorPoint> last_points = points_of_last;
  pillarizer.run(nullptr, 0, pillars);
  net.run(pillars, out);
  CHECK(out.num_sites() == 0);
  pillarizer.run(last_points.data(), int64_t(last_points.size()), pillars);
  net.run(pillars, out);
  CHECK(out.sites == last.sites);
  CHECK(out.cls == last.cls);
  CHECK(out.box == last.box);
  CHECK(out.dir == last.dir);
}

TEST_CASE("the exporter's F16 file holds the F32 model rounded to half", "[parity]") {
  const std::string dir = parity_dir();
  const auto f32 = SafetensorsFile::load(dir + "/model.safetensors");
  const auto f16 = SafetensorsFile::load(dir + "/model_f16.safetensors");
  CHECK(f16.metadata_value("dtype") == "F16");
  REQUIRE(f16.tensors().size() == f32.tensors().size());
  for (const auto& [name, t] : f32.tensors()) {
    INFO(name);
    const auto& h = f16.tensor(name);
    CHECK(h.dtype == "F16");
    REQUIRE(h.shape == t.shape);
    for (size_t i = 0; i < t.values.size(); ++i) {
      const double a = t.values[i], b = h.values[i];
      // Round to nearest half: within half an ulp (2^-11 relative; 2^-25 absolute for subnormals).
      REQUIRE(std::abs(a - b) <= std::max(std::ldexp(std::abs(a), -11), std::ldexp(1.0, -25)));
    }
  }
  Network net(f16);
  CHECK(net.config().pfn_channels == 16);
}
