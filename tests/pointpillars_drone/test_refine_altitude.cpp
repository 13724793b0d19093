// The altitude refinement (refine_altitude.hpp) against hand-built frames whose answer is known:
// a drone's cluster, the ground below it in the same column, points outside the rotated
// footprint, too few points, and a wall spread over every height.
#include <catch2/catch.hpp>

#include <random>
#include <vector>

#include "pointpillars_drone/detector/refine_altitude.hpp"

using namespace scatterconv::drone;

namespace {
struct P {
  float x, y, z;
};

Detection box_at(float x, float y, float z, float yaw = 0) {
  Detection d;
  d.box = {x, y, z, 1.6f, 1.6f, 1.0f, yaw};
  d.layer = 10;
  return d;
}

AltitudeRefineOptions on() {
  AltitudeRefineOptions o;
  o.enabled = true;
  return o;
}
}  // namespace

TEST_CASE("the box moves to the drone's cluster, not the ground below it", "[refine_altitude]") {
  const unsigned seed = std::random_device{}();
  INFO("seed " << seed);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> xy(-0.3f, 0.3f), dz(-0.05f, 0.05f);
  std::vector<P> pts;
  for (int i = 0; i < 12; ++i) pts.push_back({10 + xy(rng), 2 + xy(rng), 1.8f + dz(rng)});  // the drone
  // The ground in the same column, 4.0-4.2 m below the drone: outside the +-2.5 m search
  // around the network's z (0.6), though it has more points.
  for (int i = 0; i < 40; ++i) pts.push_back({10 + xy(rng), 2 + xy(rng), -2.2f - 0.1f * float(i % 3)});
  for (int i = 0; i < 30; ++i) pts.push_back({13 + xy(rng), 2 + xy(rng), 0.2f});  // outside the footprint
  std::vector<Detection> dets{box_at(10, 2, 0.6f)};
  std::vector<float> cluster;
  for (int i = 0; i < 12; ++i) cluster.push_back(pts[size_t(i)].z);
  std::sort(cluster.begin(), cluster.end());
  const float median = 0.5f * (cluster[5] + cluster[6]);
  AnchorConfig anchors;  // 21 layers of 1 m from z = -10.5
  REQUIRE(refine_altitude(dets, pts.data(), pts.size(), anchors, on()) == 1);
  CHECK(dets[0].box.z == Approx(median).margin(1e-6));
  CHECK(dets[0].layer == 12);  // [1.5, 2.5)
  CHECK(dets[0].box.x == 10.0f);  // nothing else changes
  CHECK(dets[0].box.h == 1.0f);
}

TEST_CASE("within the search the densest window wins, even the ground's (documented limit)", "[refine_altitude]") {
  std::vector<P> pts;
  for (int i = 0; i < 12; ++i) pts.push_back({0.1f * float(i % 4), 0, 1.8f});   // a drone
  for (int i = 0; i < 20; ++i) pts.push_back({0.05f * float(i % 5), 0.1f, -0.4f});  // a roof 2.2 m below
  std::vector<Detection> dets{box_at(0, 0, 0.6f)};
  refine_altitude(dets, pts.data(), pts.size(), AnchorConfig{}, on());
  CHECK(dets[0].box.z == Approx(-0.4f));
}

TEST_CASE("the footprint is the rotated box", "[refine_altitude]") {
  // A 3.0 x 0.4 m box at yaw 90 deg covers |dx| <= 0.2, |dy| <= 1.5.
  Detection d;
  d.box = {0, 0, 0, 3.0f, 0.4f, 1.0f, float(kPi / 2)};
  std::vector<P> inside{{0.1f, 1.2f, 1.0f}, {-0.1f, -1.3f, 1.1f}, {0.0f, 0.5f, 1.05f}};
  std::vector<P> outside{{1.2f, 0.1f, -1.0f}, {1.3f, -0.1f, -1.0f}, {0.5f, 0.0f, -1.0f}, {1.0f, 0.0f, -1.02f}};
  std::vector<P> all = inside;
  all.insert(all.end(), outside.begin(), outside.end());
  std::vector<Detection> dets{d};
  refine_altitude(dets, all.data(), all.size(), AnchorConfig{}, on());
  CHECK(dets[0].box.z == Approx(1.05f));  // the inside cluster's median, though outside has more
}

TEST_CASE("too few points or a disabled refinement leave the box alone", "[refine_altitude]") {
  std::vector<P> two{{0, 0, 1.0f}, {0.1f, 0, 1.02f}};
  std::vector<Detection> dets{box_at(0, 0, 0.2f)};
  CHECK(refine_altitude(dets, two.data(), two.size(), AnchorConfig{}, on()) == 0);
  CHECK(dets[0].box.z == 0.2f);
  CHECK(dets[0].layer == 10);
  std::vector<P> five(5, P{0, 0, 1.0f});
  AltitudeRefineOptions off;
  off.enabled = false;
  CHECK(refine_altitude(dets, five.data(), five.size(), AnchorConfig{}, off) == 0);
  CHECK(dets[0].box.z == 0.2f);
  // Points beyond the search distance do not count.
  std::vector<P> far(10, P{0, 0, 3.0f});
  CHECK(refine_altitude(dets, far.data(), far.size(), AnchorConfig{}, on()) == 0);
}

TEST_CASE("among equal windows the one nearest the network's z wins", "[refine_altitude]") {
  // A wall: one point every 0.1 m from z -2 to +2; every 0.5 m window holds 6 points.
  std::vector<P> wall;
  for (int i = 0; i <= 40; ++i) wall.push_back({0, 0, -2.0f + 0.1f * float(i)});
  std::vector<Detection> dets{box_at(0, 0, 0.73f)};
  refine_altitude(dets, wall.data(), wall.size(), AnchorConfig{}, on());
  CHECK(std::abs(dets[0].box.z - 0.73f) <= 0.1f);
}

TEST_CASE("bad refinement options are named", "[refine_altitude]") {
  AltitudeRefineOptions o = on();
  o.window_m = 0;
  std::vector<Detection> dets{box_at(0, 0, 0)};
  std::vector<P> p(3, P{0, 0, 0});
  CHECK_THROWS_WITH(refine_altitude(dets, p.data(), p.size(), AnchorConfig{}, o),
                    Catch::Matchers::Contains("window > 0"));
}
