// The detector network on the GPU (float or half), from the same NetworkLayers as the CPU
// Network (docs/network.md, "The CUDA path"). A plain C++ header: the CUDA code is compiled once
// into pointpillars::network_cuda (src/network_cuda.cu), so callers need no nvcc. In a build
// without CUDA the same class exists and its constructor throws CudaUnavailable.
//
//   Network cpu(file);                                   // loads, checks, folds
//   CudaNetwork gpu(cpu.layers(), cpu.config().pillars, {Precision::fp16});
//   gpu.run(pillars, out);                               // all head outputs (parity, tools)
//   gpu.detect(points, n, 0.3, out, stats);              // points in, candidate sites out
//
// Weights are uploaded once (folded BN, converted to the precision); every buffer is sized
// for the config's max_pillars at construction, so frames allocate nothing on the GPU, and with
// options.graph the whole network (PFN .. head and candidate selection) is captured into a CUDA
// graph and replayed per frame; captured again only when the site capacities it was captured
// with change (options.speculative_capacities) or the in-graph pillarizer needs more room.
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "pointpillars_drone/network/network.hpp"
#include "pointpillars_drone/pillars/pillarizer.hpp"

namespace scatterconv::drone {

// No usable GPU, or a build without the CUDA backend. what() says which.
class CudaUnavailable : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class Precision {
  fp32,  // float storage, fp32 arithmetic (no TF32)
  fp16   // __half storage of weights and maps, fp32 accumulation; head outputs in fp32
};
// "fp32" / "fp16" (also "float" / "half"); throws std::invalid_argument naming the text.
Precision parse_precision(const std::string& text);
const char* precision_name(Precision p);

enum class BackboneMode {
  sparse,  // the detector: scatter convolutions at the active sites only
  dense    // the same weights run densely on the zero-filled pillar map (im2col + cuBLAS):
           // what a dense PointPillars computes (bias and ReLU everywhere), for benchmarks
};

enum class PillarizerMode {
  in_graph,  // detect(): the pillarizer's kernels run in the network's stream (and its CUDA
             // graph) with the counts on the device: no synchronisation, no allocation
  thrust     // detect(): gpu::PillarizerCuda (pillarizer_cuda.cuh; Thrust calls, which
             // synchronise and allocate their scratch), then the network
};

// cuda::Algo, named here so that this header needs no CUDA one.
enum class ConvAlgo { automatic, tiled, gather_gemm, gemm_scatter };

struct CudaNetworkOptions {
  Precision precision = Precision::fp32;
  // true: the network is captured into a CUDA graph at the first frame and replayed (site
  // counts stay on the device, kernels run over capacities; captured again when those change).
  // false: eager launches with exact site counts on the host (one stream synchronisation per
  // sparse conv, upsample and concat).
  bool graph = true;
  BackboneMode backbone = BackboneMode::sparse;
  PillarizerMode pillarizer = PillarizerMode::in_graph;
  // Graph mode, sparse backbone: capture the graph with speculative site capacities (sized
  // from the counts of recent frames, docs/network.md "Site capacities in the graph") instead
  // of the worst-case bounds; a frame that overflows one is run again with grown capacities.
  // false: every capacity at its bound (no rerun ever; kernels and GEMMs over the bounds).
  bool speculative_capacities = true;
  // run_candidates / detect: the split head (the cls GEMM over every head site, box and dir for
  // the candidates alone; docs/network.md). false: the whole 1x1 conv as run() does (the
  // reference the split is measured against; the same candidates within float rounding).
  bool split_head = true;
  // Sparse backbone: each block's upsample on a second stream (its own Context: cuBLAS handle
  // and workspace), concurrent with the next blocks, joined before the concat (in the graph: a
  // branch). The same kernels on the same data: the same outputs. Measured against false in
  // docs/network.md; off by default until it is.
  bool overlap_upsamples = false;
  // The library's path for every conv of the sparse backbone and head (cuda::Context::algo):
  // automatic picks per layer (docs/cuda.md); the others force one, to measure a choice.
  ConvAlgo conv_algo = ConvAlgo::automatic;
  // The library's and the detector's own kernels launched with programmatic dependent launch
  // (cuda::Context::programmatic_launch, scatterconv/cuda/launch.cuh): each launched while
  // the kernel before it runs. Takes effect on sm_90+ with CUDA 12.3+; the same kernels in the
  // same order either way, so the same outputs. Off by default: measured on an H100
  // (docs/network.md, run 6) the fp16 frame took 0.546 ms with it against 0.518 ms without
  // (fp32: 1.091 against 1.108 ms, 1.5% faster with it).
  bool programmatic_launch = false;
  // Sparse backbone: the concat's output sites found by one kernel reading the upsamples' site
  // indices (cuda::Context::concat_sites_from_indices, the library's default); false: a mark
  // kernel per upsample, then the scan (three launches more a frame). The same sites either
  // way, so the same outputs.
  bool concat_sites_from_indices = true;
  // Sparse backbone: every site pass (each block's sparse conv, each upsample of stride > 1,
  // the concat) on a stream of its own (its own Context), forked before the PFN, while the
  // products run on the main stream, each waiting only for its own layer's sites (in the
  // graph: a branch; the library's *_sites / *_products halves, docs/cuda.md). A site pass
  // needs the sites before it, not the features, so the passes leave the chain of convs. The
  // same kernels on the same data: the same outputs. Takes effect with
  // concat_sites_from_indices (the concat's pass then reads indices only). Measured on an H200
  // (docs/network.md, run 11): fp16 network 0.381 -> 0.365 ms, fp32 0.956 -> 0.951; false runs
  // every pass in the chain of kernels (benchmark mode "sparse graph, site passes in line").
  bool sites_ahead = true;
  int device = 0;  // CUDA device ordinal
};

// Device time of the last frame's stages, in milliseconds (CUDA events).
struct CudaFrameTimes {
  double upload_ms = 0;     // points or pillars host -> device (and the staging copies)
  double pillarize_ms = 0;  // the GPU pillarizer (detect() only; eager mode: in a graph, the
                            // in-graph pillarizer's time is part of network_ms)
  double network_ms = 0;    // PFN, backbone, upsamples, concat, head, candidate selection
  double download_ms = 0;   // head outputs or candidates device -> host and unpacked (host clock)
};

class CudaNetwork {
 public:
  // Throws CudaUnavailable without a device (or CUDA backend), std::invalid_argument for a
  // layer description the GPU path cannot run (e.g. a dense upsample with kernel != stride).
  CudaNetwork(const NetworkLayers& layers, const PillarConfig& pillars, CudaNetworkOptions options = {});
  ~CudaNetwork();
  CudaNetwork(CudaNetwork&&) noexcept;
  CudaNetwork& operator=(CudaNetwork&&) noexcept;

  // Host pillars (a Pillarizer of this config) -> every head output at every head site, as
  // Network::run gives them. Sparse: the concat's sites; dense: every cell of the head grid.
  void run(const Pillars& pillars, HeadOutput& out, CudaFrameTimes* times = nullptr);

  // Candidate view of the head outputs: only the sites where some anchor's score
  // sigmoid(cls) can reach score_threshold (selected on the GPU with a margin below the
  // threshold, so no candidate is lost), and at those sites only the candidate anchors' cls,
  // box and dir (the other anchors' cls are -inf, their box and dir 0). postprocess() on it
  // gives exactly what it gives on the full outputs. score_threshold <= 0 keeps everything.
  void run_candidates(const Pillars& pillars, double score_threshold, HeadOutput& out,
                      CudaFrameTimes* times = nullptr);

  // The whole frame on the GPU: points (arrival order) -> the GPU pillarizer (the CPU
  // Pillarizer's rules and bits, docs/weights.md) -> the network -> the candidate view as
  // run_candidates. stats: the pillarizer's counts (nothing lost silently).
  void detect(const DetectorPoint* points, int64_t n, double score_threshold, HeadOutput& out,
              PillarStats& stats, CudaFrameTimes* times = nullptr);

  // The pillars the last detect() made on the GPU (coords, offsets, features; stats), copied
  // back: for tests and tools, not needed for detection.
  void download_pillars(Pillars& out);

  const CudaNetworkOptions& options() const;
  std::string device_name() const;  // e.g. "NVIDIA H100 80GB HBM3 (sm_90)"
  int64_t graph_captures() const;   // how often a graph was captured (all causes)
  // Nodes of the graph captured last (kernels, copies, memsets, event records); 0 before the
  // first capture and in eager mode. Each node costs a launch gap on replay: what the graph's
  // time is made of when the kernels are short.
  int64_t graph_nodes() const;
  // Frames run a second time because a speculative site capacity overflowed (each grew the
  // capacities and recaptured the graph first). 0 in eager mode.
  int64_t capacity_regrows() const;
  // The output capacities the graph is (or will next be) captured with, in forward order: per
  // block its sparse convs, then its upsample unless its stride is 1 (it keeps the block's
  // sites); last the concat. Before the first frame, and
  // without speculative capacities, these are the bounds.
  std::vector<int64_t> site_capacities() const;
  int64_t last_head_sites() const;  // head sites of the last frame
  int64_t last_candidates() const;  // (site, anchor) candidates of the last run_candidates / detect

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Number of CUDA devices; 0 (and *why set) when there is none, no driver, or no CUDA backend.
int cuda_device_count(std::string* why = nullptr);
// Whether this build has the CUDA backend at all.
bool cuda_backend_built();
// scatterconv::cuda::allocation_count(): cudaMalloc / cudaMallocHost calls of the backend's
// buffers so far (0 without CUDA); tests check that steady-state frames do not move it.
int64_t cuda_allocation_count();

}  // namespace scatterconv::drone
