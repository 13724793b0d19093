// The network configuration a weights file carries in its metadata ("config", JSON; fields and
// defaults: docs/weights.md, ppdrone/config.py). Only what inference needs is read; a missing
// field takes the reference's default, a field of the wrong type is an error naming it.
#pragma once

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pointpillars_drone/network/safetensors.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"

namespace scatterconv::drone {

inline constexpr const char* kWeightsFormat = "scatterconv-pointpillars-drone";
inline constexpr int kWeightsFormatVersion = 1;

struct NetworkConfig {
  PillarConfig pillars;  // range, pillar size, limits, intensity
  int num_point_features = 9;
  int pfn_channels = 64;
  std::vector<int> layer_nums{4, 6, 6}, layer_strides{2, 2, 2}, num_filters{64, 128, 256},
      upsample_strides{1, 2, 4}, num_upsample_filters{128, 128, 128};
  double bn_eps = 1e-3;
  int anchor_layers = 21;
  int anchor_rotations = 2;
  int code_size = 7;
  int num_dir_bins = 2;
  std::string format = kWeightsFormat;
  int format_version = kWeightsFormatVersion;
  nlohmann::json json;  // the whole config as read (anchors, box coder, post for the decoder)

  // ---- derived ----
  int nx() const { return pillars.nx(); }
  int ny() const { return pillars.ny(); }
  int num_blocks() const { return int(layer_nums.size()); }
  // [h, w] after each block (3x3, pad 1, stride s: (n - 1) / s + 1).
  std::vector<std::array<int, 2>> block_grids() const {
    std::vector<std::array<int, 2>> out;
    int h = ny(), w = nx();
    for (int s : layer_strides) {
      h = (h - 1) / s + 1;
      w = (w - 1) / s + 1;
      out.push_back({h, w});
    }
    return out;
  }
  std::array<int, 2> head_grid() const {
    const auto g = block_grids();
    return {g[0][0] * upsample_strides[0], g[0][1] * upsample_strides[0]};
  }
  int num_anchors() const { return anchor_layers * anchor_rotations; }
  int cls_channels() const { return num_anchors(); }
  int box_channels() const { return num_anchors() * code_size; }
  int dir_channels() const { return num_anchors() * num_dir_bins; }
  int head_channels() const { return cls_channels() + box_channels() + dir_channels(); }
  int concat_channels() const {
    int k = 0;
    for (int u : num_upsample_filters) k += u;
    return k;
  }

  // Throws WeightsError (prefixed by where) when the config is not one this code can run.
  void validate(const std::string& where) const {
    const auto bad = [&](const std::string& what) { throw WeightsError(where + ": config: " + what); };
    if (format != kWeightsFormat) bad("format '" + format + "' is not '" + kWeightsFormat + "'");
    if (format_version != kWeightsFormatVersion)
      bad("format_version " + std::to_string(format_version) + " is not " + std::to_string(kWeightsFormatVersion));
    try {
      pillars.validate();
    } catch (const std::invalid_argument& e) {
      bad(e.what());
    }
    if (num_point_features != 9) bad("pillars.num_point_features must be 9");
    if (pfn_channels < 1) bad("pillars.pfn_channels must be >= 1");
    const size_t n = layer_nums.size();
    if (n < 1) bad("backbone.layer_nums is empty");
    if (layer_strides.size() != n || num_filters.size() != n || upsample_strides.size() != n ||
        num_upsample_filters.size() != n)
      bad("backbone.layer_strides, num_filters, upsample_strides, num_upsample_filters must have " +
          std::to_string(n) + " entries like layer_nums");
    for (size_t b = 0; b < n; ++b) {
      const std::string i = "[" + std::to_string(b) + "]";
      if (layer_nums[b] < 1) bad("backbone.layer_nums" + i + " must be >= 1");
      if (layer_strides[b] < 1) bad("backbone.layer_strides" + i + " must be >= 1");
      if (num_filters[b] < 1) bad("backbone.num_filters" + i + " must be >= 1");
      if (upsample_strides[b] < 1) bad("backbone.upsample_strides" + i + " must be >= 1");
      if (num_upsample_filters[b] < 1) bad("backbone.num_upsample_filters" + i + " must be >= 1");
    }
    if (!(bn_eps > 0)) bad("backbone.bn_eps must be > 0");
    const auto grids = block_grids();
    const auto head = head_grid();
    for (size_t b = 0; b < n; ++b)
      if (grids[b][0] * upsample_strides[b] != head[0] || grids[b][1] * upsample_strides[b] != head[1])
        bad("upsample " + std::to_string(b) + ": grid " + std::to_string(grids[b][0]) + " x " +
            std::to_string(grids[b][1]) + " times stride " + std::to_string(upsample_strides[b]) +
            " is not the head grid " + std::to_string(head[0]) + " x " + std::to_string(head[1]));
    if (anchor_layers < 1) bad("anchors.num_layers must be >= 1");
    if (anchor_rotations < 1) bad("anchors.rotations_deg is empty");
    if (code_size != 7) bad("box_coder.code_size must be 7");
    if (num_dir_bins != 2) bad("box_coder.num_dir_bins must be 2");
  }

  // Parses the metadata "config" JSON; where names the file in errors.
  static NetworkConfig from_json(const std::string& text, const std::string& where) {
    NetworkConfig c;
    try {
      c.json = nlohmann::json::parse(text);
    } catch (const nlohmann::json::parse_error& e) {
      throw WeightsError(where + ": metadata 'config' is not valid JSON (" + e.what() + ")");
    }
    if (!c.json.is_object()) throw WeightsError(where + ": metadata 'config' is not a JSON object");
    const nlohmann::json& j = c.json;
    const auto get = [&](const char* section, const char* key, auto& value) {
      const std::string path = std::string(section) + (*section ? "." : "") + key;
      const nlohmann::json* s = &j;
      if (*section) {
        if (!j.contains(section)) return;
        s = &j[section];
        if (!s->is_object()) throw WeightsError(where + ": config." + section + " is not an object");
      }
      if (!s->contains(key)) return;
      try {
        (*s)[key].get_to(value);
      } catch (const nlohmann::json::exception&) {
        throw WeightsError(where + ": config." + path + " = " + (*s)[key].dump() + " has the wrong type");
      }
    };
    std::vector<double> range(c.pillars.range.begin(), c.pillars.range.end());
    std::vector<double> size(c.pillars.pillar_size.begin(), c.pillars.pillar_size.end());
    get("pillars", "point_cloud_range", range);
    get("pillars", "pillar_size", size);
    if (range.size() != 6) throw WeightsError(where + ": config.pillars.point_cloud_range needs 6 values");
    if (size.size() != 2) throw WeightsError(where + ": config.pillars.pillar_size needs 2 values");
    std::copy(range.begin(), range.end(), c.pillars.range.begin());
    std::copy(size.begin(), size.end(), c.pillars.pillar_size.begin());
    get("pillars", "max_points_per_pillar", c.pillars.max_points_per_pillar);
    get("pillars", "max_pillars", c.pillars.max_pillars);
    get("pillars", "use_intensity", c.pillars.use_intensity);
    get("pillars", "intensity_scale", c.pillars.intensity_scale);
    get("pillars", "num_point_features", c.num_point_features);
    get("pillars", "pfn_channels", c.pfn_channels);
    get("backbone", "layer_nums", c.layer_nums);
    get("backbone", "layer_strides", c.layer_strides);
    get("backbone", "num_filters", c.num_filters);
    get("backbone", "upsample_strides", c.upsample_strides);
    get("backbone", "num_upsample_filters", c.num_upsample_filters);
    get("backbone", "bn_eps", c.bn_eps);
    get("anchors", "num_layers", c.anchor_layers);
    std::vector<double> rotations(size_t(c.anchor_rotations), 0.0);
    get("anchors", "rotations_deg", rotations);
    c.anchor_rotations = int(rotations.size());
    get("box_coder", "code_size", c.code_size);
    get("box_coder", "num_dir_bins", c.num_dir_bins);
    get("", "format", c.format);
    get("", "format_version", c.format_version);
    c.validate(where);
    return c;
  }

  // The config of a weights file: checks the metadata's format, format_version and dtype first.
  static NetworkConfig from_file(const SafetensorsFile& file) {
    const std::string& where = file.name();
    const auto& meta = file.metadata();
    const auto value = [&](const char* key) {
      const auto it = meta.find(key);
      if (it == meta.end()) throw WeightsError(where + ": __metadata__ has no '" + key + "'");
      return it->second;
    };
    const std::string format = value("format"), version = value("format_version");
    if (format != kWeightsFormat)
      throw WeightsError(where + ": unknown format '" + format + "' (this reader knows '" + kWeightsFormat + "')");
    if (version != std::to_string(kWeightsFormatVersion))
      throw WeightsError(where + ": unknown format_version '" + version + "' (this reader knows " +
                         std::to_string(kWeightsFormatVersion) + ")");
    return from_json(value("config"), where);
  }
};

}  // namespace scatterconv::drone
