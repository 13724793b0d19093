// The three operators on device tensors: sparse_conv2d, submanifold_conv2d,
// sparse_conv_transpose2d, with the CPU backend's semantics and argument checks.
//
// All work goes on ctx.stream(); weight (kernel_h x kernel_w x Cin x Cout, HWIO) and bias
// (Cout or null) are device pointers. With ctx.site_count == SiteCount::host, sparse_conv2d and
// sparse_conv_transpose2d synchronise the stream once, to learn their output's site count;
// submanifold_conv2d never synchronises. With SiteCount::device none does (see docs/cuda.md).
#pragma once

#include <cuda_fp16.h>

#include <cstdint>

#include "scatterconv/conv_params.hpp"
#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/gather_gemm.cuh"
#include "scatterconv/cuda/gemm_scatter.cuh"
#include "scatterconv/cuda/numeric.cuh"
#include "scatterconv/cuda/one_to_one.cuh"
#include "scatterconv/cuda/sites.cuh"
#include "scatterconv/cuda/tensor.cuh"
#include "scatterconv/cuda/tiled.cuh"
#include "scatterconv/detail/check.hpp"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cuda {

// Per-call options beyond the CPU signature.
struct ConvOptions {
  bool relu = false;
  // Index of the input's sites (e.g. the output_index of the layer that made the input);
  // built into the context's workspace when null and the tiled path needs one.
  const DeviceSiteIndex* input_index = nullptr;
  // sparse / transposed: receives the output's site index, for the submanifold layers that
  // follow. The context's workspace holds it when null.
  DeviceSiteIndex* output_index = nullptr;
  // sparse / transposed: a cap on the output's capacity, -1 for none (the bound of
  // output_capacity, as without the option). A speculative capacity: kernels, cuBLAS GEMMs and
  // buffers downstream are sized by it, not by the worst case. The output keeps its first
  // min(bound, cap) sites in raster order; sites past that get -1 in the output index and no
  // row, the device count is clamped to the capacity and *overflow is set (docs/cuda.md, "A
  // capped capacity"). With SiteCount::host and no overflow flag, more sites than the cap throw
  // SiteCapacityExceeded; with SiteCount::device a cap needs an overflow flag.
  int64_t max_output_sites = -1;
  // Device int set to 1 when the output had more sites than its capacity; never cleared by the
  // operators (clear it before the calls it should watch; one flag may watch several).
  int32_t* overflow = nullptr;
  // Device int receiving the output's site count before the cap: what a capacity must hold.
  int32_t* needed_sites = nullptr;
};

namespace detail {

using scatterconv::detail::fail;
using scatterconv::detail::identity_t;

// check_weight false: a site pass, which reads no weight.
template <class T>
void check_device_args(Context& ctx, const char* op, const DeviceSparseTensor<T>& in,
                       const T* weight, int cout, const Conv2dParams& params,
                       const DeviceSparseTensor<T>* out, bool check_weight = true) {
  static_assert(is_supported_v<T>, "scatterconv::cuda operators take float or __half");
  scatterconv::detail::check_grid(op, "input", in.batch, in.height, in.width);
  if (in.channels < 1) fail(op, "input.channels = ", in.channels, " must be >= 1");
  if (in.num_sites > in.capacity)
    fail(op, "input.num_sites = ", in.num_sites, " exceeds input.capacity = ", in.capacity);
  if (in.num_sites < -1) fail(op, "input.num_sites = ", in.num_sites, " must be >= -1");
  if (in.rows() > INT32_MAX) fail(op, "input has ", in.rows(), " sites; rows are int32");
  if (in.rows() > 0 && (!in.coords.data() || !in.features.data()))
    fail(op, "input has ", in.rows(), " rows but no device buffers");
  if (!in.count.data()) fail(op, "input has no device count (use cuda::to_device)");
  scatterconv::detail::check_params(op, params);
  if (check_weight && weight == nullptr) fail(op, "weight is null");
  if (cout < 1) fail(op, "out_channels = ", cout, " must be >= 1");
  if (out == &in) fail(op, "output must not be the input tensor");
  if (ctx.validate_inputs) validate_on_host(ctx, in, op);
}

// How a layer's products are computed (Context::algo resolved for one layer). one_to_one: the
// tiled path of a one-to-one scatter in __half (one_to_one.cuh).
enum class Path { tiled, gather_gemm, gemm_scatter, one_to_one };

// Algo::automatic, from the measurements in docs/cuda.md (H200 run 1, H100 run 3): the one-to-one
// scatters (1x1 kernels, transposed kernel == stride) are a GEMM and a store, which the
// one-to-one kernel does in __half (Algo::tiled too) and gemm_scatter in float; fp32 FFMA tiles win only at small channel counts (cuBLAS' fp32 GEMM beats
// them from 64 x 64 submanifold and 32 x 32 sparse on); fp16 tensor-core tiles win below 128 x 128
// submanifold and 256 x 256 sparse.
template <class T>
Path choose_path(const Context& ctx, const TapGeometry& g, int cin, int cout, bool submanifold) {
  if (ctx.algo == Algo::gemm_scatter) return Path::gemm_scatter;
  if (ctx.algo == Algo::gather_gemm) return Path::gather_gemm;
  // A one-to-one scatter (1x1, transposed kernel == stride) in __half: one GEMM-and-store kernel
  // on tensor cores (the tiled kernel would walk each tile's taps, most rows empty in each).
  if (std::is_same<T, __half>::value && scatter_is_one_to_one(g) && one_to_one_f16_applies(ctx, g, cin, cout))
    return Path::one_to_one;
  const bool ok = tiled_supported(ctx, g.taps(), std::is_same<T, __half>::value);
  if (!ok) return Path::gemm_scatter;  // documented: falls back where the tiled kernels do not apply
  if (ctx.algo == Algo::tiled) return Path::tiled;
  if (scatter_is_one_to_one(g)) return Path::gemm_scatter;
  // Run 3 (H100, 5,124 sites, docs/cuda.md): fp32 tiles lose to gather_gemm's SGEMM from 64 x 64
  // submanifold and to gemm_scatter from 32 x 32 sparse on; fp16 tiles lose to gemm_scatter at
  // 256 x 256 sparse. Run 10 (H100): fp16 tiles lose to gather_gemm from 128 x 128 submanifold
  // on (26.4 against 23.5 us at 128).
  const int64_t work = int64_t(cin) * cout;
  const bool tiles_win = std::is_same<T, __half>::value
                             ? work < (submanifold ? 128 * 128 : 256 * 256)
                             : (submanifold ? work <= 32 * 32 : work <= 16 * 16);
  if (tiles_win) return Path::tiled;
  // Otherwise one cuBLAS GEMM: over the output rows (gather_gemm) where there are no more
  // output than input sites (submanifold, downsampling), over the input rows with the atomic
  // scatter (gemm_scatter) where a stride-1 conv dilates the sites several-fold.
  const bool dilating = g.direction == ConvDirection::forward && g.stride_y * g.stride_x < 4;
  return submanifold || !dilating ? Path::gather_gemm : Path::gemm_scatter;
}

template <class T>
const DeviceSiteIndex& input_index_for(Context& ctx, const DeviceSparseTensor<T>& in,
                                       const ConvOptions& opt, const char* op) {
  if (opt.input_index) {
    const auto& ix = *opt.input_index;
    if (ix.batch != in.batch || ix.height != in.height || ix.width != in.width)
      fail(op, "input_index grid ", ix.batch, " x ", ix.height, " x ", ix.width,
           " differs from the input grid ", in.batch, " x ", in.height, " x ", in.width);
    if (ix.num_sites >= 0 && in.num_sites >= 0 && ix.num_sites != in.num_sites)
      fail(op, "input_index has ", ix.num_sites, " sites but input has ", in.num_sites);
    return ix;
  }
  build_site_index(ctx, in, ctx.ws.in_index);
  return ctx.ws.in_index;
}

// Products of in's sites scattered to the sites of out_index (out already holds coords/count,
// or, with copy_from_input (submanifold), takes in's: the tiled, gather and one-to-one kernels
// copy them as they go, gemm_scatter with two copies). in_index is needed by the tiled and
// gather_gemm paths. (copy_from_input was once the output's coords pointer doubling as the flag:
// null for an output of capacity 0, so such an output never got its count.)
template <class T>
void conv_products(Context& ctx, const DeviceSparseTensor<T>& in, const T* weight, const T* bias,
                   int cout, const TapGeometry& g, const DeviceSiteIndex& out_index,
                   const DeviceSiteIndex* in_index, Path path, DeviceSparseTensor<T>& out,
                   bool relu, bool copy_from_input) {
  const int64_t out_rows = out.rows();
  // The output's sites as the kernels read them, and where they copy them (copy_from_input).
  const int32_t* const site_coords = copy_from_input ? in.coords.data() : out.coords.data();
  const int32_t* const site_count = copy_from_input ? in.count.data() : out.count.data();
  int32_t* const copy_coords = copy_from_input ? out.coords.data() : nullptr;
  int32_t* const copy_count = copy_from_input ? out.count.data() : nullptr;
  if (out_rows == 0) {  // no rows (capacity 0): nothing to compute, only the count to give
    if (copy_count) set_device_count(ctx, copy_count, 0);
    return;
  }
  if (path == Path::tiled) {
    TiledArgs<T> a{};
    a.x = in.features.data();
    a.cin = in.channels;
    a.in_index = in_index->grid.data();
    a.in_h = in.height;
    a.in_w = in.width;
    a.out_coords = site_coords;
    a.out_count = site_count;
    a.inv = inverse_geometry(g, in.height, in.width);
    a.w = weight;
    a.bias = bias;
    a.cout = cout;
    a.relu = relu;
    a.out = out.features.data();
    a.copy_coords = copy_coords;
    a.copy_count = copy_count;
    a.pipeline = ctx.tiled_pipeline;
    tiled_conv(ctx, a, out_rows);
    return;
  }
  // one_to_one: misaligned buffers (a caller's own pointers) take gemm_scatter.
  if (path == Path::one_to_one && !one_to_one_aligned(in.features.data(), weight, out.features.data()))
    path = Path::gemm_scatter;
  if (path == Path::gather_gemm) {
    gather_gemm_conv(ctx, in.features.data(), in.channels, *in_index, site_coords, site_count, out_rows,
                     inverse_geometry(g, in.height, in.width), weight, bias, cout, relu,
                     out.features.data(), copy_coords, copy_count);
    return;
  }
  if (path == Path::one_to_one) {
    if constexpr (std::is_same<T, __half>::value) {
      const OneToOneArgs a{in.features.data(), in.channels, in.coords.data(), in.count.data(), g,
                           out_index.grid.data(), weight, bias, cout, relu, out.features.data(),
                           copy_coords, copy_count};
      one_to_one_f16(ctx, a, in.rows());
    }
    return;
  }
  if (copy_from_input) {  // gemm_scatter
    cudaStream_t s = ctx.stream();
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(out.coords.data(), in.coords.data(),
                                           sizeof(int32_t) * 3 * size_t(in.rows()),
                                           cudaMemcpyDeviceToDevice, s));
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(out.count.data(), in.count.data(), sizeof(int32_t),
                                           cudaMemcpyDeviceToDevice, s));
  }
  gemm_scatter_conv(ctx, in, weight, bias, cout, g, out_index, out.count.data(), out_rows, relu,
                    out.features.data());
}

// The output grid and tap geometry of a sparse or transposed conv, with the grids' checks.
template <class T>
TapGeometry sparse_like_geometry(const char* op, const DeviceSparseTensor<T>& in,
                                 const Conv2dParams& params, ConvDirection dir) {
  const auto grid = dir == ConvDirection::forward
                        ? conv_output_grid(in.height, in.width, params, op)
                        : conv_transpose_output_grid(in.height, in.width, params, op);
  const auto g = TapGeometry::make(params, grid[0], grid[1], dir);
  check_cells(op, int64_t(in.batch) * grid[0] * grid[1]);
  check_cells(op, int64_t(in.batch) * in.height * in.width);
  return g;
}

// The site pass of a sparse or transposed conv: out shaped (capped capacity), its coords, count
// and site index from in's sites. in's features are not read.
template <class T>
void sparse_like_sites(Context& ctx, const char* op, const DeviceSparseTensor<T>& in, int cout,
                       const Conv2dParams& params, DeviceSparseTensor<T>& out,
                       const ConvOptions& opt, ConvDirection dir) {
  const auto g = sparse_like_geometry(op, in, params, dir);
  const int64_t capacity = capped_capacity(ctx, op, output_capacity(in.rows(), in.batch, g),
                                           opt.max_output_sites, opt.overflow);
  out.shape(in.batch, g.out_height, g.out_width, cout, capacity);
  DeviceSiteIndex& out_index = opt.output_index ? *opt.output_index : ctx.ws.out_index;
  if (opt.input_index == &out_index) fail(op, "output_index must not be the input_index");
  const int64_t sites = reached_sites(ctx, in, g, out, out_index, opt.overflow, opt.needed_sites);
  check_fits(op, sites, out.capacity, opt.max_output_sites, opt.overflow);
}

// The products of a sparse or transposed conv whose output has been through its site pass.
// out_index: the index the site pass wrote.
template <class T>
void sparse_like_products(Context& ctx, const char* op, const DeviceSparseTensor<T>& in,
                          const T* weight, const T* bias, int cout, const Conv2dParams& params,
                          DeviceSparseTensor<T>& out, const DeviceSiteIndex& out_index,
                          const ConvOptions& opt, ConvDirection dir) {
  const auto g = sparse_like_geometry(op, in, params, dir);
  const Path path = choose_path<T>(ctx, g, in.channels, cout, false);
  const DeviceSiteIndex* in_index =
      path == Path::tiled || path == Path::gather_gemm ? &input_index_for(ctx, in, opt, op) : nullptr;
  conv_products(ctx, in, weight, bias, cout, g, out_index, in_index, path, out, opt.relu, false);
}

template <class T>
void sparse_like_conv(Context& ctx, const char* op, const DeviceSparseTensor<T>& in,
                      const T* weight, const T* bias, int cout, const Conv2dParams& params,
                      DeviceSparseTensor<T>& out, const ConvOptions& opt, ConvDirection dir) {
  check_device_args(ctx, op, in, weight, cout, params, &out);
  sparse_like_sites(ctx, op, in, cout, params, out, opt, dir);
  sparse_like_products(ctx, op, in, weight, bias, cout, params, out,
                       opt.output_index ? *opt.output_index : ctx.ws.out_index, opt, dir);
}

// The products half called on its own (sparse_conv2d_products): the output must be what the
// site pass of this layer left (its grid, channels and index), and the input must have the
// capacity of the tensor the site pass read (the same sites).
template <class T>
void split_products(Context& ctx, const char* op, const DeviceSparseTensor<T>& in,
                    const T* weight, const T* bias, int cout, const Conv2dParams& params,
                    DeviceSparseTensor<T>& out, const ConvOptions& opt, ConvDirection dir) {
  check_device_args(ctx, op, in, weight, cout, params, &out);
  if (!opt.output_index)
    fail(op, "options.output_index is null: the products read the index their site pass wrote "
             "(give both halves the same output_index)");
  const auto g = sparse_like_geometry(op, in, params, dir);
  const DeviceSiteIndex& ix = *opt.output_index;
  if (out.batch != in.batch || out.height != g.out_height || out.width != g.out_width ||
      out.channels != cout || ix.batch != in.batch || ix.height != g.out_height ||
      ix.width != g.out_width)
    fail(op, "output (", out.batch, " x ", out.height, " x ", out.width, " x ", out.channels,
         ") or its index (", ix.batch, " x ", ix.height, " x ", ix.width,
         ") is not what this layer's site pass makes (", in.batch, " x ", g.out_height, " x ",
         g.out_width, " x ", cout, "): run the site pass first, with the same options");
  if (out.capacity > output_capacity(in.rows(), in.batch, g))
    fail(op, "output capacity ", out.capacity, " exceeds the bound of input's ", in.rows(),
         " rows: the input is not the one the site pass read");
  sparse_like_products(ctx, op, in, weight, bias, cout, params, out, ix, opt, dir);
}

}  // namespace detail

// ---- sparse (regular) convolution ------------------------------------------------------------
template <class T>
void sparse_conv2d_into(Context& ctx, const DeviceSparseTensor<T>& input,
                        const detail::identity_t<T>* weight, const detail::identity_t<T>* bias,
                        int out_channels, const Conv2dParams& params, DeviceSparseTensor<T>& output,
                        const ConvOptions& options = {}) {
  detail::sparse_like_conv(ctx, "cuda::sparse_conv2d", input, weight, bias, out_channels, params,
                           output, options, ConvDirection::forward);
}

template <class T>
DeviceSparseTensor<T> sparse_conv2d(Context& ctx, const DeviceSparseTensor<T>& input,
                                    const detail::identity_t<T>* weight,
                                    const detail::identity_t<T>* bias, int out_channels,
                                    const Conv2dParams& params, bool relu = false,
                                    DeviceSiteIndex* output_index = nullptr) {
  DeviceSparseTensor<T> out;
  ConvOptions o;
  o.relu = relu;
  o.output_index = output_index;
  sparse_conv2d_into(ctx, input, weight, bias, out_channels, params, out, o);
  return out;
}

// ---- transposed (scatter) convolution ------------------------------------------------------
template <class T>
void sparse_conv_transpose2d_into(Context& ctx, const DeviceSparseTensor<T>& input,
                                  const detail::identity_t<T>* weight,
                                  const detail::identity_t<T>* bias, int out_channels,
                                  const Conv2dParams& params, DeviceSparseTensor<T>& output,
                                  const ConvOptions& options = {}) {
  detail::sparse_like_conv(ctx, "cuda::sparse_conv_transpose2d", input, weight, bias,
                           out_channels, params, output, options, ConvDirection::transposed);
}

template <class T>
DeviceSparseTensor<T> sparse_conv_transpose2d(Context& ctx, const DeviceSparseTensor<T>& input,
                                              const detail::identity_t<T>* weight,
                                              const detail::identity_t<T>* bias, int out_channels,
                                              const Conv2dParams& params, bool relu = false,
                                              DeviceSiteIndex* output_index = nullptr) {
  DeviceSparseTensor<T> out;
  ConvOptions o;
  o.relu = relu;
  o.output_index = output_index;
  sparse_conv_transpose2d_into(ctx, input, weight, bias, out_channels, params, out, o);
  return out;
}

// ---- the site pass and the products apart ---------------------------------------------------
// sparse_conv2d_into and sparse_conv_transpose2d_into are a site pass (the output's coords,
// count and site index, from the input's sites alone: its features are not read) followed by
// the products. The *_sites and *_products functions are those two halves, so that a caller can
// run the site passes of later layers on another Context's stream while the products of earlier
// layers run (in a graph, a branch: a site pass waits for the sites before it, not for features).
// The caller orders the two streams (an event after the site pass, waited on before the
// products); both halves take the same params and options, and options.output_index must be
// set (the products read that index). The products' input must hold the sites the site pass
// read (the same tensor, or one with its coords, count and capacity: a submanifold conv's output
// of it); `output` must not be used in between. The same kernels as the fused call: the same
// outputs. With SiteCount::host the site pass synchronises its own context's stream.
template <class T>
void sparse_conv2d_sites(Context& ctx, const DeviceSparseTensor<T>& input, int out_channels,
                         const Conv2dParams& params, DeviceSparseTensor<T>& output,
                         const ConvOptions& options = {}) {
  constexpr const char* op = "cuda::sparse_conv2d_sites";
  detail::check_device_args<T>(ctx, op, input, nullptr, out_channels, params, &output, false);
  detail::sparse_like_sites(ctx, op, input, out_channels, params, output, options, ConvDirection::forward);
}

template <class T>
void sparse_conv2d_products(Context& ctx, const DeviceSparseTensor<T>& input,
                            const detail::identity_t<T>* weight, const detail::identity_t<T>* bias,
                            int out_channels, const Conv2dParams& params,
                            DeviceSparseTensor<T>& output, const ConvOptions& options) {
  detail::split_products(ctx, "cuda::sparse_conv2d_products", input, weight, bias, out_channels,
                         params, output, options, ConvDirection::forward);
}

template <class T>
void sparse_conv_transpose2d_sites(Context& ctx, const DeviceSparseTensor<T>& input,
                                   int out_channels, const Conv2dParams& params,
                                   DeviceSparseTensor<T>& output, const ConvOptions& options = {}) {
  constexpr const char* op = "cuda::sparse_conv_transpose2d_sites";
  detail::check_device_args<T>(ctx, op, input, nullptr, out_channels, params, &output, false);
  detail::sparse_like_sites(ctx, op, input, out_channels, params, output, options,
                            ConvDirection::transposed);
}

template <class T>
void sparse_conv_transpose2d_products(Context& ctx, const DeviceSparseTensor<T>& input,
                                      const detail::identity_t<T>* weight,
                                      const detail::identity_t<T>* bias, int out_channels,
                                      const Conv2dParams& params, DeviceSparseTensor<T>& output,
                                      const ConvOptions& options) {
  detail::split_products(ctx, "cuda::sparse_conv_transpose2d_products", input, weight, bias,
                         out_channels, params, output, options, ConvDirection::transposed);
}

// ---- submanifold convolution ---------------------------------------------------------------
// index must describe input's sites (build_site_index(input), or the output_index of the sparse
// conv that made input). Only its grid and, when both are on the host, its count are checked
// (a full check would need the coords on the host: ctx.validate_inputs checks the input only).
// Never synchronises; graph-capturable.
template <class T>
void submanifold_conv2d_into(Context& ctx, const DeviceSparseTensor<T>& input,
                             const DeviceSiteIndex& index, const detail::identity_t<T>* weight,
                             const detail::identity_t<T>* bias, int out_channels,
                             const Conv2dParams& params, DeviceSparseTensor<T>& output,
                             const ConvOptions& options = {}) {
  constexpr const char* op = "cuda::submanifold_conv2d";
  detail::check_device_args(ctx, op, input, weight, out_channels, params, &output);
  scatterconv::detail::check_submanifold_params(op, params);
  if (index.batch != input.batch || index.height != input.height || index.width != input.width ||
      (index.num_sites >= 0 && input.num_sites >= 0 && index.num_sites != input.num_sites))
    scatterconv::detail::fail(op, "index (", index.batch, " x ", index.height, " x ", index.width,
                              ", ", index.num_sites, " sites) does not describe the sites of input (",
                              input.batch, " x ", input.height, " x ", input.width, ", ",
                              input.num_sites, " sites)");
  const auto g = TapGeometry::make(params, input.height, input.width, ConvDirection::forward);
  output.shape(input.batch, input.height, input.width, out_channels, input.capacity);
  output.num_sites = input.num_sites;
  const detail::Path path = detail::choose_path<T>(ctx, g, input.channels, out_channels, true);
  detail::conv_products(ctx, input, weight, bias, out_channels, g, index, &index, path, output,
                        options.relu, true);
}

template <class T>
DeviceSparseTensor<T> submanifold_conv2d(Context& ctx, const DeviceSparseTensor<T>& input,
                                         const DeviceSiteIndex& index,
                                         const detail::identity_t<T>* weight,
                                         const detail::identity_t<T>* bias, int out_channels,
                                         const Conv2dParams& params, bool relu = false) {
  DeviceSparseTensor<T> out;
  ConvOptions o;
  o.relu = relu;
  submanifold_conv2d_into(ctx, input, index, weight, bias, out_channels, params, out, o);
  return out;
}

// Builds the input's site index (into the context's workspace) first.
template <class T>
DeviceSparseTensor<T> submanifold_conv2d(Context& ctx, const DeviceSparseTensor<T>& input,
                                         const detail::identity_t<T>* weight,
                                         const detail::identity_t<T>* bias, int out_channels,
                                         const Conv2dParams& params, bool relu = false) {
  scatterconv::detail::check_grid("cuda::submanifold_conv2d", "input", input.batch, input.height,
                                  input.width);
  build_site_index(ctx, input, ctx.ws.in_index);
  return submanifold_conv2d(ctx, input, ctx.ws.in_index, weight, bias, out_channels, params, relu);
}

}  // namespace scatterconv::cuda
