// The CUDA backend of the detector network (network_cuda.hpp, docs/network.md "The CUDA path").
//
// One template, NetworkGpu<T> for T = float or __half, runs NetworkLayers with the library's
// CUDA operators. What is not a library operator lives here: the PFN kernel (with the scatter
// to the input map), the head as one cuBLAS GEMM over the concat's rows (its sites are the
// concat's, so a 1x1 submanifold conv is exactly a GEMM on the feature rows, no scatter), the
// candidate selection, and for the dense baseline the kernel == stride transposed conv and the
// channel concat on dense maps.
#include <cublas_v2.h>
#include <cuda_fp16.h>
#include <cuda_runtime.h>

#include <cub/cub.cuh>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include <scatterconv/cuda/scatterconv_cuda.cuh>

#include "pointpillars_drone/network/network_cuda.hpp"
#include "pointpillars_drone/pillars/pillarizer_cuda.cuh"

// Not `using namespace scatterconv`: scatterconv::cuda would clash with libcu++'s ::cuda in the
// code nvcc generates for CUB's kernels (docs/cuda.md).
namespace scu = scatterconv::cuda;

namespace scatterconv::drone {

namespace {

constexpr int kThreads = 256;
unsigned blocks_for(int64_t n) { return unsigned((n + kThreads - 1) / kThreads); }

// One (site, anchor) candidate, as downloaded: its head site, anchor, cls logit, 7 box
// residuals, direction logits; row: its row of the head's input (for the split head).
struct CandidateRecord {
  int32_t y, x, anchor, row;
  float cls;
  float box[7];
  float dir[2];
};

// The first kEarlyCandidates records go to pinned memory after every forward() (publish_kernel
// below, 3.5 KiB): a frame with at most that many candidates (a trained model's
// usual case) needs no copy and no synchronisation after the network's; more are copied then.
constexpr int64_t kEarlyCandidates = 64;

// The frame's results for the host, stored by one block straight into pinned host memory
// (device-accessible, cudaHostGetDevicePointer): the first kEarlyCandidates records, the frame's
// counts and, with the in-graph pillarizer, its stats. One kernel node of the graph where three
// device-to-host copy nodes were, and a PDL link in the chain (launch.cuh). It also clears the
// overflow flag for the next frame once it has copied it (a memset node per frame less: every
// frame's graph ends here, and the flag starts at 0, set so when the counts are reserved).
struct PublishArgs {
  static constexpr int kRegions = 3;
  const int32_t* src[kRegions];
  int32_t* dst[kRegions];  // device pointers of pinned host memory
  int words[kRegions];     // 0: nothing
  int32_t* clear;          // set to 0 after the copies (nullptr: nothing)
};
__global__ void publish_kernel(PublishArgs a) {
  scu::detail::enter_dependent_grid();
  for (int r = 0; r < PublishArgs::kRegions; ++r)
    for (int i = int(threadIdx.x); i < a.words[r]; i += int(blockDim.x)) a.dst[r][i] = a.src[r][i];
  if (a.clear) {
    __syncthreads();  // every copy has read the flag
    if (threadIdx.x == 0) *a.clear = 0;
  }
}

// ---- PFN --------------------------------------------------------------------------------------
// One thread per (pillar, channel), a block = `pillars_per_block` pillars x C channels:
// relu(W' f + b') maxed over the pillar's points, with the CPU's operations in the CPU's order
// (explicit roundings: bitwise the CPU's float result). The block's points' features are staged
// in shared memory first, all their loads in flight at once: read in the loop over a pillar's
// points, they were a chain of dependent global loads, and the pillar with the most points (up to
// max_points_per_pillar) set the kernel's time. Rows past the staged `stage_rows` (host pillars
// with more points than the config's maximum) are read from global memory, in a loop of their
// own: with one loop choosing shared or global per row, every feature was a generic load
// (long-scoreboard stalls even when it hit shared memory). The thread's channel's weights and
// bias sit in registers (NF = in_features known at compile time: kPointFeatures; NF = 0 is the
// fallback for any nf <= kPfnMaxFeatures, read at run time).
// Sparse: writes row p of the input map and its coords (0, iy, ix); dense (dense_width > 0):
// writes the pillar's cell of the zero-filled B x H x W x C map.
constexpr int kPfnMaxFeatures = 16;

// relu(w . f + bias) of one point's NF features f (NF = 0: nf of them), maxed into o.
template <int NF>
__device__ __forceinline__ void pfn_point(const float* f, const float (&w)[NF > 0 ? NF : kPfnMaxFeatures], float bias,
                                          int nf, float& o) {
  float acc = bias;
#pragma unroll
  for (int k = 0; k < (NF > 0 ? NF : kPfnMaxFeatures); ++k)
    if (NF > 0 || k < nf) acc = __fadd_rn(acc, __fmul_rn(f[k], w[k]));
  o = o < acc ? acc : o;  // std::max(o, acc); ReLU: o starts at 0
}

template <class T, int NF>
__global__ void pfn_kernel(const int32_t* __restrict__ pillar_coords, const int32_t* __restrict__ offsets,
                           const float* __restrict__ features, const int32_t* __restrict__ count, int64_t bound,
                           const float* __restrict__ w, const float* __restrict__ b, int channels, int nf_arg,
                           int pillars_per_block, int stage_rows, T* __restrict__ out,
                           int32_t* __restrict__ out_coords, int dense_width) {
  scu::detail::enter_dependent_grid();
  constexpr int kW = NF > 0 ? NF : kPfnMaxFeatures;
  const int nf = NF > 0 ? NF : nf_arg;
  extern __shared__ float s_f[];  // stage_rows x nf features
  const int64_t n = bound < *count ? bound : *count;
  const int64_t p0 = int64_t(blockIdx.x) * pillars_per_block;
  if (p0 >= n) return;  // the whole block
  const int64_t p_end = p0 + pillars_per_block < n ? p0 + pillars_per_block : n;
  const int ch = int(threadIdx.x % channels);
  float wr[kW];  // loaded with the staging below in flight
#pragma unroll
  for (int k = 0; k < kW; ++k) wr[k] = NF > 0 || k < nf ? w[k * channels + ch] : 0.f;
  const float bias = b[ch];
  const int32_t r0 = offsets[p0];
  const int32_t staged = min(offsets[p_end] - r0, stage_rows);
#pragma unroll 4
  for (int i = threadIdx.x; i < staged * nf; i += blockDim.x) s_f[i] = features[int64_t(r0) * nf + i];
  __syncthreads();
  const int64_t p = p0 + threadIdx.x / channels;
  if (p >= p_end) return;
  float o = 0.f;  // ReLU >= 0 and every pillar has a point: 0 is the max's identity
  const int32_t r_end = offsets[p + 1], staged_end = min(r_end, r0 + staged);
  int32_t r = offsets[p];
#pragma unroll 4
  for (; r < staged_end; ++r) pfn_point<NF>(s_f + (r - r0) * nf, wr, bias, nf, o);
  for (; r < r_end; ++r) pfn_point<NF>(features + int64_t(r) * nf, wr, bias, nf, o);
  const int iy = pillar_coords[2 * p], ix = pillar_coords[2 * p + 1];
  if (dense_width > 0) {
    out[(int64_t(iy) * dense_width + ix) * channels + ch] = scu::detail::Num<T>::from_float(o);
    return;
  }
  out[p * channels + ch] = scu::detail::Num<T>::from_float(o);
  if (ch == 0) {
    out_coords[3 * p] = 0;
    out_coords[3 * p + 1] = iy;
    out_coords[3 * p + 2] = ix;
  }
}

// The PFN's launch: pillars per block (256 threads' worth, at least one pillar) and shared
// memory (the block's points at max_points_per_pillar each, within 48 KiB).
struct PfnLaunch {
  int pillars_per_block = 1, stage_rows = 0;
  size_t smem = 0;
  static PfnLaunch make(int channels, int nf, int max_points) {
    PfnLaunch l;
    l.pillars_per_block = std::max(1, 256 / channels);
    const size_t limit = 48 * 1024, row = sizeof(float) * size_t(nf);
    while (l.pillars_per_block > 1 && row * size_t(l.pillars_per_block) * max_points > limit)
      l.pillars_per_block /= 2;
    l.stage_rows = int(std::min<size_t>(limit / row, size_t(l.pillars_per_block) * max_points));
    l.smem = row * size_t(l.stage_rows);
    return l;
  }
  unsigned blocks(int64_t pillars) const { return unsigned((pillars + pillars_per_block - 1) / pillars_per_block); }
  int threads(int channels) const { return pillars_per_block * channels; }
};

// ---- candidates ---------------------------------------------------------------------------
// The candidates, one scan_apply over e = row * A + a < rows * A (scan.cuh): the anchor is a
// candidate iff its row is a head site (row < *count: rows is a capacity in graph mode) and its
// logit (head GEMM + bias, the value downloaded) is >= *min_logit (a NaN logit is kept: the
// host decides, as it does on the CPU path). At the exclusive scan of the flags each candidate's
// record is written: in (row, anchor) order, i.e. the sites in raster order; finish writes
// their number and the head's site count (*count; 0 without rows: an eager frame without
// pillars). coords null: row = y * width + x (dense head grid).
struct CandidateOp {
  const float* head;
  int ld;
  const float* bias;
  const int32_t* count;
  int anchors;
  const double* min_logit;
  const int32_t* coords;
  int width;
  bool with_box_dir;  // else candidate_box_dir_kernel writes them
  CandidateRecord* out;
  int32_t* total;
  int32_t* head_sites;
  bool has_rows;
  __device__ int32_t value(int64_t e) const {
    const int64_t row = e / anchors;
    const int a = int(e % anchors);
    if (row >= *count) return 0;
    const float v = head[row * ld + a] + bias[a];
    return !(double(v) < *min_logit);
  }
  __device__ void apply(int64_t e, int32_t at, int32_t flag) const {
    if (!flag) return;
    const int64_t row = e / anchors;
    const int a = int(e % anchors);
    const float* h = head + row * ld;
    CandidateRecord r;
    if (coords) {
      r.y = coords[3 * row + 1];
      r.x = coords[3 * row + 2];
    } else {
      r.y = int32_t(row / width);
      r.x = int32_t(row % width);
    }
    r.anchor = a;
    r.row = int32_t(row);
    r.cls = h[a] + bias[a];
    const int box0 = anchors + 7 * a, dir0 = anchors + 7 * anchors + 2 * a;
    if (with_box_dir) {
      for (int k = 0; k < 7; ++k) r.box[k] = h[box0 + k] + bias[box0 + k];
      for (int d = 0; d < 2; ++d) r.dir[d] = h[dir0 + d] + bias[dir0 + d];
    }
    out[at] = r;
  }
  __device__ void finish(int32_t n) const {
    *total = n;
    *head_sites = has_rows ? *count : 0;
  }
};

// The split head's second half: the 7 box and 2 direction outputs of each candidate alone,
// one warp per candidate (a dot product of its input row with 9 weight rows), fp32
// accumulation of the stored T inputs as the GEMM does. With a trained model the candidates are
// a handful per frame, so this replaces 9/10 of the head's GEMM (docs/network.md, "What runs where").
// w: per anchor its 9 output rows of K weights ([A][9][K], stored as T like the GEMM's); bias:
// the whole head's.
template <class T>
__global__ void candidate_box_dir_kernel(const T* __restrict__ x, int k, const T* __restrict__ w,
                                         const float* __restrict__ bias, int anchors,
                                         const int32_t* __restrict__ total, int64_t capacity,
                                         CandidateRecord* __restrict__ recs) {
  scu::detail::enter_dependent_grid();
  const int lane = threadIdx.x & 31;
  const int64_t warp = (int64_t(blockIdx.x) * blockDim.x + threadIdx.x) >> 5;
  const int64_t warps = (int64_t(gridDim.x) * blockDim.x) >> 5;
  const int64_t n = min(int64_t(*total), capacity);
  for (int64_t c = warp; c < n; c += warps) {
    const int a = recs[c].anchor;
    const T* xr = x + int64_t(recs[c].row) * k;
    const T* wa = w + int64_t(a) * 9 * k;
    float acc[9];
#pragma unroll
    for (int j = 0; j < 9; ++j) acc[j] = 0.f;
    for (int i = lane; i < k; i += 32) {
      const float xv = scu::detail::Num<T>::to_float(xr[i]);
#pragma unroll
      for (int j = 0; j < 9; ++j) acc[j] = fmaf(xv, scu::detail::Num<T>::to_float(wa[int64_t(j) * k + i]), acc[j]);
    }
#pragma unroll
    for (int j = 0; j < 9; ++j)
      for (int o = 16; o > 0; o >>= 1) acc[j] += __shfl_xor_sync(0xffffffffu, acc[j], o);
    if (lane == 0) {
      const int box0 = anchors + 7 * a, dir0 = anchors + 7 * anchors + 2 * a;
      for (int j = 0; j < 7; ++j) recs[c].box[j] = acc[j] + bias[box0 + j];
      for (int d = 0; d < 2; ++d) recs[c].dir[d] = acc[7 + d] + bias[dir0 + d];
    }
  }
}

// ---- dense baseline -----------------------------------------------------------------------
// Transposed conv with kernel == stride s (pad 0, dilation 1) on a dense map: output pixel
// (y s + m, x s + n) takes tap t = m s + n of input pixel (y, x) from the products P
// (pixels x s^2 x Cout, fp32); bias, ReLU, cast, written into channels [offset, offset + Cout)
// of the dense concat (ld channels per pixel).
template <class T>
__global__ void dense_upsample_kernel(const float* __restrict__ products, int in_w, int s, int cout,
                                      const T* __restrict__ bias, int64_t out_pixels, int out_w, int ld, int offset,
                                      T* __restrict__ out) {
  const int64_t e = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (e >= out_pixels * cout) return;
  const int64_t pix = e / cout;
  const int o = int(e % cout);
  const int oy = int(pix / out_w), ox = int(pix % out_w);
  const int t = (oy % s) * s + ox % s;
  const int64_t in_pix = int64_t(oy / s) * in_w + ox / s;
  float v = products[(in_pix * s * s + t) * cout + o] + scu::detail::Num<T>::to_float(bias[o]);
  v = fmaxf(v, 0.f);
  out[pix * ld + offset + o] = scu::detail::Num<T>::from_float(v);
}

__global__ void set_value_kernel(int32_t* p, int32_t v) { *p = v; }

// ---- the in-graph pillarizer ------------------------------------------------------------------
// PillarizerCuda's steps (pillarizer_cuda.cuh) with the counts kept on the device and every
// launch over fixed capacities, so that they can join the network's CUDA graph: admission in
// first-point order by a scan of the first-point flags (no sort of the cells), the pillars'
// raster order by a scan over the grid, the points' arrival order inside a pillar by a stable
// radix sort by pillar (fewer key bits than by cell), then PillarizerCuda's own ranks and
// features kernels (same arithmetic, same bits as the CPU Pillarizer). Each scan is one kernel,
// scan.cuh's scan_apply, with what was computed before and after it fused (AdmitOp, NumberOp,
// OffsetsOp): a frame is full of small dependent launches, and each costs more than its work.
enum PillarStat { kInRange, kOccupied, kInDropped, kUsed, kPillars, kStatCount };

// The per-frame counts, gathered on the device and downloaded by one copy at the end of the
// network: head sites, candidates, the site-capacity overflow flag, then each capped layer's
// needed site count (forward order: per block its sparse convs and its upsample unless that
// keeps the block's sites, identity_upsample; the concat).
enum FrameCount { kHeadSites, kCandidates, kOverflow, kNeeded };

// Speculative site capacities (graph mode): a count of n sites asks for 1.25 n + 64 rounded up
// to 256; they shrink only when the largest count of the last kCapacityWindow frames is below
// half the capacity.
constexpr int64_t kCapacityWindow = 64;
int64_t speculative_capacity(int64_t n) { return (n + (n + 3) / 4 + 64 + 255) / 256 * 256; }

// Per point slot i < capacity: cell or -1, first point of each cell (atomicMin), in-range
// count (one atomic per warp).
__global__ void points_cells_kernel(const float4* __restrict__ points, const int32_t* __restrict__ n_dev,
                                    int64_t capacity, gpu::kernels::Geometry g, int32_t* __restrict__ cell_of,
                                    int32_t* __restrict__ first, int32_t* __restrict__ stats) {
  scu::detail::enter_dependent_grid();
  const int64_t i = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  int c = -1;
  if (i < *n_dev) c = gpu::kernels::point_cell(points[i], g);
  if (i < capacity) {
    cell_of[i] = c;
    if (c >= 0) atomicMin(&first[c], int32_t(i));
  }
  const unsigned in = __ballot_sync(0xffffffffu, c >= 0);
  if ((threadIdx.x & 31) == 0 && in) atomicAdd(&stats[kInRange], __popc(in));
}

// first_'s value for a cell without points (memset 0x7f: above any point index).
constexpr int32_t kNoPoint = 0x7f7f7f7f;

// Admission, one scan_apply over the point slots (scan.cuh): a slot is flagged iff it is its
// cell's first point, and the exclusive scan of the flags is that point's rank in first-point
// order: its cell is admitted iff the rank < max_pillars. admitted[c] is written for every
// occupied cell (0 or 1), and read only for occupied cells (NumberOp), so it is never cleared.
// finish: the occupied cells' count.
struct AdmitOp {
  const int32_t* cell_of;
  const int32_t* first;
  int max_pillars;
  int32_t* admitted;
  int32_t* stats;
  __device__ int32_t value(int64_t i) const {
    const int c = cell_of[i];
    return c >= 0 && first[c] == int32_t(i);
  }
  __device__ void apply(int64_t i, int32_t rank, int32_t is_first) const {
    if (is_first) admitted[cell_of[i]] = rank < max_pillars;
  }
  __device__ void finish(int32_t occupied) const { stats[kOccupied] = occupied; }
};

// Numbering, one scan_apply over the grid: a cell is flagged iff occupied and admitted; the
// exclusive scan is its pillar id (raster order), kept in pillar_of_cell with its coords; the
// other cells get -1; finish: the pillar count (the network's input count). pillar_of_cell is
// then the site index of the network's input (its row of each cell, -1 elsewhere: the first
// sparse conv reads it instead of building one). Each occupied cell's first is set back to
// kNoPoint once read (nothing after the numbering reads first), so first is all kNoPoint at
// the end of every frame and needs no memset at the start of the next (set once, in
// reserve_points).
struct NumberOp {
  int32_t* first;
  const int32_t* admitted;
  int nx;
  int32_t* pillar_of_cell;
  int32_t* coords;
  int32_t* pillar_count;
  int32_t* stats;
  __device__ int32_t value(int64_t c) const { return first[c] != kNoPoint && admitted[c]; }
  __device__ void apply(int64_t c, int32_t p, int32_t is_pillar) const {
    if (first[c] != kNoPoint) first[c] = kNoPoint;  // read by value(c) in this thread only, before
    if (is_pillar) {
      pillar_of_cell[c] = p;
      coords[2 * p] = int32_t(c / nx);
      coords[2 * p + 1] = int32_t(c % nx);
    } else {
      pillar_of_cell[c] = -1;
    }
  }
  __device__ void finish(int32_t pillars) const { *pillar_count = stats[kPillars] = pillars; }
};

// Offsets, one scan_apply over the max_pillars kept counts (zero past the pillar count):
// offsets[p] = the exclusive scan, offsets[max_pillars] and the used points' stat = the total.
struct OffsetsOp {
  const int32_t* count;
  int max_pillars;
  int32_t* offsets;
  int32_t* stats;
  __device__ int32_t value(int64_t p) const { return count[p]; }
  __device__ void apply(int64_t p, int32_t offset, int32_t) const { offsets[p] = offset; }
  __device__ void finish(int32_t used) const { offsets[max_pillars] = stats[kUsed] = used; }
};

// Per point slot: its sort key, the pillar (raster order) or max_pillars for none (out of range,
// past the frame, or in a dropped pillar: those sort last), and the count of points in dropped
// pillars. Sorting by pillar rather than by cell takes fewer key bits, so fewer radix passes;
// the admitted points come out in the same order (pillar ids grow with the cell).
__global__ void point_keys_kernel(const int32_t* __restrict__ cell_of, const int32_t* __restrict__ pillar_of_cell,
                                  int64_t capacity, int max_pillars, uint32_t* __restrict__ keys,
                                  int32_t* __restrict__ stats) {
  scu::detail::enter_dependent_grid();
  const int64_t i = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  const int c = i < capacity ? cell_of[i] : -1;
  const int p = c >= 0 ? pillar_of_cell[c] : -1;
  if (i < capacity) keys[i] = p >= 0 ? uint32_t(p) : uint32_t(max_pillars);
  const bool dropped = c >= 0 && p < 0;
  const unsigned d = __ballot_sync(0xffffffffu, dropped);
  if ((threadIdx.x & 31) == 0 && d) atomicAdd(&stats[kInDropped], __popc(d));
}

// The in-graph sort's keys are pillars already; max_pillars (none) maps to -1.
struct PillarOfKey {
  int none;
  __device__ int operator()(int key) const { return key < none ? key : -1; }
};

__global__ void iota_kernel(int32_t* v, int64_t n) {
  const int64_t i = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (i < n) v[i] = int32_t(i);
}

scu::Algo to_algo(ConvAlgo a) {
  switch (a) {
    case ConvAlgo::tiled: return scu::Algo::tiled;
    case ConvAlgo::gather_gemm: return scu::Algo::gather_gemm;
    case ConvAlgo::gemm_scatter: return scu::Algo::gemm_scatter;
    default: return scu::Algo::automatic;
  }
}

std::string cuda_error_text(cudaError_t e) {
  return std::string(cudaGetErrorName(e)) + ": " + cudaGetErrorString(e);
}

// Conservative logit bound of score_threshold: sigmoid(x) >= t (in double, on the host) implies
// x >= the bound, with a margin for the host's exp and division rounding. -inf keeps all.
double min_logit_for(double t) {
  if (std::isnan(t)) return std::numeric_limits<double>::infinity();  // s >= NaN is never true
  if (t <= 0) return -std::numeric_limits<double>::infinity();
  if (t >= 1) return t > 1 ? std::numeric_limits<double>::infinity() : 36.0;  // sigmoid(x) == 1 needs x > 36.7
  const double l = std::log(t / (1 - t));
  return l - 1e-6 * (1 + std::abs(l));
}

}  // namespace

// ---- the network on one precision ---------------------------------------------------------
class NetworkGpuBase {
 public:
  virtual ~NetworkGpuBase() = default;
  virtual void run(const Pillars& pillars, HeadOutput* full, double score_threshold, HeadOutput* cands,
                   CudaFrameTimes* times) = 0;
  virtual void detect(const DetectorPoint* points, int64_t n, double score_threshold, HeadOutput& out,
                      PillarStats& stats, CudaFrameTimes* times) = 0;
  virtual void download_pillars(Pillars& out) = 0;
  virtual std::vector<int64_t> site_capacities() const = 0;
  int64_t graph_captures = 0, capacity_regrows = 0, last_head_sites = 0, last_candidates = 0;
  int64_t graph_nodes = 0;  // nodes of the graph captured last (kernels, copies, memsets, events)
};

template <class T>
class NetworkGpu final : public NetworkGpuBase {
  using Tensor = scu::DeviceSparseTensor<T>;
  struct Layer {
    const ConvLayer* desc;
    scu::DeviceBuffer<T> w, b;
  };

 public:
  NetworkGpu(const NetworkLayers& layers, const PillarConfig& pillars, const CudaNetworkOptions& opt)
      : L_((check_layers(layers, pillars), layers)), pcfg_(pillars), opt_(opt) {
    geometry_ = {pcfg_.range[0], pcfg_.range[1], pcfg_.range[2], pcfg_.range[5], pcfg_.pillar_size[0],
                 pcfg_.pillar_size[1], pcfg_.nx(), pcfg_.ny()};
    SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&stream_, cudaStreamNonBlocking));
    try {
      ctx_ = std::make_unique<scu::Context>(stream_);
      ctx_->algo = to_algo(opt_.conv_algo);
      ctx_->programmatic_launch = opt_.programmatic_launch;
      ctx_->concat_sites_from_indices = opt_.concat_sites_from_indices;
      for (auto& ev : ev_) SCATTERCONV_CUDA_CHECK(cudaEventCreate(&ev));
      SCATTERCONV_CUDA_CHECK(cudaEventCreate(&ev_mid_));
      if (overlap()) {  // the upsamples' stream, its own cuBLAS handle and workspace
        SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&side_stream_, cudaStreamNonBlocking));
        side_ctx_ = std::make_unique<scu::Context>(side_stream_);
        side_ctx_->algo = ctx_->algo;
        side_ctx_->programmatic_launch = opt_.programmatic_launch;
        side_ctx_->concat_sites_from_indices = opt_.concat_sites_from_indices;
        for (auto& ev : ev_fork_) SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&ev, cudaEventDisableTiming));
        SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&ev_join_, cudaEventDisableTiming));
        block_out_.resize(L_.blocks.size());
      }
      if (sites_ahead()) {  // the site passes' stream and Context (no cuBLAS use: kernels only)
        // Each pass is its block's first conv's: a later sparse conv in a block would rewrite
        // the block's index while the block's convs read it.
        for (size_t b = 0; b < L_.blocks.size(); ++b)
          for (size_t li = 0; li < L_.blocks[b].size(); ++li)
            if ((L_.blocks[b][li].kind == LayerKind::sparse_conv) != (li == 0))
              throw std::invalid_argument("CudaNetworkOptions::sites_ahead: block " + std::to_string(b) +
                                          " layer " + std::to_string(li) +
                                          (li == 0 ? " is not a sparse conv" : " is a sparse conv") +
                                          "; the site passes run ahead only where each block is one "
                                          "sparse conv then submanifold convs");
        SCATTERCONV_CUDA_CHECK(cudaStreamCreateWithFlags(&sites_stream_, cudaStreamNonBlocking));
        sites_ctx_ = std::make_unique<scu::Context>(sites_stream_);
        sites_ctx_->programmatic_launch = opt_.programmatic_launch;
        sites_ctx_->concat_sites_from_indices = true;
        SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&ev_sites_fork_, cudaEventDisableTiming));
        first_out_.resize(L_.blocks.size());
      }
      upload_weights();
      n_sites_ = 1;  // the concat
      for (const auto& block : L_.blocks)
        for (const ConvLayer& l : block) n_sites_ += l.kind == LayerKind::sparse_conv;
      for (size_t b = 0; b < L_.upsamples.size(); ++b) n_sites_ += !identity_upsample(b);
      history_.assign(size_t(kCapacityWindow * n_sites_), 0);
      if (sites_ahead()) {
        ev_sites_.assign(size_t(n_sites_), nullptr);
        for (auto& ev : ev_sites_) SCATTERCONV_CUDA_CHECK(cudaEventCreateWithFlags(&ev, cudaEventDisableTiming));
      }
      reserve_buffers();
    } catch (...) {
      release();
      throw;
    }
  }

  ~NetworkGpu() override { release(); }

  void run(const Pillars& pillars, HeadOutput* full, double score_threshold, HeadOutput* cands,
           CudaFrameTimes* times) override {
    if (pillars.nx != L_.input_width || pillars.ny != L_.input_height)
      throw std::invalid_argument("CudaNetwork::run: pillars grid " + std::to_string(pillars.ny) + " x " +
                                  std::to_string(pillars.nx) + " is not the network's " +
                                  std::to_string(L_.input_height) + " x " + std::to_string(L_.input_width));
    const int64_t p = pillars.num_pillars();
    check_host_pillars("CudaNetwork::run", pillars);
    have_pillars_ = false;  // the staged pillars are the caller's now
    check_counts("CudaNetwork::run", p, pillars.features.size() / kPointFeatures);
    use_head(full != nullptr);
    record(0);
    cudaStream_t s = stream_;
    if (p > 0) {
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pil_coords_.data(), pillars.coords.data(), sizeof(int32_t) * 2 * p,
                                             cudaMemcpyHostToDevice, s));
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pil_offsets_.data(), pillars.offsets.data(),
                                             sizeof(int32_t) * (p + 1), cudaMemcpyHostToDevice, s));
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pt_features_.data(), pillars.features.data(),
                                             sizeof(float) * pillars.features.size(), cudaMemcpyHostToDevice, s));
    }
    record(1);
    record(2);
    network(p, score_threshold);
    record(3);
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s));
    while (settle_capacities()) {  // a site capacity overflowed: the staged pillars again
      network(p, score_threshold);
      record(3);
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s));
    }
    const auto d0 = std::chrono::steady_clock::now();
    if (full) download_full(*full);
    if (cands) download_candidates(*cands);
    if (times) fill_times(*times, d0);
  }

  void detect(const DetectorPoint* points, int64_t n, double score_threshold, HeadOutput& out, PillarStats& stats,
              CudaFrameTimes* times) override {
    if (n < 0 || n > INT32_MAX)
      throw std::invalid_argument("CudaNetwork::detect: " + std::to_string(n) + " points (at most 2^31 - 1)");
    if (n > 0 && !points) throw std::invalid_argument("CudaNetwork::detect: points is null");
    cudaStream_t s = stream_;
    const bool in_graph = opt_.pillarizer == PillarizerMode::in_graph;
    use_head(false);
    if (in_graph) reserve_points(n);  // grows (and drops the points graph) only past the capacity
    host_points_.reserve(size_t(kPointHeader + n));
    dev_points_.reserve(size_t(kPointHeader + n));
    // Converted into pinned memory and copied in chunks: each chunk's copy overlaps the
    // conversion of the next (upload_ms starts with the first copy). The header row (the
    // point count, for the in-graph pillarizer) travels with the first chunk: no copy of its own.
    float4* hp = host_points_.data();
    const int32_t count = int32_t(n);
    std::memcpy(&hp[0].x, &count, sizeof count);
    constexpr int64_t kUploadChunk = 8192;
    for (int64_t c0 = 0; c0 < n || (c0 == 0 && in_graph); c0 += kUploadChunk) {
      const int64_t c1 = std::min(n, c0 + kUploadChunk);
      for (int64_t i = c0; i < c1; ++i)
        hp[kPointHeader + i] = make_float4(points[i].x, points[i].y, points[i].z, points[i].intensity);
      if (c0 == 0) record(0);
      const int64_t r0 = c0 == 0 ? 0 : kPointHeader + c0;  // rows of the buffers
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(dev_points_.data() + r0, hp + r0,
                                             sizeof(float4) * size_t(kPointHeader + c1 - r0), cudaMemcpyHostToDevice,
                                             s));
    }
    if (n == 0 && !in_graph) record(0);
    if (in_graph) {
      record(1);
      record(2);
      set_min_logit(score_threshold);
      execute(graph_points_, true, -1);
      record(3);
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s));
      while (settle_capacities()) {  // a site capacity overflowed: the staged points, the whole graph again
        execute(graph_points_, true, -1);
        mid_recorded_ = false;  // the frame's GPU time is all in network_ms (see fill_times)
        record(3);
        SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s));
      }
      const int32_t* st = pstats_host_.data();
      last_stats_ = PillarStats{};
      last_stats_.points_in = n;
      last_stats_.points_out_of_range = n - st[kInRange];
      last_stats_.pillars_over_limit = std::max<int64_t>(0, int64_t(st[kOccupied]) - pcfg_.max_pillars);
      last_stats_.points_in_dropped_pillars = st[kInDropped];
      last_stats_.points_used = st[kUsed];
      last_stats_.points_over_pillar_limit = int64_t(st[kInRange]) - st[kInDropped] - st[kUsed];
      last_stats_.pillars = st[kPillars];
    } else {
      record(1);
      if (!pillarizer_) pillarizer_ = std::make_unique<gpu::PillarizerCuda>(pcfg_);
      pillarizer_->run(dev_point_rows(), int(n), dpillars_, s);  // synchronises once itself
      last_stats_ = dpillars_.stats;
      const int64_t p = dpillars_.num_pillars();
      const int64_t used = last_stats_.points_used;
      check_counts("CudaNetwork::detect", p, used);
      if (p > 0) {  // into the network's fixed buffers (a graph reads fixed addresses)
        SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pil_coords_.data(), gpu::raw(dpillars_.coords),
                                               sizeof(int32_t) * 2 * p, cudaMemcpyDeviceToDevice, s));
        SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pil_offsets_.data(), gpu::raw(dpillars_.offsets),
                                               sizeof(int32_t) * (p + 1), cudaMemcpyDeviceToDevice, s));
        SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pt_features_.data(), gpu::raw(dpillars_.features),
                                               sizeof(float) * size_t(used) * kPointFeatures,
                                               cudaMemcpyDeviceToDevice, s));
      }
      record(2);
      network(p, score_threshold);
      record(3);
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s));
      while (settle_capacities()) {  // a site capacity overflowed: the staged pillars again
        network(p, score_threshold);
        record(3);
        SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(s));
      }
    }
    stats = last_stats_;
    have_pillars_ = true;
    const auto d0 = std::chrono::steady_clock::now();
    download_candidates(out);
    if (times) fill_times(*times, d0);
  }

  std::vector<int64_t> site_capacities() const override { return dense() ? std::vector<int64_t>{} : site_cap_; }

  void download_pillars(Pillars& out) override {
    out = Pillars{};
    out.nx = L_.input_width;
    out.ny = L_.input_height;
    if (!have_pillars_) return;
    out.stats = last_stats_;
    const int64_t p = last_stats_.pillars, used = last_stats_.points_used;
    out.coords.resize(size_t(2 * p));
    out.offsets.assign(size_t(p + 1), 0);
    out.features.resize(size_t(used) * kPointFeatures);
    if (p > 0) {
      SCATTERCONV_CUDA_CHECK(cudaMemcpy(out.offsets.data(), pil_offsets_.data(),
                                        sizeof(int32_t) * out.offsets.size(), cudaMemcpyDeviceToHost));
      SCATTERCONV_CUDA_CHECK(cudaMemcpy(out.coords.data(), pil_coords_.data(), sizeof(int32_t) * out.coords.size(),
                                        cudaMemcpyDeviceToHost));
      SCATTERCONV_CUDA_CHECK(cudaMemcpy(out.features.data(), pt_features_.data(),
                                        sizeof(float) * out.features.size(), cudaMemcpyDeviceToHost));
    }
  }

 private:
  bool dense() const { return opt_.backbone == BackboneMode::dense; }
  int anchors() const { return L_.cls_channels; }
  // Head output row stride: the channels padded to a multiple of 8 (16-byte half rows), which
  // cuBLAS' tensor-core kernels want; the padding columns have zero weights and are never read.
  int head_ld() const { return (L_.head.out_channels + 7) / 8 * 8; }
  // The split head's cls GEMM: the first A output channels, padded alike (the padding columns
  // are box outputs of anchor 0, computed and never read).
  int cls_ld() const { return (anchors() + 7) / 8 * 8; }

  void release() noexcept {
    if (graph_exec_) cudaGraphExecDestroy(graph_exec_);
    if (graph_points_) cudaGraphExecDestroy(graph_points_);
    graph_exec_ = graph_points_ = nullptr;
    for (auto& ev : ev_) {
      if (ev) cudaEventDestroy(ev);
      ev = nullptr;
    }
    if (ev_mid_) cudaEventDestroy(ev_mid_);
    ev_mid_ = nullptr;
    for (auto& ev : ev_fork_) {
      if (ev) cudaEventDestroy(ev);
      ev = nullptr;
    }
    if (ev_join_) cudaEventDestroy(ev_join_);
    ev_join_ = nullptr;
    side_ctx_.reset();
    if (side_stream_) cudaStreamDestroy(side_stream_);
    side_stream_ = nullptr;
    for (auto& ev : ev_sites_)
      if (ev) cudaEventDestroy(ev);
    ev_sites_.clear();
    if (ev_sites_fork_) cudaEventDestroy(ev_sites_fork_);
    ev_sites_fork_ = nullptr;
    sites_ctx_.reset();
    if (sites_stream_) cudaStreamDestroy(sites_stream_);
    sites_stream_ = nullptr;
    ctx_.reset();  // the cuBLAS handle uses the stream
    if (stream_) cudaStreamDestroy(stream_);
    stream_ = nullptr;
  }

  // What the GPU path can run; before anything is allocated.
  static void check_layers(const NetworkLayers& L_, const PillarConfig& pcfg_) {
    if (L_.blocks.empty() || L_.upsamples.size() != L_.blocks.size())
      throw std::invalid_argument("CudaNetwork: the network has no blocks or not one upsample per block");
    if (L_.box_channels != 7 * L_.cls_channels || L_.dir_channels != 2 * L_.cls_channels ||
        L_.head.out_channels != L_.cls_channels + L_.box_channels + L_.dir_channels)
      throw std::invalid_argument("CudaNetwork: head channels are not A | 7A | 2A");
    if (L_.pfn.in_features != kPointFeatures)
      throw std::invalid_argument("CudaNetwork: the PFN takes " + std::to_string(L_.pfn.in_features) +
                                  " features, the pillarizer gives " + std::to_string(kPointFeatures));
    if (L_.pfn.out_channels > 1024)  // (its weights are in registers, its points in shared memory)
      throw std::invalid_argument("CudaNetwork: pfn_channels " + std::to_string(L_.pfn.out_channels) +
                                  " is too large for the PFN kernel (threads per block)");
    if (L_.upsamples.size() > size_t(scu::detail::kMaxConcatInputs))
      throw std::invalid_argument("CudaNetwork: more upsamples than the CUDA concat takes");
    for (const ConvLayer& u : L_.upsamples) {
      const auto& q = u.params;
      if (q.kernel != q.stride || q.padding[0] != 0 || q.padding[1] != 0 || q.dilation[0] != 1 || q.dilation[1] != 1)
        throw std::invalid_argument("CudaNetwork: upsample " + u.name +
                                    " is not a kernel == stride transposed conv (pad 0, dilation 1)");
    }
    if (pcfg_.nx() != L_.input_width || pcfg_.ny() != L_.input_height)
      throw std::invalid_argument("CudaNetwork: the pillar config's grid is not the network's");
  }

  void upload(const std::vector<float>& v, scu::DeviceBuffer<T>& d) {
    std::vector<T> h(v.size());
    for (size_t i = 0; i < v.size(); ++i) h[i] = scu::detail::Num<T>::from_float(v[i]);
    d.reserve(std::max<size_t>(h.size(), 1));
    if (!h.empty())
      SCATTERCONV_CUDA_CHECK(cudaMemcpy(d.data(), h.data(), sizeof(T) * h.size(), cudaMemcpyHostToDevice));
  }
  void upload_f32(const std::vector<float>& v, scu::DeviceBuffer<float>& d) {
    d.reserve(std::max<size_t>(v.size(), 1));
    if (!v.empty()) SCATTERCONV_CUDA_CHECK(cudaMemcpy(d.data(), v.data(), sizeof(float) * v.size(), cudaMemcpyHostToDevice));
  }

  void upload_weights() {
    upload_f32(L_.pfn.weight, pfn_w_);  // the PFN computes in float in both precisions
    upload_f32(L_.pfn.bias, pfn_b_);
    for (const auto& block : L_.blocks) {
      std::vector<Layer> b;
      for (const ConvLayer& l : block) {
        b.push_back({&l, {}, {}});
        upload(l.weight, b.back().w);
        upload(l.bias, b.back().b);
      }
      blocks_.push_back(std::move(b));
    }
    for (const ConvLayer& u : L_.upsamples) {
      ups_w_.push_back({&u, {}, {}});
      upload(u.weight, ups_w_.back().w);
      upload(u.bias, ups_w_.back().b);
    }
    std::vector<float> hw(size_t(L_.head.in_channels) * head_ld(), 0.0f);  // K x ld, zero padding
    for (int i = 0; i < L_.head.in_channels; ++i)
      std::copy_n(L_.head.weight.data() + size_t(i) * L_.head.out_channels, L_.head.out_channels,
                  hw.data() + size_t(i) * head_ld());
    upload(hw, head_w_);                 // the 1x1 conv's HWIO: K x (A + 7A + 2A), padded
    upload_f32(L_.head.bias, head_b_);  // added in float when the outputs are read
    // The split head (candidates only): its cls GEMM reads head_w_'s first cls_ld columns; the
    // box and dir columns regrouped per anchor ([A][9][K]) for candidate_box_dir_kernel, whose
    // warps read a weight row each (coalesced; head_w_'s columns are ld apart).
    const int K = L_.head.in_channels, O = L_.head.out_channels, A = anchors();
    std::vector<float> bd(size_t(A) * 9 * K);
    for (int an = 0; an < A; ++an)
      for (int j = 0; j < 9; ++j) {
        const int col = j < 7 ? A + 7 * an + j : A + 7 * A + 2 * an + (j - 7);
        for (int i = 0; i < K; ++i) bd[(size_t(an) * 9 + j) * K + i] = L_.head.weight[size_t(i) * O + col];
      }
    upload(bd, box_dir_w_);
  }

  int64_t max_points() const { return int64_t(pcfg_.max_pillars) * pcfg_.max_points_per_pillar; }

  void check_counts(const char* op, int64_t p, int64_t points) const {
    if (p > pcfg_.max_pillars)
      throw std::invalid_argument(std::string(op) + ": " + std::to_string(p) + " pillars, more than max_pillars " +
                                  std::to_string(pcfg_.max_pillars) + " of the config the network was built for");
    if (points > max_points())
      throw std::invalid_argument(std::string(op) + ": " + std::to_string(points) +
                                  " points, more than max_pillars x max_points_per_pillar");
  }

  // Host pillars must be what a Pillarizer writes: the PFN kernel trusts offsets and coords.
  void check_host_pillars(const char* op, const Pillars& h) const {
    const int64_t p = h.num_pillars();
    const auto bad = [&](const std::string& what) { throw std::invalid_argument(std::string(op) + ": pillars: " + what); };
    if (h.coords.size() != size_t(2 * p)) bad("coords has an odd size");
    if (h.offsets.size() != size_t(p) + 1 && !(p == 0 && h.offsets.empty()))
      bad("offsets has " + std::to_string(h.offsets.size()) + " entries for " + std::to_string(p) + " pillars");
    const int64_t points = h.offsets.empty() ? 0 : h.offsets[size_t(p)];
    if ((!h.offsets.empty() && h.offsets[0] != 0) || h.features.size() != size_t(points) * kPointFeatures)
      bad("features has " + std::to_string(h.features.size()) + " floats, offsets say " + std::to_string(points) +
          " points of " + std::to_string(kPointFeatures));
    for (int64_t q = 0; q < p; ++q) {
      const int32_t y = h.coords[size_t(2 * q)], x = h.coords[size_t(2 * q + 1)];
      const int64_t key = int64_t(y) * L_.input_width + x;
      const bool ordered = q == 0 || key > int64_t(h.coords[size_t(2 * q - 2)]) * L_.input_width + h.coords[size_t(2 * q - 1)];
      if (y < 0 || y >= L_.input_height || x < 0 || x >= L_.input_width)
        bad("pillar " + std::to_string(q) + " (" + std::to_string(y) + ", " + std::to_string(x) + ") is outside the grid");
      if (!ordered) bad("pillar " + std::to_string(q) + " is not in raster order after pillar " + std::to_string(q - 1));
      if (h.offsets[size_t(q + 1)] <= h.offsets[size_t(q)]) bad("pillar " + std::to_string(q) + " has no point");
    }
  }

  // Every buffer at its final size: the first graph capture must find nothing to allocate.
  void reserve_buffers() {
    const int64_t cap = pcfg_.max_pillars;
    pil_coords_.reserve(size_t(2 * cap));
    pil_offsets_.reserve(size_t(cap + 1));
    pt_features_.reserve(size_t(max_points()) * kPointFeatures);
    host_points_.reserve(kPointHeader + (1 << 16));
    dev_points_.reserve(kPointHeader + (1 << 16));
    min_logit_dev_.reserve(1);
    min_logit_host_.reserve(1);
    counts_host_.reserve(size_t(kNeeded + n_sites_));
    early_records_.reserve(size_t(kEarlyCandidates));
    counts_host_dev_ = device_view(counts_host_.data());
    early_records_dev_ = device_view(early_records_.data());
    pillar_count_host_.reserve(1);
    frame_counts_.reserve(size_t(kNeeded + n_sites_));
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(frame_counts_.data(), 0, sizeof(int32_t) * size_t(kNeeded + n_sites_), stream_));
    site_seen_.assign(size_t(n_sites_), 0);
    const int C = L_.pfn.out_channels;
    if (dense()) {
      dense_count_.reserve(1);
      dense_pillars_.reserve(1);
      const int64_t cells = int64_t(L_.head_height) * L_.head_width;
      set_value_kernel<<<1, 1, 0, stream_>>>(dense_count_.data(), int32_t(cells));
      SCATTERCONV_CUDA_CHECK_LAUNCH("set_value_kernel");
      dense_in_.shape(1, L_.input_height, L_.input_width, C);
      int64_t biggest = 0;
      int h = L_.input_height, w = L_.input_width;
      for (const auto& block : L_.blocks) {
        for (const ConvLayer& l : block) {
          const auto g = conv_output_grid(h, w, l.params, "CudaNetwork");
          h = g[0];
          w = g[1];
          biggest = std::max(biggest, int64_t(h) * w * l.out_channels);
        }
      }
      dense_a_.data.reserve(size_t(biggest));
      dense_b_.data.reserve(size_t(biggest));
      int concat = 0;
      for (const ConvLayer& u : L_.upsamples) concat += u.out_channels;
      dense_cat_.shape(1, L_.head_height, L_.head_width, concat);
    } else {
      input_.shape(1, L_.input_height, L_.input_width, C, cap);
      input_.num_sites = 0;
    }
    block_index_.resize(L_.blocks.size());
    up_index_.resize(L_.upsamples.size());
    ups_.resize(L_.upsamples.size());
    // One pass with device-side counts over an empty frame sizes everything the operators
    // own: with SiteCount::device and no cap their buffers take the capacities' bounds, which
    // depend on the input capacity (max_pillars) alone and bound every frame's exact sizes. So
    // eager frames and every graph capture (whose speculative capacities are at most these
    // bounds) find all buffers large enough and allocate nothing. The pass records the bounds.
    *pillar_count_host_.data() = 0;
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pillar_count_dev(), pillar_count_host_.data(), sizeof(int32_t),
                                           cudaMemcpyHostToDevice, stream_));
    *min_logit_host_.data() = std::numeric_limits<double>::infinity();
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(min_logit_dev_.data(), min_logit_host_.data(), sizeof(double),
                                           cudaMemcpyHostToDevice, stream_));
    set_site_count(scu::SiteCount::device);
    input_.num_sites = -1;
    capping_ = false;
    forward(nullptr);
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream_));
    site_bound_ = site_cap_ = site_seen_;
    if (opt_.pillarizer == PillarizerMode::in_graph) reserve_points(0);
  }

  bool speculative() const { return opt_.graph && !dense() && opt_.speculative_capacities; }
  // An upsample of stride 1 (kernel 1 x 1: check_layers) keeps every site where it is: its
  // output sites are its block's, in the same order. It runs as a 1x1 submanifold conv on the
  // block's index (the same products; no site pass: a mark kernel and a compaction less a
  // frame), and the concat reads that index.
  bool identity_upsample(size_t b) const {
    const auto& q = L_.upsamples[b].params;
    return q.stride[0] == 1 && q.stride[1] == 1;
  }
  bool overlap() const { return !dense() && opt_.overlap_upsamples; }
  // The concat's site pass then reads the indices only, not the identity upsample's coords,
  // which the main stream writes (a copy) while the sites stream runs ahead.
  bool sites_ahead() const { return !dense() && opt_.sites_ahead && opt_.concat_sites_from_indices; }
  void set_site_count(scu::SiteCount c) {
    ctx_->site_count = c;
    if (side_ctx_) side_ctx_->site_count = c;
    if (sites_ctx_) sites_ctx_->site_count = c;
  }

  // The capacity a count of n sites asks for at capped layer i, at most its bound.
  int64_t capacity_for(int i, int64_t n) const { return std::min(site_bound_[size_t(i)], speculative_capacity(n)); }

  // Called after the synchronisation that ends a frame's network. With speculative capacities:
  // true when one overflowed. That frame's outputs are incomplete: the capacities have grown
  // to what it needed (x1.25, at most the bounds), the graphs are dropped, and the caller runs
  // the frame again (each overflow grows some capacity, so this ends, at the latest at the
  // bounds, which cannot overflow). Otherwise the frame is valid and its counts join the
  // window the capacities follow: after the first frame (run with the bounds) they become
  // what the counts ask for; later they grow as soon as a count asks for more, and shrink only
  // when the largest count of the last kCapacityWindow frames is below half the capacity. A
  // change drops the graphs, captured again at the next frame.
  bool settle_capacities() {
    if (!speculative()) return false;
    const int32_t* c = counts_host_.data();
    std::vector<int64_t>& caps = next_cap_;  // kept across frames: no allocation per frame
    caps.assign(site_cap_.begin(), site_cap_.end());
    if (c[kOverflow]) {
      for (int i = 0; i < n_sites_; ++i) caps[size_t(i)] = std::max(caps[size_t(i)], capacity_for(i, c[kNeeded + i]));
      if (caps == site_cap_) {  // no count asks for more: not possible, but never loop
        if (site_cap_ == site_bound_)
          throw std::logic_error("CudaNetwork: a site capacity overflowed at its bound (a bug: the bounds hold every frame)");
        caps = site_bound_;
      }
      site_cap_ = caps;
      ++capacity_regrows;
      drop_graphs();
      return true;
    }
    int32_t* slot = history_.data() + (history_frames_ % kCapacityWindow) * n_sites_;
    for (int i = 0; i < n_sites_; ++i) slot[i] = c[kNeeded + i];
    ++history_frames_;
    const int64_t filled = std::min(history_frames_, kCapacityWindow);
    for (int i = 0; i < n_sites_; ++i) {
      int64_t most = 0;
      for (int64_t f = 0; f < filled; ++f) most = std::max<int64_t>(most, history_[size_t(f * n_sites_ + i)]);
      const int64_t want = capacity_for(i, most);
      int64_t& cap = caps[size_t(i)];
      if (!speculating_ || want > cap || (history_frames_ >= kCapacityWindow && 2 * most < cap)) cap = want;
    }
    speculating_ = true;
    if (caps != site_cap_) {
      site_cap_ = caps;
      drop_graphs();
    }
    return false;
  }

  // The head a frame needs: the whole 1x1 conv for full outputs, else the split head. A change
  // drops the graphs (captured again with it at the next frame).
  void use_head(bool full) {
    full = full || !opt_.split_head;
    if (full == full_head_) return;
    full_head_ = full;
    drop_graphs();
  }

  void drop_graphs() {
    for (cudaGraphExec_t* g : {&graph_exec_, &graph_points_})
      if (*g) {
        SCATTERCONV_CUDA_CHECK(cudaGraphExecDestroy(*g));
        *g = nullptr;
      }
  }

  // The cap of capped layer i (capturing with speculative capacities), and where its needed
  // count goes. ConvOptions and ConcatOptions share these fields.
  template <class Options>
  void site_options(Options& o, int i) {
    o.needed_sites = frame_counts_.data() + kNeeded + i;
    if (capping_) {
      o.max_output_sites = site_cap_[size_t(i)];
      o.overflow = frame_counts_.data() + kOverflow;
    }
  }

  int32_t* pillar_count_dev() { return dense() ? dense_pillars_.data() : input_.count.data(); }

  void record(int i) { SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_[i], stream_)); }
  // After the stream's synchronisation behind ev_[3]; download_start: when the download began
  // (host clock: it is host work, and a copy and synchronisation only for more than
  // kEarlyCandidates candidates, so no event closes it: one record and synchronisation less).
  void fill_times(CudaFrameTimes& t, std::chrono::steady_clock::time_point download_start) {
    float ms[3];
    for (int i = 0; i < 3; ++i) SCATTERCONV_CUDA_CHECK(cudaEventElapsedTime(&ms[i], ev_[i], ev_[i + 1]));
    t.upload_ms = ms[0];
    t.pillarize_ms = ms[1];
    t.network_ms = ms[2];
    t.download_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - download_start).count();
    // A frame run again after a site capacity overflowed has all its GPU time from ev_[2] on
    // (both runs, and the recapture between them) in network_ms: mid_recorded_ is false then.
    if (mid_recorded_) {  // the in-graph pillarizer ran between ev_[2] and ev_mid_
      // A timing split only: should a driver refuse times of a graph's event node, the
      // network time keeps the pillarizer's and pillarize_ms stays 0.
      if (cudaEventElapsedTime(&ms[0], ev_[2], ev_mid_) == cudaSuccess &&
          cudaEventElapsedTime(&ms[1], ev_mid_, ev_[3]) == cudaSuccess) {
        t.pillarize_ms = ms[0];
        t.network_ms = ms[1];
      } else {
        cudaGetLastError();
      }
    }
  }

  // The candidates' bound to the device, only when it changed (a copy per frame is a node of
  // the stream before the graph; the same threshold frame after frame needs none). The pinned
  // host word always holds what the device has: every write to it is copied (the sizing pass
  // sets both to infinity), and the stream is idle between frames, so no copy reads it here.
  void set_min_logit(double score_threshold) {
    const double bound = min_logit_for(score_threshold);
    if (*min_logit_host_.data() == bound) return;
    *min_logit_host_.data() = bound;
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(min_logit_dev_.data(), min_logit_host_.data(), sizeof(double),
                                           cudaMemcpyHostToDevice, stream_));
  }

  // The network on the staged pillars (p of them, from the host), eagerly or through the graph;
  // leaves the head's and the candidates' counts in counts_host_ once the stream has run.
  void network(int64_t p, double score_threshold) {
    set_min_logit(score_threshold);
    // The pillar count goes to the device from pinned memory (the frame ends with a
    // synchronisation, so the value is not overwritten before the copy has read it).
    *pillar_count_host_.data() = int32_t(p);
    SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(pillar_count_dev(), pillar_count_host_.data(), sizeof(int32_t),
                                           cudaMemcpyHostToDevice, stream_));
    execute(graph_exec_, false, p);
  }

  // Eager: the pillarizer (with_pillarizer) and the network with exact site counts from the
  // first sparse conv on (the input count is on the device only when the GPU pillarized).
  // Graph: captured into exec at the first call with device-side counts, then replayed.
  void execute(cudaGraphExec_t& exec, bool with_pillarizer, int64_t host_pillars) {
    cudaStream_t s = stream_;
    mid_recorded_ = with_pillarizer && !opt_.graph;
    // The results for the host stored last by one kernel (publish), which also clears the
    // overflow flag for the next frame: so that from the pillarizer's first kernel to the end
    // the graph is a chain of kernels (with PDL, launch.cuh, each launched while the one
    // before runs). The pillarizer / network split is timed in eager mode only: in a graph
    // the event node would break that chain, and its times were refused anyway (fill_times).
    const auto body = [&] {
      if (with_pillarizer) {
        pillarize();
        if (!opt_.graph) SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_mid_, s));
      }
      // Block 1's input is the pillars: the in-graph pillarizer's index of them, else (pillars
      // from the host) the library builds one.
      forward(with_pillarizer ? &pillar_index_ : nullptr);
      publish(with_pillarizer);
    };
    if (!opt_.graph) {
      set_site_count(scu::SiteCount::host);
      input_.num_sites = host_pillars;
      capping_ = false;
      body();
      return;
    }
    if (!exec) {
      set_site_count(scu::SiteCount::device);
      input_.num_sites = -1;
      capping_ = speculative();
      cudaGraph_t graph = nullptr;
      SCATTERCONV_CUDA_CHECK(cudaStreamBeginCapture(s, cudaStreamCaptureModeThreadLocal));
      try {
        body();
      } catch (...) {
        cudaStreamEndCapture(s, &graph);
        if (graph) cudaGraphDestroy(graph);
        throw;
      }
      SCATTERCONV_CUDA_CHECK(cudaStreamEndCapture(s, &graph));
      size_t nodes = 0;
      if (cudaGraphGetNodes(graph, nullptr, &nodes) == cudaSuccess) graph_nodes = int64_t(nodes);
      const cudaError_t e = cudaGraphInstantiateWithFlags(&exec, graph, 0);
      cudaGraphDestroy(graph);
      SCATTERCONV_CUDA_CHECK(e);
      ++graph_captures;
    }
    SCATTERCONV_CUDA_CHECK(cudaGraphLaunch(exec, s));
  }

  // Room for n points in the in-graph pillarizer: capacities in powers of two from 2^15; a
  // larger frame regrows them and the points graph is captured again.
  void reserve_points(int64_t n) {
    if (n <= point_capacity_ && point_capacity_ > 0) return;
    int64_t cap = int64_t(1) << 15;
    while (cap < n) cap *= 2;
    if (graph_points_) {
      SCATTERCONV_CUDA_CHECK(cudaGraphExecDestroy(graph_points_));
      graph_points_ = nullptr;
    }
    const size_t c = size_t(cap), cells = size_t(geometry_.nx) * geometry_.ny, pillars = size_t(pcfg_.max_pillars);
    dev_points_.reserve(kPointHeader + c);
    host_points_.reserve(kPointHeader + c);
    for (auto* b : {&cell_of_, &sorted_index_, &iota_, &rank_}) b->reserve(c);
    keys_.reserve(c);
    sorted_keys_.reserve(c);
    first_.reserve(cells);
    // kNoPoint everywhere, once: every frame's numbering leaves it so again (NumberOp).
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(first_.data(), 0x7f, sizeof(int32_t) * cells, stream_));
    admitted_.reserve(cells);
    pillar_index_.shape(1, geometry_.ny, geometry_.nx);
    pcounts_.reserve(pillars + kStatCount);  // the kept counts, then the stats: one memset
    run_start_.reserve(pillars);
    pstats_host_.reserve(kStatCount);
    pstats_host_dev_ = device_view(pstats_host_.data());
    // The scans' states: a tile count each, fixed here (the admission's grows with the points).
    admit_scan_.reserve(cap);
    number_scan_.reserve(int64_t(cells));
    offsets_scan_.reserve(int64_t(pillars));
    iota_kernel<<<blocks_for(cap), kThreads, 0, stream_>>>(iota_.data(), cap);
    SCATTERCONV_CUDA_CHECK_LAUNCH("iota_kernel");
    size_t d = 0;
    SCATTERCONV_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(nullptr, d, keys_.data(), sorted_keys_.data(), iota_.data(),
                                                          sorted_index_.data(), int(cap), 0, key_bits(), stream_));
    pz_tmp_.reserve(std::max(d, size_t(1)));
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream_));
    point_capacity_ = cap;
  }

  int key_bits() const {
    int bits = 1;
    while ((int64_t(1) << bits) <= int64_t(pcfg_.max_pillars)) ++bits;  // keys go up to max_pillars
    return bits;
  }

  // The in-graph pillarizer on dev_point_rows() (dev_point_count() of them): writes the staged pillars, the
  // pillar count (the network's input count) and the stats; no synchronisation.
  void pillarize() {
    cudaStream_t s = stream_;
    const int64_t cap = point_capacity_, cells = int64_t(geometry_.nx) * geometry_.ny;
    const int max_pillars = pcfg_.max_pillars;
    int32_t* const pcount = pcounts_.data();
    int32_t* const stats = pcount + max_pillars;
    size_t tmp = pz_tmp_.capacity();
    const bool pdl = ctx_->programmatic();
    SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(pcount, 0, sizeof(int32_t) * size_t(max_pillars + kStatCount), s));
    scu::detail::launch_kernel(pdl, points_cells_kernel, blocks_for(cap), kThreads, 0, s, "points_cells_kernel",
                               dev_point_rows(), dev_point_count(), cap, geometry_, cell_of_.data(), first_.data(),
                               stats);
    scu::detail::scan_apply(admit_scan_, cap,
                            AdmitOp{cell_of_.data(), first_.data(), max_pillars, admitted_.data(), stats}, s, pdl);
    scu::detail::scan_apply(number_scan_, cells,
                            NumberOp{first_.data(), admitted_.data(), geometry_.nx, pillar_index_.grid.data(),
                                     pil_coords_.data(), pillar_count_dev(), stats},
                            s, pdl);
    scu::detail::launch_kernel(pdl, point_keys_kernel, blocks_for(cap), kThreads, 0, s, "point_keys_kernel",
                               cell_of_.data(), pillar_index_.grid.data(), cap, max_pillars, keys_.data(), stats);
    SCATTERCONV_CUDA_CHECK(cub::DeviceRadixSort::SortPairs(pz_tmp_.data(), tmp, keys_.data(), sorted_keys_.data(),
                                                          iota_.data(), sorted_index_.data(), int(cap), 0, key_bits(),
                                                          s));
    // PillarizerCuda's kernels from here: ranks (keep the first max_points_per_pillar of each
    // pillar in arrival order), offsets, features.
    scu::detail::launch_kernel(pdl, gpu::kernels::ranks_kernel<PillarOfKey>, blocks_for(cap), kThreads, 0, s,
                               "ranks_kernel", reinterpret_cast<const int*>(sorted_keys_.data()), int(cap),
                               PillarOfKey{max_pillars}, pcfg_.max_points_per_pillar, rank_.data(), pcount,
                               run_start_.data());
    scu::detail::scan_apply(offsets_scan_, max_pillars, OffsetsOp{pcount, max_pillars, pil_offsets_.data(), stats}, s,
                            pdl);
    scu::detail::launch_kernel(pdl, gpu::kernels::features, gpu::kernels::features_blocks(max_pillars), 256, 0, s,
                               "features", dev_point_rows(), sorted_index_.data(), run_start_.data(), pcount,
                               pil_offsets_.data(), pil_coords_.data(), max_pillars, geometry_,
                               pcfg_.use_intensity ? pcfg_.intensity_scale : 0.0, pt_features_.data());
  }

  // The PFN kernel over the staged pillars (count: their number, on the device) into out (and
  // out_coords: sparse) or, dense_width > 0, the dense map.
  void pfn(const int32_t* count, T* out, int32_t* out_coords, int dense_width) {
    const int C = L_.pfn.out_channels, nf = L_.pfn.in_features;
    // check_layers refuses both already; nf < 1 would divide by zero in PfnLaunch::make.
    if (nf < 1 || (nf != kPointFeatures && nf > kPfnMaxFeatures))
      throw std::invalid_argument("CudaNetwork: the PFN kernel takes 1 to " + std::to_string(kPfnMaxFeatures) +
                                  " features, not " + std::to_string(nf));
    const PfnLaunch l = PfnLaunch::make(C, nf, pcfg_.max_points_per_pillar);
    const int64_t cap = pcfg_.max_pillars;
    const auto kernel = nf == kPointFeatures ? pfn_kernel<T, kPointFeatures> : pfn_kernel<T, 0>;
    scu::detail::launch_kernel(ctx_->programmatic(), kernel, l.blocks(cap), l.threads(C), l.smem, stream_,
                               "pfn_kernel", pil_coords_.data(), pil_offsets_.data(), pt_features_.data(), count,
                               cap, pfn_w_.data(), pfn_b_.data(), C, nf, l.pillars_per_block, l.stage_rows, out,
                               out_coords, dense_width);
  }

  // sites_ahead: every site pass of the backbone, in forward()'s order of site numbers, on the
  // sites stream, forked from the main stream here (after the PFN, which writes the input's
  // coords), an event after each for its products to wait on. Each pass reads the sites before
  // it: block b's sparse conv those of block b - 1's (first_out_[b - 1]: every conv of a block
  // has them), an upsample its block's, the concat the upsamples' indices. Nothing the main
  // stream writes in this frame is read here.
  void site_passes_ahead(const scu::DeviceSiteIndex* pillar_index) {
    scu::Context& sc = *sites_ctx_;
    SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_sites_fork_, stream_));
    SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(sites_stream_, ev_sites_fork_, 0));
    int site = 0;
    const Tensor* in = &input_;
    for (size_t b = 0; b < blocks_.size(); ++b) {
      const Layer& l = blocks_[b].front();
      if (l.desc->kind != LayerKind::sparse_conv)
        throw std::logic_error("CudaNetwork: sites_ahead needs each block's first conv to be its sparse conv");
      scu::ConvOptions o;
      o.input_index = b > 0 ? &block_index_[b - 1] : pillar_index;
      o.output_index = &block_index_[b];
      site_options(o, site);
      scu::sparse_conv2d_sites(sc, *in, l.desc->out_channels, l.desc->params, first_out_[b], o);
      site_seen_[size_t(site)] = first_out_[b].capacity;
      SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_sites_[size_t(site++)], sites_stream_));
      in = &first_out_[b];
      const Layer& u = ups_w_[b];
      if (identity_upsample(b)) {  // no pass; shaped as its submanifold conv will shape it, for the concat's capacity
        ups_[b].shape(in->batch, in->height, in->width, u.desc->out_channels, in->capacity);
        ups_[b].num_sites = in->num_sites;
        continue;
      }
      scu::ConvOptions ou;
      ou.input_index = &block_index_[b];
      ou.output_index = &up_index_[b];
      site_options(ou, site);
      scu::sparse_conv_transpose2d_sites(sc, *in, u.desc->out_channels, u.desc->params, ups_[b], ou);
      site_seen_[size_t(site)] = ups_[b].capacity;
      SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_sites_[size_t(site++)], sites_stream_));
    }
    std::vector<const Tensor*> cat_in;
    std::vector<const scu::DeviceSiteIndex*> cat_ix;
    for (size_t b = 0; b < ups_.size(); ++b) {
      cat_in.push_back(&ups_[b]);
      cat_ix.push_back(identity_upsample(b) ? &block_index_[b] : &up_index_[b]);
    }
    scu::ConcatOptions co;
    site_options(co, site);
    scu::sparse_concat_sites(sc, cat_in, cat_, head_index_, cat_ix, co);
    site_seen_[size_t(site)] = cat_.capacity;
    SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_sites_[size_t(site)], sites_stream_));
  }

  // Everything from the staged pillars to the candidates: what the graph holds.
  // pillar_index: the site index of input_ (the in-graph pillarizer's), or null for the
  // library to build one.
  void forward(const scu::DeviceSiteIndex* pillar_index) {
    scu::Context& ctx = *ctx_;
    cudaStream_t s = stream_;
    const T* head_in = nullptr;
    int64_t head_rows = 0;
    const int32_t* head_count = nullptr;
    const int32_t* head_coords = nullptr;
    if (dense()) {
      SCATTERCONV_CUDA_CHECK(cudaMemsetAsync(dense_in_.data.data(), 0, sizeof(T) * size_t(dense_in_.size()), s));
      pfn(dense_pillars_.data(), dense_in_.data.data(), nullptr, L_.input_width);
      const scu::DeviceDenseTensor<T>* in = &dense_in_;
      scu::DeviceDenseTensor<T>* bufs[2] = {&dense_a_, &dense_b_};
      int which = 0, offset = 0;
      for (size_t b = 0; b < blocks_.size(); ++b) {
        for (const Layer& l : blocks_[b]) {
          scu::DeviceDenseTensor<T>& out = *bufs[which];
          scu::dense_conv2d_im2col_into(ctx, *in, l.w.data(), l.b.data(), l.desc->out_channels, l.desc->params,
                                        l.desc->relu, out);
          in = &out;
          which ^= 1;
        }
        const Layer& u = ups_w_[b];
        const int st = u.desc->params.stride[0], taps = st * st, cout = u.desc->out_channels;
        const int64_t pixels = in->pixels();
        dense_products_.reserve(size_t(pixels * taps * cout));
        scu::detail::site_products(ctx, in->data.data(), pixels, in->channels, u.w.data(), taps, cout,
                                   dense_products_.data());
        const int64_t out_pixels = int64_t(in->height * st) * (in->width * st);  // the head grid (config.validate)
        dense_upsample_kernel<T><<<blocks_for(out_pixels * cout), kThreads, 0, s>>>(
            dense_products_.data(), in->width, st, cout, u.b.data(), out_pixels, dense_cat_.width,
            dense_cat_.channels, offset, dense_cat_.data.data());
        SCATTERCONV_CUDA_CHECK_LAUNCH("dense_upsample_kernel");
        offset += cout;
      }
      head_in = dense_cat_.data.data();
      head_rows = dense_cat_.pixels();
      head_count = dense_count_.data();
    } else {
      const bool ahead = sites_ahead();
      pfn(input_.count.data(), input_.features.data(), input_.coords.data(), 0);
      if (ahead) site_passes_ahead(pillar_index);  // after the PFN: it writes the input's coords
      const Tensor* in = &input_;
      Tensor* bufs[2] = {&a_, &b_};
      int which = 0, site = 0;
      for (size_t b = 0; b < blocks_.size(); ++b) {
        for (size_t li = 0; li < blocks_[b].size(); ++li) {
          const Layer& l = blocks_[b][li];
          // Overlapped upsamples read a block's output while the next block runs: it has a
          // buffer of its own then, not one of the two the next block's convs take in turn.
          // With sites ahead, the sparse conv's output is the tensor its site pass shaped
          // (first_out_: its coords are the sites stream's, not one of the two buffers the
          // previous block's convs still take in turn).
          const bool last = li + 1 == blocks_[b].size();
          const bool sparse = l.desc->kind == LayerKind::sparse_conv;
          Tensor& out = ahead && sparse ? first_out_[b] : overlap() && last ? block_out_[b] : *bufs[which];
          scu::ConvOptions o;
          o.relu = l.desc->relu;
          if (sparse) {
            o.input_index = b > 0 ? &block_index_[b - 1] : pillar_index;
            o.output_index = &block_index_[b];
            site_options(o, site);
            if (ahead) {
              SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(s, ev_sites_[size_t(site)], 0));
              scu::sparse_conv2d_products(ctx, *in, l.w.data(), l.b.data(), l.desc->out_channels, l.desc->params,
                                          out, o);
            } else {
              scu::sparse_conv2d_into(ctx, *in, l.w.data(), l.b.data(), l.desc->out_channels, l.desc->params, out, o);
              site_seen_[size_t(site)] = out.capacity;
            }
            ++site;
          } else {
            scu::submanifold_conv2d_into(ctx, *in, block_index_[b], l.w.data(), l.b.data(), l.desc->out_channels,
                                         l.desc->params, out, o);
          }
          in = &out;
          which ^= 1;
        }
        const Layer& u = ups_w_[b];
        scu::ConvOptions o;
        o.relu = u.desc->relu;
        scu::Context* up_ctx = &ctx;
        if (overlap()) {  // fork: the upsample on the side stream, after the block (a graph branch)
          SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_fork_[b], s));
          SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(side_stream_, ev_fork_[b], 0));
          up_ctx = side_ctx_.get();
        }
        if (identity_upsample(b)) {
          scu::submanifold_conv2d_into(*up_ctx, *in, block_index_[b], u.w.data(), u.b.data(), u.desc->out_channels,
                                       u.desc->params, ups_[b], o);
        } else {
          o.input_index = &block_index_[b];
          o.output_index = &up_index_[b];
          site_options(o, site);
          if (ahead) {
            SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(up_ctx->stream(), ev_sites_[size_t(site)], 0));
            scu::sparse_conv_transpose2d_products(*up_ctx, *in, u.w.data(), u.b.data(), u.desc->out_channels,
                                                  u.desc->params, ups_[b], o);
          } else {
            scu::sparse_conv_transpose2d_into(*up_ctx, *in, u.w.data(), u.b.data(), u.desc->out_channels,
                                              u.desc->params, ups_[b], o);
            site_seen_[size_t(site)] = ups_[b].capacity;
          }
          ++site;
        }
      }
      if (overlap()) {  // join before the concat
        SCATTERCONV_CUDA_CHECK(cudaEventRecord(ev_join_, side_stream_));
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(s, ev_join_, 0));
      }
      std::vector<const Tensor*> cat_in;
      std::vector<const scu::DeviceSiteIndex*> cat_ix;
      for (size_t b = 0; b < ups_.size(); ++b) {
        cat_in.push_back(&ups_[b]);
        cat_ix.push_back(identity_upsample(b) ? &block_index_[b] : &up_index_[b]);
      }
      if (ahead) {  // the concat's sites are the sites stream's last pass: its wait joins the branch
        SCATTERCONV_CUDA_CHECK(cudaStreamWaitEvent(s, ev_sites_[size_t(site)], 0));
        scu::sparse_concat_features(ctx, cat_in, cat_, head_index_, cat_ix);
      } else {
        scu::ConcatOptions co;
        site_options(co, site);
        scu::sparse_concat_into(ctx, cat_in, cat_, &head_index_, cat_ix, co);
        site_seen_[size_t(site)] = cat_.capacity;
      }
      ++site;
      head_in = cat_.features.data();
      head_rows = cat_.rows();
      head_count = cat_.count.data();
      head_coords = cat_.coords.data();
    }
    // Head: one GEMM over the rows (the concat's sites are the head's), fp32 out: the whole 1x1
    // conv (full_head_), or only its cls columns, the candidates' box and dir coming after.
    const int ld = full_head_ ? head_ld() : cls_ld(), k = L_.head.in_channels;
    head_out_.reserve(size_t(std::max<int64_t>(head_rows, 1) * ld));
    if (head_rows > 0) {
      if (head_rows > INT32_MAX) throw std::invalid_argument("CudaNetwork: head rows exceed int");
      const float alpha = 1.f, beta = 0.f;
      SCATTERCONV_CUBLAS_CHECK(cublasGemmEx(ctx.cublas(), CUBLAS_OP_N, CUBLAS_OP_N, ld, int(head_rows), k, &alpha,
                                            head_w_.data(), scu::detail::Num<T>::cuda_type, head_ld(), head_in,
                                            scu::detail::Num<T>::cuda_type, k, &beta, head_out_.data(), CUDA_R_32F,
                                            ld, CUBLAS_COMPUTE_32F, CUBLAS_GEMM_DEFAULT));
    }
    // Candidates: one scan (flags, positions, records, their count and the head's); split
    // head: their box and dir. The first records and the counts to the host.
    const int a = anchors();
    const int64_t elems = head_rows * a;
    if (elems > INT32_MAX) throw std::invalid_argument("CudaNetwork: head rows x anchors exceed int");
    cand_records_.reserve(size_t(std::max<int64_t>(elems, kEarlyCandidates)));
    // Sized, like every buffer, by the first forward() (reserve_buffers: head_rows is the bound
    // then), so that no capture allocates; the tile count is fixed from then on. Should that
    // ever fail, growing it inside a capture would free the state another graph still uses and
    // then fail to allocate (cudaMalloc and a synchronisation in a capture): refuse it clearly.
    if (cand_scan_.tiles() == 0 || elems > cand_scan_.max_items()) {  // (at least one tile, for elems = 0)
      cudaStreamCaptureStatus capture = cudaStreamCaptureStatusNone;
      SCATTERCONV_CUDA_CHECK(cudaStreamIsCapturing(s, &capture));
      if (capture != cudaStreamCaptureStatusNone)
        throw std::logic_error("CudaNetwork: the candidate scan needs " + std::to_string(elems) +
                               " items but holds " + std::to_string(cand_scan_.max_items()) +
                               ", and it cannot grow inside a graph capture (a bug: reserve_buffers "
                               "sizes it at the bound)");
      cand_scan_.reserve(elems);
    }
    scu::detail::scan_apply(cand_scan_, elems,
                            CandidateOp{head_out_.data(), ld, head_b_.data(), head_count, a, min_logit_dev_.data(),
                                        head_coords, L_.head_width, full_head_, cand_records_.data(),
                                        frame_counts_.data() + kCandidates, frame_counts_.data() + kHeadSites,
                                        head_rows > 0},
                            s, ctx.programmatic());
    if (elems > 0 && !full_head_) {
      // A warp per candidate over a small fixed grid: the count is on the device, and with a
      // trained model it is a handful (a random one makes it large: the grid strides).
      const unsigned grid = unsigned(std::min<int64_t>(64, (elems + kThreads / 32 - 1) / (kThreads / 32)));
      scu::detail::launch_kernel(ctx.programmatic(), candidate_box_dir_kernel<T>, grid, kThreads, 0, s,
                                 "candidate_box_dir_kernel", head_in, k, box_dir_w_.data(), head_b_.data(), a,
                                 frame_counts_.data() + kCandidates, elems, cand_records_.data());
    }
    head_coords_ptr_ = head_coords;
  }

  // The device's address of pinned host memory (publish_kernel stores there), taken once where
  // the buffer is reserved, not per frame.
  static int32_t* device_view(void* host) {
    void* d = nullptr;
    SCATTERCONV_CUDA_CHECK(cudaHostGetDevicePointer(&d, host, 0));
    return static_cast<int32_t*>(d);
  }

  // After forward(): to pinned memory, by publish_kernel, the first records (those past the
  // count are stale or unwritten, copied and never read: download_candidates), the frame's
  // counts (the head's and the candidates' written by the scan's finish, the sites needed),
  // and with_stats the in-graph pillarizer's stats.
  void publish(bool with_stats) {
    static_assert(sizeof(CandidateRecord) % sizeof(int32_t) == 0, "records are copied as int32 words");
    PublishArgs a{};
    a.src[0] = reinterpret_cast<const int32_t*>(cand_records_.data());
    a.dst[0] = early_records_dev_;
    a.words[0] = int(kEarlyCandidates * sizeof(CandidateRecord) / sizeof(int32_t));
    a.src[1] = frame_counts_.data();
    a.dst[1] = counts_host_dev_;
    a.words[1] = int(kNeeded + n_sites_);
    if (with_stats) {
      a.src[2] = pcounts_.data() + pcfg_.max_pillars;
      a.dst[2] = pstats_host_dev_;
      a.words[2] = kStatCount;
    }
    a.clear = frame_counts_.data() + kOverflow;
    scu::detail::launch_kernel(ctx_->programmatic(), publish_kernel, 1, 256, 0, stream_, "publish_kernel", a);
  }

  void download_full(HeadOutput& out) {
    const int64_t m = counts_host_.data()[kHeadSites];
    last_head_sites = m;
    const int ld = head_ld(), a = L_.cls_channels, bx = L_.box_channels, d = L_.dir_channels;
    out.height = L_.head_height;
    out.width = L_.head_width;
    out.sites.resize(size_t(m) * 2);
    out.cls.resize(size_t(m) * a);
    out.box.resize(size_t(m) * bx);
    out.dir.resize(size_t(m) * d);
    host_head_.resize(size_t(m) * ld);
    host_coords_.resize(size_t(m) * 3);
    if (m > 0) {
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(host_head_.data(), head_out_.data(), sizeof(float) * host_head_.size(),
                                             cudaMemcpyDeviceToHost, stream_));
      if (!dense())
        SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(host_coords_.data(), head_coords_ptr_,
                                               sizeof(int32_t) * host_coords_.size(), cudaMemcpyDeviceToHost, stream_));
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream_));
    }
    const float* bias = L_.head.bias.data();
    for (int64_t r = 0; r < m; ++r) {
      if (dense()) {
        out.sites[size_t(2 * r)] = int32_t(r / L_.head_width);
        out.sites[size_t(2 * r + 1)] = int32_t(r % L_.head_width);
      } else {
        out.sites[size_t(2 * r)] = host_coords_[size_t(3 * r + 1)];
        out.sites[size_t(2 * r + 1)] = host_coords_[size_t(3 * r + 2)];
      }
      const float* row = host_head_.data() + r * ld;
      for (int c = 0; c < a; ++c) out.cls[size_t(r * a + c)] = row[c] + bias[c];
      for (int c = 0; c < bx; ++c) out.box[size_t(r * bx + c)] = row[a + c] + bias[a + c];
      for (int c = 0; c < d; ++c) out.dir[size_t(r * d + c)] = row[a + bx + c] + bias[a + bx + c];
    }
  }

  void download_candidates(HeadOutput& out) {
    last_head_sites = counts_host_.data()[kHeadSites];
    const int64_t n = counts_host_.data()[kCandidates];
    last_candidates = n;
    const CandidateRecord* r = early_records_.data();  // forward() copied the first kEarlyCandidates
    if (n > kEarlyCandidates) {
      host_records_.reserve(size_t(n));
      SCATTERCONV_CUDA_CHECK(cudaMemcpyAsync(host_records_.data(), cand_records_.data(), sizeof(CandidateRecord) * n,
                                             cudaMemcpyDeviceToHost, stream_));
      SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream_));
      r = host_records_.data();
    }
    const int a = L_.cls_channels;
    out.height = L_.head_height;
    out.width = L_.head_width;
    out.sites.clear();
    out.cls.clear();
    out.box.clear();
    out.dir.clear();
    int64_t site = -1;
    for (int64_t i = 0; i < n; ++i) {
      if (i == 0 || r[i].y != r[i - 1].y || r[i].x != r[i - 1].x) {  // records come in (site, anchor) order
        ++site;
        out.sites.push_back(r[i].y);
        out.sites.push_back(r[i].x);
        out.cls.resize(out.cls.size() + size_t(a), -std::numeric_limits<float>::infinity());
        out.box.resize(out.box.size() + size_t(7 * a), 0.f);
        out.dir.resize(out.dir.size() + size_t(2 * a), 0.f);
      }
      const int an = r[i].anchor;
      out.cls[size_t(site * a + an)] = r[i].cls;
      std::copy_n(r[i].box, 7, out.box.data() + (site * a + an) * 7);
      std::copy_n(r[i].dir, 2, out.dir.data() + (site * a + an) * 2);
    }
  }

  const NetworkLayers& L_;
  PillarConfig pcfg_;
  CudaNetworkOptions opt_;
  cudaStream_t stream_ = nullptr;
  std::unique_ptr<scu::Context> ctx_;
  cudaEvent_t ev_[4] = {};  // before upload, pillarizer, network; after the network
  cudaEvent_t ev_mid_ = nullptr;  // between the in-graph pillarizer and the network (a graph node)
  // overlap_upsamples: the upsamples' stream and Context, a fork event per block, the join
  cudaStream_t side_stream_ = nullptr;
  std::unique_ptr<scu::Context> side_ctx_;
  cudaEvent_t ev_fork_[scu::detail::kMaxConcatInputs] = {};
  cudaEvent_t ev_join_ = nullptr;
  // sites_ahead: the site passes' stream and Context, the fork, an event after each pass
  cudaStream_t sites_stream_ = nullptr;
  std::unique_ptr<scu::Context> sites_ctx_;
  cudaEvent_t ev_sites_fork_ = nullptr;
  std::vector<cudaEvent_t> ev_sites_;
  bool mid_recorded_ = false;
  cudaGraphExec_t graph_exec_ = nullptr;
  std::unique_ptr<gpu::PillarizerCuda> pillarizer_;  // PillarizerMode::thrust, made at first use
  gpu::DevicePillars dpillars_;
  // the in-graph pillarizer
  gpu::kernels::Geometry geometry_{};
  int64_t point_capacity_ = 0;
  cudaGraphExec_t graph_points_ = nullptr;  // pillarizer + network (detect); graph_exec_: network (run)
  scu::PinnedBuffer<int32_t> pstats_host_;
  scu::DeviceBuffer<int32_t> cell_of_, first_, admitted_, sorted_index_, iota_, rank_, pcounts_,
      run_start_;  // pcounts_: max_pillars kept counts, then the kStatCount stats
  // Each cell's pillar (NumberOp): the site index of the network's input after the in-graph
  // pillarizer, read by block 1's sparse conv (forward's pillar_index).
  scu::DeviceSiteIndex pillar_index_;
  scu::detail::ScanBuffer admit_scan_, number_scan_, offsets_scan_;
  scu::DeviceBuffer<uint32_t> keys_, sorted_keys_;
  scu::DeviceBuffer<unsigned char> pz_tmp_;
  PillarStats last_stats_;
  bool have_pillars_ = false;

  // weights
  scu::DeviceBuffer<float> pfn_w_, pfn_b_, head_b_;
  std::vector<std::vector<Layer>> blocks_;
  std::vector<Layer> ups_w_;
  scu::DeviceBuffer<T> head_w_, box_dir_w_;
  // The head the graphs are (or will be) captured with: the whole 1x1 conv (run() with full
  // outputs) or the split head (cls GEMM, candidates, their box and dir alone).
  bool full_head_ = true;
  // staged input (fixed addresses)
  scu::DeviceBuffer<int32_t> pil_coords_, pil_offsets_;
  scu::DeviceBuffer<float> pt_features_;
  // The frame's points, host (pinned) and device: a header row (x: the point count as int32
  // bits), then the points (x, y, z, intensity).
  static constexpr int64_t kPointHeader = 1;
  scu::PinnedBuffer<float4> host_points_;
  scu::DeviceBuffer<float4> dev_points_;
  float4* dev_point_rows() { return dev_points_.data() + kPointHeader; }
  const int32_t* dev_point_count() { return reinterpret_cast<const int32_t*>(dev_points_.data()); }
  scu::PinnedBuffer<int32_t> pillar_count_host_, counts_host_;
  scu::PinnedBuffer<double> min_logit_host_;  // = *min_logit_dev_ (set_min_logit)
  scu::DeviceBuffer<double> min_logit_dev_;
  // sparse maps (block_out_: each block's output, with overlap_upsamples)
  Tensor input_, a_, b_, cat_;
  std::vector<Tensor> block_out_;
  std::vector<Tensor> first_out_;  // sites_ahead: each block's sparse conv's output
  std::vector<Tensor> ups_;
  std::vector<scu::DeviceSiteIndex> block_index_, up_index_;
  scu::DeviceSiteIndex head_index_;
  // dense maps
  scu::DeviceDenseTensor<T> dense_in_, dense_a_, dense_b_, dense_cat_;
  scu::DeviceBuffer<float> dense_products_;
  scu::DeviceBuffer<int32_t> dense_count_, dense_pillars_;
  // head and candidates
  scu::DeviceBuffer<float> head_out_;
  scu::detail::ScanBuffer cand_scan_;
  // per-frame counts (FrameCount), downloaded together into counts_host_
  scu::DeviceBuffer<int32_t> frame_counts_;
  // site capacities (settle_capacities): per capped layer its bound, the capacity the graphs
  // are captured with, the capacity forward() last gave it; the window of needed counts
  int n_sites_ = 0;
  std::vector<int64_t> site_bound_, site_cap_, site_seen_, next_cap_;
  bool capping_ = false;      // forward() passes site_cap_ (a capture with speculative capacities)
  bool speculating_ = false;  // site_cap_ follows the counts (after the first valid frame)
  std::vector<int32_t> history_;  // kCapacityWindow frames x n_sites_ needed counts, a ring
  int64_t history_frames_ = 0;
  scu::DeviceBuffer<CandidateRecord> cand_records_;
  scu::PinnedBuffer<CandidateRecord> host_records_;  // a frame's records past kEarlyCandidates
  int32_t* counts_host_dev_ = nullptr;    // counts_host_, early_records_ and pstats_host_ as the
  int32_t* early_records_dev_ = nullptr;  // device addresses them (device_view)
  int32_t* pstats_host_dev_ = nullptr;
  scu::PinnedBuffer<CandidateRecord> early_records_;  // the first kEarlyCandidates (a fixed address)
  const int32_t* head_coords_ptr_ = nullptr;
  std::vector<float> host_head_;
  std::vector<int32_t> host_coords_;
};

// ---- the public class -----------------------------------------------------------------------
struct CudaNetwork::Impl {
  CudaNetworkOptions options;
  NetworkLayers layers;  // the network's own copy (the GPU keeps pointers into it)
  std::string device;
  std::unique_ptr<NetworkGpuBase> net;
};

int cuda_device_count(std::string* why) {
  int n = 0;
  const cudaError_t e = cudaGetDeviceCount(&n);
  if (e != cudaSuccess) {
    cudaGetLastError();  // clear the sticky error of a failed driver probe
    if (why) *why = "no usable CUDA device (cudaGetDeviceCount: " + cuda_error_text(e) + ")";
    return 0;
  }
  if (n == 0 && why) *why = "no CUDA device";
  return n;
}

bool cuda_backend_built() { return true; }
int64_t cuda_allocation_count() { return scu::allocation_count(); }

CudaNetwork::CudaNetwork(const NetworkLayers& layers, const PillarConfig& pillars, CudaNetworkOptions options)
    : impl_(std::make_unique<Impl>()) {
  std::string why;
  const int n = cuda_device_count(&why);
  if (n == 0) throw CudaUnavailable("CUDA network: " + why);
  if (options.device < 0 || options.device >= n)
    throw CudaUnavailable("CUDA network: device " + std::to_string(options.device) + " does not exist (" +
                          std::to_string(n) + " device(s))");
  SCATTERCONV_CUDA_CHECK(cudaSetDevice(options.device));
  cudaDeviceProp prop;
  SCATTERCONV_CUDA_CHECK(cudaGetDeviceProperties(&prop, options.device));
  impl_->options = options;
  impl_->layers = layers;
  impl_->device = std::string(prop.name) + " (sm_" + std::to_string(prop.major * 10 + prop.minor) + ")";
  if (options.precision == Precision::fp16)
    impl_->net = std::make_unique<NetworkGpu<__half>>(impl_->layers, pillars, options);
  else
    impl_->net = std::make_unique<NetworkGpu<float>>(impl_->layers, pillars, options);
}

CudaNetwork::~CudaNetwork() = default;
CudaNetwork::CudaNetwork(CudaNetwork&&) noexcept = default;
CudaNetwork& CudaNetwork::operator=(CudaNetwork&&) noexcept = default;

void CudaNetwork::run(const Pillars& pillars, HeadOutput& out, CudaFrameTimes* times) {
  impl_->net->run(pillars, &out, 0.0, nullptr, times);
}
void CudaNetwork::run_candidates(const Pillars& pillars, double score_threshold, HeadOutput& out,
                                 CudaFrameTimes* times) {
  impl_->net->run(pillars, nullptr, score_threshold, &out, times);
}
void CudaNetwork::detect(const DetectorPoint* points, int64_t n, double score_threshold, HeadOutput& out,
                         PillarStats& stats, CudaFrameTimes* times) {
  impl_->net->detect(points, n, score_threshold, out, stats, times);
}
void CudaNetwork::download_pillars(Pillars& out) { impl_->net->download_pillars(out); }
const CudaNetworkOptions& CudaNetwork::options() const { return impl_->options; }
std::string CudaNetwork::device_name() const { return impl_->device; }
int64_t CudaNetwork::graph_captures() const { return impl_->net->graph_captures; }
int64_t CudaNetwork::capacity_regrows() const { return impl_->net->capacity_regrows; }
int64_t CudaNetwork::graph_nodes() const { return impl_->net->graph_nodes; }
std::vector<int64_t> CudaNetwork::site_capacities() const { return impl_->net->site_capacities(); }
int64_t CudaNetwork::last_head_sites() const { return impl_->net->last_head_sites; }
int64_t CudaNetwork::last_candidates() const { return impl_->net->last_candidates; }

}  // namespace scatterconv::drone
