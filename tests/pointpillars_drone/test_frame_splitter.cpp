// Frame splitter: windows of GPS time, the sensor transform, and time that goes backwards.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "pointpillars_drone/frames/frame_splitter.hpp"

using namespace scatterconv::drone;

namespace {
std::vector<Frame> split(FrameSplitter& s, const std::vector<double>& times) {
  std::vector<Frame> frames;
  const auto take = [&frames](Frame&& f) { frames.push_back(std::move(f)); };
  for (size_t i = 0; i < times.size(); ++i) s.push(double(i), 0, 0, 7, times[i], take);
  s.finish(take);
  return frames;
}
}  // namespace

TEST_CASE("points fall into 100 ms windows from the first point's time", "[frames]") {
  FrameSplitter s(FrameSplitter::Options{});
  // 1000.00 .. 1000.35 s: windows [1000.0, 1000.1), [1000.1, 1000.2), ...
  const auto frames = split(s, {1000.00, 1000.05, 1000.0999, 1000.1001, 1000.15, 1000.25, 1000.35});
  REQUIRE(frames.size() == 4);
  REQUIRE(frames[0].points.size() == 3);
  REQUIRE(frames[1].points.size() == 2);
  REQUIRE(frames[2].points.size() == 1);
  REQUIRE(frames[3].points.size() == 1);
  REQUIRE(frames[3].index == 3);
  REQUIRE(frames[1].start_time == Approx(1000.1));
  REQUIRE(frames[1].end_time == Approx(1000.2));
  REQUIRE(frames[1].points[0].x == 3.0f);  // the points keep their stream order
  REQUIRE(frames[0].points[2].intensity == 7.0f);
  REQUIRE(s.stats().backward_steps == 0);
  REQUIRE(s.stats().frames == 4);
}

TEST_CASE("a gap in time skips window indices, or emits empty frames on request", "[frames]") {
  FrameSplitter a(FrameSplitter::Options{});
  const auto f = split(a, {5.0, 5.01, 5.52});
  REQUIRE(f.size() == 2);
  REQUIRE(f[1].index == 5);
  FrameSplitter::Options o;
  o.emit_empty = true;
  o.window_s = 0.2;
  FrameSplitter b(o);
  const auto g = split(b, {5.0, 5.01, 5.52});
  REQUIRE(g.size() == 3);
  REQUIRE(g[1].points.empty());
  REQUIRE(g[2].index == 2);
  // A gap after a window other than 0: every index once, in order (windows 0, 1, 4 get points).
  FrameSplitter c(o);
  const auto h = split(c, {5.0, 5.25, 5.9});
  REQUIRE(h.size() == 5);
  for (std::size_t i = 0; i < h.size(); ++i) REQUIRE(h[i].index == int64_t(i));
  REQUIRE(h[1].points.size() == 1);
  REQUIRE(h[2].points.empty());
  REQUIRE(h[3].points.empty());
  REQUIRE(h[4].points.size() == 1);
}

TEST_CASE("time going backwards is counted and kept in order, or is an error", "[frames]") {
  FrameSplitter s(FrameSplitter::Options{});
  const auto frames = split(s, {10.00, 10.05, 10.12, 10.11, 10.08, 10.21});
  REQUIRE(frames.size() == 3);
  REQUIRE(frames[1].points.size() == 3);   // 10.12, 10.11 and the late 10.08
  REQUIRE(frames[1].late_points == 1);
  REQUIRE(frames[1].points[2].time == 10.08);
  REQUIRE(s.stats().backward_steps == 2);
  REQUIRE(s.stats().late_points == 1);
  REQUIRE(s.stats().first_backward_point == 3);
  REQUIRE(s.stats().largest_backward_step == Approx(0.03));

  FrameSplitter::Options o;
  o.late = FrameSplitter::LatePoints::error;
  FrameSplitter strict(o);
  REQUIRE_THROWS_WITH(split(strict, {10.00, 10.12, 10.08}),
                      Catch::Matchers::Contains("point 2 at GPS time 10.08") &&
                          Catch::Matchers::Contains("time went backwards"));
}

TEST_CASE("the sensor transform moves points into the detector frame", "[frames]") {
  // Sensor pitched down 30 degrees (a rotation about y whose first column, the sensor's x axis
  // in the detector frame, is (cos a, 0, -sin a)), mounted 0.2 m above the body origin.
  const double a = 30.0 * M_PI / 180.0;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m(0, 0) = std::cos(a);
  m(0, 2) = std::sin(a);
  m(2, 0) = -std::sin(a);
  m(2, 2) = std::cos(a);
  m(2, 3) = 0.2;
  FrameSplitter::Options o;
  o.sensor_to_detector = RigidTransform(m);
  FrameSplitter s(o);
  std::vector<Frame> frames;
  s.push(10.0, 0.0, 0.0, 1, 0.0, [&](Frame&& f) { frames.push_back(std::move(f)); });
  s.finish([&](Frame&& f) { frames.push_back(std::move(f)); });
  REQUIRE(frames.size() == 1);
  const auto& p = frames[0].points[0];
  // A point 10 m along the sensor's axis lands 10 m away, below the horizon by 30 degrees.
  REQUIRE(p.x == Approx(10 * std::cos(a)).epsilon(1e-6));
  REQUIRE(p.z == Approx(0.2 - 10 * std::sin(a)).epsilon(1e-6));
  REQUIRE(std::hypot(p.x, p.z - 0.2) == Approx(10.0).epsilon(1e-6));
}

TEST_CASE("bad options and points are rejected", "[frames]") {
  FrameSplitter::Options o;
  o.window_s = 0;
  REQUIRE_THROWS_AS(FrameSplitter(o), std::invalid_argument);
  Eigen::Matrix4d scaled = Eigen::Matrix4d::Identity() * 2.0;
  scaled(3, 3) = 1;
  REQUIRE_THROWS_WITH(RigidTransform(scaled), Catch::Matchers::Contains("not rigid"));
  Eigen::Matrix4d mirrored = Eigen::Matrix4d::Identity();
  mirrored(1, 1) = -1;
  REQUIRE_THROWS_WITH(RigidTransform(mirrored), Catch::Matchers::Contains("determinant -1"));
  FrameSplitter s(FrameSplitter::Options{});
  REQUIRE_THROWS_WITH(s.push(NAN, 0, 0, 0, 1.0, [](Frame&&) {}), Catch::Matchers::Contains("point 0 has a non-finite"));
}
