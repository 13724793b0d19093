// drone-eval: precision, recall and F1 of drone-detect's output against a label file
// (docs/evaluation.md). Exit status: 0 done, 1 bad input file or unwritable --json file,
// 2 bad command line.
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <pointpillars_drone/eval/evaluate.hpp>
#include <pointpillars_drone/eval/records.hpp>
#include <pointpillars_drone/eval/report.hpp>

namespace ev = scatterconv::drone::eval;

namespace {

const char* kUsage =
    "usage: drone-eval --labels LABELS.jsonl --detections DETECTIONS.jsonl [options]\n"
    "\n"
    "Scores drone-detect's JSON-lines output against a label file (docs/labels.md) and prints\n"
    "precision, recall and F1 overall, by range and by altitude layer (docs/evaluation.md).\n"
    "Per frame, detections are taken by descending score (ties in file order); each is matched\n"
    "to the still unmatched ground-truth box of highest rotated 3D IoU: a TP if that IoU is at\n"
    "least the threshold, else an FP. Unmatched ground truth is an FN. Ground truth with fewer\n"
    "than --min-points returns is a hard case: not counted in recall, and a detection matched\n"
    "to it is ignored (neither TP nor FP). The label file decides which frames exist.\n"
    "\n"
    "options:\n"
    "  --labels FILE          label file, JSON lines, one frame per line (required)\n"
    "  --detections FILE      detections, JSON lines, one detection per line (required)\n"
    "  --iou T                3D IoU threshold of a true positive, in (0, 1] (default 0.3)\n"
    "  --min-points N         ground truth with fewer returns is a hard case (default 10)\n"
    "  --score-threshold S    drop detections with score < S before matching (default: keep all)\n"
    "  --layer-bottom Z       bottom of layer 0, m (default -10.5)\n"
    "  --layer-height H       layer height, m (default 1.0)\n"
    "  --num-layers L         number of layers; z outside is clamped to 0..L-1 (default 21)\n"
    "  --strict               a detection of a frame not in the labels, or whose time differs\n"
    "                         from its frame's by more than 1 ms, is an error (default: warning)\n"
    "  --json FILE            also write the full result as JSON to FILE ('-': stdout, and the\n"
    "                         table goes to stderr)\n"
    "  --help                 this text\n"
    "\n"
    "Precision, recall or F1 of 0/0 is printed as n/a (null in JSON).\n"
    "Exit status: 0 done, 1 bad input file (or --json file not writable), 2 bad command line.\n";

[[noreturn]] void usage_error(const std::string& msg) {
  std::cerr << "drone-eval: " << msg << "\n(drone-eval --help for usage)\n";
  std::exit(2);
}

double parse_double(const std::string& opt, const std::string& s) {
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v)) usage_error(opt + ": not a number: '" + s + "'");
  return v;
}

long long parse_int(const std::string& opt, const std::string& s) {
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (s.empty() || *end != '\0' || errno == ERANGE) usage_error(opt + ": not an integer: '" + s + "'");
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::string labels_path, dets_path, json_path;
  ev::EvalConfig cfg;
  std::vector<std::string> args(argv + 1, argv + argc);
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= args.size()) usage_error(a + " needs a value");
      return args[++i];
    };
    if (a == "--help" || a == "-h") {
      std::cout << kUsage;
      return 0;
    } else if (a == "--labels") {
      labels_path = value();
    } else if (a == "--detections") {
      dets_path = value();
    } else if (a == "--iou") {
      cfg.iou_threshold = parse_double(a, value());
    } else if (a == "--min-points") {
      cfg.min_points = parse_int(a, value());
    } else if (a == "--score-threshold") {
      cfg.score_threshold = parse_double(a, value());
    } else if (a == "--layer-bottom") {
      cfg.layer_bottom = parse_double(a, value());
    } else if (a == "--layer-height") {
      cfg.layer_height = parse_double(a, value());
    } else if (a == "--num-layers") {
      const long long n = parse_int(a, value());
      if (n < 1 || n > 100000) usage_error("--num-layers must be in 1..100000");
      cfg.num_layers = static_cast<int>(n);
    } else if (a == "--strict") {
      cfg.strict = true;
    } else if (a == "--json") {
      json_path = value();
    } else {
      usage_error("unknown argument '" + a + "'");
    }
  }
  if (labels_path.empty()) usage_error("--labels is required");
  if (dets_path.empty()) usage_error("--detections is required");
  try {
    cfg.validate();
  } catch (const std::invalid_argument& e) {
    usage_error(e.what());
  }

  ev::EvalResult result;
  try {
    const std::vector<ev::LabelFrame> labels = ev::read_labels(labels_path);
    const std::vector<ev::DetectionRecord> dets = ev::read_detections(dets_path);
    result = ev::evaluate(labels, dets, cfg, dets_path);
  } catch (const ev::InputError& e) {
    std::cerr << "drone-eval: error: " << e.what() << "\n";
    return 1;
  }
  for (const std::string& w : result.warnings) std::cerr << "drone-eval: warning: " << w << "\n";
  const std::int64_t nwarn = result.unlabelled + result.time_mismatches;
  if (nwarn > static_cast<std::int64_t>(result.warnings.size()))
    std::cerr << "drone-eval: warning: " << nwarn - static_cast<std::int64_t>(result.warnings.size())
              << " more warnings not shown\n";

  const bool json_stdout = json_path == "-";
  ev::print_table(json_stdout ? std::cerr : std::cout, result, cfg);
  if (!json_path.empty()) {
    const std::string text = ev::to_json(result, cfg).dump(2) + "\n";
    if (json_stdout) {
      std::cout << text;
    } else {
      std::ofstream out(json_path, std::ios::binary);
      if (!(out << text) || !(out.flush())) {
        std::cerr << "drone-eval: error: cannot write " << json_path << "\n";
        return 1;
      }
    }
  }
  return 0;
}
