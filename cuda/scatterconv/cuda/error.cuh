// Error reporting of the CUDA backend: every CUDA runtime and cuBLAS status is checked, and a
// failure raises scatterconv::cuda::Error naming the call, the file and the line. Bad input
// raises std::invalid_argument with the same messages as the CPU backend.
#pragma once

#include <cublas_v2.h>
#include <cuda_runtime.h>

#include <stdexcept>
#include <string>

namespace scatterconv::cuda {

class Error : public std::runtime_error {
 public:
  Error(const std::string& what, std::string call, std::string file, int line)
      : std::runtime_error(what), call_(std::move(call)), file_(std::move(file)), line_(line) {}
  const std::string& call() const { return call_; }
  const std::string& file() const { return file_; }
  int line() const { return line_; }

 private:
  std::string call_, file_;
  int line_;
};

namespace detail {

// cublasGetStatusString is newer than CUDA 11.4, so the names are spelt out here.
inline const char* cublas_status_name(cublasStatus_t s) {
  switch (s) {
    case CUBLAS_STATUS_SUCCESS: return "CUBLAS_STATUS_SUCCESS";
    case CUBLAS_STATUS_NOT_INITIALIZED: return "CUBLAS_STATUS_NOT_INITIALIZED";
    case CUBLAS_STATUS_ALLOC_FAILED: return "CUBLAS_STATUS_ALLOC_FAILED";
    case CUBLAS_STATUS_INVALID_VALUE: return "CUBLAS_STATUS_INVALID_VALUE";
    case CUBLAS_STATUS_ARCH_MISMATCH: return "CUBLAS_STATUS_ARCH_MISMATCH";
    case CUBLAS_STATUS_MAPPING_ERROR: return "CUBLAS_STATUS_MAPPING_ERROR";
    case CUBLAS_STATUS_EXECUTION_FAILED: return "CUBLAS_STATUS_EXECUTION_FAILED";
    case CUBLAS_STATUS_INTERNAL_ERROR: return "CUBLAS_STATUS_INTERNAL_ERROR";
    case CUBLAS_STATUS_NOT_SUPPORTED: return "CUBLAS_STATUS_NOT_SUPPORTED";
    case CUBLAS_STATUS_LICENSE_ERROR: return "CUBLAS_STATUS_LICENSE_ERROR";
    default: return "unknown cuBLAS status";
  }
}

[[noreturn]] inline void throw_cuda(cudaError_t e, const char* call, const char* file, int line) {
  throw Error(std::string("scatterconv::cuda: ") + call + " failed with " + cudaGetErrorName(e) +
                  " (" + cudaGetErrorString(e) + ") at " + file + ":" + std::to_string(line),
              call, file, line);
}

[[noreturn]] inline void throw_cublas(cublasStatus_t s, const char* call, const char* file,
                                      int line) {
  throw Error(std::string("scatterconv::cuda: ") + call + " failed with " +
                  cublas_status_name(s) + " at " + file + ":" + std::to_string(line),
              call, file, line);
}

inline void check_cuda(cudaError_t e, const char* call, const char* file, int line) {
  if (e != cudaSuccess) throw_cuda(e, call, file, line);
}

inline void check_cublas(cublasStatus_t s, const char* call, const char* file, int line) {
  if (s != CUBLAS_STATUS_SUCCESS) throw_cublas(s, call, file, line);
}

}  // namespace detail
}  // namespace scatterconv::cuda

#define SCATTERCONV_CUDA_CHECK(expr) \
  ::scatterconv::cuda::detail::check_cuda((expr), #expr, __FILE__, __LINE__)
#define SCATTERCONV_CUBLAS_CHECK(expr) \
  ::scatterconv::cuda::detail::check_cublas((expr), #expr, __FILE__, __LINE__)
// After a kernel launch: a bad configuration shows up here, not at the next call.
#define SCATTERCONV_CUDA_CHECK_LAUNCH(name) \
  ::scatterconv::cuda::detail::check_cuda(cudaGetLastError(), "launch of " name, __FILE__, __LINE__)
