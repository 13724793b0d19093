// Site passes on the GPU: the site index of a tensor, and the output sites of a sparse or
// transposed convolution (0/1 mask over the output grid, exclusive scan, compaction), exactly
// what the CPU's SiteIndex::mark / finish_marking compute, in the same raster order.
//
// The scan is CUB's DeviceScan::ExclusiveSum, the routine thrust::exclusive_scan runs on the
// GPU, called directly: with its scratch from the Context it neither allocates nor synchronises
// the stream (thrust::cuda::par.on(stream) does both, and par_nosync is newer than CUDA 11.4),
// so it can be captured into a CUDA graph.
#pragma once

#include <cub/cub.cuh>

#include <algorithm>
#include <climits>
#include <cstdint>

#include "scatterconv/conv_params.hpp"
#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/tensor.cuh"
#include "scatterconv/tap_geometry.hpp"

namespace scatterconv::cuda {
namespace detail {

constexpr int kThreads = 256;

inline unsigned blocks_for(int64_t n, int threads = kThreads) {
  return unsigned((n + threads - 1) / threads);
}

template <int = 0>
__global__ void index_from_coords_kernel(const int32_t* __restrict__ coords,
                                         const int32_t* __restrict__ count, int64_t bound,
                                         int height, int width, int32_t* __restrict__ grid) {
  const int64_t r = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (r >= bound || r >= *count) return;
  const int32_t* c = coords + 3 * r;
  grid[(int64_t(c[0]) * height + c[1]) * width + c[2]] = int32_t(r);
}

// One thread per (input site, tap): marks the output position the tap reaches.
template <int = 0>
__global__ void mark_reached_kernel(const int32_t* __restrict__ coords,
                                    const int32_t* __restrict__ count, int64_t bound,
                                    TapGeometry g, int32_t* __restrict__ mask) {
  const int taps = g.taps();
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  const int64_t r = e / taps;
  if (r >= bound || r >= *count) return;
  const int t = int(e % taps);
  const int32_t* c = coords + 3 * r;
  int oy, ox;
  if (g.target(c[1], c[2], t, oy, ox))
    mask[(int64_t(c[0]) * g.out_height + oy) * g.out_width + ox] = 1;
}

// index holds the exclusive scan of mask; turns it into rows (-1 where inactive), writes the
// active sites' coords and the count.
template <int = 0>
__global__ void compact_sites_kernel(const int32_t* __restrict__ mask, int32_t* __restrict__ index,
                                     int64_t cells, int height, int width,
                                     int32_t* __restrict__ coords, int32_t* __restrict__ count) {
  const int64_t k = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (k >= cells) return;
  const int32_t m = mask[k], row = index[k];
  if (k == cells - 1) *count = row + m;
  if (m) {
    const int64_t plane = int64_t(height) * width, yx = k % plane;
    coords[3 * int64_t(row)] = int32_t(k / plane);
    coords[3 * int64_t(row) + 1] = int32_t(yx / width);
    coords[3 * int64_t(row) + 2] = int32_t(yx % width);
  } else {
    index[k] = -1;
  }
}

// Most outputs one input site can reach along one axis (an upper bound used for capacities).
inline int64_t axis_reach(int k, int s, int d, ConvDirection dir) {
  if (dir == ConvDirection::transposed || s == 1) return k;
  int best = 0;
  for (int res = 0; res < s; ++res) {
    int n = 0;
    for (int m = 0; m < k; ++m) n += (int64_t(m) * d) % s == res;
    best = std::max(best, n);
  }
  return best;
}

// Upper bound of the output sites: reach per input times input rows, at most the grid.
inline int64_t output_capacity(int64_t in_rows, int batch, const TapGeometry& g) {
  const int64_t cells = int64_t(batch) * g.out_height * g.out_width;
  const int64_t reach = axis_reach(g.kernel_h, g.stride_y, g.dil_y, g.direction) *
                        axis_reach(g.kernel_w, g.stride_x, g.dil_x, g.direction);
  if (in_rows == 0) return 0;
  if (reach > 0 && in_rows > cells / reach) return cells;
  return std::min(cells, in_rows * reach);
}

inline void check_cells(const char* op, int64_t cells) {
  if (cells > INT_MAX)
    scatterconv::detail::fail(op, "grid of ", cells, " cells is too large (int32 rows, CUB scan)");
}

}  // namespace detail

// The site index of a tensor's sites: -1 everywhere, then each site's row. Two kernels, no sync.
template <class T>
void build_site_index(Context& ctx, const DeviceSparseTensor<T>& t, DeviceSiteIndex& index) {
  detail::check_cells("cuda::build_site_index", int64_t(t.batch) * t.height * t.width);
  index.shape(t.batch, t.height, t.width);
  index.num_sites = t.num_sites;
  SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(index.grid.data(), 0xFF,
                                         sizeof(int32_t) * size_t(index.cells()), ctx.stream()));
  const int64_t rows = t.rows();
  if (rows == 0) return;
  detail::index_from_coords_kernel<0><<<detail::blocks_for(rows), detail::kThreads, 0,
                                        ctx.stream()>>>(t.coords.data(), t.count.data(), rows,
                                                        t.height, t.width, index.grid.data());
  SCATTERCONV_CUDA_CHECK_LAUNCH("index_from_coords_kernel");
}

namespace detail {

// Output-site passes: begin_marks clears the mask of an output grid, mark_reached marks what
// an input's sites reach through g, finish_marks scans and compacts into index, out.coords and
// out.count. With SiteCount::host the count is copied back (one synchronisation) into
// out.num_sites and index.num_sites; with SiteCount::device both are -1.
inline void begin_marks(Context& ctx, int64_t cells) {
  ctx.ws.mask.reserve(size_t(cells));
  SCATTERCONV_CUDA_CHECK(
      cudaMemsetAsync(ctx.ws.mask.data(), 0, sizeof(int32_t) * size_t(cells), ctx.stream()));
}

template <class T>
void mark_reached(Context& ctx, const DeviceSparseTensor<T>& in, const TapGeometry& g) {
  const int64_t rows = in.rows();
  if (rows == 0) return;
  mark_reached_kernel<0><<<blocks_for(rows * g.taps()), kThreads, 0, ctx.stream()>>>(
      in.coords.data(), in.count.data(), rows, g, ctx.ws.mask.data());
  SCATTERCONV_CUDA_CHECK_LAUNCH("mark_reached_kernel");
}

template <class U>
void finish_marks(Context& ctx, DeviceSiteIndex& index, DeviceSparseTensor<U>& out) {
  const int64_t cells = index.cells();
  cudaStream_t s = ctx.stream();
  size_t tmp = 0;
  SCATTERCONV_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(nullptr, tmp, ctx.ws.mask.data(),
                                                       index.grid.data(), int(cells), s));
  ctx.ws.scan_tmp.reserve(std::max<size_t>(tmp, 1));
  SCATTERCONV_CUDA_CHECK(cub::DeviceScan::ExclusiveSum(ctx.ws.scan_tmp.data(), tmp,
                                                       ctx.ws.mask.data(), index.grid.data(),
                                                       int(cells), s));
  compact_sites_kernel<0><<<blocks_for(cells), kThreads, 0, s>>>(
      ctx.ws.mask.data(), index.grid.data(), cells, index.height, index.width, out.coords.data(),
      out.count.data());
  SCATTERCONV_CUDA_CHECK_LAUNCH("compact_sites_kernel");
  out.num_sites = ctx.site_count == SiteCount::host ? read_count(ctx, out.count.data()) : -1;
  index.num_sites = out.num_sites;
}

// The output sites of a sparse / transposed convolution; out must already be shaped with a
// capacity bound.
template <class T, class U>
void reached_sites(Context& ctx, const DeviceSparseTensor<T>& in, const TapGeometry& g,
                   DeviceSparseTensor<U>& out, DeviceSiteIndex& index) {
  index.shape(in.batch, g.out_height, g.out_width);
  begin_marks(ctx, index.cells());
  mark_reached(ctx, in, g);
  finish_marks(ctx, index, out);
}

}  // namespace detail
}  // namespace scatterconv::cuda
