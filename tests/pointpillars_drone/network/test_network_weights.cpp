// The weights loader, the config and the network's checks, on small files this test writes
// (a tiny writer below) and then breaks one way at a time. Every error must be a WeightsError
// naming the file and the tensor (or the header byte offset).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "pointpillars_drone/network/network.hpp"

using namespace scatterconv::drone;
using Catch::Matchers::Contains;

namespace {

const char* kName = "test_model.safetensors";

// A 32 x 32 pillar grid, 3 blocks of 1-2 convs, 3 x 2 anchors: a whole network in a few kB.
std::string small_config_json(const std::function<void(nlohmann::json&)>& edit = {}) {
  nlohmann::json c = {
      {"pillars", {{"point_cloud_range", {0.0, -2.56, -1.5, 5.12, 2.56, 1.5}},
                   {"pillar_size", {0.16, 0.16}},
                   {"max_points_per_pillar", 8},
                   {"max_pillars", 500},
                   {"use_intensity", true},
                   {"intensity_scale", 1.0},
                   {"num_point_features", 9},
                   {"pfn_channels", 8}}},
      {"backbone", {{"layer_nums", {2, 1, 2}},
                    {"layer_strides", {2, 2, 2}},
                    {"num_filters", {8, 12, 16}},
                    {"upsample_strides", {1, 2, 4}},
                    {"num_upsample_filters", {4, 4, 4}},
                    {"bn_eps", 0.001},
                    {"bn_momentum", 0.01}}},
      {"anchors", {{"num_layers", 3}, {"rotations_deg", {0.0, 90.0}}}},
      {"box_coder", {{"name", "second_residual"}, {"code_size", 7}, {"num_dir_bins", 2}}},
      {"post", {{"score_threshold", 0.3}}},
      {"format", kWeightsFormat},
      {"format_version", kWeightsFormatVersion}};
  if (edit) edit(c);
  return c.dump();
}

uint16_t float_to_half_rne(float f) {  // for the F16 file; values here are normal halves
  uint32_t b;
  std::memcpy(&b, &f, 4);
  const uint32_t sign = (b >> 16) & 0x8000u;
  const int exp = int((b >> 23) & 0xff) - 127 + 15;
  uint32_t mant = b & 0x7fffffu;
  if (exp <= 0) return uint16_t(sign);  // flush (not used for our values)
  uint32_t h = sign | (uint32_t(exp) << 10) | (mant >> 13);
  const uint32_t rest = mant & 0x1fffu;
  if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;
  return uint16_t(h);
}

struct Tensor {
  std::string dtype = "F32";
  std::vector<int64_t> shape;
  std::vector<uint8_t> data;
};

struct FakeFile {
  std::map<std::string, std::string> meta;
  std::map<std::string, Tensor> tensors;
  std::function<void(nlohmann::json&)> edit_header;  // applied to the header before writing

  std::vector<uint8_t> bytes() const {
    nlohmann::json h;
    h["__metadata__"] = meta;
    uint64_t offset = 0;
    for (const auto& [name, t] : tensors) {
      h[name] = {{"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", {offset, offset + t.data.size()}}};
      offset += t.data.size();
    }
    if (edit_header) edit_header(h);
    std::string text = h.dump();
    while (text.size() % 8) text += ' ';
    std::string out(8, '\0');
    for (int i = 0; i < 8; ++i) out[size_t(i)] = char(uint8_t(uint64_t(text.size()) >> (8 * i)));
    out += text;
    for (const auto& [name, t] : tensors) out.append(t.data.begin(), t.data.end());
    return std::vector<uint8_t>(out.begin(), out.end());
  }
};

Tensor make_tensor(const std::vector<int64_t>& shape, const std::vector<float>& v, const std::string& dtype) {
  Tensor t;
  t.dtype = dtype;
  t.shape = shape;
  for (float x : v) {
    if (dtype == "F16") {
      const uint16_t h = float_to_half_rne(x);
      t.data.push_back(uint8_t(h));
      t.data.push_back(uint8_t(h >> 8));
    } else if (dtype == "F64") {
      const double d = x;
      uint8_t b[8];
      std::memcpy(b, &d, 8);
      t.data.insert(t.data.end(), b, b + 8);
    } else if (dtype == "I32") {
      const int32_t i = int32_t(x);
      uint8_t b[4];
      std::memcpy(b, &i, 4);
      t.data.insert(t.data.end(), b, b + 4);
    } else {
      uint8_t b[4];
      std::memcpy(b, &x, 4);
      t.data.insert(t.data.end(), b, b + 4);
    }
  }
  return t;
}

std::vector<float> random_values(int64_t n, bool positive, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(positive ? 0.5f : -0.5f, positive ? 1.5f : 0.5f);
  std::vector<float> v(static_cast<size_t>(n));
  for (auto& x : v) x = u(rng);
  return v;
}

FakeFile good_file(const std::string& dtype = "F32") {
  FakeFile f;
  const std::string cfg_json = small_config_json();
  f.meta = {{"config", cfg_json}, {"format", kWeightsFormat}, {"format_version", "1"},
            {"dtype", dtype}, {"producer", "test"}};
  const NetworkConfig cfg = NetworkConfig::from_json(cfg_json, "test");
  std::mt19937 rng(3);
  for (const auto& [name, shape] : expected_tensors(cfg)) {
    int64_t n = 1;
    for (int64_t d : shape) n *= d;
    const bool var = name.size() > 11 && name.compare(name.size() - 11, 11, "running_var") == 0;
    f.tensors[name] = make_tensor(shape, random_values(n, var, rng), dtype);
  }
  return f;
}

SafetensorsFile parse(const FakeFile& f) { return SafetensorsFile::parse(kName, f.bytes()); }

void build(const FakeFile& f) { Network net(parse(f)); }

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const WeightsError& e) {
    return e.what();
  }
  return "(no WeightsError)";
}

Pillars some_pillars(const NetworkConfig& cfg, int count) {
  Pillarizer pz(cfg.pillars);
  std::vector<DetectorPoint> pts;
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> x(0.0f, 5.12f), y(-2.56f, 2.56f), z(-1.4f, 1.4f);
  for (int i = 0; i < count; ++i) pts.push_back({x(rng), y(rng), z(rng), 0.5f, 0.0});
  Pillars p;
  pz.run(pts.data(), int64_t(pts.size()), p);
  return p;
}

}  // namespace

TEST_CASE("a good file loads, its config is read and the network runs", "[weights]") {
  const auto file = parse(good_file());
  CHECK(file.metadata_value("producer") == "test");
  const NetworkConfig cfg = NetworkConfig::from_file(file);
  CHECK(cfg.nx() == 32);
  CHECK(cfg.ny() == 32);
  CHECK(cfg.head_grid() == std::array<int, 2>{16, 16});
  CHECK(cfg.num_anchors() == 6);
  CHECK(cfg.concat_channels() == 12);
  CHECK(expected_tensors(cfg).size() == 5 + 5 * 5 + 5 * 3 + 6);
  Network net(file);
  CHECK(net.layers().blocks.size() == 3);
  CHECK(net.layers().blocks[1][0].kind == LayerKind::sparse_conv);
  CHECK(net.layers().blocks[0][1].kind == LayerKind::submanifold_conv);
  CHECK(net.layers().head.out_channels == 6 + 42 + 12);

  HeadOutput out;
  Pillars empty = some_pillars(cfg, 0);
  net.run(empty, out);
  CHECK(out.num_sites() == 0);
  CHECK(out.height == 16);

  const Pillars p = some_pillars(cfg, 200);
  REQUIRE(p.num_pillars() > 10);
  net.run(p, out);
  CHECK(out.num_sites() > 0);
  CHECK(out.cls.size() == size_t(out.num_sites()) * 6);
  CHECK(out.box.size() == size_t(out.num_sites()) * 42);
  CHECK(out.dir.size() == size_t(out.num_sites()) * 12);
  for (int64_t r = 1; r < out.num_sites(); ++r)  // raster order
    CHECK(out.sites[size_t(r) * 2] * 16 + out.sites[size_t(r) * 2 + 1] >
          out.sites[size_t(r) * 2 - 2] * 16 + out.sites[size_t(r) * 2 - 1]);

  // The head is the three convs side by side: the cls bias reaches cls, box bias box.
  const auto& cls_bias = file.floats("head.cls.bias");
  const auto& box_bias = file.floats("head.box.bias");
  CHECK(net.layers().head.bias[0] == cls_bias[0]);
  CHECK(net.layers().head.bias[6] == box_bias[0]);

  // From a path on disk too.
  const std::string path = "network_weights_good.safetensors";
  {
    const auto bytes = good_file().bytes();
    std::ofstream o(path, std::ios::binary);
    o.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  }
  CHECK(Network::from_file(path).layers().pfn.out_channels == 8);
  std::remove(path.c_str());
  CHECK_THAT(error_of([] { SafetensorsFile::load("no/such/file.safetensors"); }),
             Contains("no/such/file.safetensors: cannot open"));
}

TEST_CASE("F16 is converted to float exactly", "[weights]") {
  CHECK(half_to_float(0x3c00) == 1.0f);
  CHECK(half_to_float(0xc000) == -2.0f);
  CHECK(half_to_float(0x7bff) == 65504.0f);
  CHECK(half_to_float(0x0001) == std::ldexp(1.0f, -24));  // smallest subnormal
  CHECK(half_to_float(0x03ff) == std::ldexp(1023.0f, -24));
  CHECK(half_to_float(0x0400) == std::ldexp(1.0f, -14));  // smallest normal
  CHECK(half_to_float(0x3555) == 0x1.554p-2f);
  CHECK(std::signbit(half_to_float(0x8000)));
  CHECK(half_to_float(0x8000) == 0.0f);
  CHECK(std::isinf(half_to_float(0x7c00)));
  CHECK(half_to_float(0xfc00) < 0);
  CHECK(std::isnan(half_to_float(0x7e00)));
  // Every finite half round-trips through float -> half.
  for (uint32_t h = 0; h < 0x10000u; ++h) {
    if (((h >> 10) & 0x1f) == 0x1f || ((h >> 10) & 0x1f) == 0) continue;
    REQUIRE(float_to_half_rne(half_to_float(uint16_t(h))) == h);
  }

  const FakeFile f16 = good_file("F16");
  const auto file = parse(f16);
  const auto& t = f16.tensors.at("pfn.linear.weight");
  const auto& v = file.floats("pfn.linear.weight");
  REQUIRE(v.size() * 2 == t.data.size());
  for (size_t i = 0; i < v.size(); ++i)
    CHECK(v[i] == half_to_float(uint16_t(t.data[2 * i] | t.data[2 * i + 1] << 8)));
  Network net(file);
  CHECK(net.layers().pfn.weight.size() == 72);
}

TEST_CASE("missing, mis-shaped, mistyped and extra tensors are named", "[weights]") {
  SECTION("missing") {
    FakeFile f = good_file();
    f.tensors.erase("backbone.block1.conv0.weight");
    CHECK_THAT(error_of([&] { build(f); }),
               Contains(std::string(kName) + ": tensor backbone.block1.conv0.weight: missing (expected shape (12, 8, 3, 3))"));
  }
  SECTION("missing BN statistics") {
    FakeFile f = good_file();
    f.tensors.erase("up2.bn.running_var");
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor up2.bn.running_var: missing"));
  }
  SECTION("mis-shaped") {
    FakeFile f = good_file();
    std::mt19937 rng(1);
    f.tensors["backbone.block2.conv1.weight"] = make_tensor({16, 12, 3, 3}, random_values(16 * 12 * 9, false, rng), "F32");
    CHECK_THAT(error_of([&] { build(f); }),
               Contains("tensor backbone.block2.conv1.weight: expected shape (16, 16, 3, 3), got (16, 12, 3, 3)"));
  }
  SECTION("mis-shaped head (another anchor count)") {
    FakeFile f = good_file();
    std::mt19937 rng(1);
    f.tensors["head.cls.bias"] = make_tensor({4}, random_values(4, false, rng), "F32");
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor head.cls.bias: expected shape (6,), got (4,)"));
  }
  SECTION("wrong dtype: F64") {
    FakeFile f = good_file();
    std::mt19937 rng(1);
    f.tensors["pfn.bn.bias"] = make_tensor({8}, random_values(8, false, rng), "F64");
    CHECK_THAT(error_of([&] { parse(f); }), Contains(std::string(kName) + ": tensor pfn.bn.bias: dtype F64 is not one of F16, F32"));
  }
  SECTION("wrong dtype: I32") {
    FakeFile f = good_file();
    f.tensors["up0.weight"] = make_tensor({8, 4, 1, 1}, std::vector<float>(32, 1.0f), "I32");
    CHECK_THAT(error_of([&] { parse(f); }), Contains("tensor up0.weight: dtype I32 is not one of F16, F32"));
  }
  SECTION("unknown dtype") {
    FakeFile f = good_file();
    f.edit_header = [](nlohmann::json& h) { h["pfn.bn.weight"]["dtype"] = "Q7"; };
    CHECK_THAT(error_of([&] { parse(f); }), Contains("tensor pfn.bn.weight: unknown dtype 'Q7'"));
  }
  SECTION("an F16 tensor in an F32 file") {
    FakeFile f = good_file();
    std::mt19937 rng(1);
    f.tensors["head.dir.bias"] = make_tensor({12}, random_values(12, false, rng), "F16");
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor head.dir.bias: dtype F16, but the file's dtype is F32"));
  }
  SECTION("extra tensor") {
    FakeFile f = good_file();
    std::mt19937 rng(1);
    f.tensors["backbone.block0.conv2.weight"] = make_tensor({8, 8, 3, 3}, random_values(576, false, rng), "F32");
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor backbone.block0.conv2.weight: unexpected (shape (8, 8, 3, 3))"));
  }
  SECTION("num_batches_tracked is not part of the file") {
    FakeFile f = good_file();
    f.tensors["pfn.bn.num_batches_tracked"] = make_tensor({}, {1.0f}, "F32");
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor pfn.bn.num_batches_tracked: unexpected (shape ())"));
  }
  SECTION("a running variance that BN cannot fold") {
    FakeFile f = good_file();
    f.tensors["up1.bn.running_var"] = make_tensor({4}, {1.0f, -1.0f, 1.0f, 1.0f}, "F32");
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor up1.bn.running_var"));
  }
}

TEST_CASE("broken files: truncation, header length, JSON, offsets", "[weights]") {
  const std::vector<uint8_t> good = good_file().bytes();
  const auto parse_bytes = [](const std::vector<uint8_t>& b) { return SafetensorsFile::parse(kName, b); };
  SECTION("truncated data") {
    std::vector<uint8_t> b(good.begin(), good.end() - 10);
    const std::string e = error_of([&] { parse_bytes(b); });
    CHECK_THAT(e, Contains(std::string(kName) + ": tensor up2.weight: data_offsets"));  // the last in name order
    CHECK_THAT(e, Contains("run past the end of the data"));
  }
  SECTION("truncated inside the header") {
    std::vector<uint8_t> b(good.begin(), good.begin() + 100);
    CHECK_THAT(error_of([&] { parse_bytes(b); }), Contains("header byte 0: header length"));
  }
  SECTION("shorter than the length field") {
    std::vector<uint8_t> b(good.begin(), good.begin() + 5);
    CHECK_THAT(error_of([&] { parse_bytes(b); }), Contains("fewer than the 8-byte header length"));
  }
  SECTION("header length beyond the file") {
    std::vector<uint8_t> b = good;
    b[6] = 0x01;  // + 2^48
    CHECK_THAT(error_of([&] { parse_bytes(b); }), Contains("runs past the end of the file"));
  }
  SECTION("bad JSON") {
    std::vector<uint8_t> b = good;
    b[8] = 'x';  // the opening brace
    const std::string e = error_of([&] { parse_bytes(b); });
    CHECK_THAT(e, Contains(std::string(kName) + ": header byte"));
    CHECK_THAT(e, Contains("not valid JSON"));
  }
  SECTION("header not an object") {
    FakeFile f = good_file();
    f.edit_header = [](nlohmann::json& h) { h = nlohmann::json::array({1, 2}); };
    CHECK_THAT(error_of([&] { parse(f); }), Contains("header byte 8: the header is not a JSON object"));
  }
  SECTION("non-string metadata") {
    FakeFile f = good_file();
    f.edit_header = [](nlohmann::json& h) { h["__metadata__"]["format_version"] = 1; };
    CHECK_THAT(error_of([&] { parse(f); }), Contains("__metadata__ key 'format_version' is not a string"));
  }
  SECTION("shape does not match the byte span") {
    FakeFile f = good_file();
    f.edit_header = [](nlohmann::json& h) { h["pfn.linear.weight"]["shape"] = {8, 10}; };
    CHECK_THAT(error_of([&] { parse(f); }), Contains("tensor pfn.linear.weight: data_offsets [28400,28688] span 288 bytes but shape (8, 10) F32 needs 320"));
  }
  SECTION("negative shape") {
    FakeFile f = good_file();
    f.edit_header = [](nlohmann::json& h) { h["pfn.bn.bias"]["shape"] = {-8}; };
    CHECK_THAT(error_of([&] { parse(f); }), Contains("tensor pfn.bn.bias: shape [-8] has a non-integer or negative entry"));
  }
  SECTION("overlapping tensors") {
    FakeFile f = good_file();
    f.edit_header = [](nlohmann::json& h) { h["up0.bn.weight"]["data_offsets"] = h["up0.bn.bias"]["data_offsets"]; };
    CHECK_THAT(error_of([&] { parse(f); }), Contains("overlap tensor"));
  }
  SECTION("trailing bytes") {
    std::vector<uint8_t> b = good;
    b.insert(b.end(), 4, 0);
    CHECK_THAT(error_of([&] { parse_bytes(b); }), Contains("4 trailing bytes after the last tensor"));
  }
}

TEST_CASE("unknown formats and bad configs are rejected", "[weights]") {
  SECTION("unknown format") {
    FakeFile f = good_file();
    f.meta["format"] = "someone-elses-detector";
    CHECK_THAT(error_of([&] { build(f); }),
               Contains(std::string(kName) + ": unknown format 'someone-elses-detector'"));
  }
  SECTION("unknown format_version") {
    FakeFile f = good_file();
    f.meta["format_version"] = "2";
    CHECK_THAT(error_of([&] { build(f); }), Contains("unknown format_version '2'"));
  }
  SECTION("no config") {
    FakeFile f = good_file();
    f.meta.erase("config");
    CHECK_THAT(error_of([&] { build(f); }), Contains("__metadata__ has no 'config'"));
  }
  SECTION("config's own format_version") {
    FakeFile f = good_file();
    f.meta["config"] = small_config_json([](nlohmann::json& c) { c["format_version"] = 3; });
    CHECK_THAT(error_of([&] { build(f); }), Contains("config: format_version 3 is not 1"));
  }
  SECTION("config JSON invalid") {
    FakeFile f = good_file();
    f.meta["config"] = "{\"pillars\": ";
    CHECK_THAT(error_of([&] { build(f); }), Contains("metadata 'config' is not valid JSON"));
  }
  SECTION("a field of the wrong type") {
    FakeFile f = good_file();
    f.meta["config"] = small_config_json([](nlohmann::json& c) { c["backbone"]["layer_nums"] = "four"; });
    CHECK_THAT(error_of([&] { build(f); }), Contains("config.backbone.layer_nums = \"four\" has the wrong type"));
  }
  SECTION("inconsistent upsample grids") {
    FakeFile f = good_file();
    f.meta["config"] = small_config_json([](nlohmann::json& c) { c["backbone"]["upsample_strides"] = {1, 2, 2}; });
    CHECK_THAT(error_of([&] { build(f); }), Contains("upsample 2: grid 4 x 4 times stride 2 is not the head grid 16 x 16"));
  }
  SECTION("a config for a bigger network than the tensors") {
    FakeFile f = good_file();
    f.meta["config"] = small_config_json([](nlohmann::json& c) { c["anchors"]["num_layers"] = 4; });
    CHECK_THAT(error_of([&] { build(f); }), Contains("tensor head.cls.weight: expected shape (8, 12, 1, 1), got (6, 12, 1, 1)"));
  }
  SECTION("metadata dtype") {
    FakeFile f = good_file();
    f.meta["dtype"] = "F64";
    CHECK_THAT(error_of([&] { build(f); }), Contains("metadata dtype 'F64' is not F32 or F16"));
  }
}

TEST_CASE("the network refuses pillars of another grid", "[weights]") {
  Network net(parse(good_file()));
  Pillars p;
  p.nx = 64;
  p.ny = 64;
  p.offsets = {0};
  HeadOutput out;
  CHECK_THROWS_AS(net.run(p, out), std::invalid_argument);
}
