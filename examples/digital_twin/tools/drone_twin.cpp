// drone-twin: the digital twin's command line (docs/twin.md).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <sys/stat.h>
#include <vector>

#include "digital_twin/dataset_writer.hpp"
#include "digital_twin/directivity.hpp"
#include "digital_twin/euclidean_augment.hpp"
#include "digital_twin/drone_tracer.hpp"
#include "digital_twin/errors.hpp"
#include "digital_twin/sensor.hpp"
#include "digital_twin/twinset.hpp"

using namespace digital_twin;

namespace {

const char* kUsage = R"(drone-twin: a simulated Livox LiDAR that ray-traces drones into scenes (docs/twin.md)

usage: drone-twin COMMAND [OPTIONS]

commands:
  twinset OUT_DIR     write the compact training set OUT_DIR/backgrounds.safetensors and
                      OUT_DIR/instances.safetensors (format: docs/twin.md, "Twinset format")
  dataset OUT_DIR SCENARIO.json...
                      simulate each scenario (one sequence each, docs/twin.md "Scenario
                      format") and write OUT_DIR/SPLIT/NAME.las, OUT_DIR/SPLIT/NAME.labels.jsonl
                      (docs/labels.md), OUT_DIR/hard_cases.jsonl, OUT_DIR/manifest.json; an
                      "output_frame": "earth" scenario also OUT_DIR/SPLIT/NAME.flight/ (earth
                      LAS, SBET, flight logs, drone_label.json: docs/twin.md)
  augment IN.las IN.labels.jsonl OUT.las OUT.labels.jsonl
                      Euclidean augmentation (the paper's baseline): paste rotated, translated
                      copies of each labelled drone cluster elsewhere in its frame
  directivity OUT_PREFIX
                      returns on a drone in every 1 m cell of the field of view in a 100 ms
                      and a 200 ms window: OUT_PREFIX.csv and OUT_PREFIX_{100ms,200ms}_zZ.png
  help                this text

options of twinset and directivity:
  --sensor MODE       avia (default: Mid-70 pattern stretched to 70.4 x 77.2 deg, 240k rays/s),
                      mid70 (the pattern file as it is, 100k rays/s), rosette (parametric)
  --pattern FILE      Mid-70 pattern .npy (default SHARED/scan_pattern/mid70.npy)
  --mesh FILE         drone mesh (any format assimp reads; default: SHARED/mesh/iris.stl with
                      its four propellers)
  --mesh-scale S      scale of the drone mesh (default 1)
  --noise M           range noise sigma in metres (default 0.02)
  --no-progress       no progress bar on standard error

twinset options:
  --seed N            seed (default 1); the same seed gives the same bytes
  --backgrounds B     number of backgrounds (default 400)
  --instances N       number of drone instances (default 2500)
  --phases K          pattern phases (default 8)
  --scenes LIST       comma-separated scene kinds (default field,bridge,lock,urban; also empty)
  --height-min H, --height-max H   sensor height above ground / water (default 3, 30 m)
  --range-min R, --range-max R     instance range from the sensor (default 2, 68 m)
  --min-hits N        keep instances with at least N returns (default 1)

dataset options (the sensor, mesh and seed come from each scenario file):
  --train F, --val F  fractions of sequences for train and val by a hash of the name
                      (default 0.7, 0.15; the rest is test); a scenario's "split" wins
  --min-points N      boxes with fewer returns are listed as hard cases (default 10)
  --las-per-frame     one LAS file per frame (OUT_DIR/SPLIT/NAME/frame_NNNNNN.las)
  --pattern FILE, --no-progress as above

augment options:
  --copies N          copies per cluster (default 1); --min-points N: clusters with fewer
                      points are not copied (default 10); --seed N

directivity options (and --sensor, --pattern, --mesh, --mesh-scale):
  --cell M            cell size (default 1 m); --x-max X (default 60), --y-half Y (40),
                      --z-half Z (10.5); --yaw DEG drone heading (default 0)
  --slices LIST       z of the PNG slices (default -10,-5,0,5,10)
  --threshold N       cells with fewer returns are drawn as blind (default 10)
  --max-colour N      returns at the red end of the colour ramp (default 50)

SHARED is )" DIGITAL_TWIN_SHARED_DATA_DIR R"(.
)";

struct Args {
  std::string command;
  std::vector<std::string> positional;
  std::map<std::string, std::string> opt;
  std::vector<std::string> used;
};

const std::vector<std::string> kFlags = {"--no-progress", "--las-per-frame"};

Args parse(int argc, char** argv) {
  Args a;
  if (argc < 2) throw TwinError("no command given (try drone-twin help)");
  a.command = argv[1];
  for (int i = 2; i < argc; ++i) {
    std::string s = argv[i];
    if (s.rfind("--", 0) == 0) {
      if (std::find(kFlags.begin(), kFlags.end(), s) != kFlags.end()) {
        a.opt[s] = "1";
        continue;
      }
      if (i + 1 >= argc) throw TwinError("option " + s + " needs a value");
      a.opt[s] = argv[++i];
    } else {
      a.positional.push_back(s);
    }
  }
  return a;
}

std::string get(Args& a, const std::string& k, const std::string& def) {
  a.used.push_back(k);
  auto it = a.opt.find(k);
  return it == a.opt.end() ? def : it->second;
}

double get_num(Args& a, const std::string& k, double def) {
  const std::string v = get(a, k, "");
  if (v.empty()) return def;
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (!end || *end || !std::isfinite(d)) throw TwinError("option " + k + ": \"" + v + "\" is not a number");
  return d;
}

long long get_int(Args& a, const std::string& k, long long def) {
  const std::string v = get(a, k, "");
  if (v.empty()) return def;
  char* end = nullptr;
  const long long d = std::strtoll(v.c_str(), &end, 10);
  if (!end || *end) throw TwinError("option " + k + ": \"" + v + "\" is not an integer");
  return d;
}

std::uint64_t get_seed(Args& a) {
  const long long s = get_int(a, "--seed", 1);
  if (s < 0) throw TwinError("option --seed must be >= 0");
  return std::uint64_t(s);
}

void check_all_used(const Args& a) {
  for (const auto& kv : a.opt)
    if (std::find(a.used.begin(), a.used.end(), kv.first) == a.used.end())
      throw TwinError("unknown option " + kv.first + " for command " + a.command);
}

std::string shared(const std::string& rel) { return std::string(DIGITAL_TWIN_SHARED_DATA_DIR) + "/" + rel; }

SensorSpec sensor_from_args(Args& a) {
  const PatternMode m = pattern_mode_from_string(get(a, "--sensor", "avia"));
  const std::string file = get(a, "--pattern", shared("scan_pattern/mid70.npy"));
  SensorSpec s = m == PatternMode::avia ? SensorSpec::avia(file) : m == PatternMode::mid70 ? SensorSpec::mid70(file) : SensorSpec::rosette();
  s.range_noise_m = get_num(a, "--noise", s.range_noise_m);
  s.validate();
  return s;
}

DroneMeshSpec mesh_from_args(Args& a, std::string& name) {
  const std::string mesh = get(a, "--mesh", "");
  const double scale = get_num(a, "--mesh-scale", 1.0);
  if (mesh.empty()) {
    DroneMeshSpec s = DroneMeshSpec::iris(shared("mesh"));
    s.scale = scale;
    name = "iris.stl + 4 props (iris_prop_ccw.dae, iris_prop_cw.dae), scale " + std::to_string(scale);
    return s;
  }
  name = mesh + ", scale " + std::to_string(scale);
  return DroneMeshSpec::single(mesh, scale);
}

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ','))
    if (!item.empty()) out.push_back(item);
  return out;
}

std::string command_line(int argc, char** argv) {
  std::string s = "drone-twin";
  for (int i = 1; i < argc; ++i) s += std::string(" ") + argv[i];
  return s;
}

int cmd_twinset(Args& a, const std::string& cmdline) {
  if (a.positional.size() != 1) throw TwinError("twinset needs one OUT_DIR");
  const std::string dir = a.positional[0];
  TwinsetOptions o;
  const SensorSpec spec = sensor_from_args(a);
  std::string mesh_name;
  const DroneMeshSpec mesh = mesh_from_args(a, mesh_name);
  o.seed = get_seed(a);
  o.backgrounds = get_int(a, "--backgrounds", o.backgrounds);
  o.instances = get_int(a, "--instances", o.instances);
  o.phases = get_int(a, "--phases", o.phases);
  const std::string scenes = get(a, "--scenes", "");
  if (!scenes.empty()) o.scenes = split_list(scenes);
  o.sensor_height_min = get_num(a, "--height-min", o.sensor_height_min);
  o.sensor_height_max = get_num(a, "--height-max", o.sensor_height_max);
  o.range_min = get_num(a, "--range-min", o.range_min);
  o.range_max = get_num(a, "--range-max", o.range_max);
  o.min_hits = get_int(a, "--min-hits", o.min_hits);
  o.progress = get(a, "--no-progress", "") != "1";
  o.generator = cmdline;
  check_all_used(a);
  mkdir(dir.c_str(), 0755);
  ScanPattern pattern(spec);
  DroneModel drone(mesh);
  const TwinsetSummary s = write_twinset(dir, pattern, drone, mesh_name, o);
  std::printf("twinset %s: %lld backgrounds (%.1f MB), %lld instances with %lld returns (%.1f MB), %lld poses tried\n",
              dir.c_str(), (long long)s.backgrounds, s.background_bytes / 1e6, (long long)s.instances,
              (long long)s.returns, s.instance_bytes / 1e6, (long long)s.attempts);
  return 0;
}

int cmd_dataset(Args& a, const std::string& cmdline) {
  if (a.positional.size() < 2) throw TwinError("dataset needs OUT_DIR and at least one SCENARIO.json");
  DatasetOptions o;
  o.train = get_num(a, "--train", o.train);
  o.val = get_num(a, "--val", o.val);
  o.min_points = get_int(a, "--min-points", o.min_points);
  o.las_per_frame = get(a, "--las-per-frame", "") == "1";
  o.progress = get(a, "--no-progress", "") != "1";
  o.generator = cmdline;
  o.mesh_dir = shared("mesh");
  const std::string pattern = get(a, "--pattern", shared("scan_pattern/mid70.npy"));
  check_all_used(a);
  std::vector<Scenario> scenarios;
  for (std::size_t i = 1; i < a.positional.size(); ++i) scenarios.push_back(read_scenario(a.positional[i], pattern));
  const auto out = write_dataset(scenarios, a.positional[0], o);
  for (const auto& s : out)
    std::printf("%s [%s]: %lld frames, %lld points, %lld boxes (%lld hard cases) -> %s\n", s.name.c_str(), s.split.c_str(),
                (long long)s.frames, (long long)s.points, (long long)s.boxes, (long long)s.hard_cases, s.las.c_str());
  for (const auto& s : out)  // legal, but rarely meant: e.g. a monitor facing away from its scene
    if (s.points == 0)
      std::fprintf(stderr, "drone-twin: warning: sequence %s has no returns at all (is the scene in the sensor's view?)\n",
                   s.name.c_str());
  return 0;
}

int cmd_augment(Args& a) {
  if (a.positional.size() != 4) throw TwinError("augment needs IN.las IN.labels.jsonl OUT.las OUT.labels.jsonl");
  AugmentOptions o;
  o.copies = get_int(a, "--copies", o.copies);
  o.min_points = get_int(a, "--min-points", o.min_points);
  o.seed = get_seed(a);
  check_all_used(a);
  const AugmentSummary s = euclidean_augment_files(a.positional[0], a.positional[1], a.positional[2], a.positional[3], o);
  std::printf("augment: %lld frames, %lld clusters copied %lld times, %lld -> %lld points\n", (long long)s.frames,
              (long long)s.clusters, (long long)s.pasted, (long long)s.points_in, (long long)s.points_out);
  return 0;
}

int cmd_directivity(Args& a) {
  if (a.positional.size() != 1) throw TwinError("directivity needs OUT_PREFIX");
  const SensorSpec spec = sensor_from_args(a);
  std::string mesh_name;
  const DroneMeshSpec mesh = mesh_from_args(a, mesh_name);
  DirectivityOptions o;
  o.cell = get_num(a, "--cell", o.cell);
  o.x_max = get_num(a, "--x-max", o.x_max);
  o.y_half = get_num(a, "--y-half", o.y_half);
  o.z_half = get_num(a, "--z-half", o.z_half);
  o.yaw = get_num(a, "--yaw", 0) * M_PI / 180;
  o.progress = get(a, "--no-progress", "") != "1";
  std::vector<double> slices;
  for (const auto& v : split_list(get(a, "--slices", "-10,-5,0,5,10"))) {
    char* end = nullptr;
    const double d = std::strtod(v.c_str(), &end);
    if (!end || *end) throw TwinError("option --slices: \"" + v + "\" is not a number");
    if (std::abs(d) >= o.z_half) throw TwinError("option --slices: " + v + " is outside +-z-half");
    slices.push_back(d);
  }
  const int threshold = int(get_int(a, "--threshold", 10)), maxc = int(get_int(a, "--max-colour", 50));
  check_all_used(a);
  ScanPattern pattern(spec);
  DroneModel drone(mesh);
  const auto cells = directivity(pattern, drone, o);
  write_directivity_csv(a.positional[0] + ".csv", cells);
  std::size_t files = 0;
  for (bool w200 : {false, true}) files += write_directivity_pngs(a.positional[0], cells, o, slices, w200, threshold, maxc).size();
  std::int64_t blind100 = 0, blind200 = 0;
  for (const auto& c : cells) {
    blind100 += c.returns_100ms < threshold;
    blind200 += c.returns_200ms < threshold;
  }
  std::printf("directivity: %zu cells in the field of view; < %d returns in 100 ms: %lld, in 200 ms: %lld; %s.csv and %zu PNG slices\n",
              cells.size(), threshold, (long long)blind100, (long long)blind200, a.positional[0].c_str(), files);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    Args a = parse(argc, argv);
    if (a.command == "help" || a.command == "--help" || a.command == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    const std::string cmdline = command_line(argc, argv);
    if (a.command == "twinset") return cmd_twinset(a, cmdline);
    if (a.command == "dataset") return cmd_dataset(a, cmdline);
    if (a.command == "augment") return cmd_augment(a);
    if (a.command == "directivity") return cmd_directivity(a);
    throw TwinError("unknown command \"" + a.command + "\" (try drone-twin help)");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "drone-twin: %s\n", e.what());
    return 2;
  }
}
