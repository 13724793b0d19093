// cuda::Context: the stream, the cuBLAS and cuBLASLt handles and the reusable workspace of the
// operators.
//
// Every operator enqueues its work on ctx.stream() and draws its scratch memory from the
// context. Buffers only grow, so once a first call has sized them (and made the cuBLASLt plans
// of its shapes), later calls with the same or smaller capacities allocate nothing and can be
// captured into a CUDA graph (with site_count = SiteCount::device, see docs/cuda.md).
#pragma once

#include <cublas_v2.h>
#include <cuda_runtime.h>

#include <cstdint>
#include <map>
#include <memory>
#include <vector>

#include "scatterconv/cuda/buffer.cuh"
#include "scatterconv/cuda/error.cuh"
#include "scatterconv/cuda/launch.cuh"
#include "scatterconv/cuda/lt_gemm.cuh"
#include "scatterconv/cuda/scan.cuh"

namespace scatterconv::cuda {

// How the operators compute the products.
enum class Algo {
  automatic,     // per layer by size (choose_path in ops.cuh): one_to_one, tiled, gather_gemm or
                 // gemm_scatter
  gemm_scatter,  // the paper's path: cuBLAS GEMM of all taps, atomicAdd scatter, epilogue
  tiled,         // one kernel: output tiles gather their inputs through the site index into
                 // shared memory, products stay in registers, epilogue fused (no atomics)
  gather_gemm    // gather each output's tap inputs into one matrix, one cuBLAS GEMM, epilogue
};

// Where the number of output sites of a sparse or transposed convolution is known.
enum class SiteCount {
  host,   // copied back after the site pass (one stream synchronisation per such call); the
          // output's num_sites is exact
  device  // stays in device memory; the output's num_sites is -1 and kernels are launched over
          // its capacity (an upper bound). No host synchronisation: graph-capturable.
};

// The site grid of a tensor: B x H x W int32 holding each active site's row, or -1.
struct DeviceSiteIndex {
  int batch = 0, height = 0, width = 0;
  int64_t num_sites = -1;  // -1 when only the device knows it
  DeviceBuffer<int32_t> grid;

  int64_t cells() const { return int64_t(batch) * height * width; }
  void shape(int b, int h, int w) {
    batch = b;
    height = h;
    width = w;
    grid.reserve(size_t(cells()));
  }
};

namespace detail {
struct Workspace {
  DeviceBuffer<int32_t> mask;           // the 0/1 site mask of a grid (marked site passes)
  bool mask_clean = false;              // mask known to be all zero (sites.cuh, begin_marks)
  // The site passes' scan states, one per tile count (sites.cuh, site_scan_state)
  std::map<int, ScanBuffer> site_scan_states;
  DeviceBuffer<unsigned char> scan_tmp; // CUB's scan scratch
  DeviceBuffer<float> products;         // gemm_scatter: N x (taps x Cout) products
  DeviceBuffer<float> accum;            // gemm_scatter: fp32 accumulator of the scatter;
                                        // gather_gemm: fp32 GEMM output before the epilogue
  DeviceBuffer<unsigned char> gathered; // gather_gemm: out rows x (taps x Cin) inputs
  DeviceBuffer<unsigned char> dense;    // dense im2col: column buffer and fp32 output tile
  DeviceBuffer<unsigned char> cublas;   // cuBLAS workspace (graph capture needs a fixed one)
  DeviceSiteIndex in_index, out_index;  // indices built for callers that pass none
  std::vector<std::unique_ptr<DeviceSiteIndex>> extra_index;  // sparse_concat inputs
  PinnedBuffer<int32_t> host_count;     // SiteCount::host: the count copied back
  DeviceBuffer<int32_t> site_total;     // SiteCount::host: a site pass's count before the capacity
  LtGemms lt;                           // gather_gemm's fused GEMMs: cuBLASLt handle and plans
  // Host-side counts of launches enqueued on paths the host may decline silently (the results
  // are right either way), so that tests can tell that the path they ask for ran: tiled __half
  // kernels with two tap groups, gather_gemm GEMMs with cuBLASLt's fused epilogue. A captured
  // launch counts once, when captured.
  uint64_t tiled_two_group_launches = 0;
  uint64_t fused_gemm_calls = 0;
};
}  // namespace detail

class Context {
 public:
  explicit Context(cudaStream_t stream = nullptr) : stream_(stream) {
    int device = 0;
    SCATTERCONV_CUDA_CHECK(cudaGetDevice(&device));
    cudaDeviceProp prop;
    SCATTERCONV_CUDA_CHECK(cudaGetDeviceProperties(&prop, device));
    sm_count_ = prop.multiProcessorCount;
    cc_major_ = prop.major;
    cc_minor_ = prop.minor;
    programmatic_supported_ = detail::programmatic_launch_supported(compute_capability());
    SCATTERCONV_CUBLAS_CHECK(cublasCreate(&cublas_));
    SCATTERCONV_CUBLAS_CHECK(cublasSetStream(cublas_, stream_));
#if defined(CUBLAS_VER_MAJOR) && CUBLAS_VER_MAJOR >= 12
    // A fixed workspace keeps cuBLAS from allocating inside a graph capture (32 MiB is what
    // cuBLAS asks for on Hopper). cublasSetWorkspace is not in CUDA 11.4's cuBLAS headers.
    ws.cublas.reserve(size_t(32) << 20);
    SCATTERCONV_CUBLAS_CHECK(cublasSetWorkspace(cublas_, ws.cublas.data(), ws.cublas.capacity()));
#endif
    // cuBLASLt's handle now, not on the first fused GEMM, which may come inside a graph capture
    // (cublasLtCreate is no call to capture).
    ws.lt.init();
    ws.host_count.reserve(1);
    ws.site_total.reserve(1);
  }
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  ~Context() {
    if (cublas_) cublasDestroy(cublas_);
  }

  cudaStream_t stream() const { return stream_; }
  void set_stream(cudaStream_t s) {
    stream_ = s;
    SCATTERCONV_CUBLAS_CHECK(cublasSetStream(cublas_, s));
#if defined(CUBLAS_VER_MAJOR) && CUBLAS_VER_MAJOR >= 12
    // cublasSetStream resets the workspace to cuBLAS's own pool, which allocates (in a capture
    // too): the fixed one again.
    SCATTERCONV_CUBLAS_CHECK(cublasSetWorkspace(cublas_, ws.cublas.data(), ws.cublas.capacity()));
#endif
  }
  void synchronize() const { SCATTERCONV_CUDA_CHECK(cudaStreamSynchronize(stream_)); }
  cublasHandle_t cublas() const { return cublas_; }
  int sm_count() const { return sm_count_; }
  int compute_capability() const { return cc_major_ * 10 + cc_minor_; }

  // Options read by every operator.
  Algo algo = Algo::automatic;
  SiteCount site_count = SiteCount::host;
  bool allow_tf32 = false;       // float GEMMs of gemm_scatter, gather_gemm and the dense baseline on TF32
  bool validate_inputs = false;  // copy each device input's coords to the host and check them
  bool tiled_pipeline = true;    // tiled: pipelined loads (false: the single-stage kernel)
  // tiled __half: input channels per step, 32 or 64 (0: 64 from 64 input channels on; 64 falls
  // back to 32 where its shared memory with a large kernel's prologue would pass 48 KiB)
  int tiled_k_chunk = 0;
  // tiled __half, pipelined: shared stages, 2 (loads one step ahead) or 3 (two steps ahead);
  // 0: 3 where they fit 48 KiB with the prologue, else 2
  int tiled_stages = 0;
  // gather_gemm: bias, ReLU and the cast in cuBLASLt's GEMM epilogue (false, or where cuBLASLt
  // has no algorithm or refuses it at run time, or the bias is not 16-byte aligned: a cuBLAS
  // GEMM into fp32 and an epilogue kernel)
  bool fused_gemm_epilogue = true;
  // tiled __half: warp tiles per block that split its (tap, k-chunk) steps, 1 or 2 (tap groups,
  // tiled.cuh). Two only with the pipelined kernel (tiled_pipeline), 16-byte loads (cin and cout
  // multiples of 8, input and weights 16-byte aligned) and the short tile (the grid of 64-row
  // blocks has fewer than 2 per multiprocessor), and where two groups' stages fit 48 KiB with
  // the prologue: elsewhere a 2 is ignored (one group). 0: 2 where those hold, the grid of
  // 32-row blocks has fewer than 2 per multiprocessor and the layer has at least 4 steps
  // (taps x ceil(cin / 32)), else 1. The grid, so the choice, follows the rows launched over:
  // an eager call over the exact count and a graph over the capacity can differ in it (and in
  // the last bits of fp16 results: the fp32 sum order of the two groups).
  int tiled_tap_groups = 0;
  // The operators' own kernels launched with programmatic dependent launch (launch.cuh): each
  // launched while its predecessor still runs, waiting on the device for its inputs. Takes
  // effect where programmatic_launch_supported() (sm_90+, CUDA 12.3+); false: plain launches.
  // Results are the same either way (same kernels, same order of every sum). Off by default:
  // measured on an H100 (docs/cuda.md, run 8), the capped fp16 backbone took 680 us with it
  // against 654 us without, fp32 1,719 against 1,717.
  bool programmatic_launch = false;
  // sparse_concat with every input's site index given: its output sites found by one kernel
  // that reads those indices at each cell (sites.cuh, UnionCells). false, or an index
  // missing: a mark kernel per input scatters into a mask, then the scan reads it. The same
  // sites in the same order either way.
  bool concat_sites_from_indices = true;
  bool programmatic() const { return programmatic_launch && programmatic_supported_; }
  bool programmatic_launch_supported() const { return programmatic_supported_; }

  detail::Workspace ws;  // scratch memory; public for the library's own headers

 private:
  cudaStream_t stream_ = nullptr;
  cublasHandle_t cublas_ = nullptr;
  int sm_count_ = 0, cc_major_ = 0, cc_minor_ = 0;
  bool programmatic_supported_ = false;
};

}  // namespace scatterconv::cuda
