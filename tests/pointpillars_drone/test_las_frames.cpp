// LAS files cut into frames, on the shared files (upstream facts in ../shared/data/SOURCES.md).
#include <catch2/catch.hpp>

#include "pointpillars_drone/frames/las_frames.hpp"

using namespace scatterconv::drone;

TEST_CASE("simple.las cuts into 100 ms frames that hold every point once", "[las_frames]") {
  std::vector<Frame> frames;
  const auto stats = split_las_file(std::string(LAS_TEST_DATA_DIR) + "/simple.las", FrameSplitter::Options{},
                                    [&](Frame&& f) { frames.push_back(std::move(f)); });
  REQUIRE(stats.points == 1065);
  int64_t points = 0, late = 0;
  double t_min = 1e300, t_max = -1e300;
  for (const auto& f : frames) {
    points += int64_t(f.points.size());
    late += f.late_points;
    REQUIRE(!f.points.empty());
    for (const auto& p : f.points) {
      t_min = std::min(t_min, p.time);
      t_max = std::max(t_max, p.time);
      // In-window unless counted late.
      if (p.time >= f.start_time) REQUIRE(p.time < f.end_time + 1e-9);
    }
  }
  REQUIRE(points == 1065);
  REQUIRE(late == stats.late_points);
  REQUIRE(stats.frames == int64_t(frames.size()));
  // GPS time range asserted upstream: 245370.417075 .. 249783.162158, compared there at float
  // precision; the stored doubles (laspy reads the same) are 245370.41706455982 and
  // 249783.16215837188.
  REQUIRE(t_min == Approx(245370.41706455982).margin(1e-9));
  REQUIRE(t_max == Approx(249783.16215837188).margin(1e-9));
  REQUIRE(t_min == Approx(245370.417075).margin(1e-4));
  REQUIRE(t_max == Approx(249783.162158).margin(1e-4));
  // Window 0 starts at the first point of the file.
  REQUIRE(frames.front().index == 0);
}

TEST_CASE("a LAS file without GPS time cannot be framed", "[las_frames]") {
  // 1.2_0.las is point format 0: no GPS time.
  REQUIRE_THROWS_WITH(split_las_file(std::string(LAS_TEST_DATA_DIR) + "/permutations/1.2_0.las",
                                     FrameSplitter::Options{}, [](Frame&&) {}),
                      Catch::Matchers::Contains("point format 0 at byte 104 has no GPS time"));
}
