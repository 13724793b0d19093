// Label and detection records of the drone detector's evaluation, and their JSON Lines
// readers (docs/labels.md). Every error names the file and the 1-based line number.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <istream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <pointpillars_drone/postprocess/types.hpp>

namespace scatterconv::drone::eval {

/// A malformed label or detection file. what() is "FILE:LINE: message" (LINE is 1-based; 0
/// when the file itself could not be opened).
class InputError : public std::runtime_error {
 public:
  InputError(const std::string& file, std::size_t line, const std::string& message)
      : std::runtime_error(file + ":" + std::to_string(line) + ": " + message), file_(file), line_(line) {}
  const std::string& file() const { return file_; }
  std::size_t line() const { return line_; }

 private:
  std::string file_;
  std::size_t line_;
};

/// The mesh's tight box size (optional in the labels).
struct TightSize {
  double l = 0, w = 0, h = 0;
};

/// One labelled drone in one frame (detector frame, metres, yaw rad CCW from +x).
struct GtBox {
  Box3dF64 box;
  std::int64_t track_id = 0;
  std::int64_t points = 0;  // LiDAR returns on the drone in this frame
  std::optional<TightSize> tight;
};

/// One line of a label file: a frame and its drones (boxes empty: no drone in the frame).
struct LabelFrame {
  std::string sequence;
  std::int64_t frame = 0;
  double time = 0;  // GPS seconds, window start
  std::vector<GtBox> boxes;
  std::size_t line = 0;  // line of the file it came from
};

/// One line of drone-detect's output.
struct DetectionRecord {
  std::int64_t frame = 0;
  double time = 0;
  Box3dF64 box;
  double score = 0;
  std::int64_t layer = 0;
  std::size_t line = 0;
};

namespace detail {

inline const nlohmann::json& require(const nlohmann::json& obj, const char* key, const std::string& where,
                                     const std::string& file, std::size_t line) {
  auto it = obj.find(key);
  if (it == obj.end()) throw InputError(file, line, "missing key \"" + std::string(key) + "\"" + where);
  return *it;
}

inline double get_number(const nlohmann::json& obj, const char* key, const std::string& where,
                         const std::string& file, std::size_t line) {
  const nlohmann::json& v = require(obj, key, where, file, line);
  if (!v.is_number())
    throw InputError(file, line, "\"" + std::string(key) + "\"" + where + " must be a number, got " +
                                     std::string(v.type_name()));
  const double d = v.get<double>();
  if (!std::isfinite(d)) throw InputError(file, line, "\"" + std::string(key) + "\"" + where + " is not finite");
  return d;
}

inline double get_positive(const nlohmann::json& obj, const char* key, const std::string& where,
                           const std::string& file, std::size_t line) {
  const double d = get_number(obj, key, where, file, line);
  if (!(d > 0)) throw InputError(file, line, "\"" + std::string(key) + "\"" + where + " must be > 0");
  return d;
}

inline std::int64_t get_integer(const nlohmann::json& obj, const char* key, const std::string& where,
                                const std::string& file, std::size_t line) {
  const nlohmann::json& v = require(obj, key, where, file, line);
  if (!v.is_number_integer())
    throw InputError(file, line, "\"" + std::string(key) + "\"" + where + " must be an integer, got " +
                                     (v.is_number() ? std::string("a non-integer number") : std::string(v.type_name())));
  if (v.is_number_unsigned() && v.get<std::uint64_t>() > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()))
    throw InputError(file, line, "\"" + std::string(key) + "\"" + where + " is out of range");
  return v.get<std::int64_t>();
}

inline Box3dF64 get_box(const nlohmann::json& obj, const std::string& where, const std::string& file,
                        std::size_t line) {
  Box3dF64 b;
  b.x = get_number(obj, "x", where, file, line);
  b.y = get_number(obj, "y", where, file, line);
  b.z = get_number(obj, "z", where, file, line);
  b.l = get_positive(obj, "l", where, file, line);
  b.w = get_positive(obj, "w", where, file, line);
  b.h = get_positive(obj, "h", where, file, line);
  b.yaw = get_number(obj, "yaw", where, file, line);
  return b;
}

/// Calls fn(object, line) for each non-blank line of in, parsed as a JSON object.
template <class Fn>
inline void for_each_json_line(std::istream& in, const std::string& file, Fn&& fn) {
  std::string text;
  std::size_t line = 0;
  while (std::getline(in, text)) {
    ++line;
    if (!text.empty() && text.back() == '\r') text.pop_back();
    if (text.find_first_not_of(" \t") == std::string::npos) continue;
    nlohmann::json obj;
    try {
      obj = nlohmann::json::parse(text);
    } catch (const nlohmann::json::parse_error& e) {
      throw InputError(file, line, std::string("bad JSON: ") + e.what());
    }
    if (!obj.is_object()) throw InputError(file, line, "expected a JSON object, got " + std::string(obj.type_name()));
    fn(obj, line);
  }
  if (in.bad()) throw InputError(file, line, "read error");
}

inline std::ifstream open_or_throw(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, 0, "cannot open file");
  return in;
}

}  // namespace detail

/// Parses a label file (docs/labels.md) from a stream; `file` names it in errors. Frame numbers
/// must be unique within the file (detections refer to frames by number alone).
inline std::vector<LabelFrame> parse_labels(std::istream& in, const std::string& file) {
  std::vector<LabelFrame> frames;
  std::map<std::int64_t, std::size_t> seen;  // frame -> line
  detail::for_each_json_line(in, file, [&](const nlohmann::json& obj, std::size_t line) {
    LabelFrame f;
    f.line = line;
    const nlohmann::json& seq = detail::require(obj, "sequence", "", file, line);
    if (!seq.is_string())
      throw InputError(file, line, "\"sequence\" must be a string, got " + std::string(seq.type_name()));
    f.sequence = seq.get<std::string>();
    f.frame = detail::get_integer(obj, "frame", "", file, line);
    f.time = detail::get_number(obj, "time", "", file, line);
    const nlohmann::json& boxes = detail::require(obj, "boxes", "", file, line);
    if (!boxes.is_array())
      throw InputError(file, line, "\"boxes\" must be an array, got " + std::string(boxes.type_name()));
    for (std::size_t i = 0; i < boxes.size(); ++i) {
      const std::string where = " in boxes[" + std::to_string(i) + "]";
      const nlohmann::json& b = boxes[i];
      if (!b.is_object()) throw InputError(file, line, "boxes[" + std::to_string(i) + "] must be an object");
      GtBox g;
      g.box = detail::get_box(b, where, file, line);
      g.track_id = detail::get_integer(b, "track_id", where, file, line);
      g.points = detail::get_integer(b, "points", where, file, line);
      if (g.points < 0) throw InputError(file, line, "\"points\"" + where + " must be >= 0");
      auto t = b.find("tight");
      if (t != b.end()) {
        if (!t->is_object()) throw InputError(file, line, "\"tight\"" + where + " must be an object");
        const std::string tw = " in boxes[" + std::to_string(i) + "].tight";
        g.tight = TightSize{detail::get_positive(*t, "l", tw, file, line), detail::get_positive(*t, "w", tw, file, line),
                            detail::get_positive(*t, "h", tw, file, line)};
      }
      f.boxes.push_back(g);
    }
    auto [it, fresh] = seen.emplace(f.frame, line);
    if (!fresh)
      throw InputError(file, line, "frame " + std::to_string(f.frame) + " already labelled on line " +
                                       std::to_string(it->second));
    frames.push_back(std::move(f));
  });
  return frames;
}

/// Parses drone-detect output (one detection per line; unknown keys are ignored).
inline std::vector<DetectionRecord> parse_detections(std::istream& in, const std::string& file) {
  std::vector<DetectionRecord> dets;
  detail::for_each_json_line(in, file, [&](const nlohmann::json& obj, std::size_t line) {
    DetectionRecord d;
    d.line = line;
    d.frame = detail::get_integer(obj, "frame", "", file, line);
    d.time = detail::get_number(obj, "time", "", file, line);
    d.box = detail::get_box(obj, "", file, line);
    d.score = detail::get_number(obj, "score", "", file, line);
    d.layer = detail::get_integer(obj, "layer", "", file, line);
    dets.push_back(d);
  });
  return dets;
}

inline std::vector<LabelFrame> read_labels(const std::string& path) {
  std::ifstream in = detail::open_or_throw(path);
  return parse_labels(in, path);
}

inline std::vector<DetectionRecord> read_detections(const std::string& path) {
  std::ifstream in = detail::open_or_throw(path);
  return parse_detections(in, path);
}

}  // namespace scatterconv::drone::eval
