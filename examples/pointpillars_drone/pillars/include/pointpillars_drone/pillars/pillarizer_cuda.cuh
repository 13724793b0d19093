// The pillarizer on the GPU: the same rules and the same output as the CPU Pillarizer
// (pillarizer.hpp, docs/weights.md), bit for bit, on a caller's stream.
//
//   1. per point: its cell or -1; atomicMin of the point index into first[cell];
//   2. occupied cells sorted by first point: the first max_pillars are admitted (admission in
//      first-point order, as on the CPU), the rest dropped with their points;
//   3. points stable-sorted by cell: each point's rank in its pillar in arrival order; the
//      first max_points_per_pillar are kept;
//   4. admitted cells in raster order (a scan over the grid), per-pillar counts and offsets;
//   5. per pillar, the mean of its kept points summed one by one in arrival order in double (one
//      warp a pillar, its lanes loading the points at once: the sum is the CPU's to the bit);
//      per kept point, its nine features.
//
// Sizing the outputs needs the pillar and point counts on the host: run() synchronises the
// stream once, after step 4.
#pragma once

#include <cuda_runtime.h>
#include <thrust/binary_search.h>
#include <thrust/copy.h>
#include <thrust/count.h>
#include <thrust/device_vector.h>
#include <thrust/execution_policy.h>
#include <thrust/fill.h>
#include <thrust/transform.h>
#include <thrust/functional.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/scan.h>
#include <thrust/sequence.h>
#include <thrust/sort.h>

#include <climits>
#include <vector>

#include "pointpillars_drone/pillars/pillarizer.hpp"
#include "scatterconv/cuda/error.cuh"
#include "scatterconv/cuda/launch.cuh"

// (Not "cuda": a namespace of that name next to libcu++'s ::cuda breaks nvcc's generated stubs.)
namespace scatterconv::drone::gpu {

namespace kernels {

struct Geometry {
  double x0, y0, z0, z1, px, py;
  int nx, ny;
};

// Matches the CPU: floor((x - x0) / px) in double, explicit roundings (no contraction).
__device__ inline int point_cell(const float4& p, const Geometry& g) {
  const double fx = floor(__ddiv_rn(__dsub_rn(double(p.x), g.x0), g.px));
  const double fy = floor(__ddiv_rn(__dsub_rn(double(p.y), g.y0), g.py));
  const double z = p.z;
  if (!(fx >= 0 && fx < g.nx && fy >= 0 && fy < g.ny && z >= g.z0 && z < g.z1)) return -1;
  return int(fy) * g.nx + int(fx);
}

__global__ void cells_and_first(const float4* points, int n, Geometry g, int* cell, int* first) {
  const int i = blockIdx.x * blockDim.x + threadIdx.x;
  if (i >= n) return;
  const int c = point_cell(points[i], g);
  cell[i] = c;
  if (c >= 0) atomicMin(&first[c], i);
}

// pillar_of_cell[c] = kAdmitted for the first max_pillars cells by first point, kDropped after.
__global__ void admit(const int* cells_by_first, int occupied, int max_pillars, int* pillar_of_cell) {
  const int k = blockIdx.x * blockDim.x + threadIdx.x;
  if (k < occupied) pillar_of_cell[cells_by_first[k]] = k < max_pillars ? -3 : -2;
}

// Admitted cells, in raster order, get their pillar id.
__global__ void number_pillars(const int* admitted_cells, int pillars, int nx, int* pillar_of_cell,
                               int* coords) {
  const int p = blockIdx.x * blockDim.x + threadIdx.x;
  if (p >= pillars) return;
  const int c = admitted_cells[p];
  pillar_of_cell[c] = p;
  coords[2 * p] = c / nx;
  coords[2 * p + 1] = c % nx;
}

// For the points sorted by (key, arrival): rank within the key's run, count per pillar, and
// where each pillar's run of points starts. The key is a cell (pillar_of(key) =
// pillar_of_cell[key]) or, in the CUDA network's in-graph pillarizer, the pillar itself; a key
// whose pillar is < 0 (dropped, out of range) is counted nowhere.
struct PillarOfCell {
  const int* pillar_of_cell;
  __device__ int operator()(int key) const { return pillar_of_cell[key]; }
};
template <class PillarOf>
__global__ void ranks_kernel(const int* sorted_key, int m, PillarOf pillar_of, int max_points, int* rank,
                             int* count, int* run_start) {
  scatterconv::cuda::detail::enter_dependent_grid();  // the detector's graph launches it with PDL
  const int k = blockIdx.x * blockDim.x + threadIdx.x;
  if (k >= m) return;
  const int c = sorted_key[k];
  // The run of this key starts at the first k' <= k with the same key: walk back at most
  // max_points steps to decide whether this point is kept (later ones need not know exactly).
  int start = k, steps = 0;
  while (start > 0 && sorted_key[start - 1] == c && steps < max_points) {
    --start;
    ++steps;
  }
  const bool head = start == 0 || sorted_key[start - 1] != c;
  const int r = head ? k - start : max_points;  // >= max_points: not kept
  rank[k] = r;
  const int p = pillar_of(c);
  if (p >= 0 && r < max_points) {
    atomicAdd(&count[p], 1);
    if (r == 0) run_start[p] = k;
  }
}

// One warp per pillar (launch pillars x 32 threads: features_blocks): lane j loads point j of
// each 32, all at once (one thread walking a pillar's points was a chain of dependent loads,
// and the fullest pillar set the kernel's time); the sums still add the points one by one in
// arrival order, each lane adding every point it is handed by shuffle, so that every lane holds
// the CPU's double sum to the bit; then each lane writes the features of its points.
constexpr int kFeatureWarpThreads = 32;
__global__ void features(const float4* points, const int* sorted_index, const int* run_start,
                         const int* count, const int* offsets, const int* coords, int pillars, Geometry g,
                         double intensity_scale, float* out) {
  scatterconv::cuda::detail::enter_dependent_grid();  // the detector's graph launches it with PDL
  const int lane = threadIdx.x % kFeatureWarpThreads;
  const int64_t p = (int64_t(blockIdx.x) * blockDim.x + threadIdx.x) / kFeatureWarpThreads;
  if (p >= pillars) return;  // the whole warp
  const int s = run_start[p], n = count[p];
  if (n == 0) return;
  double sx = 0, sy = 0, sz = 0;  // in arrival order, as the CPU sums
  for (int j0 = 0; j0 < n; j0 += kFeatureWarpThreads) {
    float4 q = make_float4(0.f, 0.f, 0.f, 0.f);
    if (j0 + lane < n) q = points[sorted_index[s + j0 + lane]];
    const int m = min(kFeatureWarpThreads, n - j0);
    for (int k = 0; k < m; ++k) {
      sx = __dadd_rn(sx, double(__shfl_sync(0xffffffffu, q.x, k)));
      sy = __dadd_rn(sy, double(__shfl_sync(0xffffffffu, q.y, k)));
      sz = __dadd_rn(sz, double(__shfl_sync(0xffffffffu, q.z, k)));
    }
  }
  const double mx = __ddiv_rn(sx, n), my = __ddiv_rn(sy, n), mz = __ddiv_rn(sz, n);
  const double cx = __dadd_rn(g.x0, __dmul_rn(coords[2 * p + 1] + 0.5, g.px));
  const double cy = __dadd_rn(g.y0, __dmul_rn(coords[2 * p] + 0.5, g.py));
  for (int j = lane; j < n; j += kFeatureWarpThreads) {
    const float4 q = points[sorted_index[s + j]];
    const double x = q.x, y = q.y, z = q.z;
    float* f = out + size_t(offsets[p] + j) * kPointFeatures;
    f[0] = float(x);
    f[1] = float(y);
    f[2] = float(z);
    f[3] = float(__dmul_rn(double(q.w), intensity_scale));
    f[4] = float(__dsub_rn(x, mx));
    f[5] = float(__dsub_rn(y, my));
    f[6] = float(__dsub_rn(z, mz));
    f[7] = float(__dsub_rn(x, cx));
    f[8] = float(__dsub_rn(y, cy));
  }
}
// Blocks of 256 threads for `features` over `pillars` pillars (8 pillars a block).
inline unsigned features_blocks(int64_t pillars) {
  return unsigned((pillars * kFeatureWarpThreads + 255) / 256);
}

struct IsOccupied {
  const int* first;
  __device__ bool operator()(int c) const { return first[c] != INT_MAX; }
};
struct IsAdmitted {
  const int* pillar_of_cell;
  __device__ bool operator()(int c) const { return pillar_of_cell[c] == -3; }
};
struct FirstOf {
  const int* first;
  __device__ int operator()(int c) const { return first[c]; }
};
struct IsDroppedCell {
  const int* pillar_of_cell;
  __device__ bool operator()(int c) const { return pillar_of_cell[c] == -2; }
};
struct InRange {
  __device__ bool operator()(int c) const { return c >= 0; }
};

}  // namespace kernels

template <class V>
auto raw(V& v) -> decltype(thrust::raw_pointer_cast(v.data())) {
  return thrust::raw_pointer_cast(v.data());
}

// Device-side result: the same arrays as Pillars, in device memory.
struct DevicePillars {
  int nx = 0, ny = 0;
  thrust::device_vector<int> coords, offsets;
  thrust::device_vector<float> features;
  PillarStats stats;
  int64_t num_pillars() const { return int64_t(coords.size() / 2); }
};

class PillarizerCuda {
 public:
  explicit PillarizerCuda(PillarConfig config) : cfg_(std::move(config)) {
    cfg_.validate();
    g_ = {cfg_.range[0], cfg_.range[1], cfg_.range[2], cfg_.range[5], cfg_.pillar_size[0], cfg_.pillar_size[1],
          cfg_.nx(), cfg_.ny()};
    first_.resize(size_t(g_.nx) * g_.ny);
    pillar_of_cell_.resize(first_.size());
  }

  // points: n (x, y, z, intensity) in device memory, arrival order.
  void run(const float4* points, int n, DevicePillars& out, cudaStream_t stream = 0) {
    const auto policy = thrust::cuda::par.on(stream);
    const int cells = g_.nx * g_.ny;
    out.nx = g_.nx;
    out.ny = g_.ny;
    out.stats = PillarStats{};
    out.stats.points_in = n;
    cell_.resize(size_t(n));
    thrust::fill(policy, first_.begin(), first_.end(), INT_MAX);
    thrust::fill(policy, pillar_of_cell_.begin(), pillar_of_cell_.end(), -1);
    if (n > 0) {
      kernels::cells_and_first<<<blocks(n), kThreads, 0, stream>>>(points, n, g_, raw(cell_), raw(first_));
      SCATTERCONV_CUDA_CHECK_LAUNCH("cells_and_first");
    }
    // 2. Admission in first-point order.
    occupied_.resize(size_t(cells));
    const int occupied = int(thrust::copy_if(policy, thrust::counting_iterator<int>(0), thrust::counting_iterator<int>(cells),
                                             occupied_.begin(), kernels::IsOccupied{raw(first_)}) -
                             occupied_.begin());
    key_.resize(size_t(occupied));
    thrust::transform(policy, occupied_.begin(), occupied_.begin() + occupied, key_.begin(), kernels::FirstOf{raw(first_)});
    thrust::sort_by_key(policy, key_.begin(), key_.end(), occupied_.begin());
    if (occupied > 0) {
      kernels::admit<<<blocks(occupied), kThreads, 0, stream>>>(raw(occupied_), occupied, cfg_.max_pillars,
                                                                 raw(pillar_of_cell_));
      SCATTERCONV_CUDA_CHECK_LAUNCH("admit");
    }
    // 4 (first half). Admitted cells in raster order.
    admitted_.resize(size_t(std::min(occupied, cfg_.max_pillars)));
    const int pillars = int(thrust::copy_if(policy, thrust::counting_iterator<int>(0), thrust::counting_iterator<int>(cells),
                                            admitted_.begin(), kernels::IsAdmitted{raw(pillar_of_cell_)}) -
                            admitted_.begin());
    out.coords.resize(size_t(2 * pillars));
    if (pillars > 0) {
      kernels::number_pillars<<<blocks(pillars), kThreads, 0, stream>>>(raw(admitted_), pillars, g_.nx,
                                                                         raw(pillar_of_cell_), raw(out.coords));
      SCATTERCONV_CUDA_CHECK_LAUNCH("number_pillars");
    }
    // 3. In-range points stably sorted by cell: arrival order inside each pillar.
    sorted_cell_.resize(size_t(n));
    sorted_index_.resize(size_t(n));
    const int in_range = int(thrust::copy_if(policy, thrust::counting_iterator<int>(0), thrust::counting_iterator<int>(n),
                                             cell_.begin(), sorted_index_.begin(), kernels::InRange{}) -
                             sorted_index_.begin());
    thrust::copy_if(policy, cell_.begin(), cell_.end(), sorted_cell_.begin(), kernels::InRange{});
    thrust::stable_sort_by_key(policy, sorted_cell_.begin(), sorted_cell_.begin() + in_range, sorted_index_.begin());
    rank_.resize(size_t(in_range));
    count_.assign(size_t(pillars), 0);
    run_start_.resize(size_t(pillars));
    if (in_range > 0) {
      kernels::ranks_kernel<<<blocks(in_range), kThreads, 0, stream>>>(
          raw(sorted_cell_), in_range, kernels::PillarOfCell{raw(pillar_of_cell_)}, cfg_.max_points_per_pillar,
          raw(rank_), raw(count_), raw(run_start_));
      SCATTERCONV_CUDA_CHECK_LAUNCH("ranks");
    }
    out.offsets.resize(size_t(pillars) + 1);
    thrust::exclusive_scan(policy, count_.begin(), count_.end(), out.offsets.begin());
    // The one host synchronisation: counts size the feature array and fill the stats.
    const int used = pillars ? int(out.offsets[size_t(pillars) - 1]) + int(count_[size_t(pillars) - 1]) : 0;
    out.offsets[size_t(pillars)] = used;
    const int dropped_pillars = std::max(0, occupied - cfg_.max_pillars);
    const int in_dropped = int(thrust::count_if(policy, sorted_cell_.begin(), sorted_cell_.begin() + in_range,
                                                kernels::IsDroppedCell{raw(pillar_of_cell_)}));
    PillarStats& st = out.stats;
    st.points_out_of_range = n - in_range;
    st.pillars_over_limit = dropped_pillars;
    st.points_in_dropped_pillars = in_dropped;
    st.points_used = used;
    st.points_over_pillar_limit = in_range - in_dropped - used;
    st.pillars = pillars;
    // 5. Features.
    out.features.resize(size_t(used) * kPointFeatures);
    if (pillars > 0) {
      kernels::features<<<kernels::features_blocks(pillars), 256, 0, stream>>>(
          points, raw(sorted_index_), raw(run_start_), raw(count_), raw(out.offsets), raw(out.coords), pillars, g_,
          cfg_.use_intensity ? cfg_.intensity_scale : 0.0, raw(out.features));
      SCATTERCONV_CUDA_CHECK_LAUNCH("features");
    }
    SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream));
  }

  // Host in, host out: uploads the points, runs, downloads into a Pillars.
  void run_host(const DetectorPoint* points, int64_t n, Pillars& out, cudaStream_t stream = 0) {
    std::vector<float4> host(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) host[size_t(i)] = {points[i].x, points[i].y, points[i].z, points[i].intensity};
    upload_.resize(size_t(n));
    thrust::copy(host.begin(), host.end(), upload_.begin());
    DevicePillars d;
    run(raw(upload_), int(n), d, stream);
    out.nx = d.nx;
    out.ny = d.ny;
    out.stats = d.stats;
    out.coords.resize(d.coords.size());
    out.offsets.resize(d.offsets.size());
    out.features.resize(d.features.size());
    thrust::copy(d.coords.begin(), d.coords.end(), out.coords.begin());
    thrust::copy(d.offsets.begin(), d.offsets.end(), out.offsets.begin());
    thrust::copy(d.features.begin(), d.features.end(), out.features.begin());
  }

 private:
  static constexpr int kThreads = 256;
  static int blocks(int n) { return (n + kThreads - 1) / kThreads; }

  PillarConfig cfg_;
  kernels::Geometry g_{};
  thrust::device_vector<int> first_, pillar_of_cell_, cell_, occupied_, key_, admitted_, sorted_cell_,
      sorted_index_, rank_, count_, run_start_;
  thrust::device_vector<float4> upload_;
};

}  // namespace scatterconv::drone::gpu
