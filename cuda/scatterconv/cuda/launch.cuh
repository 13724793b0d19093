// Kernel launches with programmatic dependent launch (PDL, Hopper and later).
//
// A frame of the detector is ~70 small kernels in a row, each a few microseconds: the time
// between one kernel's end and the next one's start (the launch, the grid's blocks reaching
// the multiprocessors) is a large share of it. With PDL a kernel may be launched while its
// predecessor in the stream still runs: its blocks are resident and waiting when the
// predecessor finishes.
//
// The contract, for every kernel launched through launch_kernel with programmatic = true:
// its first statement is enter_dependent_grid(). That waits (griddepcontrol.wait) until every
// grid it depends on has completed and its memory is visible, before the kernel reads or
// writes anything, and then lets the next grid in the stream be launched early
// (griddepcontrol.launch_dependents). The next grid is launched only once every block of this
// one has passed that point, so its waiting blocks never take room this grid's blocks need;
// and since every kernel waits first, each waits, through its predecessor, for all earlier
// work. A kernel whose predecessor does not ask for the overlap (a cuBLAS GEMM, a memset, a
// copy) simply starts after it, as without PDL. Below sm_90 both instructions compile to
// nothing, and launch_kernel launches as <<<>>> does.
#pragma once

#include <cuda_runtime.h>

#include <string>
#include <utility>

#include "scatterconv/cuda/error.cuh"

namespace scatterconv::cuda::detail {

__device__ __forceinline__ void enter_dependent_grid() {
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
  asm volatile("griddepcontrol.wait;\n" ::: "memory");
  asm volatile("griddepcontrol.launch_dependents;\n" ::: "memory");
#endif
}

// Whether this build and this process can launch with PDL on a device of compute capability
// cc: sm_90+, and a runtime and driver of CUDA 12.3 or later (where stream capture turns the
// launch attribute into a programmatic edge of the graph).
inline bool programmatic_launch_supported(int cc) {
#if CUDART_VERSION >= 12030
  if (cc < 90) return false;
  int driver = 0, runtime = 0;
  if (cudaDriverGetVersion(&driver) != cudaSuccess || cudaRuntimeGetVersion(&runtime) != cudaSuccess) {
    (void)cudaGetLastError();
    return false;
  }
  return driver >= 12030 && runtime >= 12030;
#else
  (void)cc;
  return false;
#endif
}

inline void check_launch(cudaError_t e, const char* what) {
  if (e != cudaSuccess) {
    const std::string call = std::string("launch of ") + what;
    throw_cuda(e, call.c_str(), __FILE__, __LINE__);
  }
}

// kernel<<<grid, block, smem, s>>>(args...), with the PDL launch attribute when programmatic
// and s is a stream of its own (the kernel must begin with enter_dependent_grid(): see the top). `what` names the
// kernel in a launch error.
template <class... Params, class... Args>
void launch_kernel(bool programmatic, void (*kernel)(Params...), dim3 grid, dim3 block,
                   size_t smem, cudaStream_t s, const char* what, Args&&... args) {
#if CUDART_VERSION >= 12030
  // Not on the legacy default stream, whose implicit synchronisation with the other streams
  // the attribute is not meant to loosen: plain launches there.
  if (programmatic && s != nullptr && s != cudaStreamLegacy) {
    cudaLaunchConfig_t cfg = {};
    cfg.gridDim = grid;
    cfg.blockDim = block;
    cfg.dynamicSmemBytes = smem;
    cfg.stream = s;
    cudaLaunchAttribute attr[1];
    attr[0].id = cudaLaunchAttributeProgrammaticStreamSerialization;
    attr[0].val.programmaticStreamSerializationAllowed = 1;
    cfg.attrs = attr;
    cfg.numAttrs = 1;
    check_launch(cudaLaunchKernelEx(&cfg, kernel, Params(std::forward<Args>(args))...), what);
    return;
  }
#else
  (void)programmatic;
#endif
  kernel<<<grid, block, smem, s>>>(Params(std::forward<Args>(args))...);
  check_launch(cudaGetLastError(), what);
}

}  // namespace scatterconv::cuda::detail
