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
// passes are all small.) Which cells are sites comes either from a 0/1 mask that a mark kernel
// wrote from the input's sites (one thread per site and tap), or, where the input's site index
// is at hand, from the scan itself reading that index from each output cell (one kernel
// instead of two, and for a concat of k inputs one instead of k + 1; Context::
// gathered_site_passes). Nothing allocates or synchronises the stream, so a pass can be
// captured into a CUDA graph.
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

// ReachedCells: output cell k of a sparse / transposed conv is a site when some tap reads an
// active input cell. This is mark_reached_kernel's rule seen from the output, through the
// input's site index: per axis, the band of input positions that can reach output o
// (TapGeometry::input_rows_reaching) and, of those, the ones a tap really takes there (for a
// fixed tap the map is injective, so "input i reaches o through tap m" is "o reads i through m").
// It is one kernel where marking is two, and no mask is written, so nothing is cleared. A cell
// costs one load per (row, column) of its band: 9 for a 3x3 conv, 1 for a transposed kernel ==
// stride; so 4 cells a thread, twice the blocks of the mask's 8.
struct ReachedCells {
  static constexpr int kScanItems = 4;
  const int32_t* in_index;  // the input's site grid, batch x in_height x in_width
  int in_height, in_width;
  TapGeometry g;  // the conv's own (input -> output), g.out_height x g.out_width the output grid

  // Whether input position i of one axis feeds output position o through a tap of that axis:
  // o = (i + p - m d) / s exactly (forward) or o = i s - p + m d (transposed), some 0 <= m < k.
  __device__ static bool feeds(int i, int o, int k, int s, int p, int d, bool forward) {
    const int md = forward ? i + p - o * s : o + p - i * s;
    if (md < 0) return false;
    if (d == 1) return md < k;
    return md % d == 0 && md / d < k;
  }

  __device__ int32_t operator()(int64_t k) const {
    // k < cells <= INT_MAX (check_cells): int arithmetic.
    const int plane = g.out_height * g.out_width;
    const int b = int(k) / plane, yx = int(k) - b * plane;
    const int oy = yx / g.out_width, ox = yx - oy * g.out_width;
    const bool fwd = g.direction == ConvDirection::forward;
    int y_lo, y_hi, x_lo, x_hi;
    g.input_rows_reaching(oy, oy, y_lo, y_hi);
    TapGeometry gx = g;  // the same band along x: the formula with x's kernel, stride, pad, dilation
    gx.kernel_h = g.kernel_w;
    gx.stride_y = g.stride_x;
    gx.pad_y = g.pad_x;
    gx.dil_y = g.dil_x;
    gx.input_rows_reaching(ox, ox, x_lo, x_hi);
    y_lo = y_lo > 0 ? y_lo : 0;
    x_lo = x_lo > 0 ? x_lo : 0;
    y_hi = y_hi < in_height - 1 ? y_hi : in_height - 1;
    x_hi = x_hi < in_width - 1 ? x_hi : in_width - 1;
    const int32_t* base = in_index + int64_t(b) * in_height * in_width;
    int32_t hit = 0;
    for (int iy = y_lo; iy <= y_hi; ++iy) {
      if (!feeds(iy, oy, g.kernel_h, g.stride_y, g.pad_y, g.dil_y, fwd)) continue;
      const int32_t* row = base + int64_t(iy) * in_width;
      for (int ix = x_lo; ix <= x_hi; ++ix)
        if (feeds(ix, ox, g.kernel_w, g.stride_x, g.pad_x, g.dil_x, fwd))
          hit |= int32_t(__ldg(row + ix) >= 0);
    }
    return hit;
  }
  __device__ void consumed(int64_t, int32_t) const {}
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
// (optional) receives the unclamped count. The scan's one-shot state (ticket, tile status
// words, done; scan.cuh) follows the mask in one zeroed buffer (begin_marks), which every pass
// leaves zeroed again: MarkedCells clears each mask entry after reading it, the other cells
// write no mask, and the scan's last block clears its state. So the next pass, of any grid
// size, needs no memset.
template <class Cells>
struct CompactSitesOp {
  // Cells a thread: Cells::kScanItems where it declares one (scan.cuh's ScanItemsOf).
  static constexpr int kScanItems = ScanItemsOf<Cells>::value;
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

// The smallest tile of any CompactSitesOp (ReachedCells'): the one-shot state holds its count.
constexpr int kSiteMinTile = kScanThreads * ReachedCells::kScanItems;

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
// out.coords and out.count. Gathered (Context::gathered_site_passes, where the input's site
// index is at hand): begin_marks, then gather_sites, whose one kernel reads the input's index
// from each output cell (ReachedCells, UnionCells) and compacts. Either way at most
// out.capacity sites (see CompactSitesOp; overflow and total are optional device ints). With
// SiteCount::host the unclamped count is copied back (one synchronisation): out.num_sites and
// index.num_sites get it clamped to the capacity and it is returned. With SiteCount::device
// both are -1 and so is the return value.
// The mask's buffer also holds the scan's one-shot state (scan.cuh: a ticket, the tile status
// words and the done word, after the mask, 8-byte aligned). It is all zero between passes: a
// pass's scan leaves it so (CompactSitesOp, scan.cuh). So begin_marks clears it only where the
// host cannot vouch for that: a buffer just grown, or a pass that marked and did not finish
// (ws.mask_clean false); the frames of a graph or of steady eager calls get no memset.
inline size_t mask_ints(int64_t cells) {
  return size_t(cells + 1) / 2 * 2 + 2 * (2 + size_t(scan_tiles(cells, kSiteMinTile)));
}
inline unsigned long long* scan_state(Context& ctx, int64_t cells) {
  return reinterpret_cast<unsigned long long*>(ctx.ws.mask.data() + size_t(cells + 1) / 2 * 2);
}

inline void begin_marks(Context& ctx, int64_t cells) {
  const size_t ints = mask_ints(cells);
  if (ints > ctx.ws.mask.capacity()) {  // a new buffer (reserve frees the old one)
    ctx.ws.mask.reserve(ints);
    ctx.ws.mask_clean = false;
  }
  if (!ctx.ws.mask_clean)
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(ctx.ws.mask.data(), 0,
                                           sizeof(int32_t) * ctx.ws.mask.capacity(), ctx.stream()));
  ctx.ws.mask_clean = false;  // until this pass's scan is enqueued (compact_sites)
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
    unsigned long long* state = scan_state(ctx, n);
    const int tiles = int(scan_tiles(n, scan_tile_of<CompactSitesOp<Cells>>()));
    launch_scan_apply(state, tiles, n, op, ctx.stream(), ctx.programmatic(), state + 1 + tiles);
  }
  ctx.ws.mask_clean = true;  // the scan (or, with no cells, nothing) leaves mask and state zero
  const int64_t count = host ? read_count(ctx, total) : -1;
  out.num_sites = host ? std::min(count, out.capacity) : -1;
  index.num_sites = out.num_sites;
  return count;
}

template <class U>
int64_t finish_marks(Context& ctx, DeviceSiteIndex& index, DeviceSparseTensor<U>& out,
                     int32_t* overflow = nullptr, int32_t* total = nullptr) {
  return compact_sites(ctx, MarkedCells{ctx.ws.mask.data()}, index, out, overflow, total);
}

// The output sites of a sparse / transposed convolution; out must already be shaped with its
// capacity (the bound, or less with ConvOptions::max_output_sites). in_index: the input's site
// index, or null; with one (and ctx.gathered_site_passes) one gathering kernel, else the mark
// kernel and the scan. The same sites in the same order either way. Returns compact_sites'.
template <class T, class U>
int64_t reached_sites(Context& ctx, const DeviceSparseTensor<T>& in, const TapGeometry& g,
                      DeviceSparseTensor<U>& out, DeviceSiteIndex& index,
                      const DeviceSiteIndex* in_index = nullptr, int32_t* overflow = nullptr,
                      int32_t* total = nullptr) {
  index.shape(in.batch, g.out_height, g.out_width);
  begin_marks(ctx, index.cells());
  if (in_index && ctx.gathered_site_passes) {
    const ReachedCells cells{in_index->grid.data(), in.height, in.width, g};
    return compact_sites(ctx, cells, index, out, overflow, total);
  }
  mark_reached(ctx, in, g);
  return finish_marks(ctx, index, out, overflow, total);
}

}  // namespace detail
}  // namespace scatterconv::cuda
