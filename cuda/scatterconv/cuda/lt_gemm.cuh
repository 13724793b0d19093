// A GEMM whose epilogue adds the bias, applies ReLU and stores T, in one cuBLASLt call.
//
// gather_gemm's products used to go through an fp32 accumulator in DRAM and an epilogue kernel
// (one more launch and a write and read of rows x Cout floats per layer); cuBLASLt's BIAS and
// RELU_BIAS epilogues do the same arithmetic (fp32 accumulation, + bias, max(0, .), rounded once
// to T) inside the GEMM's own kernel. The algorithm is asked of cuBLASLt's heuristic once per
// shape and operand alignment and kept in the context (the query costs host time on every eager
// call otherwise); where the heuristic offers none, or cublasLtMatmul refuses the one it offered
// (a heuristic's SUCCESS does not guarantee that the algorithm runs), the caller falls back to
// cuBLAS + the epilogue kernel.
// The handle is made with the context (init(), from Context's constructor), never on a first
// fused GEMM that may sit inside a graph capture. A plan is made on the first call of its key:
// descriptor creation and the heuristic are host-only, but, like the buffers, a plan is meant to
// come from an eager call of the same shapes before a capture.
#pragma once

#include <cublasLt.h>
#include <cuda_runtime.h>

#include <cstdint>
#include <map>
#include <memory>
#include <tuple>
#include <type_traits>
#include <utility>
#include <vector>

#include "scatterconv/cuda/error.cuh"

namespace scatterconv::cuda::detail {

// One shape's descriptors and algorithm. Column-major, as cuBLAS: D (m x n, ld m) =
// epilogue(A (m x k, ld m) * B (k x n, ld k)), A, B, D of type `type`, bias of m values of it.
struct LtPlan {
  cublasLtMatmulDesc_t op = nullptr;
  cublasLtMatrixLayout_t a = nullptr, b = nullptr, d = nullptr;
  cublasLtMatmulAlgo_t algo{};
  // The heuristic returned an algorithm and cublasLtMatmul has not refused it (LtGemms::run
  // clears it on a refusal, so that later calls skip the plan).
  bool usable = false;
  size_t workspace = 0;

  LtPlan() = default;
  LtPlan(const LtPlan&) = delete;
  LtPlan& operator=(const LtPlan&) = delete;
  ~LtPlan() {
    if (op) cublasLtMatmulDescDestroy(op);
    if (a) cublasLtMatrixLayoutDestroy(a);
    if (b) cublasLtMatrixLayoutDestroy(b);
    if (d) cublasLtMatrixLayoutDestroy(d);
  }
};

// A matmul preference freed on the way out of a throw. The normal path frees it itself, with
// its status checked; here, as in the destructors of LtPlan and LtGemms, the status of a destroy
// is dropped (a deleter runs during unwinding and cannot throw).
struct LtPreferenceDeleter {
  void operator()(cublasLtMatmulPreference_t p) const { cublasLtMatmulPreferenceDestroy(p); }
};
using LtPreference =
    std::unique_ptr<std::remove_pointer_t<cublasLtMatmulPreference_t>, LtPreferenceDeleter>;

// The cuBLASLt handle of a context and its plans by (m, n, k, type, compute, bias, relu) and
// the alignment of every pointer.
class LtGemms {
 public:
  LtGemms() = default;
  LtGemms(const LtGemms&) = delete;
  LtGemms& operator=(const LtGemms&) = delete;
  ~LtGemms() {
    plans_.clear();
    if (handle_) cublasLtDestroy(handle_);
  }

  // The context's handle; called once, from Context's constructor (cublasLtCreate is not a
  // call to make inside a graph capture).
  void init() {
    if (!handle_) SCATTERCONV_CUBLAS_CHECK(cublasLtCreate(&handle_));
  }

  // The plan of a shape, made on first use (workspace_bytes: what the algorithm may use), for
  // operands as aligned as a, b, d and bias are (the heuristic otherwise assumes 256 bytes for
  // a, b, d and takes a null bias pointer as aligned to anything, and cuBLASLt refuses less
  // aligned pointers at run time). bias: m values of `type`, or null for no bias. The algorithm
  // is the heuristic's first.
  LtPlan& plan(int m, int n, int k, cudaDataType_t type, cublasComputeType_t compute,
               const void* bias, bool relu, size_t workspace_bytes, const void* a, const void* b,
               const void* d) {
    const Key key{m, n, k, int(type), int(compute), bias != nullptr, relu,
                  alignment(a), alignment(b), alignment(d), alignment(bias)};
    auto it = plans_.find(key);
    if (it != plans_.end()) return *it->second;
    // Eager calls with exact site counts bring a new n every frame: a bounded cache (cleared
    // when full; graph mode's fixed capacities stay far below it).
    if (plans_.size() >= kMaxPlans) plans_.clear();
    auto p = std::make_unique<LtPlan>();
    const auto found = heuristic(*p, 1, m, n, k, type, compute, bias, relu, workspace_bytes, a, b, d);
    if (!found.empty()) {
      p->algo = found[0].algo;
      p->workspace = found[0].workspaceSize;
      p->usable = true;
    }
    return *(plans_[key] = std::move(p));
  }

  // Up to `most` algorithms the heuristic offers for a shape, in its order (best first by its
  // own estimate), with p's descriptors made as plan() makes them (p.algo and p.usable are left
  // alone; run() takes p with any of the results' algo copied in). Not cached: for benchmarks
  // that time the offers (bench_conv_cuda's lt/ rows).
  std::vector<cublasLtMatmulHeuristicResult_t> candidates(LtPlan& p, int most, int m, int n, int k,
                                                          cudaDataType_t type,
                                                          cublasComputeType_t compute,
                                                          const void* bias, bool relu,
                                                          size_t workspace_bytes, const void* a,
                                                          const void* b, const void* d) {
    return heuristic(p, most, m, n, k, type, compute, bias, relu, workspace_bytes, a, b, d);
  }

  // D = epilogue(A B) with a usable plan; bias: m values of the plan's type, or null when the
  // plan has none. Enqueued on stream, capturable into a CUDA graph. False where cuBLASLt
  // refuses the plan's algorithm for these operands (NOT_SUPPORTED, e.g. an alignment the
  // heuristic did not foresee): the plan is marked unusable, so later calls skip it, and the
  // caller takes the unfused path for this call (the status comes from cuBLASLt's checks on the
  // host, before it launches anything, so this is safe during a capture too). Any other failure
  // throws cuda::Error.
  bool run(LtPlan& p, const void* a, const void* b, const void* bias, void* d, void* workspace,
           cudaStream_t stream) {
    if (bias)
      SCATTERCONV_CUBLAS_CHECK(
          cublasLtMatmulDescSetAttribute(p.op, CUBLASLT_MATMUL_DESC_BIAS_POINTER, &bias, sizeof(bias)));
    const float alpha = 1.f, beta = 0.f;
    const cublasStatus_t st = cublasLtMatmul(handle_, p.op, &alpha, a, p.a, b, p.b, &beta, d, p.d, d,
                                             p.d, &p.algo, workspace, p.workspace, stream);
    if (st == CUBLAS_STATUS_NOT_SUPPORTED) {
      p.usable = false;
      return false;
    }
    SCATTERCONV_CUBLAS_CHECK(st);
    return true;
  }

 private:
  // p's descriptors for the shape, then the heuristic's offers (at most `most`, those whose
  // state is SUCCESS; none where it has no algorithm for this epilogue / type).
  std::vector<cublasLtMatmulHeuristicResult_t> heuristic(LtPlan& p, int most, int m, int n, int k,
                                                         cudaDataType_t type,
                                                         cublasComputeType_t compute,
                                                         const void* bias, bool relu,
                                                         size_t workspace_bytes, const void* a,
                                                         const void* b, const void* d) {
    const uint32_t align_a = alignment(a), align_b = alignment(b), align_d = alignment(d);
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatmulDescCreate(&p.op, compute, CUDA_R_32F));
    const cublasLtEpilogue_t epi = bias ? (relu ? CUBLASLT_EPILOGUE_RELU_BIAS : CUBLASLT_EPILOGUE_BIAS)
                                        : (relu ? CUBLASLT_EPILOGUE_RELU : CUBLASLT_EPILOGUE_DEFAULT);
    SCATTERCONV_CUBLAS_CHECK(
        cublasLtMatmulDescSetAttribute(p.op, CUBLASLT_MATMUL_DESC_EPILOGUE, &epi, sizeof(epi)));
    // The heuristic reads the bias pointer's value for its alignment (cublasLt.h), so the real one
    // (run() sets each call's own, of the same alignment: the key).
    if (bias)
      SCATTERCONV_CUBLAS_CHECK(
          cublasLtMatmulDescSetAttribute(p.op, CUBLASLT_MATMUL_DESC_BIAS_POINTER, &bias, sizeof(bias)));
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatrixLayoutCreate(&p.a, type, uint64_t(m), uint64_t(k), int64_t(m)));
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatrixLayoutCreate(&p.b, type, uint64_t(k), uint64_t(n), int64_t(k)));
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatrixLayoutCreate(&p.d, type, uint64_t(m), uint64_t(n), int64_t(m)));
    cublasLtMatmulPreference_t created = nullptr;
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatmulPreferenceCreate(&created));
    LtPreference pref(created);
    const uint64_t max_workspace = workspace_bytes;  // the attribute is a uint64_t
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatmulPreferenceSetAttribute(
        pref.get(), CUBLASLT_MATMUL_PREF_MAX_WORKSPACE_BYTES, &max_workspace, sizeof(max_workspace)));
    const std::pair<cublasLtMatmulPreferenceAttributes_t, uint32_t> aligns[] = {
        {CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_A_BYTES, align_a},
        {CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_B_BYTES, align_b},
        {CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_C_BYTES, align_d},
        {CUBLASLT_MATMUL_PREF_MIN_ALIGNMENT_D_BYTES, align_d}};
    for (const auto& [attr, v] : aligns)
      SCATTERCONV_CUBLAS_CHECK(cublasLtMatmulPreferenceSetAttribute(pref.get(), attr, &v, sizeof(v)));
#if defined(CUBLAS_VER_MAJOR) && CUBLAS_VER_MAJOR < 12
    // cuBLASLt 11.x's heuristic filters by an epilogue mask of the preference, whose default lets
    // through algorithms of the default epilogue only; it may not read the descriptor's epilogue
    // (cuBLASLt 12 removed the mask). The epilogue values are bit flags: the mask is the epilogue.
    const uint32_t epilogue_mask = uint32_t(epi);
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatmulPreferenceSetAttribute(
        pref.get(), CUBLASLT_MATMUL_PREF_EPILOGUE_MASK, &epilogue_mask, sizeof(epilogue_mask)));
#endif
    std::vector<cublasLtMatmulHeuristicResult_t> results(size_t(most < 1 ? 1 : most));
    int found = 0;
    const cublasStatus_t st = cublasLtMatmulAlgoGetHeuristic(handle_, p.op, p.a, p.b, p.d, p.d, pref.get(),
                                                             int(results.size()), results.data(), &found);
    SCATTERCONV_CUBLAS_CHECK(cublasLtMatmulPreferenceDestroy(pref.release()));
    // NOT_SUPPORTED (no algorithm for this epilogue / type here) is an answer, not a failure.
    if (st != CUBLAS_STATUS_NOT_SUPPORTED) SCATTERCONV_CUBLAS_CHECK(st);
    std::vector<cublasLtMatmulHeuristicResult_t> ok;
    if (st == CUBLAS_STATUS_SUCCESS)
      for (int i = 0; i < found && i < int(results.size()); ++i)
        if (results[size_t(i)].state == CUBLAS_STATUS_SUCCESS) ok.push_back(results[size_t(i)]);
    return ok;
  }

  // m, n, k, type, compute, bias, relu, then the alignments of a, b, d and bias.
  using Key = std::tuple<int, int, int, int, int, bool, bool, uint32_t, uint32_t, uint32_t, uint32_t>;
  // The largest power of two up to 256 dividing p's address (256 for null).
  static uint32_t alignment(const void* p) {
    const uintptr_t v = reinterpret_cast<uintptr_t>(p);
    uint32_t a = 256;
    while (a > 1 && v % a != 0) a /= 2;
    return a;
  }
  static constexpr size_t kMaxPlans = 256;
  cublasLtHandle_t handle_ = nullptr;
  std::map<Key, std::unique_ptr<LtPlan>> plans_;
};

}  // namespace scatterconv::cuda::detail
