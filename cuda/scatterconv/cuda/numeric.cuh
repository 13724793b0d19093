// float / __half: conversions and the cuBLAS data types.
#pragma once

#include <cublas_v2.h>
#include <cuda_fp16.h>
#include <library_types.h>

namespace scatterconv::cuda::detail {

template <class T>
struct Num;
template <>
struct Num<float> {
  static constexpr cudaDataType_t cuda_type = CUDA_R_32F;
  __host__ __device__ static float to_float(float v) { return v; }
  __host__ __device__ static float from_float(float v) { return v; }
};
template <>
struct Num<__half> {
  static constexpr cudaDataType_t cuda_type = CUDA_R_16F;
  __host__ __device__ static float to_float(__half v) { return __half2float(v); }
  __host__ __device__ static __half from_float(float v) { return __float2half_rn(v); }
};

template <class T>
constexpr bool is_supported_v = std::is_same<T, float>::value || std::is_same<T, __half>::value;

}  // namespace scatterconv::cuda::detail
