// Unit tests of the drone detector's post-processing: anchors, box coder, rotated IoU, NMS and
// the threshold / ordering rules (docs/postprocess.md).
#include <catch2/catch.hpp>

#include <pointpillars_drone/postprocess/postprocess.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <cstdint>
#include <iostream>
#include <numeric>
#include <random>
#include <vector>

using namespace scatterconv::drone;

namespace {

AnchorConfig tiny_anchor_config() {  // ppdrone tiny_config(): 20.48 m x 20.48 m, 128 pillars, head 64 x 64, 7 layers
  AnchorConfig c;
  c.point_cloud_range = {0.0, -10.24, -3.5, 20.48, 10.24, 3.5};
  c.head_h = 64;
  c.head_w = 64;
  c.num_layers = 7;
  return c;
}

double wrap_angle(double a) { return a - std::floor(a / (2 * kPi) + 0.5) * 2 * kPi; }

Box3dF64 box(double x, double y, double z, double l, double w, double h, double yaw) { return {x, y, z, l, w, h, yaw}; }

std::uint32_t test_seed(std::uint32_t fallback) {
  std::uint32_t s = fallback;
  std::cout << "seed " << s << "\n";
  return s;
}

}  // namespace

TEST_CASE("anchors: layers, counts, yaws and cell centres", "[anchors]") {
  const AnchorConfig c;  // default config
  REQUIRE(c.anchors_per_cell() == 42);
  REQUIRE(c.num_rotations() == 2);
  REQUIRE(c.grid_nx() == 504);
  REQUIRE(c.head_stride() == 2);
  CHECK(c.cell_x() == Approx(0.32).epsilon(1e-12));
  CHECK(c.cell_y() == Approx(0.32).epsilon(1e-12));
  CHECK(c.layer_bottom() == -10.5);
  for (int l = 0; l < 21; ++l) CHECK(c.layer_center(l) == Approx(-10.0 + l).margin(1e-12));
  for (int a = 0; a < 42; ++a) {
    const Box3dF64 b = anchor_at_f64(c, 0, 0, a);
    CHECK(anchor_layer(c, a) == a / 2);
    CHECK(b.z == Approx(-10.0 + a / 2).margin(1e-12));
    CHECK(b.yaw == Approx(a % 2 == 0 ? 0.0 : kPi / 2).margin(1e-15));
    CHECK(b.l == 1.6);
    CHECK(b.w == 1.6);
    CHECK(b.h == 1.0);
  }
  // Grid corners: cell (y, x) centre = (x0 + (x + 0.5) 0.32, y0 + (y + 0.5) 0.32).
  const Box3dF64 c00 = anchor_at_f64(c, 0, 0, 0);
  CHECK(c00.x == Approx(0.16).margin(1e-12));
  CHECK(c00.y == Approx(-40.16).margin(1e-12));
  const Box3dF64 c_last = anchor_at_f64(c, 251, 251, 41);
  CHECK(c_last.x == Approx(80.48).margin(1e-12));
  CHECK(c_last.y == Approx(40.16).margin(1e-12));
  CHECK(c_last.z == Approx(10.0).margin(1e-12));
  const Box3dF64 c_rowcol = anchor_at_f64(c, 0, 251, 0);  // column runs along x, row along y
  CHECK(c_rowcol.x == Approx(80.48).margin(1e-12));
  CHECK(c_rowcol.y == Approx(-40.16).margin(1e-12));
  const Box3d f = anchor_at(c, 251, 0, 1);
  CHECK(f.x == Approx(0.16f));
  CHECK(f.y == Approx(40.16f));
  CHECK(f.yaw == Approx(static_cast<float>(kPi / 2)));

  const AnchorConfig t = tiny_anchor_config();
  REQUIRE(t.anchors_per_cell() == 14);
  for (int l = 0; l < 7; ++l) CHECK(t.layer_center(l) == Approx(-3.0 + l).margin(1e-12));
  const std::vector<Box3d> all = make_anchors(t);
  REQUIRE(all.size() == 64u * 64u * 14u);
  // Element n = (y * W + x) * A + a.
  const std::size_t n = (static_cast<std::size_t>(63) * 64 + 5) * 14 + 13;
  CHECK(all[n].x == Approx(5.5f * 0.32f));
  CHECK(all[n].y == Approx(-10.24f + 63.5f * 0.32f));
  CHECK(all[n].z == Approx(3.0f));
  CHECK(all[n].yaw == Approx(static_cast<float>(kPi / 2)));
}

TEST_CASE("box coder: decode by hand, with the direction rule", "[coder]") {
  const BoxCoderConfig bc;
  const Box3dF64 anc = box(1.0, 2.0, -10.0, 1.6, 1.6, 1.0, 0.0);
  const double diag = std::sqrt(1.6 * 1.6 + 1.6 * 1.6);
  const float t[7] = {0.5f, -0.25f, 0.2f, static_cast<float>(std::log(2.0)), 0.0f, static_cast<float>(std::log(0.5)),
                      0.1f};
  const Box3dF64 d = decode(t, anc);
  CHECK(d.x == Approx(1.0 + 0.5 * diag).epsilon(1e-12));
  CHECK(d.y == Approx(2.0 - 0.25 * diag).epsilon(1e-12));
  CHECK(d.z == Approx(-10.0 + static_cast<double>(0.2f)).epsilon(1e-12));
  CHECK(d.l == Approx(3.2).epsilon(1e-6));
  CHECK(d.w == Approx(1.6).epsilon(1e-12));
  CHECK(d.h == Approx(0.5).epsilon(1e-6));
  CHECK(d.yaw == Approx(static_cast<double>(0.1f)).epsilon(1e-12));

  // yaw_r = 0.1: rot = 0.1 - pi/4 + pi (in [0, pi)); + pi/4 -> 0.1 + pi; bin 1 adds pi -> 0.1 + 2 pi
  // -> wrapped 0.1. Bin 0 gives 0.1 + pi -> wrapped 0.1 - pi.
  const float bin1[2] = {-1.0f, 2.0f}, bin0[2] = {3.0f, 0.5f}, tie[2] = {0.25f, 0.25f};
  CHECK(direction_bin(bin1) == 1);
  CHECK(direction_bin(bin0) == 0);
  CHECK(direction_bin(tie) == 0);
  const double y01 = static_cast<double>(0.1f);
  CHECK(decode_with_direction(t, bin1, anc, bc).yaw == Approx(y01).margin(1e-12));
  CHECK(decode_with_direction(t, bin0, anc, bc).yaw == Approx(y01 - kPi).margin(1e-12));
  CHECK(decode_with_direction(t, tie, anc, bc).yaw == Approx(y01 - kPi).margin(1e-12));
  // yaw_r = 1.0 lies in [pi/4, 5 pi/4): bin 0 keeps it, bin 1 flips it to 1 - pi.
  CHECK(apply_direction(1.0, 0, bc) == Approx(1.0).margin(1e-12));
  CHECK(apply_direction(1.0, 1, bc) == Approx(1.0 - kPi).margin(1e-12));
  // A 90-degree anchor: yaw_r = pi/2 + 3 = 4.5708 -> bin 0: 4.5708 - pi = 1.4292; bin 1: 4.5708 - 2 pi.
  CHECK(apply_direction(kPi / 2 + 3.0, 0, bc) == Approx(kPi / 2 + 3.0 - kPi).margin(1e-12));
  CHECK(apply_direction(kPi / 2 + 3.0, 1, bc) == Approx(kPi / 2 + 3.0 - 2 * kPi).margin(1e-12));
  // The output range is [-pi, pi).
  // -pi - pi/4 -> 3 pi/4 in [0, pi); + pi/4 = pi, wrapped to -pi (bin 0); bin 1: 2 pi -> 0.
  CHECK(apply_direction(-kPi, 0, bc) == Approx(-kPi).margin(1e-12));
  CHECK(apply_direction(-kPi, 1, bc) == Approx(0.0).margin(1e-12));
  CHECK(apply_direction(kPi, 0, bc) == Approx(-kPi).margin(1e-12));
  // Direction targets agree with the rule: target(yaw) decodes yaw back.
  CHECK(direction_target(0.1, bc) == 1);
  CHECK(direction_target(1.0, bc) == 0);
  CHECK(limit_period(7.0, 0.5, 2 * kPi) == Approx(7.0 - 2 * kPi).margin(1e-15));
}

TEST_CASE("box coder: encode / decode round trip on random boxes", "[coder]") {
  const std::uint32_t seed = test_seed(20261213u);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> pos(-40.0, 40.0), size(0.2, 5.0), yaw(-kPi, kPi), dz(-10.0, 10.0);
  const AnchorConfig ac;
  const BoxCoderConfig bc;
  for (int i = 0; i < 2000; ++i) {
    const Box3dF64 anc = anchor_at_f64(ac, static_cast<int>(rng() % 252), static_cast<int>(rng() % 252),
                                       static_cast<int>(rng() % 42));
    const Box3dF64 g = box(pos(rng) + 40.0, pos(rng), dz(rng), size(rng), size(rng), size(rng), yaw(rng));
    const std::array<double, 7> t = encode(g, anc);
    Box3dF64 d = decode(t, anc);
    CHECK(d.x == Approx(g.x).epsilon(1e-12).margin(1e-12));
    CHECK(d.y == Approx(g.y).epsilon(1e-12).margin(1e-12));
    CHECK(d.z == Approx(g.z).epsilon(1e-12).margin(1e-12));
    CHECK(d.l == Approx(g.l).epsilon(1e-12));
    CHECK(d.w == Approx(g.w).epsilon(1e-12));
    CHECK(d.h == Approx(g.h).epsilon(1e-12));
    CHECK(d.yaw == Approx(g.yaw).margin(1e-12));
    // With the direction target's bin the wrapped yaw comes back (mod 2 pi).
    const double y = apply_direction(d.yaw, direction_target(g.yaw, bc), bc);
    CHECK(y >= -kPi);
    CHECK(y < kPi);
    CHECK(std::abs(wrap_angle(y - g.yaw)) < 1e-9);
    // The other bin gives the half-turn.
    const double y_flip = apply_direction(d.yaw, 1 - direction_target(g.yaw, bc), bc);
    CHECK(std::abs(std::abs(wrap_angle(y_flip - g.yaw)) - kPi) < 1e-9);
  }
}

TEST_CASE("rotated BEV IoU: hand cases", "[iou]") {
  const Box3dF64 unit = box(0, 0, 0, 1, 1, 1, 0);
  CHECK(bev_iou(unit, unit) == Approx(1.0).margin(1e-12));
  CHECK(bev_iou(unit, box(3, 0, 0, 1, 1, 1, 0)) == 0.0);                 // disjoint
  CHECK(bev_iou(unit, box(1, 0, 0, 1, 1, 1, 0)) == Approx(0.0).margin(1e-12));  // touching edges
  CHECK(bev_iou(unit, box(0.5, 0, 0, 1, 1, 1, 0)) == Approx(1.0 / 3).margin(1e-12));  // half shift
  CHECK(bev_iou(unit, box(0, 0.5, 0, 1, 1, 1, 0)) == Approx(1.0 / 3).margin(1e-12));
  CHECK(bev_intersection(unit, box(0.5, 0.5, 0, 1, 1, 1, 0)) == Approx(0.25).margin(1e-12));
  // A unit square vs itself rotated 45 degrees: a regular octagon of apothem 1/2,
  // area 8 r^2 tan(pi/8) = 2 (sqrt 2 - 1); IoU = 2 (sqrt 2 - 1) / (2 - 2 (sqrt 2 - 1)) = 1 / sqrt 2.
  const Box3dF64 rot45 = box(0, 0, 0, 1, 1, 1, kPi / 4);
  CHECK(bev_intersection(unit, rot45) == Approx(2 * (std::sqrt(2.0) - 1)).epsilon(1e-12));
  CHECK(bev_iou(unit, rot45) == Approx(1 / std::sqrt(2.0)).epsilon(1e-12));
  // A 4 x 2 rectangle vs itself rotated 90 degrees: a 2 x 2 intersection, IoU 4 / 12.
  const Box3dF64 r42 = box(5, -3, 0, 4, 2, 1, 0.3);
  CHECK(bev_iou(r42, box(5, -3, 0, 4, 2, 1, 0.3 + kPi / 2)) == Approx(1.0 / 3).epsilon(1e-12));
  // ... and a 2 x 4 rectangle rotated 90 degrees is the same rectangle.
  CHECK(bev_iou(r42, box(5, -3, 0, 2, 4, 1, 0.3 + kPi / 2)) == Approx(1.0).epsilon(1e-12));
  // A half turn is the same box.
  CHECK(bev_iou(r42, box(5, -3, 0, 4, 2, 1, 0.3 + kPi)) == Approx(1.0).epsilon(1e-12));
  // One box inside another: IoU = small / big.
  CHECK(bev_iou(box(0, 0, 0, 4, 4, 1, 0), box(0.3, -0.2, 0, 1, 1, 1, 0.7)) == Approx(1.0 / 16).epsilon(1e-12));
  // Degenerate boxes never give NaN.
  CHECK(bev_iou(box(0, 0, 0, 0, 0, 1, 0), box(0, 0, 0, 0, 0, 1, 0)) == 0.0);
  // Float boxes are accepted too.
  const Box3d uf{0, 0, 0, 1, 1, 1, 0}, sf{0.5f, 0, 0, 1, 1, 1, 0};
  CHECK(bev_iou(uf, sf) == Approx(1.0 / 3).margin(1e-12));
}

TEST_CASE("3D IoU: partial z overlap", "[iou]") {
  const Box3dF64 a = box(0, 0, 0, 1, 1, 2, 0);
  CHECK(iou3d(a, a) == Approx(1.0).margin(1e-12));
  CHECK(iou3d(a, box(0, 0, 1, 1, 1, 2, 0)) == Approx(1.0 / 3).margin(1e-12));    // z overlap 1 of 2
  CHECK(iou3d(a, box(0.5, 0, 1, 1, 1, 2, 0)) == Approx(0.5 / 3.5).margin(1e-12));  // 0.5 x 1 / (4 - 0.5)
  CHECK(iou3d(a, box(0, 0, 2, 1, 1, 2, 0)) == Approx(0.0).margin(1e-12));        // stacked, touching
  CHECK(iou3d(a, box(0, 0, 5, 1, 1, 2, 0)) == 0.0);
  // Different heights: [-1, 1] vs [0.5, 1.5] -> overlap 0.5; BEV 45-degree octagon.
  const double oct = 2 * (std::sqrt(2.0) - 1);
  const double inter = oct * 0.5;
  CHECK(iou3d(a, box(0, 0, 1.0, 1, 1, 1, kPi / 4)) == Approx(inter / (2 + 1 - inter)).epsilon(1e-12));
}

TEST_CASE("IoU: symmetric and in [0, 1] on random boxes", "[iou]") {
  const std::uint32_t seed = test_seed(4242u);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> pos(-2.0, 2.0), size(0.1, 3.0), yaw(-4.0, 4.0);
  for (int i = 0; i < 5000; ++i) {
    const Box3dF64 a = box(pos(rng), pos(rng), pos(rng), size(rng), size(rng), size(rng), yaw(rng));
    const Box3dF64 b = box(pos(rng), pos(rng), pos(rng), size(rng), size(rng), size(rng), yaw(rng));
    const double ab = bev_iou(a, b), ba = bev_iou(b, a);
    CHECK(ab >= 0.0);
    CHECK(ab <= 1.0 + 1e-12);
    CHECK(ab == Approx(ba).margin(1e-12));
    const double inter = bev_intersection(a, b);
    CHECK(inter <= std::min(a.l * a.w, b.l * b.w) * (1 + 1e-12) + 1e-12);
    const double v = iou3d(a, b);
    CHECK(v >= 0.0);
    CHECK(v <= 1.0 + 1e-12);
    CHECK(v == Approx(iou3d(b, a)).margin(1e-12));
    CHECK(v <= ab + 1e-12);  // the 3D union grows at least as fast as the intersection
    // Translation invariance.
    Box3dF64 a2 = a, b2 = b;
    a2.x += 30;
    b2.x += 30;
    a2.y -= 17;
    b2.y -= 17;
    CHECK(bev_iou(a2, b2) == Approx(ab).margin(1e-9));
  }
}

namespace {

/// O(n^2) reference: rank by (score desc, index asc), full IoU matrix, a box is kept iff no
/// higher-ranked kept box overlaps it by more than the threshold.
std::vector<std::size_t> brute_force_nms(const std::vector<Box3dF64>& boxes, const std::vector<double>& scores,
                                         double thr, std::size_t max_keep) {
  const std::size_t n = boxes.size();
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t p, std::size_t q) {
    return scores[p] != scores[q] ? scores[p] > scores[q] : p < q;
  });
  std::vector<std::vector<double>> iou(n, std::vector<double>(n));
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < n; ++j) iou[i][j] = bev_iou(boxes[i], boxes[j]);
  std::vector<std::size_t> kept;
  for (std::size_t r = 0; r < n; ++r) {
    const std::size_t i = order[r];
    bool ok = true;
    for (std::size_t k : kept) ok = ok && !(iou[k][i] > thr);
    if (ok) kept.push_back(i);
  }
  if (kept.size() > max_keep) kept.resize(max_keep);
  return kept;
}

}  // namespace

TEST_CASE("NMS: greedy BEV NMS against a brute-force reference", "[nms]") {
  const std::uint32_t seed = test_seed(777u);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> pos(0.0, 8.0), size(0.5, 2.5), yaw(-kPi, kPi);
  for (int trial = 0; trial < 60; ++trial) {
    const std::size_t n = 5 + rng() % 120;
    std::vector<Box3dF64> boxes;
    std::vector<double> scores;
    for (std::size_t i = 0; i < n; ++i) {
      boxes.push_back(box(pos(rng), pos(rng), 0, size(rng), size(rng), 1, yaw(rng)));
      scores.push_back(static_cast<double>(rng() % 16) / 16.0);  // many ties
    }
    const double thr = (trial % 3 == 0) ? 0.0 : (trial % 3 == 1 ? 0.1 : 0.5);
    const std::size_t max_keep = (trial % 4 == 0) ? 5 : n;
    const std::vector<std::size_t> want = brute_force_nms(boxes, scores, thr, max_keep);

    std::vector<std::size_t> order(n);
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](std::size_t p, std::size_t q) { return scores[p] > scores[q]; });
    std::vector<Box3dF64> sorted;
    for (std::size_t i : order) sorted.push_back(boxes[i]);
    std::vector<std::size_t> got;
    for (std::size_t k : nms_bev_sorted(sorted, thr, max_keep)) got.push_back(order[k]);
    REQUIRE(got == want);
    // Kept boxes overlap by at most the threshold.
    for (std::size_t p = 0; p < got.size(); ++p)
      for (std::size_t q = p + 1; q < got.size(); ++q) CHECK_FALSE(bev_iou(boxes[got[p]], boxes[got[q]]) > thr);
  }
}

namespace {

/// Head outputs for the tiny config filled with "nothing here" values: cls logit -20, box 0,
/// dir bin 0.
struct FakeHead {
  PostprocessConfig cfg;
  int a_n;
  std::vector<std::int32_t> sites;
  std::vector<float> cls, box, dir;
  explicit FakeHead(const std::vector<std::pair<int, int>>& yx) {
    cfg.anchors = tiny_anchor_config();
    a_n = cfg.anchors.anchors_per_cell();
    for (auto [y, x] : yx) {
      sites.push_back(y);
      sites.push_back(x);
    }
    cls.assign(yx.size() * a_n, -20.0f);
    box.assign(yx.size() * a_n * 7, 0.0f);
    dir.assign(yx.size() * a_n * 2, 0.0f);
    dir.resize(yx.size() * a_n * 2);
    for (std::size_t i = 0; i < dir.size(); i += 2) dir[i] = 1.0f;
  }
  float& logit(std::size_t m, int a) { return cls[m * a_n + a]; }
  float* code(std::size_t m, int a) { return &box[(m * a_n + a) * 7]; }
  std::vector<Detection> run() const { return postprocess(cfg, sites, cls, box, dir); }
};

float logit_of(double p) { return static_cast<float>(std::log(p / (1 - p))); }

}  // namespace

TEST_CASE("postprocess: threshold, decode and the detection fields", "[post]") {
  FakeHead h({{0, 0}, {10, 20}, {63, 63}});
  h.logit(1, 9) = 0.0f;  // score exactly 0.5
  h.cfg.post.score_threshold = 0.5;
  float* t = h.code(1, 9);
  t[0] = 0.25f;
  t[6] = 0.1f;
  h.dir[(1 * h.a_n + 9) * 2 + 0] = 0.0f;
  h.dir[(1 * h.a_n + 9) * 2 + 1] = 1.0f;  // bin 1
  std::vector<Detection> d = h.run();
  REQUIRE(d.size() == 1);  // score >= threshold keeps 0.5
  CHECK(d[0].score == 0.5f);
  CHECK(d[0].anchor == 9);
  CHECK(d[0].layer == 4);
  CHECK(d[0].anchor_index == (10 * 64 + 20) * 14 + 9);
  const Box3dF64 anc = anchor_at_f64(h.cfg.anchors, 10, 20, 9);
  CHECK(d[0].box.x == Approx(anc.x + 0.25 * std::sqrt(2 * 1.6 * 1.6)).epsilon(1e-6));
  CHECK(d[0].box.y == Approx(anc.y).epsilon(1e-6));
  CHECK(d[0].box.z == Approx(1.0).margin(1e-6));
  // anchor yaw pi/2 (r = 1) + 0.1 = 1.6708, in [pi/4, 5pi/4): bin 1 flips to 1.6708 - pi.
  CHECK(d[0].box.yaw == Approx(kPi / 2 + 0.1 - kPi).margin(1e-6));
  h.cfg.post.score_threshold = std::nextafter(0.5, 1.0);
  CHECK(h.run().empty());
}

TEST_CASE("postprocess: the logit pre-filter never changes the threshold's decision", "[post]") {
  // Logits within a few ulps of logit(threshold), and far on both sides: the candidates kept
  // must be exactly those whose double sigmoid passes the threshold.
  for (double thr : {0.05, 0.3, 0.5, 0.9, 0.999}) {
    std::vector<std::pair<int, int>> yx;
    for (int i = 0; i < 41; ++i) yx.push_back({i, (i * 7) % 64});
    FakeHead h(yx);
    h.cfg.post.score_threshold = thr;
    h.cfg.post.nms_iou_threshold = 1.0;  // far-apart cells: NMS removes nothing anyway
    // Steps of one float ulp of logit(thr), but at least 1e-7 (near logit 0 the double
    // sigmoid cannot tell denormal logits apart).
    const float l0 = logit_of(thr);
    const float step = std::max(std::nextafter(std::abs(l0), 100.0f) - std::abs(l0), 1e-7f);
    std::size_t expect = 0;
    for (int i = 0; i < 41; ++i) {
      const float v = l0 + static_cast<float>(i - 20) * step;
      h.logit(i, 0) = v;
      if (sigmoid(static_cast<double>(v)) >= thr) ++expect;
    }
    h.logit(0, 1) = std::numeric_limits<float>::quiet_NaN();  // never a detection
    INFO("threshold " << thr);
    CHECK(expect > 0);
    CHECK(expect < 41);
    CHECK(select_candidates(h.cfg, HeadOutputs{h.sites.data(), yx.size(), h.cls.data(), h.box.data(), h.dir.data()})
              .size() == expect);
  }
}

TEST_CASE("postprocess: ordering by score, ties by flat anchor index", "[post]") {
  // One candidate per far-apart cell, so NMS removes nothing.
  FakeHead h({{1, 1}, {20, 5}, {40, 60}, {50, 10}, {60, 40}});
  h.logit(2, 0) = 2.0f;   // the highest score, not the smallest n
  h.logit(0, 3) = 1.0f;   // a tie group of three: by ascending n
  h.logit(1, 7) = 1.0f;
  h.logit(3, 13) = 1.0f;
  h.logit(4, 2) = 0.5f;
  std::vector<Detection> d = h.run();
  REQUIRE(d.size() == 5);
  CHECK(d[0].anchor_index == (40 * 64 + 60) * 14 + 0);
  CHECK(d[1].anchor_index == (1 * 64 + 1) * 14 + 3);
  CHECK(d[2].anchor_index == (20 * 64 + 5) * 14 + 7);
  CHECK(d[3].anchor_index == (50 * 64 + 10) * 14 + 13);
  CHECK(d[4].anchor_index == (60 * 64 + 40) * 14 + 2);
  CHECK(d[1].score == d[2].score);
  CHECK(d[2].score == d[3].score);
  for (std::size_t i = 1; i < d.size(); ++i) CHECK(d[i - 1].score >= d[i].score);

  SECTION("nms_pre_max keeps the first candidates in rank order") {
    h.cfg.post.nms_pre_max = 2;
    d = h.run();
    REQUIRE(d.size() == 2);
    CHECK(d[1].anchor_index == (1 * 64 + 1) * 14 + 3);
  }
  SECTION("max_detections truncates after NMS") {
    h.cfg.post.max_detections = 3;
    d = h.run();
    REQUIRE(d.size() == 3);
    CHECK(d[2].anchor_index == (20 * 64 + 5) * 14 + 7);
  }
}

TEST_CASE("postprocess: class-agnostic NMS across layers and rotations", "[post]") {
  FakeHead h({{30, 30}, {30, 31}});
  h.logit(0, 0) = logit_of(0.9);   // layer 0, 0 deg
  h.logit(0, 1) = logit_of(0.8);   // layer 0, 90 deg: the same 1.6 x 1.6 square -> IoU 1
  h.logit(0, 12) = logit_of(0.85); // layer 6, same BEV square -> suppressed (class-agnostic)
  h.logit(1, 4) = logit_of(0.7);   // next cell, 0.32 m away: IoU = 1.28 / 1.92 = 2/3 > 0.1
  std::vector<Detection> d = h.run();
  REQUIRE(d.size() == 1);
  CHECK(d[0].anchor == 0);

  h.cfg.post.nms_iou_threshold = 0.7;  // 2/3 is not > 0.7; IoU 1 still is
  d = h.run();
  REQUIRE(d.size() == 2);
  CHECK(d[0].anchor == 0);
  CHECK(d[1].anchor == 4);
  CHECK(d[1].layer == 2);

  // Strictly greater: a threshold equal to the IoU keeps the box.
  h.cfg.post.nms_iou_threshold = 1.0;
  d = h.run();
  CHECK(d.size() == 4);
}

TEST_CASE("postprocess: empty input and bad sites", "[post]") {
  FakeHead empty({});
  CHECK(empty.run().empty());
  FakeHead none({{3, 3}});
  CHECK(none.run().empty());  // all scores far below threshold
  FakeHead unordered({{5, 5}, {5, 4}});
  CHECK_THROWS_AS(unordered.run(), std::invalid_argument);
  FakeHead outside({{64, 0}});
  CHECK_THROWS_AS(outside.run(), std::invalid_argument);
  FakeHead sizes({{1, 1}});
  sizes.box.pop_back();
  CHECK_THROWS_AS(sizes.run(), std::invalid_argument);
}

// The far-range score rule (PostConfig::far_range_m / far_score_threshold; drone-detect
// --far-score-threshold R:S). Tiny config: cell (y, x) centre (0.32 (x + 0.5), -10.24 + 0.32 (y + 0.5)),
// anchor a = 6 is layer 3 at z = 0, a = 12 layer 6 at z = 3 (both 0 deg); zero box codes decode
// to the anchor. Cell (32, 10): (3.36, 0.16), range 3.3638 m; cell (32, 60): (19.36, 0.16),
// range 19.3607 m at z = 0, 19.5917 m at z = 3.
TEST_CASE("far-range score rule: the box test", "[far_score]") {
  PostConfig p;
  CHECK_FALSE(far_score_rule_on(p));  // off by default
  CHECK(std::isinf(p.far_range_m));
  CHECK(passes_far_score_rule(p, box(300, 400, 0, 1.6, 1.6, 1, 0), 0.0));
  p.far_range_m = 5.0;
  p.far_score_threshold = 0.5;
  CHECK(far_score_rule_on(p));
  const Box3dF64 at5 = box(3, 4, 0, 1.6, 1.6, 1, 0);  // range exactly 5: not beyond
  CHECK(passes_far_score_rule(p, at5, 0.1));
  CHECK(passes_far_score_rule(p, box(3, 4, 0.01, 1.6, 1.6, 1, 0), 0.5));         // beyond, score == S
  CHECK_FALSE(passes_far_score_rule(p, box(3, 4, 0.01, 1.6, 1.6, 1, 0), 0.499));  // beyond, below S
  CHECK_FALSE(passes_far_score_rule(p, box(0, 0, -5.01, 1.6, 1.6, 1, 0), 0.3));   // 3D range: z counts
  p.far_range_m = 4.999;
  CHECK_FALSE(passes_far_score_rule(p, at5, 0.1));
}

TEST_CASE("far-range score rule: in postprocess", "[far_score]") {
  FakeHead h({{32, 10}, {32, 60}});
  h.logit(0, 6) = logit_of(0.4);  // near, 3.36 m
  h.logit(1, 6) = logit_of(0.4);  // far, 19.36 m
  const std::int64_t near_n = (32 * 64 + 10) * 14 + 6, far_n = (32 * 64 + 60) * 14 + 6;

  SECTION("off by default: both kept") {
    const auto d = h.run();
    REQUIRE(d.size() == 2);
  }
  SECTION("beyond R a box needs score >= S, nearer ones do not") {
    h.cfg.post.far_range_m = 15.0;
    h.cfg.post.far_score_threshold = 0.5;
    auto d = h.run();
    REQUIRE(d.size() == 1);
    CHECK(d[0].anchor_index == near_n);
    CHECK(d[0].score == Approx(0.4).epsilon(1e-6));
    h.logit(1, 6) = logit_of(0.6);  // the far box now passes, and ranks first
    d = h.run();
    REQUIRE(d.size() == 2);
    CHECK(d[0].anchor_index == far_n);
    CHECK(d[0].score == Approx(0.6).epsilon(1e-6));
    CHECK(d[1].anchor_index == near_n);
  }
  SECTION("score exactly S is kept") {
    h.logit(1, 6) = 0.0f;  // score 0.5 exactly
    h.cfg.post.far_range_m = 15.0;
    h.cfg.post.far_score_threshold = 0.5;
    CHECK(h.run().size() == 2);
    h.cfg.post.far_score_threshold = std::nextafter(0.5, 1.0);
    const auto d = h.run();
    REQUIRE(d.size() == 1);
    CHECK(d[0].anchor_index == near_n);
  }
  SECTION("R between the two ranges; R beyond both keeps both") {
    h.cfg.post.far_score_threshold = 0.9;
    h.cfg.post.far_range_m = 19.36;  // 19.3607 is beyond
    CHECK(h.run().size() == 1);
    h.cfg.post.far_range_m = 19.361;  // not beyond
    CHECK(h.run().size() == 2);
  }
}

TEST_CASE("far-range score rule: the decoded 3D centre decides", "[far_score]") {
  FakeHead h({{32, 60}});
  h.cfg.post.nms_iou_threshold = 1.0;  // the same BEV square (IoU 1) is not suppressed
  h.logit(0, 6) = logit_of(0.4);   // z = 0: range 19.3607
  h.logit(0, 12) = logit_of(0.4);  // z = 3: range 19.5917
  h.cfg.post.far_range_m = 19.5;
  h.cfg.post.far_score_threshold = 0.9;
  auto d = h.run();
  REQUIRE(d.size() == 1);
  CHECK(d[0].anchor == 6);
  CHECK(d[0].box.z == Approx(0.0).margin(1e-6));
  // Decoded, not the anchor: t_x = 0.25 moves the z = 0 box to x = 19.36 + 0.25 * 2.2627 = 19.9257
  // (range 19.9263 > 19.5): dropped too.
  h.code(0, 6)[0] = 0.25f;
  CHECK(h.run().empty());
  h.cfg.post.far_range_m = 20.0;  // both within 20 m
  d = h.run();
  REQUIRE(d.size() == 2);
  CHECK(d[0].box.x == Approx(19.36 + 0.25 * std::sqrt(2 * 1.6 * 1.6)).epsilon(1e-6));
}

TEST_CASE("far-range score rule: applied before NMS", "[far_score]") {
  // Neighbouring cells (IoU 2/3 > 0.1): the far one (19.36 m, score 0.45) suppresses the nearer
  // one (19.04 m, 0.40) unless the rule removes it first.
  FakeHead h({{32, 59}, {32, 60}});
  h.logit(0, 6) = logit_of(0.40);
  h.logit(1, 6) = logit_of(0.45);
  auto d = h.run();
  REQUIRE(d.size() == 1);
  CHECK(d[0].anchor_index == (32 * 64 + 60) * 14 + 6);
  h.cfg.post.far_range_m = 19.2;
  h.cfg.post.far_score_threshold = 0.5;
  d = h.run();
  REQUIRE(d.size() == 1);
  CHECK(d[0].anchor_index == (32 * 64 + 59) * 14 + 6);
  CHECK(d[0].score == Approx(0.40).epsilon(1e-6));
}

TEST_CASE("far-range score rule: bad values", "[far_score]") {
  FakeHead h({{32, 60}});
  h.logit(0, 6) = logit_of(0.4);
  h.cfg.post.far_range_m = -1.0;
  CHECK_THROWS_AS(h.run(), std::invalid_argument);
  h.cfg.post.far_range_m = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(h.run(), std::invalid_argument);
  h.cfg.post.far_range_m = -std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(h.run(), std::invalid_argument);
  h.cfg.post.far_range_m = 10.0;
  h.cfg.post.far_score_threshold = 1.5;
  CHECK_THROWS_AS(h.run(), std::invalid_argument);
  h.cfg.post.far_score_threshold = -0.1;
  CHECK_THROWS_AS(h.run(), std::invalid_argument);
  h.cfg.post.far_score_threshold = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_AS(h.run(), std::invalid_argument);
  h.cfg.post.far_range_m = 0.0;  // R = 0: every box away from the origin needs S
  h.cfg.post.far_score_threshold = 0.39;
  CHECK(h.run().size() == 1);
  h.cfg.post.far_score_threshold = 0.41;
  CHECK(h.run().empty());
}
