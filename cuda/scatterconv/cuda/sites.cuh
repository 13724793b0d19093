// Site passes on the GPU: the site index of a tensor, and the output sites of a sparse or
// transposed convolution or a concat (which output cells are sites, exclusive scan,
// compaction), exactly what the CPU's SiteIndex::mark / finish_marking compute, in the same
// raster order.
//
// The scan and the compaction are one kernel, scan.cuh's single-pass scan with decoupled
// look-back: each block scans its tile of the cells, publishes the tile's sum, learns the sum of
// all tiles before it from their published sums and prefixes, and compacts its tile at once
// (CompactSitesOp is the epilogue). (It was CUB's DeviceScan, an init and a scan kernel, and
// then a compaction kernel: three launches a pass, each a few microseconds of a frame whose
// passes are all small.) Which cells are sites comes from a 0/1 mask that a mark kernel wrote
// from the input's sites (one thread per site and tap), or, for a concat whose inputs' site
// indices are given, from the scan itself reading those indices at each cell (one kernel
// instead of one mark kernel per input and the scan; Context::concat_sites_from_indices). (The
// same gathering for a conv's output sites, each cell reading its band of the input's index,
// was slower than marking at the detector's densities, a few percent of the cells: docs/cuda.md
// run 10.)
// Nothing allocates or synchronises the stream, so a pass can be captured into a CUDA graph.
#pragma once

#include <algorithm>
#include <climits>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "scatterconv/conv_params.hpp"
#include "scatterconv/cuda/context.cuh"
#include "scatterconv/cuda/scan.cuh"
#include "scatterconv/cuda/tensor.cuh"
#include "scatterconv/detail/check.hpp"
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
  enter_dependent_grid();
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
  enter_dependent_grid();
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

// Where a compaction's 0/1 cells come from (CompactSitesOp's Cells: cell k's value, and what
// to do once it is read).
//
// MarkedCells: the mask that mark_reached_kernel wrote. Each entry is cleared after it is read
// (by the thread that read it), so the pass leaves the mask zeroed for the next one.
struct MarkedCells {
  int32_t* mask;
  __device__ int32_t operator()(int64_t k) const { return mask[k]; }
  __device__ void consumed(int64_t k, int32_t m) const {
    if (m) mask[k] = 0;
  }
};

// UnionCells: cell k is a site of the union of up to kMaxUnion site grids of one shape (the
// concat's output: its inputs' sites). One kernel, with the inputs' indices, where marking is a
// mark kernel per input and the scan.
constexpr int kMaxUnion = 8;
struct UnionCells {
  const int32_t* grid[kMaxUnion];
  int n;
  __device__ int32_t operator()(int64_t k) const {
    int32_t hit = 0;
    for (int i = 0; i < n; ++i) hit |= int32_t(__ldg(grid[i] + k) >= 0);
    return hit;
  }
  __device__ void consumed(int64_t, int32_t) const {}
};

// The fused scan + compaction over `cells` cells (scan.cuh: one kernel, a single pass with
// decoupled look-back; Cells gives each cell's 0/1, above). Each cell becomes its row (the
// exclusive scan of the cells) or -1 in index, and each active cell's coords are written. Only
// the first `capacity` sites (raster order) fit the output: the others get -1 in the index and
// no coords, the count is clamped to the capacity and *overflow is set, so that no later kernel
// indexes past the output's buffers and the caller learns the output is incomplete. total
// (optional) receives the unclamped count. The mask (begin_marks) is left zeroed by every pass
// (MarkedCells clears each entry after reading it; the other cells write none), and the scan's
// state is the context's state for the pass's tile count (site_scan_state: epochs, no
// clearing). So the next pass, of any grid size, needs no memset.
template <class Cells>
struct CompactSitesOp {
  Cells cells;
  int32_t* index;
  int64_t plane;  // height x width
  int width;
  int64_t capacity;
  int32_t* coords;
  int32_t* count;
  int32_t* total;
  int32_t* overflow;
  __device__ int32_t value(int64_t k) const { return cells(k); }
  __device__ void apply(int64_t k, int32_t row, int32_t m) const {
    cells.consumed(k, m);  // value(k) was read in this thread only, before
    if (m && row < capacity) {
      const int64_t yx = k % plane;
      coords[3 * int64_t(row)] = int32_t(k / plane);
      coords[3 * int64_t(row) + 1] = int32_t(yx / width);
      coords[3 * int64_t(row) + 2] = int32_t(yx % width);
      index[k] = row;
    } else {
      index[k] = -1;
    }
  }
  __device__ void finish(int32_t n) const {
    *count = int32_t(n < capacity ? n : capacity);
    if (total) *total = n;
    if (overflow && n > capacity) *overflow = 1;
  }
};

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
    scatterconv::detail::fail(op, "grid of ", cells,
                              " cells is too large (int32 rows, scan.cuh's int32 prefix sums)");
}

}  // namespace detail

// An operator with SiteCount::host found more output sites than its max_output_sites (a
// capped capacity, ConvOptions / ConcatOptions) and was given no overflow flag through which
// to report an output clamped to the cap.
class SiteCapacityExceeded : public std::runtime_error {
 public:
  SiteCapacityExceeded(const char* op, int64_t sites, int64_t cap)
      : std::runtime_error(scatterconv::detail::concat(
            "scatterconv::", op, ": ", sites, " output sites exceed max_output_sites = ", cap,
            " (give an overflow flag to accept an output clamped to the cap)")),
        op_(op),
        sites_(sites),
        cap_(cap) {}
  const std::string& op() const { return op_; }
  int64_t sites() const { return sites_; }
  int64_t cap() const { return cap_; }

 private:
  std::string op_;
  int64_t sites_, cap_;
};

namespace detail {

// The capacity of an output whose bound is `bound` under max_output_sites = cap (-1: none).
// With SiteCount::device the host never sees the count, so a cap needs an overflow flag.
inline int64_t capped_capacity(const Context& ctx, const char* op, int64_t bound, int64_t cap,
                               const int32_t* overflow) {
  if (cap < -1)
    scatterconv::detail::fail(op, "max_output_sites = ", cap, " must be >= 0, or -1 for no cap");
  if (cap >= 0 && ctx.site_count == SiteCount::device && !overflow)
    scatterconv::detail::fail(op, "max_output_sites = ", cap,
                              " with SiteCount::device needs an overflow flag: the host never "
                              "sees the count");
  return cap >= 0 ? std::min(bound, cap) : bound;
}

// After a site pass with SiteCount::host (sites >= 0): more sites than the capacity are an
// error unless an overflow flag reports them. (Without a cap the bound always holds them.)
inline void check_fits(const char* op, int64_t sites, int64_t capacity, int64_t cap,
                       const int32_t* overflow) {
  if (sites > capacity && !overflow) throw SiteCapacityExceeded(op, sites, cap);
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
  detail::launch_kernel(ctx.programmatic(), detail::index_from_coords_kernel<0>,
                        detail::blocks_for(rows), detail::kThreads, 0, ctx.stream(),
                        "index_from_coords_kernel", t.coords.data(), t.count.data(), rows,
                        t.height, t.width, index.grid.data());
}

namespace detail {

// Output-site passes. Marked: begin_marks readies the mask of an output grid, mark_reached
// marks what an input's sites reach through g, finish_marks scans and compacts into index,
// out.coords and out.count. A concat's union, where every input's index is given
// (Context::concat_sites_from_indices): compact_sites with UnionCells alone, one kernel that
// reads the inputs' indices at each output cell and compacts (no mask). Either way at most
// out.capacity sites (see CompactSitesOp; overflow and total are optional device ints). With
// SiteCount::host the unclamped count is copied back (one synchronisation): out.num_sites and
// index.num_sites get it clamped to the capacity and it is returned. With SiteCount::device
// both are -1 and so is the return value.
// The mask (marked passes) is all zero between passes: a marked pass's scan leaves it so
// (MarkedCells). So begin_marks clears it only where the host cannot vouch for that: a buffer
// just grown, or a pass that marked and did not finish (ws.mask_clean false); the frames of a
// graph or of steady eager calls get no memset.
inline void begin_marks(Context& ctx, int64_t cells) {
  if (size_t(cells) > ctx.ws.mask.capacity()) {  // a new buffer (reserve frees the old one)
    ctx.ws.mask.reserve(size_t(cells));
    ctx.ws.mask_clean = false;
  }
  if (!ctx.ws.mask_clean)
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(ctx.ws.mask.data(), 0,
                                           sizeof(int32_t) * ctx.ws.mask.capacity(), ctx.stream()));
  ctx.ws.mask_clean = false;  // until this pass's scan is enqueued (compact_sites)
}

// The scan state (scan.cuh's ScanBuffer) of the context's site passes over `cells` cells: one
// per tile count, since every launch on a state must run its tile count; passes of one count
// follow each other through the state's epochs, with nothing to clear at the end of a pass or
// before the next. Made (allocated, zeroed, synchronised: ScanBuffer::reserve) by a tile
// count's first pass, so an eager first call of a shape sizes it before any capture (as for
// every buffer of the context).
inline ScanBuffer& site_scan_state(Context& ctx, int64_t cells) {
  ScanBuffer& buf = ctx.ws.site_scan_states[int(scan_tiles(cells))];
  if (buf.tiles() == 0) buf.reserve(cells);  // scan_tiles(cells) tiles
  return buf;
}

template <class T>
void mark_reached(Context& ctx, const DeviceSparseTensor<T>& in, const TapGeometry& g) {
  const int64_t rows = in.rows();
  if (rows == 0) return;
  launch_kernel(ctx.programmatic(), mark_reached_kernel<0>, blocks_for(rows * g.taps()), kThreads,
                0, ctx.stream(), "mark_reached_kernel", in.coords.data(), in.count.data(), rows, g,
                ctx.ws.mask.data());
}

// The scan and compaction of index's cells, whose 0/1 values come from `cells`.
template <class Cells, class U>
int64_t compact_sites(Context& ctx, const Cells& cells, DeviceSiteIndex& index,
                      DeviceSparseTensor<U>& out, int32_t* overflow, int32_t* total) {
  const int64_t n = index.cells();
  const bool host = ctx.site_count == SiteCount::host;
  if (host && !total) total = ctx.ws.site_total.data();
  if (n > 0) {
    const CompactSitesOp<Cells> op{cells,          index.grid.data(),
                                   int64_t(index.height) * index.width,
                                   index.width,    out.capacity,
                                   out.coords.data(), out.count.data(),
                                   total,          overflow};
    scan_apply(site_scan_state(ctx, n), n, op, ctx.stream(), ctx.programmatic());
  }
  const int64_t count = host ? read_count(ctx, total) : -1;
  out.num_sites = host ? std::min(count, out.capacity) : -1;
  index.num_sites = out.num_sites;
  return count;
}

template <class U>
int64_t finish_marks(Context& ctx, DeviceSiteIndex& index, DeviceSparseTensor<U>& out,
                     int32_t* overflow = nullptr, int32_t* total = nullptr) {
  const int64_t count =
      compact_sites(ctx, MarkedCells{ctx.ws.mask.data()}, index, out, overflow, total);
  ctx.ws.mask_clean = true;  // the scan (or, with no cells, nothing) left the mask zero
  return count;
}

// The output sites of a sparse / transposed convolution; out must already be shaped with its
// capacity (the bound, or less with ConvOptions::max_output_sites). Returns compact_sites'.
template <class T, class U>
int64_t reached_sites(Context& ctx, const DeviceSparseTensor<T>& in, const TapGeometry& g,
                      DeviceSparseTensor<U>& out, DeviceSiteIndex& index,
                      int32_t* overflow = nullptr, int32_t* total = nullptr) {
  index.shape(in.batch, g.out_height, g.out_width);
  begin_marks(ctx, index.cells());
  mark_reached(ctx, in, g);
  return finish_marks(ctx, index, out, overflow, total);
}

}  // namespace detail
}  // namespace scatterconv::cuda
