// drone-eval end to end: a small label / detection pair, the JSON it writes, --help, and the
// exit status and message of bad input.
#include <catch2/catch.hpp>

#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "eval_test_util.hpp"

#ifndef DRONE_EVAL_EXE
#error "DRONE_EVAL_EXE must name the drone-eval executable"
#endif

namespace {

/// Runs the command through the shell; returns its exit status.
int run_cmd(const std::string& cmd) {
  const int s = std::system(cmd.c_str());
  return WIFEXITED(s) ? WEXITSTATUS(s) : -1;
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

std::string q(const std::string& s) { return "'" + s + "'"; }

const char* kLabels =
    R"({"sequence":"cli","frame":0,"time":10.0,"boxes":[{"x":10,"y":0,"z":0,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"track_id":1,"points":40}]})"
    "\n"
    R"({"sequence":"cli","frame":1,"time":10.1,"boxes":[{"x":30,"y":2,"z":3,"l":1.6,"w":1.6,"h":1.0,"yaw":0.5,"track_id":1,"points":25},{"x":50,"y":-5,"z":1,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"track_id":2,"points":4,"tight":{"l":0.6,"w":0.6,"h":0.25}}]})"
    "\n"
    R"({"sequence":"cli","frame":2,"time":10.2,"boxes":[]})"
    "\n"
    R"({"sequence":"cli","frame":3,"time":10.3,"boxes":[{"x":75,"y":0,"z":-2,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"track_id":1,"points":12}]})"
    "\n";

// Frame 0: TP (shift 0.2: IoU 1.4 / 1.8) and a duplicate FP; frame 1: TP on the 25-point box and
// one detection on the 4-point box (ignored); frame 2: an FP; frame 3: nothing (FN at range 75).
const char* kDets =
    R"({"frame":0,"time":10.0,"x":10.2,"y":0,"z":0,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"score":0.9,"layer":10,"anchor":20})"
    "\n"
    R"({"frame":0,"time":10.0,"x":10.1,"y":0.1,"z":0,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"score":0.4,"layer":10})"
    "\n"
    R"({"frame":1,"time":10.1,"x":30,"y":2,"z":3,"l":1.6,"w":1.6,"h":1.0,"yaw":0.5,"score":0.8,"layer":13})"
    "\n"
    R"({"frame":1,"time":10.1,"x":50,"y":-5,"z":1,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"score":0.7,"layer":11})"
    "\n"
    R"({"frame":2,"time":10.2,"x":5,"y":1,"z":-1,"l":1.6,"w":1.6,"h":1.0,"yaw":0,"score":0.35,"layer":9})"
    "\n";

}  // namespace

TEST_CASE("drone_eval_cli: JSON output of a small pair of files", "[cli]") {
  eval_test::TempDir dir;
  const std::string labels = dir.write("labels.jsonl", kLabels);
  const std::string dets = dir.write("dets.jsonl", kDets);
  const std::string out = dir.file("out.json");
  const std::string table = dir.file("table.txt");
  REQUIRE(run_cmd(std::string(DRONE_EVAL_EXE) + " --labels " + q(labels) + " --detections " + q(dets) + " --json " +
                  q(out) + " > " + q(table) + " 2>&1") == 0);
  const nlohmann::json j = nlohmann::json::parse(slurp(out));
  const nlohmann::json& o = j["overall"];
  CHECK(o["tp"] == 2);
  CHECK(o["fp"] == 2);
  CHECK(o["fn"] == 1);
  CHECK(o["hard"] == 1);
  CHECK(o["ignored"] == 1);
  CHECK(o["precision"].get<double>() == Approx(0.5));
  CHECK(o["recall"].get<double>() == Approx(2.0 / 3.0));
  CHECK(o["f1"].get<double>() == Approx(4.0 / 7.0));
  CHECK(o["mean_iou"].get<double>() == Approx((1.4 / 1.8 + 1.0) / 2));
  CHECK(j["counts"]["frames"] == 4);
  CHECK(j["counts"]["frames_with_gt"] == 3);
  CHECK(j["counts"]["gt_boxes"] == 4);
  CHECK(j["counts"]["detections"] == 5);
  CHECK(j["counts"]["unlabelled_detections"] == 0);
  const nlohmann::json& br = j["by_range"];
  REQUIRE(br.size() == 4);
  CHECK(br[0]["tp"] == 1);
  CHECK(br[0]["fp"] == 2);
  CHECK(br[1]["tp"] == 1);
  CHECK(br[2]["hard"] == 1);
  CHECK(br[2]["ignored"] == 1);
  CHECK(br[3]["fn"] == 1);
  CHECK(br[3]["precision"].is_null());
  CHECK(br[3]["recall"] == 0.0);
  CHECK(j["by_layer"][10]["tp"] == 1);
  CHECK(j["by_layer"][13]["tp"] == 1);
  CHECK(j["by_layer"][9]["fp"] == 1);
  CHECK(j["by_layer"][8]["fn"] == 1);
  const std::string t = slurp(table);
  CHECK(t.find("overall") != std::string::npos);
  CHECK(t.find("0.5000") != std::string::npos);

  // --score-threshold 0.5 drops the duplicate and the empty frame's FP: P = 1.
  REQUIRE(run_cmd(std::string(DRONE_EVAL_EXE) + " --labels " + q(labels) + " --detections " + q(dets) +
                  " --score-threshold 0.5 --iou 0.3 --min-points 10 --json - > " + q(out) + " 2> " + q(table)) == 0);
  const nlohmann::json s = nlohmann::json::parse(slurp(out));
  CHECK(s["overall"]["precision"] == 1.0);
  CHECK(s["counts"]["below_score_threshold"] == 2);
  CHECK(slurp(table).find("overall") != std::string::npos);

  // --min-points 0: the 4-point box counts (TP), the 12-point box is still an FN.
  REQUIRE(run_cmd(std::string(DRONE_EVAL_EXE) + " --labels " + q(labels) + " --detections " + q(dets) +
                  " --min-points 0 --json " + q(out) + " > /dev/null 2>&1") == 0);
  const nlohmann::json m = nlohmann::json::parse(slurp(out));
  CHECK(m["overall"]["tp"] == 3);
  CHECK(m["overall"]["hard"] == 0);

  // Layer options.
  REQUIRE(run_cmd(std::string(DRONE_EVAL_EXE) + " --labels " + q(labels) + " --detections " + q(dets) +
                  " --layer-bottom -4 --layer-height 2 --num-layers 4 --json " + q(out) + " > /dev/null 2>&1") == 0);
  const nlohmann::json l = nlohmann::json::parse(slurp(out));
  REQUIRE(l["by_layer"].size() == 4);
  CHECK(l["by_layer"][2]["tp"] == 1);  // z = 0: floor(4 / 2) = 2
  CHECK(l["by_layer"][3]["tp"] == 1);  // z = 3: floor(3.5) = 3
  CHECK(l["by_layer"][1]["fn"] == 1);  // z = -2: floor(1) = 1
}

TEST_CASE("drone_eval_cli: --help, bad command lines and bad files", "[cli]") {
  eval_test::TempDir dir;
  const std::string exe = DRONE_EVAL_EXE;
  const std::string out = dir.file("out.txt");
  REQUIRE(run_cmd(exe + " --help > " + q(out)) == 0);
  const std::string help = slurp(out);
  for (const char* opt : {"--labels", "--detections", "--iou", "--min-points", "--score-threshold", "--json",
                          "--layer-bottom", "--layer-height", "--num-layers", "--strict", "n/a"})
    CHECK(help.find(opt) != std::string::npos);

  const std::string labels = dir.write("labels.jsonl", kLabels);
  const std::string dets = dir.write("dets.jsonl", kDets);
  CHECK(run_cmd(exe + " --labels " + q(labels) + " 2> /dev/null") == 2);
  CHECK(run_cmd(exe + " --labels " + q(labels) + " --detections " + q(dets) + " --iou abc 2> /dev/null") == 2);
  CHECK(run_cmd(exe + " --labels " + q(labels) + " --detections " + q(dets) + " --iou 0 2> /dev/null") == 2);
  CHECK(run_cmd(exe + " --labels " + q(labels) + " --detections " + q(dets) + " --bogus 2> /dev/null") == 2);

  const std::string bad = dir.write("bad.jsonl", std::string(kDets) + R"({"frame":2,"time":10.2,"x":5})" "\n");
  CHECK(run_cmd(exe + " --labels " + q(labels) + " --detections " + q(bad) + " > /dev/null 2> " + q(out)) == 1);
  CHECK(slurp(out).find(bad + ":6: missing key \"y\"") != std::string::npos);

  const std::string extra = dir.write("extra.jsonl", std::string(kDets) +
      R"({"frame":9,"time":10.9,"x":5,"y":0,"z":0,"l":1.6,"w":1.6,"h":1,"yaw":0,"score":0.9,"layer":10})" "\n");
  CHECK(run_cmd(exe + " --labels " + q(labels) + " --detections " + q(extra) + " > /dev/null 2> " + q(out)) == 0);
  CHECK(slurp(out).find("warning: " + extra + ":6: detection for frame 9") != std::string::npos);
  CHECK(run_cmd(exe + " --strict --labels " + q(labels) + " --detections " + q(extra) + " > /dev/null 2> " + q(out)) == 1);
  CHECK(slurp(out).find("error: " + extra + ":6: detection for frame 9") != std::string::npos);
}
