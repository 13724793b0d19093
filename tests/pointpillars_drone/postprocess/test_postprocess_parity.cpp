// Parity with the PyTorch reference (ppdrone.parity_dump --tiny): the C++ post-processing of
// the stored raw head outputs frame{i}.cls/box/dir at frame{i}.sites must reproduce
// frame{i}.detections (same count, same order, values within 1e-4 max(|ref|, 1)).
//
// Usage: test_pointpillars_postprocess_parity --fixture DIR  (DIR holds reference.safetensors;
// CTest's fixture writes it). Without --fixture the test reports that it was skipped.
#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>
#include <pointpillars_drone/postprocess/postprocess.hpp>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

using namespace scatterconv::drone;

namespace {

/// A minimal safetensors reader (docs/weights.md "The file").
struct SafeTensors {
  struct Tensor {
    std::string dtype;
    std::vector<std::int64_t> shape;
    std::vector<unsigned char> data;
  };
  std::map<std::string, std::string> metadata;
  std::map<std::string, Tensor> tensors;

  explicit SafeTensors(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw std::runtime_error("cannot open " + path);
    unsigned char len_bytes[8];
    f.read(reinterpret_cast<char*>(len_bytes), 8);
    std::uint64_t n = 0;
    for (int i = 7; i >= 0; --i) n = (n << 8) | len_bytes[i];
    std::string header(n, '\0');
    f.read(&header[0], static_cast<std::streamsize>(n));
    std::vector<unsigned char> rest((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    const nlohmann::json j = nlohmann::json::parse(header);
    for (auto it = j.begin(); it != j.end(); ++it) {
      if (it.key() == "__metadata__") {
        for (auto m = it.value().begin(); m != it.value().end(); ++m) metadata[m.key()] = m.value().get<std::string>();
        continue;
      }
      Tensor t;
      t.dtype = it.value().at("dtype").get<std::string>();
      t.shape = it.value().at("shape").get<std::vector<std::int64_t>>();
      const auto off = it.value().at("data_offsets").get<std::vector<std::uint64_t>>();
      if (off.size() != 2 || off[1] < off[0] || off[1] > rest.size()) throw std::runtime_error("bad offsets: " + it.key());
      t.data.assign(rest.begin() + static_cast<std::ptrdiff_t>(off[0]), rest.begin() + static_cast<std::ptrdiff_t>(off[1]));
      tensors[it.key()] = std::move(t);
    }
  }

  template <class T>
  std::vector<T> get(const std::string& name, const char* dtype, std::vector<std::int64_t>* shape = nullptr) const {
    auto it = tensors.find(name);
    if (it == tensors.end()) throw std::runtime_error("missing tensor " + name);
    if (it->second.dtype != dtype) throw std::runtime_error(name + " has dtype " + it->second.dtype);
    if (shape) *shape = it->second.shape;
    std::vector<T> out(it->second.data.size() / sizeof(T));
    if (!out.empty()) std::memcpy(out.data(), it->second.data.data(), out.size() * sizeof(T));  // little-endian host
    return out;
  }
};

/// The post-processing parameters of a ppdrone config JSON (docs/weights.md "The config").
PostprocessConfig config_from_json(const nlohmann::json& c) {
  PostprocessConfig pc;
  const auto& p = c.at("pillars");
  const auto r = p.at("point_cloud_range").get<std::vector<double>>();
  const auto s = p.at("pillar_size").get<std::vector<double>>();
  for (int i = 0; i < 6; ++i) pc.anchors.point_cloud_range[i] = r.at(i);
  pc.anchors.pillar_size = {s.at(0), s.at(1)};
  // Head grid: Conv2d's formula per block, times upsample_strides[0] (config.py head_grid).
  const auto& b = c.at("backbone");
  int h = static_cast<int>(std::lround((r[4] - r[1]) / s[1]));
  int w = static_cast<int>(std::lround((r[3] - r[0]) / s[0]));
  const auto strides = b.at("layer_strides").get<std::vector<int>>();
  const int up0 = b.at("upsample_strides").get<std::vector<int>>().at(0);
  h = (h - 1) / strides.at(0) + 1;
  w = (w - 1) / strides.at(0) + 1;
  pc.anchors.head_h = h * up0;
  pc.anchors.head_w = w * up0;
  const auto& a = c.at("anchors");
  pc.anchors.num_layers = a.at("num_layers").get<int>();
  pc.anchors.layer_height = a.at("layer_height").get<double>();
  pc.anchors.sensor_z = a.at("sensor_z").get<double>();
  const auto sz = a.at("size").get<std::vector<double>>();
  pc.anchors.size = {sz.at(0), sz.at(1), sz.at(2)};
  pc.anchors.rotations_deg = a.at("rotations_deg").get<std::vector<double>>();
  const auto& bc = c.at("box_coder");
  pc.box_coder.num_dir_bins = bc.at("num_dir_bins").get<int>();
  pc.box_coder.dir_offset = bc.at("dir_offset").get<double>();
  pc.box_coder.dir_limit_offset = bc.at("dir_limit_offset").get<double>();
  const auto& po = c.at("post");
  pc.post.score_threshold = po.at("score_threshold").get<double>();
  pc.post.nms_pre_max = po.at("nms_pre_max").get<int>();
  pc.post.nms_iou_threshold = po.at("nms_iou_threshold").get<double>();
  pc.post.max_detections = po.at("max_detections").get<int>();
  return pc;
}

std::string fixture_dir() {
  const char* e = std::getenv("PPDRONE_PARITY_DIR");
  return e ? std::string(e) : std::string();
}

bool close(double got, double ref, double tol = 1e-4) { return std::abs(got - ref) <= tol * std::max(std::abs(ref), 1.0); }

}  // namespace

TEST_CASE("postprocess parity with ppdrone.parity_dump --tiny", "[parity]") {
  const std::string dir = fixture_dir();
  if (dir.empty()) {
    WARN("SKIPPED: PPDRONE_PARITY_DIR is not set (CTest's postprocess_parity_fixture sets it)");
    return;
  }
  const SafeTensors ref(dir + "/reference.safetensors");
  const PostprocessConfig cfg = config_from_json(nlohmann::json::parse(ref.metadata.at("config")));
  REQUIRE(ref.metadata.at("detection_columns") == "x,y,z,l,w,h,yaw,score,layer,anchor");
  const int frames = std::stoi(ref.metadata.at("frames"));
  REQUIRE(frames >= 1);
  const int a_n = cfg.anchors.anchors_per_cell();
  std::size_t total = 0;
  double max_rel = 0;  // max |cpp - ref| / max(|ref|, 1) over box fields and scores
  auto track = [&](double got, double want) {
    max_rel = std::max(max_rel, std::abs(got - want) / std::max(std::abs(want), 1.0));
  };
  for (int i = 0; i < frames; ++i) {
    const std::string p = "frame" + std::to_string(i) + ".";
    std::vector<std::int64_t> shape;
    const auto sites = ref.get<std::int32_t>(p + "sites", "I32", &shape);
    REQUIRE(shape.size() == 2);
    const auto cls = ref.get<float>(p + "cls", "F32", &shape);
    REQUIRE(shape.at(1) == a_n);
    const auto box = ref.get<float>(p + "box", "F32");
    const auto dirs = ref.get<float>(p + "dir", "F32");
    const auto want = ref.get<float>(p + "detections", "F32", &shape);
    const std::size_t k = want.size() / 10;
    const std::vector<Detection> got = postprocess(cfg, sites, cls, box, dirs);
    INFO("frame " << i << ": " << sites.size() / 2 << " sites, " << k << " reference detections");
    std::cout << "frame " << i << ": " << sites.size() / 2 << " sites, " << got.size() << " detections (reference "
              << k << ")\n";
    REQUIRE(got.size() == k);
    total += k;
    for (std::size_t d = 0; d < k; ++d) {
      const float* w = &want[d * 10];
      const Detection& g = got[d];
      INFO("detection " << d);
      CHECK(g.anchor == static_cast<int>(w[9]));
      CHECK(g.layer == static_cast<int>(w[8]));
      CHECK(close(g.score, w[7]));
      CHECK(close(g.box.x, w[0]));
      CHECK(close(g.box.y, w[1]));
      CHECK(close(g.box.z, w[2]));
      CHECK(close(g.box.l, w[3]));
      CHECK(close(g.box.w, w[4]));
      CHECK(close(g.box.h, w[5]));
      const float vals[8] = {g.box.x, g.box.y, g.box.z, g.box.l, g.box.w, g.box.h, g.box.yaw, g.score};
      for (int c = 0; c < 8; ++c)
        if (c != 6) track(vals[c], w[c]);
      const double dyaw = g.box.yaw - w[6];
      const double yaw_err = std::abs(dyaw - std::floor(dyaw / (2 * kPi) + 0.5) * 2 * kPi);
      max_rel = std::max(max_rel, yaw_err / std::max(std::abs(static_cast<double>(w[6])), 1.0));
      CHECK(yaw_err <= 1e-4);
    }
  }
  std::cout << "parity: " << frames << " frames, " << total << " detections matched, max relative error "
            << max_rel << "\n";
  CHECK(max_rel <= 1e-5);  // decoded boxes within 1e-5 relative of the float64 reference
}
