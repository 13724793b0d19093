// Sparse concat on the GPU: feature maps of one grid joined along channels over the union of
// their sites (a site missing from one input gets zeros in its channels), as
// scatterconv::sparse_concat on the CPU. Sites: the union of the inputs' (sites.cuh), scan,
// compaction; features: one gather
// kernel through each input's site index, each output element written once (16 bytes per
// thread where the channels and buffers allow).
#pragma once

#include <algorithm>
#include <cstdint>
#include <vector>

#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/numeric.cuh"
#include "scatterconv/cuda/sites.cuh"
#include "scatterconv/cuda/tensor.cuh"

namespace scatterconv::cuda {
namespace detail {

constexpr int kMaxConcatInputs = kMaxUnion;  // sites.cuh's UnionCells takes as many grids

template <class T>
struct ConcatArgs {
  int n;
  const T* features[kMaxConcatInputs];
  const int32_t* index[kMaxConcatInputs];
  int channels[kMaxConcatInputs];
  int offset[kMaxConcatInputs + 1];
  const int32_t* coords;  // output sites
  const int32_t* count;
  int height, width, total;
  T* out;
};

template <class T>
__global__ void concat_gather_kernel(ConcatArgs<T> a, int64_t rows) {
  enter_dependent_grid();
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  const int64_t row = e / a.total;
  if (row >= rows || row >= *a.count) return;
  const int c = int(e % a.total);
  int i = 0;
  while (c >= a.offset[i + 1]) ++i;
  const int32_t* s = a.coords + 3 * row;
  const int32_t r = a.index[i][(int64_t(s[0]) * a.height + s[1]) * a.width + s[2]];
  a.out[e] = r >= 0 ? a.features[i][int64_t(r) * a.channels[i] + (c - a.offset[i])]
                    : Num<T>::from_float(0.f);
}

// The same with 16 bytes per thread (8 halves or 4 floats), where every input's channels are a
// multiple of that and the buffers 16-byte aligned: one index lookup per chunk instead of one
// per element, and whole 16-byte loads and stores (the detector's concat: 3 x 128 channels).
template <class T>
__global__ void concat_gather_vec_kernel(ConcatArgs<T> a, int64_t rows) {
  enter_dependent_grid();
  constexpr int V = int(16 / sizeof(T));
  const int chunks = a.total / V;
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  const int64_t row = e / chunks;
  if (row >= rows || row >= *a.count) return;
  const int c = int(e % chunks) * V;
  int i = 0;
  while (c >= a.offset[i + 1]) ++i;
  const int32_t* s = a.coords + 3 * row;
  const int32_t r = a.index[i][(int64_t(s[0]) * a.height + s[1]) * a.width + s[2]];
  uint4 v = make_uint4(0, 0, 0, 0);  // the zero of float and of __half is all zero bits
  if (r >= 0) v = *reinterpret_cast<const uint4*>(a.features[i] + int64_t(r) * a.channels[i] + (c - a.offset[i]));
  *reinterpret_cast<uint4*>(a.out + row * a.total + c) = v;
}

template <class T>
bool concat_vectorizable(const ConcatArgs<T>& a) {
  constexpr int V = int(16 / sizeof(T));
  const auto aligned = [](const void* p) { return reinterpret_cast<uintptr_t>(p) % 16 == 0; };
  if (!aligned(a.out)) return false;
  for (int i = 0; i < a.n; ++i)
    if (a.channels[i] % V != 0 || !aligned(a.features[i])) return false;
  return true;
}

}  // namespace detail

// A capped capacity for the concat's output, with the contract of ConvOptions' fields of the
// same names (docs/cuda.md, "A capped capacity"). The bound is the inputs' capacities summed,
// at most the grid: where the inputs overlap (upsampled maps of one scene) the union is far
// smaller, and its own cap is what keeps the layers after it small.
struct ConcatOptions {
  int64_t max_output_sites = -1;
  int32_t* overflow = nullptr;
  int32_t* needed_sites = nullptr;
};

namespace detail {

// The checks and the gather's channel layout shared by the concat and its two halves.
template <class T>
ConcatArgs<T> concat_layout(Context& ctx, const char* op,
                            const std::vector<const DeviceSparseTensor<T>*>& inputs,
                            const DeviceSparseTensor<T>& out,
                            const std::vector<const DeviceSiteIndex*>& input_indices,
                            const DeviceSiteIndex& index) {
  using scatterconv::detail::fail;
  if (inputs.empty()) fail(op, "inputs is empty");
  if (inputs.size() > size_t(kMaxConcatInputs))
    fail(op, inputs.size(), " inputs; at most ", kMaxConcatInputs);
  if (!input_indices.empty() && input_indices.size() != inputs.size())
    fail(op, "input_indices has ", input_indices.size(), " entries for ", inputs.size(), " inputs");
  ConcatArgs<T> a{};
  a.n = int(inputs.size());
  for (size_t i = 0; i < inputs.size(); ++i) {
    if (!inputs[i]) fail(op, "inputs[", i, "] is null");
    const auto& t = *inputs[i];
    const auto& f = *inputs[0];
    scatterconv::detail::check_grid(op, "input", t.batch, t.height, t.width);
    if (t.channels < 1) fail(op, "inputs[", i, "].channels = ", t.channels, " must be >= 1");
    if (t.batch != f.batch || t.height != f.height || t.width != f.width)
      fail(op, "inputs[", i, "] grid ", t.batch, " x ", t.height, " x ", t.width,
           " differs from inputs[0] grid ", f.batch, " x ", f.height, " x ", f.width);
    if (&t == &out) fail(op, "output must not be an input");
    if (ctx.validate_inputs) validate_on_host(ctx, t, op, "inputs[i]");
    a.channels[i] = t.channels;
    a.offset[i + 1] = a.offset[i] + t.channels;
  }
  const auto& f = *inputs[0];
  check_cells(op, int64_t(f.batch) * f.height * f.width);
  for (size_t i = 0; i < input_indices.size(); ++i) {
    const DeviceSiteIndex* ix = input_indices[i];
    if (ix && (ix->batch != f.batch || ix->height != f.height || ix->width != f.width))
      fail(op, "input_indices[", i, "] does not match the grid");
    if (ix == &index) fail(op, "input_indices[", i, "] must not be the output index");
  }
  a.total = a.offset[a.n];
  a.height = f.height;
  a.width = f.width;
  return a;
}

// The site pass: out shaped, its coords and count and `index` from the inputs' sites (their
// features are not read).
template <class T>
void concat_sites(Context& ctx, const char* op, const std::vector<const DeviceSparseTensor<T>*>& inputs,
                  DeviceSparseTensor<T>& out, DeviceSiteIndex& index,
                  const std::vector<const DeviceSiteIndex*>& input_indices,
                  const ConcatOptions& options, int total) {
  const auto& f = *inputs[0];
  const int64_t cells = int64_t(f.batch) * f.height * f.width;
  int64_t cap = 0;
  for (const auto* t : inputs) cap += t->rows();
  out.shape(f.batch, f.height, f.width, total,
            capped_capacity(ctx, op, std::min(cap, cells), options.max_output_sites, options.overflow));
  bool all_indices = !input_indices.empty();
  for (const DeviceSiteIndex* ix : input_indices) all_indices &= ix != nullptr;
  index.shape(f.batch, f.height, f.width);
  int64_t sites = 0;
  if (all_indices && ctx.concat_sites_from_indices) {  // one kernel: the union of the inputs' indices
    UnionCells u{};
    u.n = int(inputs.size());
    for (size_t i = 0; i < inputs.size(); ++i) u.grid[i] = input_indices[i]->grid.data();
    sites = compact_sites(ctx, u, index, out, options.overflow, options.needed_sites);
  } else {  // a mark kernel per input, then the scan
    begin_marks(ctx, cells);
    TapGeometry same{1, 1, 1, 1, 0, 0, 1, 1, f.height, f.width, ConvDirection::forward};
    for (const auto* t : inputs) mark_reached(ctx, *t, same);
    sites = finish_marks(ctx, index, out, options.overflow, options.needed_sites);
  }
  check_fits(op, sites, out.capacity, options.max_output_sites, options.overflow);
}

// The features: one gather through each input's index (built into the workspace where not given).
template <class T>
void concat_gather(Context& ctx, const std::vector<const DeviceSparseTensor<T>*>& inputs,
                   DeviceSparseTensor<T>& out, const std::vector<const DeviceSiteIndex*>& input_indices,
                   ConcatArgs<T> a) {
  while (ctx.ws.extra_index.size() < inputs.size())
    ctx.ws.extra_index.push_back(std::make_unique<DeviceSiteIndex>());
  for (size_t i = 0; i < inputs.size(); ++i) {
    const DeviceSiteIndex* ix = input_indices.empty() ? nullptr : input_indices[i];
    if (!ix) {
      build_site_index(ctx, *inputs[i], *ctx.ws.extra_index[i]);
      ix = ctx.ws.extra_index[i].get();
    }
    a.features[i] = inputs[i]->features.data();
    a.index[i] = ix->grid.data();
  }
  a.coords = out.coords.data();
  a.count = out.count.data();
  a.out = out.features.data();
  const int64_t rows = out.rows();
  if (rows == 0) return;
  if (concat_vectorizable(a)) {
    launch_kernel(ctx.programmatic(), concat_gather_vec_kernel<T>,
                  blocks_for(rows * (a.total / int(16 / sizeof(T)))), kThreads, 0, ctx.stream(),
                  "concat_gather_vec_kernel", a, rows);
    return;
  }
  launch_kernel(ctx.programmatic(), concat_gather_kernel<T>, blocks_for(rows * a.total), kThreads, 0,
                ctx.stream(), "concat_gather_kernel", a, rows);
}

}  // namespace detail

// input_indices: optional, one per input (each describing that input's sites); built into the
// context's workspace where null. With every input's index given, the output sites come from
// one kernel reading them (Context::concat_sites_from_indices), else from a mark kernel per
// input and the scan. output_index, when given, receives the output's index (it must not be
// one of input_indices).
template <class T>
void sparse_concat_into(Context& ctx, const std::vector<const DeviceSparseTensor<T>*>& inputs,
                        DeviceSparseTensor<T>& out, DeviceSiteIndex* output_index = nullptr,
                        const std::vector<const DeviceSiteIndex*>& input_indices = {},
                        const ConcatOptions& options = {}) {
  constexpr const char* op = "cuda::sparse_concat";
  DeviceSiteIndex& index = output_index ? *output_index : ctx.ws.out_index;
  const auto a = detail::concat_layout(ctx, op, inputs, out, input_indices, index);
  detail::concat_sites(ctx, op, inputs, out, index, input_indices, options, a.total);
  detail::concat_gather(ctx, inputs, out, input_indices, a);
}

// The concat's two halves apart, as sparse_conv2d_sites / _products (ops.cuh): the site pass
// reads the inputs' sites (and indices) only, so it can run on another Context's stream ahead of
// the inputs' features; the caller orders the streams between the halves. Both take the same
// inputs (or tensors with the same sites), output_index (required) and input_indices.
template <class T>
void sparse_concat_sites(Context& ctx, const std::vector<const DeviceSparseTensor<T>*>& inputs,
                         DeviceSparseTensor<T>& out, DeviceSiteIndex& output_index,
                         const std::vector<const DeviceSiteIndex*>& input_indices = {},
                         const ConcatOptions& options = {}) {
  constexpr const char* op = "cuda::sparse_concat_sites";
  const auto a = detail::concat_layout(ctx, op, inputs, out, input_indices, output_index);
  detail::concat_sites(ctx, op, inputs, out, output_index, input_indices, options, a.total);
}

template <class T>
void sparse_concat_features(Context& ctx, const std::vector<const DeviceSparseTensor<T>*>& inputs,
                            DeviceSparseTensor<T>& out, const DeviceSiteIndex& output_index,
                            const std::vector<const DeviceSiteIndex*>& input_indices = {}) {
  constexpr const char* op = "cuda::sparse_concat_features";
  using scatterconv::detail::fail;
  const auto a = detail::concat_layout(ctx, op, inputs, out, input_indices, output_index);
  const auto& f = *inputs[0];
  if (out.batch != f.batch || out.height != f.height || out.width != f.width ||
      out.channels != a.total || output_index.batch != f.batch ||
      output_index.height != f.height || output_index.width != f.width)
    fail(op, "output (", out.batch, " x ", out.height, " x ", out.width, " x ", out.channels,
         ") or output_index is not what the concat's site pass makes (", f.batch, " x ",
         f.height, " x ", f.width, " x ", a.total, "): run sparse_concat_sites first");
  detail::concat_gather(ctx, inputs, out, input_indices, a);
}

}  // namespace scatterconv::cuda
