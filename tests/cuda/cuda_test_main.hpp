// The main of the CUDA backend's Catch2 tests (CATCH_CONFIG_RUNNER): without a CUDA device it
// prints why and exits 77, which CTest reports as skipped (SKIP_RETURN_CODE); with one it
// prints the device and runs the session. Any other CUDA error at start-up is a failure: on the
// GPU machine a broken setup must not pass as "skipped".
#pragma once

#include <catch2/catch.hpp>

#include <cuda_runtime.h>

#include <cstdio>

namespace scatterconv::cuda::testing {

inline int run_on_gpu(int argc, char** argv) {
  int devices = 0;
  const cudaError_t e = cudaGetDeviceCount(&devices);
  // No driver installed at all (a machine without a GPU, as CI is) reads as
  // cudaErrorInsufficientDriver with driver version 0; a driver that is there but older than the
  // runtime reads the same with its version, and that is a broken setup, not a missing device.
  int driver = 0;
  const bool no_driver = e == cudaErrorInsufficientDriver &&
                         cudaDriverGetVersion(&driver) == cudaSuccess && driver == 0;
  if (e == cudaErrorNoDevice || no_driver || (e == cudaSuccess && devices == 0)) {
    const char* why = no_driver          ? "no CUDA driver installed"
                      : e != cudaSuccess ? cudaGetErrorString(e)
                                         : "cudaGetDeviceCount returned 0";
    std::printf("SKIPPED: no CUDA device (%s)\n", why);
    return 77;
  }
  if (e != cudaSuccess) {
    std::printf("FAILED: cudaGetDeviceCount: %s (%s)\n", cudaGetErrorName(e),
                cudaGetErrorString(e));
    return 1;
  }
  cudaDeviceProp prop;
  const cudaError_t p = cudaGetDeviceProperties(&prop, 0);
  if (p != cudaSuccess) {
    std::printf("FAILED: cudaGetDeviceProperties: %s (%s)\n", cudaGetErrorName(p),
                cudaGetErrorString(p));
    return 1;
  }
  std::printf("device: %s (sm_%d%d)\n", prop.name, prop.major, prop.minor);
  return Catch::Session().run(argc, argv);
}

}  // namespace scatterconv::cuda::testing
