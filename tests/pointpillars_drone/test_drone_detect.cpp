// drone-detect end to end: a LAS file made from the parity fixture's frames goes through the
// executable; its JSON lines must be the in-process detector's detections of the same frames
// (framing, options and printing are what this checks; the network and the post-processing
// are checked against PyTorch by network_parity and postprocess_parity).
#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "pointpillars_drone/detector/detector.hpp"
#include "pointpillars_drone/frames/las_frames.hpp"
#include "pointpillars_drone/las/writer.hpp"

using namespace scatterconv;
using namespace scatterconv::drone;

TEST_CASE("drone-detect prints the detector's detections of every frame", "[drone_detect]") {
  const std::string dir = PARITY_DIR, work = DETECT_WORK_DIR;
  SafetensorsFile::Options opt;
  opt.allowed_dtypes = {"F32", "F16", "I32", "I64"};
  const auto ref = SafetensorsFile::load(dir + "/reference.safetensors", opt);
  // Three 100 ms frames of points, GPS time inside each window; intensity as LAS integers.
  std::vector<las::Point> points;
  for (int f = 0; f < 3; ++f) {
    const auto& xyzi = ref.floats("frame" + std::to_string(f) + ".points");
    const size_t n = xyzi.size() / 4;
    for (size_t j = 0; j < n; ++j) {
      las::Point p;
      p.x = xyzi[4 * j];
      p.y = xyzi[4 * j + 1];
      p.z = xyzi[4 * j + 2];
      p.intensity = uint16_t(std::lround(xyzi[4 * j + 3] * 255));
      p.gps_time = 5000.01 + 0.1 * f + 0.08 * double(j) / double(n);
      p.return_number = p.number_of_returns = 1;
      points.push_back(p);
    }
  }
  const std::string las_path = work + "/frames.las", out_path = work + "/detections.jsonl";
  las::WriterOptions wo;
  wo.scale = std::array<double, 3>{1e-6, 1e-6, 1e-6};
  wo.offset = std::array<double, 3>{0, 0, 0};
  {
    las::Writer w(las_path, wo);
    w.write(points);
    w.close();
  }
  const std::string cmd = std::string(DRONE_DETECT_EXE) + " --weights " + dir + "/model.safetensors --score-threshold 0.2" +
                          " --output " + out_path + " " + las_path + " 2> " + work + "/stderr.txt";
  REQUIRE(std::system(cmd.c_str()) == 0);

  // The same frames through the library.
  Detector detector(dir + "/model.safetensors");
  detector.postprocess().post.score_threshold = 0.2;
  std::vector<std::vector<Detection>> want;
  std::vector<double> frame_times;
  split_las_file(las_path, FrameSplitter::Options{}, [&](Frame&& f) {
    want.push_back(detector.detect(f.points));
    frame_times.push_back(f.start_time);
  });
  REQUIRE(want.size() == 3);

  std::ifstream in(out_path);
  std::string line;
  std::vector<std::vector<nlohmann::json>> got(3);
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    REQUIRE(j.at("file") == las_path);
    const int frame = j.at("frame").get<int>();
    REQUIRE((frame >= 0 && frame < 3));
    got[size_t(frame)].push_back(j);
  }
  size_t total = 0;
  for (int f = 0; f < 3; ++f) {
    INFO("frame " << f);
    REQUIRE(got[size_t(f)].size() == want[size_t(f)].size());
    total += want[size_t(f)].size();
    for (size_t k = 0; k < got[size_t(f)].size(); ++k) {
      const auto& j = got[size_t(f)][k];
      const auto& d = want[size_t(f)][k];
      REQUIRE(j.at("time").get<double>() == Approx(frame_times[size_t(f)]).margin(1e-6));
      REQUIRE(j.at("x").get<double>() == Approx(d.box.x).margin(1e-4));
      REQUIRE(j.at("y").get<double>() == Approx(d.box.y).margin(1e-4));
      REQUIRE(j.at("z").get<double>() == Approx(d.box.z).margin(1e-4));
      REQUIRE(j.at("l").get<double>() == Approx(d.box.l).margin(1e-4));
      REQUIRE(j.at("yaw").get<double>() == Approx(d.box.yaw).margin(1e-5));
      REQUIRE(j.at("score").get<double>() == Approx(d.score).margin(1e-5));
      REQUIRE(j.at("score").get<double>() >= 0.2 - 1e-6);
      REQUIRE(j.at("layer").get<int>() == d.layer);
    }
  }
  REQUIRE(total > 0);  // a random model over these frames does fire

  // --cluster-min-points reaches the refinement: no cluster holds a million returns, so every
  // box is dropped as unsupported.
  const std::string none_path = work + "/none.jsonl";
  const std::string none_cmd = std::string(DRONE_DETECT_EXE) + " --weights " + dir +
                               "/model.safetensors --score-threshold 0.2 --cluster-min-points 1000000 --output " +
                               none_path + " " + las_path + " 2> " + work + "/stderr_none.txt";
  REQUIRE(std::system(none_cmd.c_str()) == 0);
  std::ifstream none_in(none_path);
  int none_lines = 0;
  while (std::getline(none_in, line)) ++none_lines;
  CHECK(none_lines == 0);
}

TEST_CASE("drone-detect rejects bad arguments and bad files with a message", "[drone_detect]") {
  const std::string exe = DRONE_DETECT_EXE, work = DETECT_WORK_DIR;
  const auto run = [&](const std::string& args) {
    const int rc = std::system((exe + " " + args + " > " + work + "/o.txt 2> " + work + "/e.txt").c_str());
    std::ifstream e(work + "/e.txt");
    return std::make_pair(WEXITSTATUS(rc), std::string((std::istreambuf_iterator<char>(e)), std::istreambuf_iterator<char>()));
  };
  // No --weights: the bundled models/ppdrone_drone.safetensors loads, then x.las is missing.
  auto r = run("x.las");
  REQUIRE(r.first == 1);
  REQUIRE_THAT(r.second, Catch::Matchers::Contains("x.las"));
  REQUIRE_THAT(r.second, !Catch::Matchers::Contains("safetensors"));
  // Bad arguments: exit status 2 and a message naming the option.
  const auto usage_error = [&](const std::string& args, const std::string& message) {
    INFO("drone-detect " << args);
    const auto u = run(args);
    CHECK(u.first == 2);
    CHECK_THAT(u.second, Catch::Matchers::Contains(message));
  };
  usage_error("--weights w --window -5 x.las", "--window must be a positive");
  usage_error("--weights w --sensor-transform 2,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1 x.las", "not rigid");
  usage_error("--weights w --cluster-ring-ratio -1 x.las", "--cluster-ring-ratio must be a finite number >= 0");
  usage_error("--weights w --cluster-guard-height -0.5 x.las", "--cluster-guard-height must be a finite number >= 0");
  usage_error("--weights w --cluster-extent nan x.las", "--cluster-extent");
  usage_error("--weights w --cluster-connect inf x.las", "--cluster-connect");
  usage_error("--weights w --cluster-min-points 0 x.las", "--cluster-min-points must be a whole number >= 1");
  usage_error("--weights w --cluster-min-points 2.5 x.las", "--cluster-min-points must be a whole number >= 1");
  usage_error("--weights w --far-score-threshold 20 x.las", "--far-score-threshold needs R:S");
  usage_error("--weights w --far-score-threshold 20:0.3:1 x.las", "--far-score-threshold needs R:S");
  usage_error("--weights w --far-score-threshold -1:0.3 x.las", "R must be a number of metres >= 0");
  usage_error("--weights w --far-score-threshold 20:1.5 x.las", "S must be a score in [0, 1]");
  usage_error("--weights w --far-score-threshold 20:nan x.las", "--far-score-threshold");
  r = run("--weights " + work + "/missing.safetensors x.las");
  REQUIRE(r.first == 1);
  REQUIRE_THAT(r.second, Catch::Matchers::Contains("missing.safetensors"));
  r = run("--help");
  REQUIRE(r.first == 0);
}
