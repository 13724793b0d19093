// The altitude refinement (refine_altitude.hpp) against hand-built frames whose answer is known:
// a drone's cluster, the ground or a roof below it in the same column, points outside the
// rotated footprint, too few points, a pole spread over every height, and what happens to a
// detection with no drone-like cluster.
#include <catch2/catch.hpp>

#include <cmath>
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

// The refinement that keeps boxes without a cluster (the default drops them).
AltitudeRefineOptions keep() {
  AltitudeRefineOptions o = on();
  o.drop_unsupported = false;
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

TEST_CASE("a roof filling the footprint is not a drone, though it has more points", "[refine_altitude]") {
  std::vector<P> pts;
  for (int i = 0; i < 12; ++i) pts.push_back({0.1f * float(i % 4), 0, 1.8f});  // a drone, 0.3 m across
  for (int i = 0; i < 64; ++i)  // a roof 2.2 m below, a grid over the whole 1.6 m footprint
    pts.push_back({-0.75f + 0.2f * float(i % 8), -0.75f + 0.2f * float(i / 8), -0.4f});
  std::vector<Detection> dets{box_at(0, 0, 0.6f)};
  REQUIRE(refine_altitude(dets, pts.data(), pts.size(), AnchorConfig{}, on()) == 1);
  CHECK(dets[0].box.z == Approx(1.8f));
  // With the extent test off the densest window wins again: the roof.
  AltitudeRefineOptions any = on();
  any.max_extent_m = 0;
  std::vector<Detection> again{box_at(0, 0, 0.6f)};
  refine_altitude(again, pts.data(), pts.size(), AnchorConfig{}, any);
  CHECK(again[0].box.z == Approx(-0.4f));
}

TEST_CASE("a compact object denser than the drone still wins (documented limit)", "[refine_altitude]") {
  std::vector<P> pts;
  for (int i = 0; i < 12; ++i) pts.push_back({0.1f * float(i % 4), 0, 1.8f});        // a drone
  for (int i = 0; i < 20; ++i) pts.push_back({0.05f * float(i % 5), 0.1f, -0.4f});  // a 0.2 m chimney top
  std::vector<Detection> dets{box_at(0, 0, 0.6f)};
  refine_altitude(dets, pts.data(), pts.size(), AnchorConfig{}, on());
  CHECK(dets[0].box.z == Approx(-0.4f));
}

TEST_CASE("the footprint is the rotated box", "[refine_altitude]") {
  // A 3.0 x 0.4 m box at yaw 90 deg covers |dx| <= 0.2, |dy| <= 1.5.
  Detection d;
  d.box = {0, 0, 0, 3.0f, 0.4f, 1.0f, float(kPi / 2)};
  std::vector<P> inside{{0.1f, 1.2f, 1.0f}, {-0.1f, 1.3f, 1.1f}, {0.0f, 0.9f, 1.05f}};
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
  CHECK(refine_altitude(dets, two.data(), two.size(), AnchorConfig{}, keep()) == 0);
  CHECK(dets[0].box.z == 0.2f);
  CHECK(dets[0].layer == 10);
  std::vector<P> five(5, P{0, 0, 1.0f});
  AltitudeRefineOptions off;
  off.enabled = false;
  CHECK(refine_altitude(dets, five.data(), five.size(), AnchorConfig{}, off) == 0);
  CHECK(dets[0].box.z == 0.2f);
  // Points beyond the search distance do not count.
  std::vector<P> far(10, P{0, 0, 3.0f});
  CHECK(refine_altitude(dets, far.data(), far.size(), AnchorConfig{}, keep()) == 0);
  CHECK(dets.size() == 1);
  // The default drops a box whose footprint holds no cluster; a disabled refinement never does.
  CHECK(refine_altitude(dets, far.data(), far.size(), AnchorConfig{}, on()) == 0);
  CHECK(dets.empty());
}

TEST_CASE("among equal windows the one nearest the network's z wins", "[refine_altitude]") {
  // A pole: one point every 0.1 m from z -2 to +2; every 0.5 m window holds 6 points. The guard
  // test would reject every window of it (below), so it is off here.
  std::vector<P> pole;
  for (int i = 0; i <= 40; ++i) pole.push_back({0, 0, -2.0f + 0.1f * float(i)});
  std::vector<Detection> dets{box_at(0, 0, 0.73f)};
  AltitudeRefineOptions no_guard = on();
  no_guard.guard_ratio = -1;
  refine_altitude(dets, pole.data(), pole.size(), AnchorConfig{}, no_guard);
  CHECK(std::abs(dets[0].box.z - 0.73f) <= 0.1f);
}

TEST_CASE("a pole is not a drone; without a cluster a box stays or is dropped", "[refine_altitude]") {
  std::vector<P> pole;
  for (int i = 0; i <= 40; ++i) pole.push_back({0, 0, -2.0f + 0.1f * float(i)});
  std::vector<Detection> dets{box_at(0, 0, 0.73f), box_at(20, 0, 0.5f)};
  for (int i = 0; i < 5; ++i) pole.push_back({20.0f + 0.05f * float(i), 0, 1.5f});  // a drone by the second box
  CHECK(refine_altitude(dets, pole.data(), pole.size(), AnchorConfig{}, keep()) == 1);
  REQUIRE(dets.size() == 2);
  CHECK(dets[0].box.z == 0.73f);  // the pole: no cluster, the network's z stays
  CHECK(dets[1].box.z == Approx(1.5f));
  AltitudeRefineOptions drop = on();  // the default
  std::vector<Detection> dropped{box_at(0, 0, 0.73f), box_at(20, 0, 0.5f)};
  CHECK(refine_altitude(dropped, pole.data(), pole.size(), AnchorConfig{}, drop) == 1);
  REQUIRE(dropped.size() == 1);  // the pole's box is gone, the drone's kept, in order
  CHECK(dropped[0].box.x == 20.0f);
  CHECK(dropped[0].box.z == Approx(1.5f));
}

TEST_CASE("a thin pole hit in clumps 0.8 m apart: the default 0.5 m shells miss it, 1.0 m ones do not", "[refine_altitude]") {
  // A structure the scan crosses at several heights 0.8 m apart in one frame: each clump alone
  // is compact with nothing within 0.5 m above or below it, so only shells taller than the gap
  // see that the structure continues.
  std::vector<P> pole;
  for (int k = 0; k < 5; ++k)
    for (int i = 0; i < 3; ++i) pole.push_back({0.02f * float(i), 0, -2.0f + 0.8f * float(k) + 0.01f * float(i)});
  AltitudeRefineOptions half = keep();
  REQUIRE(half.guard_m == 0.5);  // the default
  std::vector<Detection> with_half{box_at(0, 0, -0.3f)};
  CHECK(refine_altitude(with_half, pole.data(), pole.size(), AnchorConfig{}, half) == 1);
  CHECK(std::abs(with_half[0].box.z - (-0.4f)) < 0.05f);  // a clump taken for a drone
  AltitudeRefineOptions tall = keep();
  tall.guard_m = 1.0;  // drone-detect --cluster-guard-height 1.0
  std::vector<Detection> with_tall{box_at(0, 0, -0.3f)};
  CHECK(refine_altitude(with_tall, pole.data(), pole.size(), AnchorConfig{}, tall) == 0);
  CHECK(with_tall[0].box.z == -0.3f);  // every clump has another within 1.0 m: no cluster
  // A drone 1.2 m above the pole's top in the same column is still found with 1.0 m shells; one
  // 0.8 m above it would not be (the price of taller shells, why 0.5 m stays the default).
  std::vector<P> both = pole;
  for (int i = 0; i < 6; ++i) both.push_back({0.1f * float(i % 3), 0.05f * float(i / 3), 2.4f});
  std::vector<Detection> drone{box_at(0, 0, 1.9f)};
  CHECK(refine_altitude(drone, both.data(), both.size(), AnchorConfig{}, tall) == 1);
  CHECK(drone[0].box.z == Approx(2.4f));
  std::vector<P> close = pole;
  for (int i = 0; i < 6; ++i) close.push_back({0.1f * float(i % 3), 0.05f * float(i / 3), 2.0f});
  std::vector<Detection> near{box_at(0, 0, 1.9f)};
  CHECK(refine_altitude(near, close.data(), close.size(), AnchorConfig{}, tall) == 0);
  std::vector<Detection> near_half{box_at(0, 0, 1.9f)};
  CHECK(refine_altitude(near_half, close.data(), close.size(), AnchorConfig{}, half) == 1);
  CHECK(near_half[0].box.z == Approx(2.0f));
}

TEST_CASE("the ring test: a roof edge continues past the footprint, a second drone does not count", "[refine_altitude]") {
  std::vector<P> pts;
  // A roof edge at z 1.0: a 0.2 m wide strip of returns along y from -3 to 3 m, through the box.
  for (int i = 0; i <= 60; ++i) pts.push_back({0.05f * float(i % 3), -3.0f + 0.1f * float(i), 1.0f});
  std::vector<Detection> edge{box_at(0, 0, 0.6f)};
  AltitudeRefineOptions ring = keep();
  ring.max_extent_m = 0;  // the strip is 1.6 m long inside the footprint: let only the ring decide
  ring.ring_m = 1.0;
  ring.ring_ratio = 1.0;  // 17 returns inside the footprint, 20 in the ring
  CHECK(refine_altitude(edge, pts.data(), pts.size(), AnchorConfig{}, ring) == 0);
  CHECK(edge[0].box.z == 0.6f);  // rejected: more returns at its height just outside than inside
  AltitudeRefineOptions no_ring = ring;
  no_ring.ring_m = 0;
  std::vector<Detection> again{box_at(0, 0, 0.6f)};
  CHECK(refine_altitude(again, pts.data(), pts.size(), AnchorConfig{}, no_ring) == 1);
  CHECK(again[0].box.z == Approx(1.0f));
  // Two drones 1.2 m apart at the same height, 8 returns each: with ratio 2 both keep their cluster.
  std::vector<P> two;
  for (int i = 0; i < 8; ++i) {
    two.push_back({10.0f + 0.05f * float(i % 4), 0.05f * float(i / 4), 2.0f});
    two.push_back({11.2f + 0.05f * float(i % 4), 0.05f * float(i / 4), 2.0f});
  }
  std::vector<Detection> pair{box_at(10.1f, 0, 1.2f), box_at(11.3f, 0, 1.2f)};
  AltitudeRefineOptions r = on();
  r.ring_m = 1.0;
  CHECK(refine_altitude(pair, two.data(), two.size(), AnchorConfig{}, r) == 2);
  REQUIRE(pair.size() == 2);
  CHECK(pair[0].box.z == Approx(2.0f));
  CHECK(pair[1].box.z == Approx(2.0f));
}

TEST_CASE("the connectivity test: a stripe of a wall continues past the footprint, a drone does not",
          "[refine_altitude]") {
  // A wall's top edge as the scan pattern leaves it: a stripe of returns at z 1.0 along y from
  // 0 to 3 m, 0.1 m apart (x 0 .. 0.1). Inside the 1.6 m footprint centred at the origin only
  // y 0 .. 0.8 of it: compact (0.8 m), nothing above or below. Only its connection to the rest
  // of the stripe, outside the footprint, tells it from a drone.
  std::vector<P> pts;
  for (int i = 0; i <= 30; ++i) pts.push_back({0.05f * float(i % 3), 0.1f * float(i), 1.0f});
  AltitudeRefineOptions plain = keep();
  plain.connect_m = 0;
  std::vector<Detection> a{box_at(0, 0, 0.6f)};
  CHECK(refine_altitude(a, pts.data(), pts.size(), AnchorConfig{}, plain) == 1);
  CHECK(a[0].box.z == Approx(1.0f));  // without the test: taken for a drone
  const AltitudeRefineOptions connected = keep();  // the default: connect_m 0.25
  REQUIRE(connected.connect_m == 0.25);
  std::vector<Detection> b{box_at(0, 0, 0.6f)};
  CHECK(refine_altitude(b, pts.data(), pts.size(), AnchorConfig{}, connected) == 0);
  CHECK(b[0].box.z == 0.6f);  // rejected: the stripe spans 3 m
  std::vector<Detection> dropped{box_at(0, 0, 0.6f)};
  CHECK(refine_altitude(dropped, pts.data(), pts.size(), AnchorConfig{}, on()) == 0);
  CHECK(dropped.empty());
  // A drone in the same column 0.6 m higher (12 returns within 0.15 m), and the stripe denser
  // inside the footprint (18 returns) so that its window is tried first: without the test the
  // stripe wins, with it the drone.
  std::vector<P> both = pts;
  for (int i = 0; i <= 8; ++i) both.push_back({0.1f, 0.1f * float(i), 1.02f});
  for (int i = 0; i < 12; ++i) both.push_back({-0.4f + 0.05f * float(i % 4), -0.5f + 0.05f * float(i / 4), 1.6f});
  std::vector<Detection> c{box_at(0, 0, 0.9f)};
  CHECK(refine_altitude(c, both.data(), both.size(), AnchorConfig{}, plain) == 1);
  CHECK(c[0].box.z == Approx(1.01f).margin(0.011));
  std::vector<Detection> d{box_at(0, 0, 0.9f)};
  CHECK(refine_altitude(d, both.data(), both.size(), AnchorConfig{}, connected) == 1);
  CHECK(d[0].box.z == Approx(1.6f));
  // A drone touching a structure is lost with it (documented: closer than connect_m). A stripe
  // from y 0.3 to 3 m and a drone 0.15 m beside its end at the same height: inside the footprint
  // together they are compact (0.8 m), but connected to the stripe's 2.2 m outside.
  std::vector<P> touching;
  for (int i = 0; i <= 27; ++i) touching.push_back({0.05f * float(i % 3), 0.3f + 0.1f * float(i), 1.0f});
  for (int i = 0; i < 12; ++i) touching.push_back({0.05f * float(i % 4), 0.05f * float(i / 4), 1.0f});
  std::vector<Detection> e{box_at(0, 0, 0.6f)}, f{box_at(0, 0, 0.6f)};
  CHECK(refine_altitude(e, touching.data(), touching.size(), AnchorConfig{}, plain) == 1);
  CHECK(e[0].box.z == Approx(1.0f));
  CHECK(refine_altitude(f, touching.data(), touching.size(), AnchorConfig{}, connected) == 0);
  CHECK(f[0].box.z == 0.6f);
  // Farther than connect_m (0.4 m beside the stripe's end and 0.3 m higher) the drone is its own
  // component: the window over both is rejected, the drone's alone (the later heights) is kept.
  for (size_t i = 28; i < touching.size(); ++i) touching[i].y -= 0.25f, touching[i].z = 1.3f;
  std::vector<Detection> g{box_at(0, -0.3f, 0.6f)};
  CHECK(refine_altitude(g, touching.data(), touching.size(), AnchorConfig{}, connected) == 1);
  CHECK(g[0].box.z == Approx(1.3f));
}

TEST_CASE("bad refinement options are named", "[refine_altitude]") {
  AltitudeRefineOptions o = on();
  o.window_m = 0;
  std::vector<Detection> dets{box_at(0, 0, 0)};
  std::vector<P> p(3, P{0, 0, 0});
  CHECK_THROWS_WITH(refine_altitude(dets, p.data(), p.size(), AnchorConfig{}, o),
                    Catch::Matchers::Contains("window > 0"));
  o = on();
  o.guard_m = -0.1;
  CHECK_THROWS_WITH(refine_altitude(dets, p.data(), p.size(), AnchorConfig{}, o),
                    Catch::Matchers::Contains("guard >= 0"));
  o = on();
  o.ring_ratio = -1;
  CHECK_THROWS_WITH(refine_altitude(dets, p.data(), p.size(), AnchorConfig{}, o),
                    Catch::Matchers::Contains("ring ratio >= 0"));
  o = on();
  o.connect_m = NAN;
  CHECK_THROWS_WITH(refine_altitude(dets, p.data(), p.size(), AnchorConfig{}, o),
                    Catch::Matchers::Contains("finite connect step"));
  o = on();
  o.max_extent_m = NAN;
  CHECK_THROWS_WITH(refine_altitude(dets, p.data(), p.size(), AnchorConfig{}, o),
                    Catch::Matchers::Contains("finite max extent"));
}
