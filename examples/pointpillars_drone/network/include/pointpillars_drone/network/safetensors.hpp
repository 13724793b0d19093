// A strict safetensors reader (docs/weights.md, "The file"): the 8-byte little-endian header
// length, the JSON header, the tensor data. Everything is checked before a value is used:
//
//   - the header length fits the file, the header is a JSON object, __metadata__ maps str -> str;
//   - every tensor has a known dtype (by default only F32 and F16 are accepted), a shape of
//     non-negative integers, data_offsets [begin, end] with end - begin = prod(shape) x size;
//   - the tensors lie inside the data region and tile it: no overlap, no gap, no trailing bytes.
//
// F32 and F16 tensors are converted to float on load (F16 exactly, subnormals included), so a
// caller never sees the file's dtype except through dtype(). Integer tensors (I32, I64), which
// only the parity fixture's reference file holds, are read when the caller allows them.
//
// Every error is a WeightsError whose message names the file and the tensor, or the header
// byte offset for a malformed header.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace scatterconv::drone {

class WeightsError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// IEEE binary16 -> binary32, exact for every value (normals, subnormals, zeros, inf, NaN).
inline float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t mant = h & 0x3ffu;
  uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (mant << 13);  // inf / NaN (payload kept)
  } else if (exp != 0) {
    bits = sign | ((exp + 112u) << 23) | (mant << 13);  // normal: rebias 15 -> 127
  } else if (mant == 0) {
    bits = sign;  // +-0
  } else {  // subnormal: normalise into a float normal
    int e = -1;
    do {
      ++e;
      mant <<= 1;
    } while ((mant & 0x400u) == 0);
    bits = sign | (uint32_t(112 - e) << 23) | ((mant & 0x3ffu) << 13);
  }
  float f;
  std::memcpy(&f, &bits, sizeof f);
  return f;
}

inline std::string shape_string(const std::vector<int64_t>& shape) {
  std::ostringstream s;
  s << "(";
  for (size_t i = 0; i < shape.size(); ++i) s << (i ? ", " : "") << shape[i];
  if (shape.size() == 1) s << ",";
  s << ")";
  return s.str();
}

// Bytes per element of a safetensors dtype name, 0 when the name is unknown.
inline int dtype_size(const std::string& dtype) {
  static const std::map<std::string, int> sizes = {{"F64", 8}, {"F32", 4}, {"F16", 2}, {"BF16", 2},
                                                   {"I64", 8}, {"I32", 4}, {"I16", 2}, {"I8", 1},
                                                   {"U64", 8}, {"U32", 4}, {"U16", 2}, {"U8", 1},
                                                   {"BOOL", 1}};
  const auto it = sizes.find(dtype);
  return it == sizes.end() ? 0 : it->second;
}

struct SafetensorsOptions {
  // dtypes a tensor may have; the weights file allows F32 and F16 only.
  std::set<std::string> allowed_dtypes{"F32", "F16"};
};

class SafetensorsFile {
 public:
  using Options = SafetensorsOptions;

  struct Tensor {
    std::string dtype;
    std::vector<int64_t> shape;
    std::vector<float> values;   // F32 / F16, converted
    std::vector<uint8_t> bytes;  // other dtypes: the raw little-endian bytes

    int64_t numel() const {
      int64_t n = 1;
      for (int64_t d : shape) n *= d;
      return n;
    }
  };

  SafetensorsFile() = default;

  static SafetensorsFile load(const std::string& path) { return load(path, Options{}); }
  static SafetensorsFile load(const std::string& path, const Options& options) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw WeightsError(path + ": cannot open the file");
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) throw WeightsError(path + ": read error");
    return parse(path, bytes, options);
  }

  // name: what error messages call the source (a path).
  static SafetensorsFile parse(const std::string& name, const std::vector<uint8_t>& bytes,
                               const Options& options = Options{}) {
    SafetensorsFile f;
    f.name_ = name;
    const auto fail = [&](const std::string& what) -> void { throw WeightsError(name + ": " + what); };
    if (bytes.size() < 8)
      fail("header byte 0: the file has " + std::to_string(bytes.size()) +
           " bytes, fewer than the 8-byte header length");
    uint64_t n = 0;
    for (int i = 7; i >= 0; --i) n = (n << 8) | bytes[size_t(i)];
    if (n > bytes.size() - 8)
      fail("header byte 0: header length " + std::to_string(n) + " runs past the end of the file (" +
           std::to_string(bytes.size() - 8) + " bytes after the length)");
    const char* text = reinterpret_cast<const char*>(bytes.data() + 8);
    nlohmann::json header;
    try {
      header = nlohmann::json::parse(text, text + n);
    } catch (const nlohmann::json::parse_error& e) {
      fail("header byte " + std::to_string(8 + e.byte) + ": the header is not valid JSON (" + e.what() + ")");
    }
    if (!header.is_object()) fail("header byte 8: the header is not a JSON object");
    const uint8_t* data = bytes.data() + 8 + n;
    const uint64_t data_size = bytes.size() - 8 - n;

    std::vector<std::pair<std::pair<uint64_t, uint64_t>, std::string>> spans;
    for (auto it = header.begin(); it != header.end(); ++it) {
      const std::string& key = it.key();
      const nlohmann::json& v = it.value();
      if (key == "__metadata__") {
        if (v.is_null()) continue;
        if (!v.is_object()) fail("__metadata__ is not a JSON object");
        for (auto m = v.begin(); m != v.end(); ++m) {
          if (!m.value().is_string()) fail("__metadata__ key '" + m.key() + "' is not a string");
          f.metadata_[m.key()] = m.value().get<std::string>();
        }
        continue;
      }
      const auto bad = [&](const std::string& what) { fail("tensor " + key + ": " + what); };
      if (!v.is_object()) bad("its header entry is not a JSON object");
      if (!v.contains("dtype") || !v["dtype"].is_string()) bad("no string 'dtype'");
      if (!v.contains("shape") || !v["shape"].is_array()) bad("no array 'shape'");
      if (!v.contains("data_offsets") || !v["data_offsets"].is_array() || v["data_offsets"].size() != 2)
        bad("no 'data_offsets' [begin, end]");
      Tensor t;
      t.dtype = v["dtype"].get<std::string>();
      const int size = dtype_size(t.dtype);
      if (size == 0) bad("unknown dtype '" + t.dtype + "'");
      if (!options.allowed_dtypes.count(t.dtype)) {
        std::string allowed;
        for (const auto& d : options.allowed_dtypes) allowed += (allowed.empty() ? "" : ", ") + d;
        bad("dtype " + t.dtype + " is not one of " + allowed);
      }
      uint64_t count = 1;
      for (const auto& d : v["shape"]) {
        if (!d.is_number_unsigned()) bad("shape " + v["shape"].dump() + " has a non-integer or negative entry");
        const uint64_t e = d.get<uint64_t>();
        if (e != 0 && count > (uint64_t(1) << 62) / e) bad("shape " + v["shape"].dump() + " is too large");
        count *= e;
        t.shape.push_back(int64_t(e));
      }
      const auto& off = v["data_offsets"];
      if (!off[0].is_number_unsigned() || !off[1].is_number_unsigned())
        bad("data_offsets " + off.dump() + " are not non-negative integers");
      const uint64_t b = off[0].get<uint64_t>(), e = off[1].get<uint64_t>();
      if (e < b) bad("data_offsets " + off.dump() + " end before they begin");
      if (count > (uint64_t(1) << 62) / 8 || e - b != count * uint64_t(size))
        bad("data_offsets " + off.dump() + " span " + std::to_string(e - b) + " bytes but shape " +
            shape_string(t.shape) + " " + t.dtype + " needs " + std::to_string(count * uint64_t(size)));
      if (e > data_size)
        bad("data_offsets " + off.dump() + " run past the end of the data (" + std::to_string(data_size) +
            " bytes; file truncated?)");
      const uint8_t* p = data + b;
      if (t.dtype == "F32") {
        t.values.resize(size_t(count));
        for (size_t i = 0; i < count; ++i) {
          const uint32_t bits = uint32_t(p[4 * i]) | uint32_t(p[4 * i + 1]) << 8 | uint32_t(p[4 * i + 2]) << 16 |
                                uint32_t(p[4 * i + 3]) << 24;
          std::memcpy(&t.values[i], &bits, 4);
        }
      } else if (t.dtype == "F16") {
        t.values.resize(size_t(count));
        for (size_t i = 0; i < count; ++i) t.values[i] = half_to_float(uint16_t(p[2 * i] | p[2 * i + 1] << 8));
      } else {
        t.bytes.assign(p, p + (e - b));
      }
      spans.push_back({{b, e}, key});
      f.tensors_.emplace(key, std::move(t));
    }
    std::sort(spans.begin(), spans.end());
    uint64_t pos = 0;
    for (size_t i = 0; i < spans.size(); ++i) {
      const auto& [range, key] = spans[i];
      if (range.first < pos)
        fail("tensor " + key + ": data_offsets [" + std::to_string(range.first) + ", " +
             std::to_string(range.second) + "] overlap tensor " + spans[i - 1].second);
      if (range.first > pos)
        fail("tensor " + key + ": a gap of " + std::to_string(range.first - pos) + " bytes before its data at " +
             std::to_string(range.first));
      pos = range.second;
    }
    if (pos != data_size)
      fail(std::to_string(data_size - pos) + " trailing bytes after the last tensor (data region " +
           std::to_string(data_size) + " bytes)");
    return f;
  }

  const std::string& name() const { return name_; }
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  const std::map<std::string, Tensor>& tensors() const { return tensors_; }
  bool contains(const std::string& tensor) const { return tensors_.count(tensor) != 0; }

  const Tensor& tensor(const std::string& key) const {
    const auto it = tensors_.find(key);
    if (it == tensors_.end()) throw WeightsError(name_ + ": tensor " + key + ": missing");
    return it->second;
  }

  // The values of an F32 / F16 tensor.
  const std::vector<float>& floats(const std::string& key) const {
    const Tensor& t = tensor(key);
    if (t.dtype != "F32" && t.dtype != "F16")
      throw WeightsError(name_ + ": tensor " + key + ": dtype " + t.dtype + " is not F32 or F16");
    return t.values;
  }

  // The values of an integer tensor (I32 or I64), widened to int64.
  std::vector<int64_t> integers(const std::string& key) const {
    const Tensor& t = tensor(key);
    const int size = t.dtype == "I32" ? 4 : t.dtype == "I64" ? 8 : 0;
    if (!size) throw WeightsError(name_ + ": tensor " + key + ": dtype " + t.dtype + " is not I32 or I64");
    std::vector<int64_t> out(t.bytes.size() / size_t(size));
    for (size_t i = 0; i < out.size(); ++i) {
      uint64_t u = 0;
      for (int k = size - 1; k >= 0; --k) u = (u << 8) | t.bytes[i * size_t(size) + size_t(k)];
      if (size == 4) out[i] = int64_t(int32_t(uint32_t(u)));
      else out[i] = int64_t(u);
    }
    return out;
  }

  std::string metadata_value(const std::string& key) const {
    const auto it = metadata_.find(key);
    if (it == metadata_.end()) throw WeightsError(name_ + ": __metadata__ has no '" + key + "'");
    return it->second;
  }

 private:
  std::string name_;
  std::map<std::string, std::string> metadata_;
  std::map<std::string, Tensor> tensors_;
};

}  // namespace scatterconv::drone
