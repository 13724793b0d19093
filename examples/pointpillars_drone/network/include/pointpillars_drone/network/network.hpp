// The detector network on the CPU (float): PFN, scatter, sparse backbone, upsamples, concat,
// 1x1 head, built from a checked weights file (docs/weights.md, docs/network.md).
//
//   auto file = SafetensorsFile::load("model.safetensors");
//   Network net(file);                       // checks every tensor, folds BN, converts layouts
//   Pillarizer pillarizer(net.config().pillars);
//   Pillars pillars; HeadOutput out;
//   for (each frame) { pillarizer.run(points, n, pillars); net.run(pillars, out); }
//
// NetworkLayers is the one description of the network (folded float weights in the library's
// layouts, layer kinds and parameters); Network runs it with the CPU operators, and another
// backend can run the same description.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <scatterconv/scatterconv.hpp>

#include "pointpillars_drone/network/config.hpp"
#include "pointpillars_drone/network/safetensors.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"

namespace scatterconv::drone {

enum class LayerKind { sparse_conv, submanifold_conv, transposed_conv };

struct ConvLayer {
  std::string name;  // tensor prefix in the file, e.g. "backbone.block1.conv0"
  LayerKind kind = LayerKind::submanifold_conv;
  int in_channels = 0, out_channels = 0;
  Conv2dParams params;
  bool relu = true;
  std::vector<float> weight;  // HWIO, BN folded
  std::vector<float> bias;    // out_channels
};

struct PfnLayer {
  int in_features = 9, out_channels = 0;
  std::vector<float> weight;  // in_features x out_channels (row-major), BN folded
  std::vector<float> bias;    // out_channels; then ReLU, then max over the pillar's points
};

struct NetworkLayers {
  PfnLayer pfn;
  std::vector<std::vector<ConvLayer>> blocks;  // block b: conv0 (sparse), conv1.. (submanifold)
  std::vector<ConvLayer> upsamples;            // up b: transposed conv on block b's output
  ConvLayer head;  // 1x1 submanifold conv at the concat's sites, no ReLU: cls | box | dir
  int cls_channels = 0, box_channels = 0, dir_channels = 0;
  int input_height = 0, input_width = 0;  // pillar grid ny x nx
  int head_height = 0, head_width = 0;
};

// Head outputs at the active head sites, rows in raster order (docs/weights.md channel order).
struct HeadOutput {
  std::vector<int32_t> sites;  // M x 2 (y, x)
  std::vector<float> cls;      // M x A
  std::vector<float> box;      // M x 7A
  std::vector<float> dir;      // M x 2A
  int height = 0, width = 0;   // head grid
  int64_t num_sites() const { return int64_t(sites.size() / 2); }
};

// name -> shape of every tensor a file of this config holds, in the documented order.
inline std::vector<std::pair<std::string, std::vector<int64_t>>> expected_tensors(const NetworkConfig& c) {
  std::vector<std::pair<std::string, std::vector<int64_t>>> out;
  const auto bn = [&](const std::string& prefix, int ch) {
    for (const char* k : {"weight", "bias", "running_mean", "running_var"})
      out.push_back({prefix + ".bn." + k, {ch}});
  };
  out.push_back({"pfn.linear.weight", {c.pfn_channels, c.num_point_features}});
  bn("pfn", c.pfn_channels);
  int cin = c.pfn_channels;
  for (int b = 0; b < c.num_blocks(); ++b) {
    const int f = c.num_filters[size_t(b)];
    for (int i = 0; i < c.layer_nums[size_t(b)]; ++i) {
      const std::string p = "backbone.block" + std::to_string(b) + ".conv" + std::to_string(i);
      out.push_back({p + ".weight", {f, i == 0 ? cin : f, 3, 3}});
      bn(p, f);
    }
    cin = f;
  }
  for (int b = 0; b < c.num_blocks(); ++b) {
    const int s = c.upsample_strides[size_t(b)];
    out.push_back({"up" + std::to_string(b) + ".weight",
                   {c.num_filters[size_t(b)], c.num_upsample_filters[size_t(b)], s, s}});
    bn("up" + std::to_string(b), c.num_upsample_filters[size_t(b)]);
  }
  const std::pair<const char*, int> heads[] = {
      {"cls", c.cls_channels()}, {"box", c.box_channels()}, {"dir", c.dir_channels()}};
  for (const auto& [name, ch] : heads) {
    out.push_back({std::string("head.") + name + ".weight", {ch, c.concat_channels(), 1, 1}});
    out.push_back({std::string("head.") + name + ".bias", {ch}});
  }
  return out;
}

// Checks the file against the config: every expected tensor present with its shape and the
// metadata's dtype, no other tensor. Throws WeightsError naming the tensor.
inline void check_tensors(const SafetensorsFile& file, const NetworkConfig& c) {
  const std::string& where = file.name();
  const auto& meta = file.metadata();
  const auto d = meta.find("dtype");
  const std::string dtype = d == meta.end() ? "F32" : d->second;
  if (dtype != "F32" && dtype != "F16")
    throw WeightsError(where + ": metadata dtype '" + dtype + "' is not F32 or F16");
  const auto expected = expected_tensors(c);
  for (const auto& [name, shape] : expected) {
    if (!file.contains(name))
      throw WeightsError(where + ": tensor " + name + ": missing (expected shape " + shape_string(shape) + ")");
    const auto& t = file.tensor(name);
    if (t.shape != shape)
      throw WeightsError(where + ": tensor " + name + ": expected shape " + shape_string(shape) + ", got " +
                         shape_string(t.shape));
    if (t.dtype != dtype)
      throw WeightsError(where + ": tensor " + name + ": dtype " + t.dtype + ", but the file's dtype is " + dtype);
  }
  for (const auto& entry : file.tensors()) {
    // Not a structured binding: a lambda capturing one is C++20 (clang says so; nvcc 11's
    // front end may refuse it).
    const std::string& name = entry.first;
    const auto& t = entry.second;
    const bool known = std::any_of(expected.begin(), expected.end(), [&](const auto& e) { return e.first == name; });
    if (!known)
      throw WeightsError(where + ": tensor " + name + ": unexpected (shape " + shape_string(t.shape) +
                         "); not part of the network this config describes");
  }
}

// Folds BN "prefix.bn.*" into weight (last axis = out channel) and bias, in double.
inline void fold_bn(const SafetensorsFile& f, const std::string& prefix, int out_channels, double eps,
                    std::vector<float>& weight, std::vector<float>& bias) {
  BatchNormParams<float> bn;
  bn.gamma = f.floats(prefix + ".bn.weight").data();
  bn.beta = f.floats(prefix + ".bn.bias").data();
  bn.running_mean = f.floats(prefix + ".bn.running_mean").data();
  bn.running_var = f.floats(prefix + ".bn.running_var").data();
  bn.eps = eps;
  try {
    fold_batch_norm(weight, bias, out_channels, bn);
  } catch (const std::invalid_argument& e) {
    throw WeightsError(f.name() + ": tensor " + prefix + ".bn.running_var: " + e.what());
  }
}

// The network description from a checked file.
inline NetworkLayers build_layers(const SafetensorsFile& f, const NetworkConfig& c) {
  check_tensors(f, c);
  NetworkLayers net;
  const double eps = c.bn_eps;
  // PFN: (C, 9) -> (9, C), fold.
  net.pfn.in_features = c.num_point_features;
  net.pfn.out_channels = c.pfn_channels;
  const auto& lw = f.floats("pfn.linear.weight");
  net.pfn.weight.resize(lw.size());
  for (int o = 0; o < c.pfn_channels; ++o)
    for (int k = 0; k < c.num_point_features; ++k)
      net.pfn.weight[size_t(k) * c.pfn_channels + o] = lw[size_t(o) * c.num_point_features + k];
  fold_bn(f, "pfn", c.pfn_channels, eps, net.pfn.weight, net.pfn.bias);

  int cin = c.pfn_channels;
  for (int b = 0; b < c.num_blocks(); ++b) {
    const int fb = c.num_filters[size_t(b)];
    std::vector<ConvLayer> block;
    for (int i = 0; i < c.layer_nums[size_t(b)]; ++i) {
      ConvLayer l;
      l.name = "backbone.block" + std::to_string(b) + ".conv" + std::to_string(i);
      l.kind = i == 0 ? LayerKind::sparse_conv : LayerKind::submanifold_conv;
      l.in_channels = i == 0 ? cin : fb;
      l.out_channels = fb;
      l.params.kernel = {3, 3};
      l.params.padding = {1, 1};
      const int s = i == 0 ? c.layer_strides[size_t(b)] : 1;
      l.params.stride = {s, s};
      l.weight = weights_from_torch_conv2d(f.floats(l.name + ".weight").data(), fb, l.in_channels, 3, 3);
      fold_bn(f, l.name, fb, eps, l.weight, l.bias);
      block.push_back(std::move(l));
    }
    net.blocks.push_back(std::move(block));
    cin = fb;
  }
  for (int b = 0; b < c.num_blocks(); ++b) {
    ConvLayer l;
    l.name = "up" + std::to_string(b);
    l.kind = LayerKind::transposed_conv;
    l.in_channels = c.num_filters[size_t(b)];
    l.out_channels = c.num_upsample_filters[size_t(b)];
    const int s = c.upsample_strides[size_t(b)];
    l.params.kernel = {s, s};
    l.params.stride = {s, s};
    l.params.padding = {0, 0};
    l.weight = weights_from_torch_conv_transpose2d(f.floats(l.name + ".weight").data(), l.in_channels,
                                                    l.out_channels, s, s);
    fold_bn(f, l.name, l.out_channels, eps, l.weight, l.bias);
    net.upsamples.push_back(std::move(l));
  }
  // Head: cls | box | dir concatenated along the output axis into one K x (A + 7A + 2A) matrix.
  const int k = c.concat_channels();
  net.cls_channels = c.cls_channels();
  net.box_channels = c.box_channels();
  net.dir_channels = c.dir_channels();
  const int total = c.head_channels();
  ConvLayer& h = net.head;
  h.name = "head";
  h.kind = LayerKind::submanifold_conv;
  h.in_channels = k;
  h.out_channels = total;
  h.params.kernel = {1, 1};
  h.params.padding = {0, 0};
  h.relu = false;
  h.weight.assign(size_t(k) * total, 0.0f);
  h.bias.clear();
  int offset = 0;
  const std::pair<const char*, int> heads[] = {
      {"cls", net.cls_channels}, {"box", net.box_channels}, {"dir", net.dir_channels}};
  for (const auto& [name, ch] : heads) {
    const std::string p = std::string("head.") + name;
    const auto io = weights_from_torch_conv2d(f.floats(p + ".weight").data(), ch, k, 1, 1);  // k x ch
    for (int i = 0; i < k; ++i)
      std::copy_n(io.data() + size_t(i) * ch, ch, h.weight.data() + size_t(i) * total + offset);
    const auto& bias = f.floats(p + ".bias");
    h.bias.insert(h.bias.end(), bias.begin(), bias.end());
    offset += ch;
  }
  net.input_height = c.ny();
  net.input_width = c.nx();
  net.head_height = c.head_grid()[0];
  net.head_width = c.head_grid()[1];
  return net;
}

// The head's K x (A + 7A + 2A) rows at the concat's sites, split into HeadOutput (sites as
// (y, x), cls | box | dir). Shared by Network and any reference that runs the same layers.
inline void split_head_output(const SparseTensor<float>& cat, const SparseTensor<float>& head,
                              const NetworkLayers& layers, HeadOutput& out) {
  const int64_t m = cat.num_sites();
  const int a = layers.cls_channels, bx = layers.box_channels, d = layers.dir_channels;
  const int total = layers.head.out_channels;
  out.height = cat.height;
  out.width = cat.width;
  out.sites.resize(size_t(m) * 2);
  out.cls.resize(size_t(m) * a);
  out.box.resize(size_t(m) * bx);
  out.dir.resize(size_t(m) * d);
  for (int64_t r = 0; r < m; ++r) {
    out.sites[size_t(r) * 2] = cat.coords[size_t(r) * 3 + 1];
    out.sites[size_t(r) * 2 + 1] = cat.coords[size_t(r) * 3 + 2];
    const float* row = head.features.data() + r * total;
    std::copy_n(row, a, out.cls.data() + r * a);
    std::copy_n(row + a, bx, out.box.data() + r * bx);
    std::copy_n(row + a + bx, d, out.dir.data() + r * d);
  }
}

class Network {
 public:
  Network(const SafetensorsFile& file, NetworkConfig config)
      : config_(std::move(config)), layers_(build_layers(file, config_)) {}
  explicit Network(const SafetensorsFile& file) : Network(file, NetworkConfig::from_file(file)) {}

  static Network from_file(const std::string& path) { return Network(SafetensorsFile::load(path)); }

  const NetworkConfig& config() const { return config_; }
  const NetworkLayers& layers() const { return layers_; }

  // PFN of every pillar: out is P x C, relu(W' f + b') maxed over the pillar's kept points.
  void pfn(const Pillars& pillars, std::vector<float>& out) const {
    const PfnLayer& l = layers_.pfn;
    const int c = l.out_channels, nf = l.in_features;
    const int64_t p = pillars.num_pillars();
    out.assign(size_t(p) * c, 0.0f);  // ReLU >= 0 and every pillar has a point: 0 is the max's identity
    for (int64_t q = 0; q < p; ++q) {
      float* o = out.data() + q * c;
      for (int32_t r = pillars.offsets[size_t(q)]; r < pillars.offsets[size_t(q) + 1]; ++r) {
        const float* f = pillars.features.data() + size_t(r) * nf;
        for (int ch = 0; ch < c; ++ch) {
          float acc = l.bias[size_t(ch)];
          for (int k = 0; k < nf; ++k) acc += f[k] * l.weight[size_t(k) * c + ch];
          o[ch] = std::max(o[ch], acc);  // relu folded in: o starts at 0
        }
      }
    }
  }

  // One frame: pillars (from a Pillarizer with config().pillars) -> head outputs. The buffers
  // of the intermediate maps, the site indices and the workspace are kept across calls.
  void run(const Pillars& pillars, HeadOutput& out) {
    if (pillars.nx != layers_.input_width || pillars.ny != layers_.input_height)
      throw std::invalid_argument("Network::run: pillars grid " + std::to_string(pillars.ny) + " x " +
                                  std::to_string(pillars.nx) + " is not the network's " +
                                  std::to_string(layers_.input_height) + " x " +
                                  std::to_string(layers_.input_width));
    // Scatter: pillar p is site (0, iy, ix); the pillarizer lists them in raster order.
    input_.batch = 1;
    input_.height = layers_.input_height;
    input_.width = layers_.input_width;
    input_.channels = layers_.pfn.out_channels;
    const int64_t p = pillars.num_pillars();
    input_.coords.resize(size_t(p) * 3);
    for (int64_t q = 0; q < p; ++q) {
      input_.coords[size_t(q) * 3] = 0;
      input_.coords[size_t(q) * 3 + 1] = pillars.coords[size_t(q) * 2];
      input_.coords[size_t(q) * 3 + 2] = pillars.coords[size_t(q) * 2 + 1];
    }
    pfn(pillars, input_.features);

    const SparseTensor<float>* in = &input_;
    ups_.resize(layers_.upsamples.size());
    for (size_t b = 0; b < layers_.blocks.size(); ++b) {
      for (const ConvLayer& l : layers_.blocks[b]) {
        if (l.kind == LayerKind::sparse_conv)
          cpu::sparse_conv2d_into(*in, l.weight.data(), l.bias.data(), l.out_channels, l.params, l.relu, y_,
                                  &index_, &ws_);
        else
          cpu::submanifold_conv2d_into(*in, index_, l.weight.data(), l.bias.data(), l.out_channels, l.params,
                                       l.relu, y_, &ws_);
        std::swap(x_, y_);
        in = &x_;
      }
      const ConvLayer& u = layers_.upsamples[b];
      cpu::sparse_conv_transpose2d_into(x_, u.weight.data(), u.bias.data(), u.out_channels, u.params, u.relu,
                                        ups_[b], nullptr, &ws_);
    }
    cat_inputs_.clear();
    for (const auto& u : ups_) cat_inputs_.push_back(&u);
    sparse_concat_into(cat_inputs_, cat_, &head_index_);
    const ConvLayer& h = layers_.head;
    cpu::submanifold_conv2d_into(cat_, head_index_, h.weight.data(), h.bias.data(), h.out_channels, h.params,
                                 h.relu, head_, &ws_);

    split_head_output(cat_, head_, layers_, out);
  }

 private:
  NetworkConfig config_;
  NetworkLayers layers_;
  SparseTensor<float> input_, x_, y_, cat_, head_;
  std::vector<SparseTensor<float>> ups_;
  std::vector<const SparseTensor<float>*> cat_inputs_;
  SiteIndex index_, head_index_;
  cpu::Workspace<float> ws_;
};

}  // namespace scatterconv::drone
