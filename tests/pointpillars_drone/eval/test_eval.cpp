// Unit tests of the drone detector's evaluation (examples/pointpillars_drone/eval).
#include <catch2/catch.hpp>

#include <cmath>
#include <sstream>
#include <string>
#include <vector>

#include <pointpillars_drone/eval/evaluate.hpp>
#include <pointpillars_drone/eval/records.hpp>
#include <pointpillars_drone/eval/report.hpp>

#include "eval_test_util.hpp"

using namespace scatterconv::drone::eval;
using scatterconv::drone::Box3dF64;
using eval_test::TempDir;

namespace {

std::string num(double v) {
  std::ostringstream os;
  os.precision(17);
  os << v;
  return os.str();
}

/// A label box JSON object: 1.6 x 1.6 x 1.0 at (x, y, z).
std::string gt_json(double x, double y, double z, int points = 50, int track = 1, double yaw = 0) {
  return "{\"x\":" + num(x) + ",\"y\":" + num(y) + ",\"z\":" + num(z) + ",\"l\":1.6,\"w\":1.6,\"h\":1.0,\"yaw\":" +
         num(yaw) + ",\"track_id\":" + std::to_string(track) + ",\"points\":" + std::to_string(points) + "}";
}

std::string frame_json(int frame, const std::vector<std::string>& boxes, const std::string& seq = "s") {
  std::string b;
  for (std::size_t i = 0; i < boxes.size(); ++i) b += (i ? "," : "") + boxes[i];
  return "{\"sequence\":\"" + seq + "\",\"frame\":" + std::to_string(frame) + ",\"time\":" + num(100.0 + 0.1 * frame) +
         ",\"boxes\":[" + b + "]}\n";
}

std::string det_json(int frame, double x, double y, double z, double score, double yaw = 0) {
  return "{\"frame\":" + std::to_string(frame) + ",\"time\":" + num(100.0 + 0.1 * frame) + ",\"x\":" + num(x) +
         ",\"y\":" + num(y) + ",\"z\":" + num(z) + ",\"l\":1.6,\"w\":1.6,\"h\":1.0,\"yaw\":" + num(yaw) +
         ",\"score\":" + num(score) + ",\"layer\":10}\n";
}

EvalResult run(const std::string& labels, const std::string& dets, const EvalConfig& cfg = {}) {
  std::istringstream li(labels), di(dets);
  return evaluate(parse_labels(li, "L.jsonl"), parse_detections(di, "D.jsonl"), cfg, "D.jsonl");
}

/// The message of the InputError that fn throws ("" if none).
template <class Fn>
std::string error_of(Fn&& fn) {
  try {
    fn();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("eval_records: labels and detections are read", "[records]") {
  const std::string labels =
      "{\"sequence\":\"flight1\",\"frame\":7,\"time\":1234.5,\"extra\":true,\"boxes\":[{\"x\":10,\"y\":-2.5,\"z\":1,"
      "\"l\":1.6,\"w\":1.6,\"h\":1,\"yaw\":0.25,\"track_id\":3,\"points\":42,\"tight\":{\"l\":0.9,\"w\":0.8,\"h\":0.3}}]}\n"
      "\n"
      "{\"sequence\":\"flight1\",\"frame\":8,\"time\":1234.6,\"boxes\":[]}\r\n";
  std::istringstream li(labels);
  const std::vector<LabelFrame> f = parse_labels(li, "L");
  REQUIRE(f.size() == 2);
  CHECK(f[0].sequence == "flight1");
  CHECK(f[0].frame == 7);
  CHECK(f[0].time == 1234.5);
  CHECK(f[0].line == 1);
  REQUIRE(f[0].boxes.size() == 1);
  CHECK(f[0].boxes[0].box.x == 10);
  CHECK(f[0].boxes[0].box.y == -2.5);
  CHECK(f[0].boxes[0].box.yaw == 0.25);
  CHECK(f[0].boxes[0].track_id == 3);
  CHECK(f[0].boxes[0].points == 42);
  REQUIRE(f[0].boxes[0].tight);
  CHECK(f[0].boxes[0].tight->w == 0.8);
  CHECK(f[1].line == 3);
  CHECK(f[1].boxes.empty());

  std::istringstream di("{\"frame\":7,\"time\":1234.5,\"x\":1,\"y\":2,\"z\":3,\"l\":1.5,\"w\":1.7,\"h\":0.9,"
                        "\"yaw\":-1,\"score\":0.75,\"layer\":13,\"track\":5,\"anchor\":{\"a\":1}}\n");
  const std::vector<DetectionRecord> d = parse_detections(di, "D");
  REQUIRE(d.size() == 1);
  CHECK(d[0].frame == 7);
  CHECK(d[0].box.l == 1.5);
  CHECK(d[0].box.h == 0.9);
  CHECK(d[0].score == 0.75);
  CHECK(d[0].layer == 13);
}

TEST_CASE("eval_bad_input: errors name the file and the line", "[bad]") {
  TempDir dir;
  const std::string good = frame_json(0, {gt_json(10, 0, 0)});
  struct Case {
    std::string second_line;
    std::string expect;
  };
  const std::vector<Case> label_cases = {
      {"{\"sequence\":\"s\",\"frame\":1,", "bad JSON"},
      {"[1,2]", "expected a JSON object"},
      {"{\"frame\":1,\"time\":0,\"boxes\":[]}", "missing key \"sequence\""},
      {"{\"sequence\":5,\"frame\":1,\"time\":0,\"boxes\":[]}", "\"sequence\" must be a string"},
      {"{\"sequence\":\"s\",\"frame\":\"1\",\"time\":0,\"boxes\":[]}", "\"frame\" must be an integer"},
      {"{\"sequence\":\"s\",\"frame\":1.5,\"time\":0,\"boxes\":[]}", "\"frame\" must be an integer"},
      {"{\"sequence\":\"s\",\"frame\":1,\"boxes\":[]}", "missing key \"time\""},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":{}}", "\"boxes\" must be an array"},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0}", "missing key \"boxes\""},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":[3]}", "boxes[0] must be an object"},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":[{\"x\":1,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,"
       "\"yaw\":0,\"track_id\":1}]}",
       "missing key \"points\" in boxes[0]"},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":[{\"x\":1,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,"
       "\"yaw\":0,\"track_id\":1,\"points\":-1}]}",
       "\"points\" in boxes[0] must be >= 0"},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":[{\"x\":\"1\",\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,"
       "\"h\":1,\"yaw\":0,\"track_id\":1,\"points\":3}]}",
       "\"x\" in boxes[0] must be a number, got string"},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":[{\"x\":1,\"y\":0,\"z\":0,\"l\":0,\"w\":1.6,\"h\":1,"
       "\"yaw\":0,\"track_id\":1,\"points\":3}]}",
       "\"l\" in boxes[0] must be > 0"},
      {"{\"sequence\":\"s\",\"frame\":1,\"time\":0,\"boxes\":[{\"x\":1,\"y\":0,\"z\":0,\"l\":1,\"w\":1.6,\"h\":1,"
       "\"yaw\":0,\"track_id\":1,\"points\":3,\"tight\":{\"l\":1,\"w\":1}}]}",
       "missing key \"h\" in boxes[0].tight"},
      {"{\"sequence\":\"s\",\"frame\":0,\"time\":0,\"boxes\":[]}", "frame 0 already labelled on line 1"},
  };
  for (std::size_t i = 0; i < label_cases.size(); ++i) {
    const std::string path = dir.write("labels" + std::to_string(i) + ".jsonl", good + label_cases[i].second_line + "\n");
    const std::string msg = error_of([&] { read_labels(path); });
    INFO(msg);
    CHECK(msg.rfind(path + ":2: ", 0) == 0);
    CHECK(msg.find(label_cases[i].expect) != std::string::npos);
  }

  const std::string dgood = det_json(0, 10, 0, 0, 0.9);
  const std::vector<Case> det_cases = {
      {"not json", "bad JSON"},
      {"{\"frame\":0,\"time\":100,\"x\":1,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,\"yaw\":0,\"layer\":3}",
       "missing key \"score\""},
      {"{\"frame\":0,\"time\":100,\"x\":1,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,\"yaw\":0,\"score\":\"hi\","
       "\"layer\":3}",
       "\"score\" must be a number"},
      {"{\"frame\":0,\"time\":100,\"x\":1,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,\"yaw\":0,\"score\":1,"
       "\"layer\":2.5}",
       "\"layer\" must be an integer"},
      {"{\"frame\":0,\"time\":100,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,\"yaw\":0,\"score\":1,\"layer\":2}",
       "missing key \"x\""},
  };
  for (std::size_t i = 0; i < det_cases.size(); ++i) {
    const std::string path = dir.write("dets" + std::to_string(i) + ".jsonl", dgood + det_cases[i].second_line + "\n");
    const std::string msg = error_of([&] { read_detections(path); });
    INFO(msg);
    CHECK(msg.rfind(path + ":2: ", 0) == 0);
    CHECK(msg.find(det_cases[i].expect) != std::string::npos);
  }

  const std::string missing = dir.file("nope.jsonl");
  CHECK(error_of([&] { read_labels(missing); }) == missing + ":0: cannot open file");

  // A detection of a frame not in the labels: a counted warning, an error with strict.
  const std::string lpath = dir.write("l.jsonl", good);
  const std::string dpath = dir.write("d.jsonl", dgood + det_json(5, 10, 0, 0, 0.9));
  const auto labels = read_labels(lpath);
  const auto dets = read_detections(dpath);
  const EvalResult r = evaluate(labels, dets, EvalConfig{}, dpath);
  CHECK(r.unlabelled == 1);
  CHECK(r.detections == 1);
  CHECK(r.overall.tp == 1);
  REQUIRE(r.warnings.size() == 1);
  CHECK(r.warnings[0].rfind(dpath + ":2: ", 0) == 0);
  EvalConfig strict;
  strict.strict = true;
  const std::string msg = error_of([&] { evaluate(labels, dets, strict, dpath); });
  CHECK(msg.rfind(dpath + ":2: detection for frame 5", 0) == 0);

  // A time that does not match the frame's.
  const std::string tpath = dir.write(
      "t.jsonl", "{\"frame\":0,\"time\":100.5,\"x\":10,\"y\":0,\"z\":0,\"l\":1.6,\"w\":1.6,\"h\":1,\"yaw\":0,"
                 "\"score\":1,\"layer\":2}\n");
  const EvalResult rt = evaluate(labels, read_detections(tpath), EvalConfig{}, tpath);
  CHECK(rt.time_mismatches == 1);
  CHECK(rt.overall.tp == 1);
  CHECK(error_of([&] { evaluate(labels, read_detections(tpath), strict, tpath); }).rfind(tpath + ":1: ", 0) == 0);
}

TEST_CASE("eval_matching: perfect detections, the IoU threshold, duplicates, score order", "[match]") {
  SECTION("perfect detections give P = R = F1 = 1") {
    const std::string labels = frame_json(0, {gt_json(10, 0, 0), gt_json(30, 5, 2, 80, 2, 0.7)}) +
                               frame_json(1, {gt_json(11, 0, 0)}) + frame_json(2, {});
    const std::string dets = det_json(0, 10, 0, 0, 0.9) + det_json(0, 30, 5, 2, 0.8, 0.7) + det_json(1, 11, 0, 0, 0.6);
    const EvalResult r = run(labels, dets);
    CHECK(r.overall.tp == 3);
    CHECK(r.overall.fp == 0);
    CHECK(r.overall.fn == 0);
    CHECK(*r.overall.precision() == 1.0);
    CHECK(*r.overall.recall() == 1.0);
    CHECK(*r.overall.f1() == 1.0);
    CHECK(*r.overall.mean_iou() == Approx(1.0));
    CHECK(r.frames == 3);
    CHECK(r.frames_with_gt == 2);
    CHECK(r.gt_boxes == 3);
  }
  SECTION("a shift along x: IoU = (l - d) / (l + d), TP just under the 0.3 limit shift, FP just over") {
    // (1.6 - d) / (1.6 + d) = 0.3 at d = 1.6 * 0.7 / 1.3 = 0.8615...
    const double l = 1.6;
    for (double d : {0.86, 0.87, 0.5}) {
      const EvalResult r = run(frame_json(0, {gt_json(20, 3, 1)}), det_json(0, 20 + d, 3, 1, 0.9));
      const double iou = (l - d) / (l + d);
      REQUIRE(r.outcomes.size() == 1);
      CHECK(r.outcomes[0].iou == Approx(iou).epsilon(1e-12));
      if (iou >= 0.3) {
        CHECK(r.overall.tp == 1);
        CHECK(r.overall.fp == 0);
        CHECK(r.overall.fn == 0);
      } else {
        CHECK(r.overall.tp == 0);
        CHECK(r.overall.fp == 1);
        CHECK(r.overall.fn == 1);
        CHECK(*r.overall.precision() == 0.0);
        CHECK(*r.overall.recall() == 0.0);
        CHECK(*r.overall.f1() == 0.0);
      }
    }
    // The threshold is inclusive and configurable.
    EvalConfig cfg;
    cfg.iou_threshold = (l - 0.5) / (l + 0.5) + 1e-9;
    CHECK(run(frame_json(0, {gt_json(20, 3, 1)}), det_json(0, 20.5, 3, 1, 0.9), cfg).overall.fp == 1);
    cfg.iou_threshold = 0.5;  // shift 0.5: IoU = 1.1 / 2.1 = 0.5238
    CHECK(run(frame_json(0, {gt_json(20, 3, 1)}), det_json(0, 20.5, 3, 1, 0.9), cfg).overall.tp == 1);
  }
  SECTION("a shift in z uses the 3D IoU") {
    // Equal boxes, h = 1, shifted by 0.6 in z: IoU = 0.4 / 1.6 = 0.25 < 0.3.
    const EvalResult r = run(frame_json(0, {gt_json(20, 0, 1)}), det_json(0, 20, 0, 1.6, 0.9));
    CHECK(r.outcomes[0].iou == Approx(0.25));
    CHECK(r.overall.fp == 1);
    CHECK(r.overall.fn == 1);
  }
  SECTION("a rotated detection: 45 degrees on the same centre") {
    // BEV IoU of a square and itself rotated by 45 deg: octagon area / union = 1 / (sqrt 2) ... checked
    // against iou3d itself (reused, not reimplemented).
    const EvalResult r = run(frame_json(0, {gt_json(20, 0, 0)}), det_json(0, 20, 0, 0, 0.9, scatterconv::drone::kPi / 4));
    Box3dF64 a{20, 0, 0, 1.6, 1.6, 1.0, 0}, b{20, 0, 0, 1.6, 1.6, 1.0, scatterconv::drone::kPi / 4};
    CHECK(r.outcomes[0].iou == Approx(scatterconv::drone::iou3d(b, a)));
    CHECK(r.overall.tp == 1);
  }
  SECTION("a duplicate detection is an FP") {
    const EvalResult r = run(frame_json(0, {gt_json(10, 0, 0)}), det_json(0, 10, 0, 0, 0.9) + det_json(0, 10.1, 0, 0, 0.8));
    CHECK(r.overall.tp == 1);
    CHECK(r.overall.fp == 1);
    CHECK(r.overall.fn == 0);
    CHECK(*r.overall.precision() == 0.5);
    CHECK(*r.overall.recall() == 1.0);
    CHECK(*r.overall.f1() == Approx(2.0 / 3.0));
    REQUIRE(r.outcomes.size() == 2);
    CHECK(r.outcomes[0].line == 1);
    CHECK(r.outcomes[0].outcome == Outcome::TP);
    CHECK(r.outcomes[1].outcome == Outcome::FP);
  }
  SECTION("the higher score takes the ground truth, even with the lower IoU") {
    // Line 1: exact box, score 0.5; line 2: shifted 0.3 m, score 0.9.
    const EvalResult r = run(frame_json(0, {gt_json(10, 0, 0)}), det_json(0, 10, 0, 0, 0.5) + det_json(0, 10.3, 0, 0, 0.9));
    REQUIRE(r.outcomes.size() == 2);
    CHECK(r.outcomes[0].line == 2);
    CHECK(r.outcomes[0].outcome == Outcome::TP);
    CHECK(r.outcomes[0].iou == Approx(1.3 / 1.9));
    CHECK(r.outcomes[1].line == 1);
    CHECK(r.outcomes[1].outcome == Outcome::FP);
    CHECK(r.overall.mean_iou() == Approx(1.3 / 1.9));
    // Equal scores: file order decides.
    const EvalResult t = run(frame_json(0, {gt_json(10, 0, 0)}), det_json(0, 10.3, 0, 0, 0.7) + det_json(0, 10, 0, 0, 0.7));
    CHECK(t.outcomes[0].line == 1);
    CHECK(t.outcomes[0].outcome == Outcome::TP);
  }
  SECTION("each detection takes the unmatched box of highest IoU") {
    // Two drones 1.0 m apart; the best detection sits between them, nearer the second.
    const std::string labels = frame_json(0, {gt_json(10, 0, 0, 50, 1), gt_json(11, 0, 0, 50, 2)});
    const EvalResult r = run(labels, det_json(0, 10.6, 0, 0, 0.9) + det_json(0, 10.0, 0, 0, 0.8));
    REQUIRE(r.outcomes.size() == 2);
    CHECK(r.outcomes[0].gt == std::size_t{1});
    CHECK(r.outcomes[1].gt == std::size_t{0});
    CHECK(r.overall.tp == 2);
    CHECK(r.overall.fp == 0);
  }
  SECTION("matching is per frame") {
    const EvalResult r = run(frame_json(0, {gt_json(10, 0, 0)}) + frame_json(1, {}), det_json(1, 10, 0, 0, 0.9));
    CHECK(r.overall.tp == 0);
    CHECK(r.overall.fp == 1);
    CHECK(r.overall.fn == 1);
  }
  SECTION("the score threshold drops detections before matching") {
    EvalConfig cfg;
    cfg.score_threshold = 0.5;
    const EvalResult r = run(frame_json(0, {gt_json(10, 0, 0)}),
                             det_json(0, 10, 0, 0, 0.4) + det_json(0, 10.3, 0, 0, 0.5) + det_json(0, 40, 0, 0, 0.1), cfg);
    CHECK(r.below_score == 2);
    CHECK(r.detections == 1);
    CHECK(r.overall.tp == 1);
    CHECK(r.overall.fp == 0);
  }
}

TEST_CASE("eval_hard_cases: boxes with fewer than min-points returns", "[hard]") {
  const std::string labels = frame_json(0, {gt_json(10, 0, 0, 9, 1), gt_json(30, 0, 0, 10, 2), gt_json(50, 0, 0, 0, 3)});
  const std::string dets = det_json(0, 10.1, 0, 0, 0.9) + det_json(0, 30, 0, 0, 0.8);
  const EvalResult r = run(labels, dets);
  // Box 1 (9 points) is detected: ignored; box 2 (exactly 10) is a TP; box 3 (0 points) is not an FN.
  CHECK(r.overall.tp == 1);
  CHECK(r.overall.fp == 0);
  CHECK(r.overall.fn == 0);
  CHECK(r.overall.hard == 2);
  CHECK(r.overall.ignored == 1);
  CHECK(*r.overall.precision() == 1.0);
  CHECK(*r.overall.recall() == 1.0);
  CHECK(r.outcomes[0].outcome == Outcome::Ignored);
  CHECK(r.by_range[0].ignored == 1);
  CHECK(r.by_range[0].hard == 1);
  CHECK(r.by_range[2].hard == 1);
  // A second detection on the hard box finds it matched: an FP.
  CHECK(run(labels, dets + det_json(0, 10, 0, 0, 0.7)).overall.fp == 1);
  // A detection below the IoU threshold of a hard box is an FP.
  CHECK(run(labels, det_json(0, 11, 0, 0, 0.7)).overall.fp == 1);
  // With min-points 0 every box counts.
  EvalConfig all;
  all.min_points = 0;
  const EvalResult a = run(labels, dets, all);
  CHECK(a.overall.tp == 2);
  CHECK(a.overall.fn == 1);
  CHECK(a.overall.hard == 0);
  CHECK(a.overall.ignored == 0);
  // Only hard cases and no detections: recall and precision are 0/0.
  const EvalResult h = run(frame_json(0, {gt_json(10, 0, 0, 3)}), "");
  CHECK(h.overall.hard == 1);
  CHECK_FALSE(h.overall.recall());
  CHECK_FALSE(h.overall.precision());
  CHECK_FALSE(h.overall.f1());
}

TEST_CASE("eval_bins: range and altitude layers", "[bins]") {
  SECTION("range bins by the GT centre for TP / FN, by the detection centre for FP") {
    const std::string labels = frame_json(0, {gt_json(10, 0, 0), gt_json(30, 0, 0, 50, 2), gt_json(50, 0, 0, 50, 3),
                                              gt_json(70, 0, 0, 50, 4), gt_json(19, 0, 7, 50, 5)});
    // TP at 10 and 30 (detection at 30 slightly beyond, still bin 20-40); FN at 50, 70 and the
    // box at (19, 0, 7), range 20.25 (3D): bin 20-40. FP at x = 39.9, 0, 6 (range 40.35): bin 40-68.
    const std::string dets = det_json(0, 10, 0, 0, 0.9) + det_json(0, 30.2, 0, 0, 0.8) + det_json(0, 39.9, 0, 6, 0.7);
    const EvalResult r = run(labels, dets);
    REQUIRE(r.by_range.size() == 4);
    CHECK(r.by_range[0].tp == 1);
    CHECK(r.by_range[0].fn == 0);
    CHECK(r.by_range[1].tp == 1);
    CHECK(r.by_range[1].fn == 1);
    CHECK(r.by_range[2].fn == 1);
    CHECK(r.by_range[2].fp == 1);
    CHECK(r.by_range[3].fn == 1);
    CHECK(*r.by_range[3].recall() == 0.0);
    CHECK_FALSE(r.by_range[3].precision());
    CHECK(*r.by_range[1].recall() == 0.5);
    CHECK(r.overall.tp == 2);
    CHECK(r.overall.fn == 3);
    CHECK(r.overall.fp == 1);
    CHECK(range_bin_names(EvalConfig{}) == std::vector<std::string>{"0-20", "20-40", "40-68", ">68"});
    // Bin edges: [lo, hi).
    EvalConfig cfg;
    CHECK(range_bin(cfg, 0) == 0);
    CHECK(range_bin(cfg, 19.999) == 0);
    CHECK(range_bin(cfg, 20) == 1);
    CHECK(range_bin(cfg, 68) == 3);
    CHECK(range_bin(cfg, 1e9) == 3);
  }
  SECTION("layers: floor((z + 10.5) / 1.0), clamped to 0..20") {
    EvalConfig cfg;
    CHECK(layer_of(cfg, -10.5) == 0);
    CHECK(layer_of(cfg, -30) == 0);
    CHECK(layer_of(cfg, -9.51) == 0);
    CHECK(layer_of(cfg, -9.5) == 1);
    CHECK(layer_of(cfg, 0) == 10);
    CHECK(layer_of(cfg, 0.49) == 10);
    CHECK(layer_of(cfg, 0.5) == 11);
    CHECK(layer_of(cfg, 10.4) == 20);
    CHECK(layer_of(cfg, 25) == 20);
    CHECK(layer_of(cfg, std::nan("")) == 0);
    EvalConfig two;
    two.layer_bottom = 0;
    two.layer_height = 2;
    two.num_layers = 3;
    CHECK(layer_of(two, 1.9) == 0);
    CHECK(layer_of(two, 2) == 1);
    CHECK(layer_of(two, 5.9) == 2);
    CHECK(layer_of(two, 100) == 2);

    const std::string labels = frame_json(0, {gt_json(10, 0, 0), gt_json(10, 0, 5, 50, 2), gt_json(10, 0, -20, 50, 3)});
    const std::string dets = det_json(0, 10, 0, 0, 0.9) + det_json(0, 20, 0, 9.9, 0.5);
    const EvalResult r = run(labels, dets);
    REQUIRE(r.by_layer.size() == 21);
    CHECK(r.by_layer[10].tp == 1);
    CHECK(r.by_layer[15].fn == 1);
    CHECK(r.by_layer[0].fn == 1);
    CHECK(r.by_layer[20].fp == 1);
    // The detection's own "layer" key does not decide its bin: z does.
    const EvalResult t = run(labels, dets, two);
    REQUIRE(t.by_layer.size() == 3);
    CHECK(t.by_layer[0].tp == 1);
    CHECK(t.by_layer[0].fn == 1);
    CHECK(t.by_layer[2].fn == 1);
    CHECK(t.by_layer[2].fp == 1);
  }
}

TEST_CASE("eval_empty: frames without drones or detections", "[empty]") {
  SECTION("no detections, no drones: all 0/0") {
    const EvalResult r = run(frame_json(0, {}) + frame_json(1, {}), "");
    CHECK(r.frames == 2);
    CHECK(r.frames_with_gt == 0);
    CHECK_FALSE(r.overall.precision());
    CHECK_FALSE(r.overall.recall());
    CHECK_FALSE(r.overall.f1());
    CHECK_FALSE(r.overall.mean_iou());
  }
  SECTION("a detection in an empty frame is an FP; precision 0, recall n/a, F1 0") {
    const EvalResult r = run(frame_json(0, {}), det_json(0, 10, 0, 0, 0.9));
    CHECK(r.overall.fp == 1);
    CHECK(*r.overall.precision() == 0.0);
    CHECK_FALSE(r.overall.recall());
    CHECK(*r.overall.f1() == 0.0);
  }
  SECTION("drones but no detections: precision n/a, recall 0") {
    const EvalResult r = run(frame_json(0, {gt_json(10, 0, 0)}), "");
    CHECK(r.overall.fn == 1);
    CHECK_FALSE(r.overall.precision());
    CHECK(*r.overall.recall() == 0.0);
    CHECK(*r.overall.f1() == 0.0);
  }
  SECTION("empty files") {
    const EvalResult r = run("", "\n\n");
    CHECK(r.frames == 0);
    CHECK(r.detections == 0);
  }
}

TEST_CASE("eval_report: JSON and table", "[report]") {
  const EvalConfig cfg;
  const EvalResult r = run(frame_json(0, {gt_json(10, 0, 0)}) + frame_json(1, {}), det_json(0, 10, 0, 0, 0.9));
  const nlohmann::json j = to_json(r, cfg);
  CHECK(j["overall"]["tp"] == 1);
  CHECK(j["overall"]["precision"] == 1.0);
  CHECK(j["by_range"].size() == 4);
  CHECK(j["by_range"][0]["bin"] == "0-20");
  CHECK(j["by_range"][1]["precision"].is_null());
  CHECK(j["by_range"][3]["max"].is_null());
  CHECK(j["by_layer"].size() == 21);
  CHECK(j["by_layer"][10]["tp"] == 1);
  CHECK(j["by_layer"][10]["z_min"] == -0.5);
  CHECK(j["counts"]["frames"] == 2);
  CHECK(j["config"]["score_threshold"].is_null());
  CHECK(j["config"]["iou_threshold"] == 0.3);
  std::ostringstream os;
  print_table(os, r, cfg);
  const std::string t = os.str();
  CHECK(t.find("overall") != std::string::npos);
  CHECK(t.find(">68") != std::string::npos);
  CHECK(t.find("n/a") != std::string::npos);
  CHECK(t.find("1.0000") != std::string::npos);
  CHECK(t.find("10 [-0.5,0.5)") != std::string::npos);
}

TEST_CASE("eval_config: bad configuration is rejected", "[config]") {
  EvalConfig c;
  c.iou_threshold = 0;
  CHECK_THROWS_AS(c.validate(), std::invalid_argument);
  c = EvalConfig{};
  c.layer_height = 0;
  CHECK_THROWS_AS(c.validate(), std::invalid_argument);
  c = EvalConfig{};
  c.range_edges = {20, 10};
  CHECK_THROWS_AS(c.validate(), std::invalid_argument);
  c = EvalConfig{};
  c.min_points = -1;
  CHECK_THROWS_AS(c.validate(), std::invalid_argument);
  CHECK_NOTHROW(EvalConfig{}.validate());
}
